"""The continuation's options, :class:`ContinuationOptions`: the ``[continue]`` section.

:mod:`relax.workflows.continuation` re-exports the class.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from . import REQUIRED, OptionError, option, validate

__all__ = ["ContinuationOptions", "PARAMETERS"]

#: the material parameters a branch can be followed in (fields of relax.energy.total.Parameters)
PARAMETERS = ("gamma", "r", "upsilon", "pi")


@dataclass(frozen=True)
class ContinuationOptions:
    """Options of a branch of certified minima followed in one parameter (SPEC section 7).

    Parameters
    ----------
    start, stop : float
        The branch runs from ``start`` to ``stop`` (either direction: cooling is ``gamma`` falling).
    param : {"gamma", "r", "upsilon", "pi"}
        The parameter followed; the others are fixed by the run.
    step : float
        The first step ``|Δparam|``.
    max_step : float
        The largest step (``--max-dparam``).
    min_step : float
        The smallest step: a corrector that fails at it ends the search for a nearby minimum there.
    grow, shrink : float
        Step factors after an easy corrector (at most ``easy_iterations``) and after a failed, slow
        (more than ``slow_iterations``) or class-changing one.
    easy_iterations, slow_iterations : int
    locate_tol : float
        A critical value is located to this relative accuracy (``|Δparam| <= locate_tol |param|``).
    max_locate : int
        Corrector solves allowed to locate one critical value.
    multiplicity_rtol, multiplicity_atol : float
        Eigenvalues within ``atol + rtol × |λ|`` (κ/R⁴) of the critical one count toward its
        multiplicity (at the located point, where the critical eigenvalue is about zero, ``atol``
        sets the scale: a fraction of the lowest eigenvalue's slope times the bracket).
    jump_amplitude : float
        Largest vertex displacement (R) of the push along ± the critical mode at a jump.
    jumps : bool
        Past a critical point, push along the critical mode and follow what the droplet falls to;
        off: the branch ends at its first critical point (located and named all the same).
    max_critical : int
        A direction ends after this many critical points (0: no limit), its last jump recorded.
    heat : bool
        After the branch reaches ``stop``, follow the minimum reached back to ``start`` (the
        hysteresis loop).
    max_steps : int
        Accepted steps at most, per direction.
    vertices : int
        Template resolution of the first state.
    """

    SECTION: ClassVar[str] = "continue"

    start: float = option(REQUIRED, "float")
    stop: float = option(REQUIRED, "float")
    param: str = option("gamma", "str", choices=PARAMETERS)
    step: float = option(0.05, "float", low=0.0, low_open=True)
    max_step: float = option(0.1, "float", low=0.0, low_open=True)
    min_step: float = option(1e-4, "float", low=0.0, low_open=True)
    grow: float = option(1.5, "float", low=1.0)
    shrink: float = option(0.5, "float", low=0.0, low_open=True, high=1.0)
    easy_iterations: int = option(8, "int", low=0)
    slow_iterations: int = option(40, "int", low=1)
    locate_tol: float = option(1e-4, "float", low=0.0, low_open=True)
    max_locate: int = option(16, "int", low=1)
    multiplicity_rtol: float = option(0.05, "float", low=0.0)
    multiplicity_atol: float = option(0.5, "float", low=0.0, unit="kappa/R^4")
    jump_amplitude: float = option(0.05, "float", low=0.0, low_open=True, unit="R")
    jumps: bool = option(True, "bool")
    max_critical: int = option(0, "int", low=0)
    heat: bool = option(False, "bool")
    max_steps: int = option(200, "int", low=1)
    vertices: int = option(2562, "int", low=12)

    def __post_init__(self):
        validate(self)
        if self.start == self.stop:
            raise OptionError("continue options start and stop must differ")
        if self.min_step > self.max_step or self.step > self.max_step:
            raise OptionError(f"continue options need min_step <= step <= max_step, got {self.min_step}, "
                              f"{self.step}, {self.max_step}")
        if self.param in ("r",) and min(self.start, self.stop) <= 0:
            raise OptionError("continue option param r needs positive start and stop")
        if self.param in ("upsilon", "pi") and min(self.start, self.stop) < 0:
            raise OptionError(f"continue option param {self.param} needs start and stop >= 0")
