"""The template names and the default defect core (no imports: scripts and tables read them cheaply).

The one copy of the tuple: :mod:`shapes.templates` builds these shapes, ``relax.tables.SHAPES``
(the row order of every energy table) is this tuple, and the workflows iterate over it.
"""
from __future__ import annotations

__all__ = ["TEMPLATE_NAMES", "DEFAULT_CORE"]

#: Template names, in the order used for every shape-indexed array.
TEMPLATE_NAMES: tuple[str, ...] = ("sphere", "icosahedron", "platelet")

#: Default Gaussian core of a defect charge, in units of R (SPEC section 2: the authors' r0 = 0.04 R).
DEFAULT_CORE: float = 0.04
