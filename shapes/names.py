"""The template names (no imports: ``relax.tables`` and the phase scripts read them cheaply).

The one copy of the tuple: :mod:`shapes.templates` builds these shapes, ``relax.tables.SHAPES``
(the row order of every energy table) is this tuple, and the workflows iterate over it.
"""
from __future__ import annotations

__all__ = ["TEMPLATE_NAMES"]

#: Template names, in the order used for every shape-indexed array.
TEMPLATE_NAMES: tuple[str, ...] = ("sphere", "icosahedron", "platelet")
