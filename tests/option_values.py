"""Non-default values for every declared option of an options class (for the schema tests)."""
from __future__ import annotations

from dataclasses import MISSING, fields

from relax.options import specs


def nondefault(cls, skip=()):
    """``{name: value}`` with a valid value different from the default for every scalar option."""
    out = {}
    defaults = {f.name: f.default for f in fields(cls)}
    for name, spec in specs(cls).items():
        d = defaults[name]
        if name in skip or d is MISSING or spec.kind in ("options", "grid", "str"):
            continue
        if spec.kind == "bool":
            v = not d
        elif spec.kind == "int":
            v = d + 1 if spec.high is None or d + 1 <= spec.high else d - 1
        else:
            v = d * 1.25 if d else 0.5
            if spec.high is not None and v > spec.high:
                v = 0.5 * (d + spec.high)
        out[name] = v
    return out
