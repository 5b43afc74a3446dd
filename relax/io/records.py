"""Frozen dataclasses as strict JSON: :class:`Record` writes, reads and rebuilds nested records.

Floats that are not finite are kept apart from JSON's numbers: nan is written as ``null`` and ±inf
as the strings ``"inf"`` / ``"-inf"``, so the files are standard JSON and read back to the same
values (:func:`number`).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

__all__ = ["Record", "plain", "number"]


def number(x) -> float:
    """A float from a number, a numeric string (``"1.5"``, ``"inf"``) or JSON's ``null`` (missing or
    unreadable -> nan)."""
    if x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def plain(x):
    """JSON-ready copy of nested dicts/lists/tuples: numpy scalars and arrays to Python, nan -> None,
    ±inf -> "inf" / "-inf"."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else (None if math.isnan(f) else ("inf" if f > 0 else "-inf"))
    return x


class Record:
    """Base of a frozen dataclass that is saved as JSON and rebuilt from it.

    ``NESTED`` (a class attribute, not a field) names the fields that hold other records:
    ``{field: (kind, RecordClass)}`` with kind ``"one"``, ``"list"`` or ``"dict"`` (values).  Fields
    annotated ``float`` / ``Optional[float]`` are read through :func:`number`.  A ``schema`` field, if
    any, must match its default on reading.
    """

    NESTED: dict = {}

    def to_dict(self) -> dict:
        """Plain JSON-ready data (:func:`plain`)."""
        return plain(asdict(self))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, ensure_ascii=False)

    @classmethod
    def from_dict(cls, d):
        """The inverse of :meth:`to_dict`."""
        kw = {}
        for f in fields(cls):
            v = d[f.name]
            kind, sub = cls.NESTED.get(f.name, (None, None))
            if f.name == "schema" and v != f.default:
                raise ValueError(f"{cls.__name__}: schema {v!r}, this version reads {f.default!r}")
            if kind == "one" and v is not None:
                v = sub.from_dict(v)
            elif kind == "list":
                v = [sub.from_dict(x) for x in v]
            elif kind == "dict":
                v = {k: sub.from_dict(x) for k, x in v.items()}
            elif f.type == "float" or (f.type == "Optional[float]" and v is not None):
                v = number(v)
            kw[f.name] = v
        return cls(**kw)

    def save(self, path) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (overwriting)."""
        from .meshio_io import atomic_write_text

        return atomic_write_text(path, self.to_json() + "\n", overwrite=True)

    @classmethod
    def load(cls, path):
        """A record from a JSON file written by :meth:`save` (one-line ValueError when unreadable)."""
        p = Path(path)
        try:
            doc = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{p}: cannot read a {cls.__name__} ({exc})") from None
        return cls.from_dict(doc)
