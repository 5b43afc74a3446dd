"""One schema for every options class: declared fields, one validator, sections of a config file.

Every options dataclass of the project (:class:`relax.optimize.RelaxOptions`,
:class:`relax.optimize.lbfgs.LBFGSOptions`, :class:`relax.workflows.resolved.ResolveOptions`,
the run, sweep and job settings) declares its fields with :func:`option`, which records
the kind, the allowed range and the unit of each, and validates itself with
:func:`validate` in ``__post_init__``.  So the checks, their messages and the units
stand in one place, and a config file is read the same way by every workflow:

- a TOML (or JSON) file has one table per options class, named by the class's
  ``SECTION`` (``[relax]``, ``[resolve]``, ``[sweep]``, ``[run]``, ``[job]``, ...);
- :func:`from_mapping` builds an options object from such a table, refusing unknown
  keys with the valid ones listed;
- :func:`to_mapping` gives the plain dict that run folders record.

The package imports only :mod:`shapes.names` (the template names and the default core): layer 2.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Demo:
...     steps: int = option(10, "int", low=1)
...     tol: float = option(1e-6, "float", low=0.0, low_open=True, unit="kappa/R^3")
...     def __post_init__(self):
...         validate(self)
>>> from_mapping(Demo, {"steps": 3}).steps
3
>>> from_mapping(Demo, {"step": 3})
Traceback (most recent call last):
...
relax.options.OptionError: unknown [Demo] option 'step'; valid: steps, tol
>>> Demo(tol=-1.0)
Traceback (most recent call last):
...
relax.options.OptionError: Demo option tol must be a number > 0 (kappa/R^3), got -1.0
"""
from __future__ import annotations

import json
import math
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path

import numpy as np

__all__ = ["OptionError", "Spec", "REQUIRED", "option", "validate", "from_mapping", "from_sections", "to_mapping",
           "specs", "read_config", "split_sections", "describe"]

KINDS = ("int", "float", "bool", "str", "grid", "options")


class OptionError(ValueError):
    """An option value, key or file that cannot be used (one line naming the option)."""


@dataclass(frozen=True)
class Spec:
    """What one option may hold.

    Attributes
    ----------
    kind : {"int", "float", "bool", "str", "grid", "options"}
        ``grid``: a list of numbers or a ``"a,b,c"`` / ``"start:stop:count[:log]"`` string
        (parsed by the owner); ``options``: a nested options dataclass (its own section).
    low, high : float or None
        Inclusive bounds (``low_open``: ``low`` itself excluded).
    choices : tuple or None
        Allowed values (``str`` options).
    optional : bool
        ``None`` is allowed.
    unit : str
        Unit of the value ("" for dimensionless, counts and switches).
    """

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple | None = None
    optional: bool = False
    unit: str = ""

    def describe(self):
        """The allowed values in words, e.g. ``'an integer >= 1'``."""
        noun = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
                "grid": "a list of numbers", "options": "a table"}[self.kind]
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"<= {self.high:g}")
        text = noun + (" " + " and ".join(parts) if parts else "")
        if self.choices is not None:
            text = "one of " + ", ".join(map(str, self.choices))
        if self.optional:
            text += " (or none)"
        return text + (f" ({self.unit})" if self.unit else "")


#: the default of an option that must be given
REQUIRED = MISSING


def option(default, kind, *, low=None, high=None, low_open=False, choices=None, optional=False, unit="",
           factory=None):
    """A dataclass field with its :class:`Spec` (``factory``: a default made per instance;
    ``default=REQUIRED``: no default)."""
    if kind not in KINDS:
        raise ValueError(f"unknown option kind {kind!r}")
    meta = {"spec": Spec(kind, low, high, low_open, tuple(choices) if choices else None, optional, unit)}
    if default is REQUIRED and factory is None:
        return field(metadata=meta)
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def specs(cls):
    """``{name: Spec}`` of an options class, in declaration order."""
    return {f.name: f.metadata["spec"] for f in fields(cls) if "spec" in f.metadata}


def _section(obj_or_cls):
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    return getattr(cls, "SECTION", cls.__name__)


def _check(name, value, spec, section, error=None):
    """The value, coerced to its kind (int -> float), or an OptionError naming the option."""
    def bad():
        return (error or OptionError)(f"{section} option {name} must be {spec.describe()}, got {value!r}")

    if value is None:
        if spec.optional:
            return None
        raise bad()
    k = spec.kind
    if k == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise bad()
        return bool(value)
    if k == "str":
        if not isinstance(value, str) or (spec.choices is not None and value not in spec.choices):
            raise bad()
        return value
    if k in ("grid", "options"):
        return value
    if isinstance(value, (bool, np.bool_)):
        raise bad()
    if k == "int":
        if not isinstance(value, (int, np.integer)):
            raise bad()
        v = int(value)
    else:
        if not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(float(value)):
            raise bad()
        v = float(value)
    if spec.low is not None and (v < spec.low or (spec.low_open and v == spec.low)):
        raise bad()
    if spec.high is not None and v > spec.high:
        raise bad()
    return v


