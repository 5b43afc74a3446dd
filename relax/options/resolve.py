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

    The resolution target is the relaxer's (``[relax] target``): the relaxer decides no status on
    a mesh that does not meet it.
    """

    SECTION: ClassVar[str] = "resolve"

    vertices: int = option(642, "int", low=12)
    max_vertices: int = option(10242, "int", low=12)
    core: float = option(DEFAULT_CORE, "float", low=0.0, unit="R")
    fine: bool = option(True, "bool")

    def __post_init__(self):
        validate(self)
        if self.fine and self.max_vertices < 4 * self.vertices - 6:
            raise OptionError(f"resolve option max_vertices {self.max_vertices} cannot hold the fine level of a "
                              f"{self.vertices}-vertex mesh (needs {4 * self.vertices - 6})")
