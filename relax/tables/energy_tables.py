"""Energy tables: the five dimensionless numbers of each droplet template.

An energy table holds, for each of the three templates ``sphere``,
``icosahedron`` and ``platelet`` (scaled to R = 1), the five coefficients of

    ℰ(r) = ℰ_W − ℰ_H r + (Γ ℰ_C + Υ ℰ_S) r² + Π ℰ_G r⁴

(SPEC.md section 1): ``E_W`` (Willmore, 2∫H² dA), ``E_H`` (spontaneous
curvature, 4∫H dA), ``E_C`` (area), ``E_S`` (stretching, ½∫σ² dA) and ``E_G``
(buoyancy, ∫(z_wall − z) dV).  All are dimensionless.

File format
-----------
A JSON or TOML file (chosen by the ``.json`` / ``.toml`` extension)::

    {
      "name": "my-table",            # optional label, defaults to the file stem
      "convention": "signed",        # optional: "signed", "paper" or free text
      "source": "where it came from",  # optional
      "sphere":      {"E_W": 25.4, "E_H": 50.3, "E_C": 12.6, "E_S": 0.0028, "E_G": 4.19},
      "icosahedron": {"E_W": ..., "E_H": ..., "E_C": ..., "E_S": ..., "E_G": ...},
      "platelet":    {"E_W": ..., "E_H": ..., "E_C": ..., "E_S": ..., "E_G": ...}
    }

or in TOML::

    name = "my-table"
    convention = "signed"
    [sphere]
    E_W = 25.4
    ...

The output of ``scripts/table1.py --json`` has this shape and is accepted as
is; extra keys inside a shape (``Phi``, ``vertices``, ...) and extra top-level
keys are ignored.  Every shape and every term is required; each value must be
a finite real number, ``E_S``, ``E_G`` and ``E_H`` must be >= 0 and ``E_W``,
``E_C`` must be > 0.

Built-in tables
---------------
``"paper"``
    Table 1 of the paper as printed, from the package data file
    ``relax/tables/data/table1_paper.json`` (the only copy of those numbers in the
    project).  Its ℰ_H row follows the paper's (unsigned, 4 Σ|H|A) convention.
``"computed"``
    Computed from the project's templates by
    :func:`relax.tables.table1.compute_table` at a given mesh resolution and ℰ_H
    convention (``"signed"``, the default, or ``"paper"``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from relax.energy.terms import CONVENTIONS, TERMS
from shapes.names import TEMPLATE_NAMES as SHAPES

__all__ = [
    "SHAPES",
    "TERMS",
    "EnergyTable",
    "TableUnavailableError",
    "load_table",
    "table_from_mapping",
    "paper_table",
]


_STRICTLY_POSITIVE = ("E_W", "E_C")
_PAPER_FILE = "table1_paper.json"


class TableUnavailableError(RuntimeError):
    """A built-in table that cannot be produced in this installation."""


@dataclass(frozen=True)
class EnergyTable:
    """The five energy numbers of the three templates.

    Parameters
    ----------
    values : ndarray, shape (3, 5), float64
        ``values[i, j]`` is term ``TERMS[j]`` of shape ``SHAPES[i]``;
        dimensionless.  Stored read-only.
    name : str
        Short label (``"paper"``, ``"computed-signed-N5000"``, a file stem).
    convention : str
        ℰ_H convention: ``"paper"`` (unsigned 4 Σ|H|A, as in Table 1),
        ``"signed"`` (4 Σ H A) or free text for user tables.
    source : str
        Free-text provenance.

    Notes
    -----
    Build instances through :func:`table_from_mapping` or :func:`load_table`,
    which validate; the constructor itself validates too.
    """

    values: np.ndarray
    name: str = "unnamed"
    convention: str = "unspecified"
    source: str = ""

    def __post_init__(self):
        v = np.array(self.values, dtype=np.float64, copy=True)
        if v.shape != (len(SHAPES), len(TERMS)):
            raise ValueError(
                f"energy table {self.name!r}: values must have shape "
                f"{(len(SHAPES), len(TERMS))} (shapes x terms), got {v.shape}"
            )
        for i, shape in enumerate(SHAPES):
            for j, term in enumerate(TERMS):
                _check_value(self.name, shape, term, v[i, j])
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    def get(self, shape: str, term: str) -> float:
        """One number, e.g. ``table.get("icosahedron", "E_H")``."""
        return float(self.values[_shape_index(shape), _term_index(term)])

    def row(self, shape: str) -> dict[str, float]:
        """The five terms of one shape as a ``{term: value}`` dict."""
        i = _shape_index(shape)
        return {t: float(self.values[i, j]) for j, t in enumerate(TERMS)}

    def delta(self, a: str, b: str) -> dict[str, float]:
        """Term-by-term difference ``b − a`` (e.g. ico − sphere for a=sphere)."""
        ia, ib = _shape_index(a), _shape_index(b)
        return {t: float(self.values[ib, j] - self.values[ia, j]) for j, t in enumerate(TERMS)}

    def as_dict(self) -> dict[str, Any]:
        """The table in the documented file format (JSON-serialisable)."""
        out: dict[str, Any] = {"name": self.name, "convention": self.convention}
        if self.source:
            out["source"] = self.source
        for shape in SHAPES:
            out[shape] = self.row(shape)
        return out

    def replace(self, shape: str, term: str, value: float, *, name: str | None = None,
                convention: str | None = None) -> "EnergyTable":
        """A copy with one number changed (validated)."""
        v = np.array(self.values)
        v[_shape_index(shape), _term_index(term)] = value
        return EnergyTable(v, name=self.name if name is None else name,
                           convention=self.convention if convention is None else convention,
                           source=self.source)


def _shape_index(shape: str) -> int:
    try:
        return SHAPES.index(shape)
    except ValueError:
        raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}") from None


def _term_index(term: str) -> int:
    try:
        return TERMS.index(term)
    except ValueError:
        raise ValueError(f"unknown term {term!r}; expected one of {TERMS}") from None


def _check_value(name: str, shape: str, term: str, x: Any) -> float:
    where = f"energy table {name!r}: {shape}.{term}"
    if isinstance(x, (bool, np.bool_)) or x is None or isinstance(x, (str, bytes)):
        raise ValueError(f"{where} must be a real number, got {x!r}")
    try:
        xf = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a real number, got {x!r}") from None
    if not math.isfinite(xf):
        raise ValueError(f"{where} must be finite, got {xf!r}")
    if xf < 0:
        raise ValueError(f"{where} = {xf!r} is negative; all terms must be >= 0")
    if term in _STRICTLY_POSITIVE and xf == 0:
        raise ValueError(f"{where} must be > 0, got 0")
    return xf


def table_from_mapping(data: Mapping[str, Any], *, name: str | None = None,
                       convention: str | None = None, source: str | None = None) -> EnergyTable:
    """Validate a ``{shape: {term: value}}`` mapping and build an :class:`EnergyTable`.

    Parameters
    ----------
    data : mapping
        In the documented file format (see the module docstring); optional
        top-level ``name``, ``convention``, ``source`` are used unless
        overridden by the keyword arguments.  Extra keys are ignored.
    name, convention, source : str, optional
        Labels overriding those in ``data``.

    Returns
    -------
    EnergyTable

    Raises
    ------
    ValueError
        If ``data`` is not a mapping, a shape or term is missing, or a value is
        not a finite real number of the allowed sign.  The message names the
        offending shape and term.
    """
    label = name if name is not None else data.get("name", "unnamed") if isinstance(data, Mapping) else "unnamed"
    label = str(label)
    if not isinstance(data, Mapping):
        raise ValueError(f"energy table {label!r}: expected a mapping of shapes, got {type(data).__name__}")
    missing = [s for s in SHAPES if s not in data]
    if missing:
        raise ValueError(
            f"energy table {label!r}: missing shape(s) {missing}; a table needs all of {list(SHAPES)}"
        )
    values = np.empty((len(SHAPES), len(TERMS)))
    for i, shape in enumerate(SHAPES):
        entry = data[shape]
        if not isinstance(entry, Mapping):
            raise ValueError(
                f"energy table {label!r}: {shape} must map term names to numbers, got {type(entry).__name__}"
            )
        absent = [t for t in TERMS if t not in entry]
        if absent:
            raise ValueError(
                f"energy table {label!r}: {shape} is missing term(s) {absent}; each shape needs {list(TERMS)}"
            )
        for j, term in enumerate(TERMS):
            values[i, j] = _check_value(label, shape, term, entry[term])
    conv = convention if convention is not None else str(data.get("convention", "unspecified"))
    src = source if source is not None else str(data.get("source", ""))
    return EnergyTable(values, name=label, convention=conv, source=src)


def paper_table() -> EnergyTable:
    """Table 1 of the paper as printed (from ``relax/tables/data/table1_paper.json``)."""
    text = resources.files("relax.tables").joinpath("data", _PAPER_FILE).read_text(encoding="utf-8")
    return table_from_mapping(json.loads(text), source=None)


def _read_file(path: Path) -> Mapping[str, Any]:
    if not path.is_file():
        raise ValueError(f"energy table file {str(path)!r} does not exist (or is not a file)")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            with path.open("r", encoding="utf-8") as fh:
                return json.load(fh)
        if suffix == ".toml":
            try:
                import tomllib  # Python >= 3.11
            except ModuleNotFoundError:  # pragma: no cover - Python 3.10
                try:
                    import tomli as tomllib
                except ModuleNotFoundError:
                    raise ValueError("reading TOML tables on Python 3.10 needs the 'tomli' package") from None
            with path.open("rb") as fh:
                return tomllib.load(fh)
    except json.JSONDecodeError as exc:
        raise ValueError(f"energy table file {str(path)!r} is not valid JSON: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"energy table file {str(path)!r} is not UTF-8 text: {exc}") from None
    except Exception as exc:  # tomllib.TOMLDecodeError and friends
        if type(exc).__name__ == "TOMLDecodeError":
            raise ValueError(f"energy table file {str(path)!r} is not valid TOML: {exc}") from None
        raise
    raise ValueError(
        f"energy table file {str(path)!r}: unknown extension {path.suffix!r}; use .json or .toml"
    )


def load_table(spec: Any = "paper", *, vertices: int | None = None,
               convention: str = "signed") -> EnergyTable:
    """Load an energy table from a name, a file, a mapping or a table.

    Parameters
    ----------
    spec : {"paper", "computed"} or str or os.PathLike or mapping or EnergyTable
        ``"paper"``: Table 1 as printed.  ``"computed"``: computed from the
        templates by :func:`relax.tables.table1.compute_table`.  Otherwise a path to a
        ``.json`` or ``.toml`` file in the documented format, a mapping in that
        format, or an :class:`EnergyTable` (returned unchanged).
    vertices : int, optional
        Mesh resolution (number of vertices) for ``"computed"``; ``None`` uses
        ``compute_table``'s default.  Ignored otherwise.
    convention : {"signed", "paper"}
        ℰ_H convention for ``"computed"``.  Ignored otherwise.

    Returns
    -------
    EnergyTable

    Raises
    ------
    ValueError
        Unknown name, missing or malformed file, or invalid table contents.
    TableUnavailableError
        ``"computed"`` requested but :mod:`relax.tables.table1` is not available.
    """
    if isinstance(spec, EnergyTable):
        return spec
    if isinstance(spec, Mapping):
        return table_from_mapping(spec)
    if isinstance(spec, str) and spec == "paper":
        return paper_table()
    if isinstance(spec, str) and spec == "computed":
        return _computed_table(vertices, convention)
    if isinstance(spec, (str, Path)) or hasattr(spec, "__fspath__"):
        path = Path(spec)
        if path.suffix.lower() not in (".json", ".toml") and not path.exists():
            raise ValueError(
                f"unknown energy table {str(spec)!r}: expected 'paper', 'computed' or a path to a .json/.toml file"
            )
        data = _read_file(path)
        if not isinstance(data, Mapping):
            raise ValueError(f"energy table file {str(path)!r}: top level must be an object of shapes")
        return table_from_mapping(data, name=str(data.get("name", path.stem)),
                                  source=str(data.get("source", str(path))))
    raise ValueError(f"cannot make an energy table from {type(spec).__name__} {spec!r}")


def _computed_table(vertices: int | None, convention: str) -> EnergyTable:
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be 'signed' or 'paper', got {convention!r}")
    if vertices is not None:
        if isinstance(vertices, bool) or int(vertices) != vertices or vertices <= 0:
            raise ValueError(f"vertices must be a positive integer, got {vertices!r}")
        vertices = int(vertices)
    try:
        from relax.tables.table1 import compute_table  # lazy: it loads the templates and the stress solver
    except ImportError as exc:
        raise TableUnavailableError(
            "--table computed needs relax.tables.table1.compute_table, which is not available in this "
            f"installation ({exc}); use --table paper or a table file instead"
        ) from None
    kwargs: dict[str, Any] = {"convention": convention}
    if vertices is not None:
        kwargs["vertices"] = vertices
    try:
        data = compute_table(**kwargs)
    except ImportError as exc:  # a dependency of compute_table (templates, ...) is missing
        raise TableUnavailableError(
            f"--table computed: relax.tables.table1.compute_table cannot run in this installation ({exc}); "
            "use --table paper or a table file instead"
        ) from None
    res = "default" if vertices is None else str(vertices)
    return table_from_mapping(
        data,
        name=f"computed-{convention}-N{res}",
        convention=convention,
        source=f"relax.tables.table1.compute_table(vertices={res}, convention={convention!r})",
    )
