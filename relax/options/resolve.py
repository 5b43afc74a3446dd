"""The resolution study's options, :class:`ResolveOptions`: the ``[resolve]`` section.

:mod:`relax.workflows.resolved` re-exports the class.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from shapes.names import DEFAULT_CORE

from . import OptionError, option, validate

__all__ = ["ResolveOptions"]


@dataclass(frozen=True)
class ResolveOptions:
    """Options of :func:`relax.workflows.resolved.resolved_minimum`: the ``[resolve]`` section.

    Parameters
    ----------
    vertices : int
        Template vertices of the start (the relaxer refines it where the shape needs it).
    max_vertices : int
        Vertex budget of the fine level; the coarse level gets a quarter (both override the
        relaxer's own ``max_vertices``, and the row records them).
    core : float
        Defect core size (R).
    fine : bool
        Compute the fine level (the resolution study); off: one level only.
    fine_modes : bool
        Start the fine level's eigensolver from the coarse certificate's block carried onto the
        subdivision (:func:`relax.optimize.subdivided_modes`), default on: with stretching (Υ 4) at
        20,470 vertices, 3 LOBPCG iterations instead of 6 (49 Hessian products instead of 85) for
        the sphere at r 1, Γ 0.796, and 13 instead of 20 (169 instead of 253) at r 8, Γ 0.05; λ_min
        the same to 3e-6 relative.  (It was off while the stretching products were differenced at
        a step of 1e-6, whose noise decided such certificates by their start:
        :data:`relax.optimize.hessian.STRETCHING_STEP`.)

    The resolution target is the relaxer's (``[relax] target``): the relaxer decides no status on
    a mesh that does not meet it.
    """

    SECTION: ClassVar[str] = "resolve"

    vertices: int = option(642, "int", low=12)
    max_vertices: int = option(10242, "int", low=12)
    core: float = option(DEFAULT_CORE, "float", low=0.0, unit="R")
    fine: bool = option(True, "bool")
    fine_modes: bool = option(True, "bool")

    def __post_init__(self):
        validate(self)
        if self.fine and self.max_vertices < 4 * self.vertices - 6:
            raise OptionError(f"resolve option max_vertices {self.max_vertices} cannot hold the fine level of a "
                              f"{self.vertices}-vertex mesh (needs {4 * self.vertices - 6})")