def validate(obj, error=None):
    """Check (and coerce in place: int -> float, numpy scalars -> Python) every declared field.

    Parameters
    ----------
    obj : an options dataclass instance
    error : type, optional
        The exception class raised (a subclass of :class:`OptionError`; default that).

    Raises
    ------
    OptionError
        Naming the first field whose value is not allowed.
    """
    section = _section(obj)
    for name, spec in specs(type(obj)).items():
        v = _check(name, getattr(obj, name), spec, section, error)
        object.__setattr__(obj, name, v)


def from_mapping(cls, mapping, *, section=None, error=None):
    """An options object from a mapping of its field names (a config-file table).

    Unknown keys are refused with the valid ones listed; a nested options field may be
    given as a mapping of its own keys.
    """
    section = section or _section(cls)
    error = error or OptionError
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise error(f"[{section}] must be a table of options, got {type(mapping).__name__}")
    known = [f.name for f in fields(cls) if f.init]
    unknown = sorted(set(mapping) - set(known))
    if unknown:
        s = "s" if len(unknown) > 1 else ""
        raise error(f"unknown [{section}] option{s} {', '.join(map(repr, unknown))}; "
                          f"valid: {', '.join(known)}")
    kw = {}
    for f in fields(cls):
        if f.name not in mapping:
            continue
        v = mapping[f.name]
        sub = f.metadata.get("spec")
        if sub is not None and sub.kind == "options" and isinstance(v, dict):
            v = from_mapping(_nested_type(cls, f), v, error=error)
        kw[f.name] = v
    return cls(**kw)


def from_sections(cls, parts, top, nested=(), error=None):
    """An options object from :func:`split_sections`' tables: ``parts[top]`` with each table named in
    ``nested`` as the nested options field of that name; every OptionError re-raised as ``error``."""
    error = error or OptionError
    try:
        return from_mapping(cls, {**parts[top], **{k: parts[k] for k in nested}}, error=error)
    except error:
        raise
    except OptionError as exc:
        raise error(str(exc)) from None


def _nested_type(cls, f):
    """The options class of a nested field (from its default)."""
    if f.default is not MISSING and is_dataclass(f.default):
        return type(f.default)
    if f.default_factory is not MISSING:
        return type(f.default_factory())
    raise TypeError(f"{cls.__name__}.{f.name}: a nested options field needs a default")


def to_mapping(obj):
    """Plain, JSON-able dict of an options object (nested options as dicts, tuples as lists)."""
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if is_dataclass(v) and not isinstance(v, type):
            v = to_mapping(v)
        elif isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, (np.integer, np.floating, np.bool_)):
            v = v.item()
        out[f.name] = v
    return out


def read_config(path):
    """The tables of a TOML (or ``.json``) config file, as a dict."""
    path = Path(path)
    if not path.is_file():
        raise OptionError(f"config file not found: {path}")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            doc = json.loads(text)
        else:
            import tomllib

            doc = tomllib.loads(text)
    except Exception as exc:
        raise OptionError(f"cannot parse {path}: {' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict):
        raise OptionError(f"{path}: a config file holds tables of options")
    return doc


def split_sections(doc, sections, top, legacy=None, where="config"):
    """Sort a config document into one mapping per section.

    Parameters
    ----------
    doc : dict
        The file's content: tables named after sections, and top-level keys.
    sections : dict of str -> type
        The options class of each table the workflow accepts (e.g. ``{"relax": RelaxOptions}``).
    top : str
        The section that top-level keys belong to (the workflow's own, e.g. ``"run"``).
    legacy : dict of str -> (str, str), optional
        Top-level keys of older files that still work: ``{old key: (section, new key)}``.
    where : str
        Named in error messages (the file).

    Returns
    -------
    dict of str -> dict
        A mapping for every name in ``sections``.

    Raises
    ------
    OptionError
        For an unknown table, a key given twice, or a top-level key that belongs in another
        section (the message names the section).
    """
    legacy = legacy or {}
    out = {name: {} for name in sections}
    for k, v in doc.items():
        if k in sections and k != top and isinstance(v, dict):
            out[k].update(v)
    own = [f.name for f in fields(sections[top])] if top in sections else []
    for k, v in doc.items():
        if k in sections and k != top and isinstance(v, dict):
            continue
        if k == top and isinstance(v, dict):
            for kk, vv in v.items():
                _put(out, top, kk, vv, where)
            continue
        if k in legacy:
            sec, new = legacy[k]
            _put(out, sec, new, v, where)
        elif k in own:
            _put(out, top, k, v, where)
        else:
            home = [s for s, cls in sections.items() if k in specs(cls) and s != top]
            if home:
                raise OptionError(f"{where}: option {k!r} belongs in the [{home[0]}] section")
            if isinstance(v, dict):
                raise OptionError(f"{where}: unknown section [{k}]; valid: {', '.join(sections)}")
            _put(out, top, k, v, where)     # unknown: refused by from_mapping with the valid keys
    return out


def _put(out, section, key, value, where):
    if key in out[section]:
        raise OptionError(f"{where}: option {key!r} of [{section}] is given twice")
    out[section][key] = value


def describe(cls):
    """Markdown table of an options class: name, default, allowed values (with unit)."""
    rows = [f"| [{_section(cls)}] option | default | allowed |", "| --- | --- | --- |"]
    for f in fields(cls):
        spec = f.metadata.get("spec")
        if spec is None:
            continue
        d = f.default if f.default is not MISSING else "(per instance)"
        rows.append(f"| `{f.name}` | `{d}` | {spec.describe()} |")
    return "\n".join(rows)
