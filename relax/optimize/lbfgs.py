"""A small projected L-BFGS minimiser with a serialisable state.

scipy.optimize's L-BFGS-B keeps its memory inside Fortran; to checkpoint a
relaxation and resume it to *the same* result, the whole state (position,
gradient, correction pairs, counters) must be data.  This module is that:
``fun(x) -> (f, g)`` on a flat float64 array, options in one dataclass and
an :class:`LBFGSState` that can be saved and restored.

Constraints enter through two optional callables:

- ``project(x) -> x``: map a trial point onto the feasible set (for the wall,
  clip heights);
- ``free_mask(x, g) -> bool array``: components allowed to move (an active
  bound pushing outward is frozen); the search direction is zero elsewhere.

A trial point where ``fun`` returns a non-finite value (for instance a mesh
whose triangles inverted) counts as a failed line-search step and is halved.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..options import option, validate

__all__ = ["LBFGSOptions", "LBFGSState", "lbfgs_step", "new_state"]


@dataclass(frozen=True)
class LBFGSOptions:
    """Options of :func:`lbfgs_step` (one place for all of them).

    Parameters
    ----------
    memory : int
        Number of correction pairs kept.
    gtol : float
        Stop when ``gnorm(g) <= gtol``, with ``gnorm`` supplied by the caller
        (default: max-abs of the free components).
    ftol : float
        Stop when the relative energy decrease over ``ftol_window`` iterations
        is below ``ftol``.
    ftol_window : int
    max_iter : int
        Iteration cap (counted over the whole run, across restarts).
    max_linesearch : int
        Halvings before the line search gives up.
    c1 : float
        Armijo constant.
    max_step : float
        Largest allowed max-abs displacement of one step (in units of x).
    """

    SECTION: ClassVar[str] = "lbfgs"

    memory: int = option(10, "int", low=1)
    gtol: float = option(1e-5, "float", low=0.0)
    ftol: float = option(1e-12, "float", low=0.0)
    ftol_window: int = option(10, "int", low=1)
    max_iter: int = option(2000, "int", low=1)
    max_linesearch: int = option(30, "int", low=1)
    c1: float = option(1e-4, "float", low=0.0)
    max_step: float = option(0.05, "float", low=0.0)

    def __post_init__(self):
        validate(self)


@dataclass
class LBFGSState:
    """Everything needed to continue a run exactly.

    Attributes
    ----------
    x, g : (N,) float64
        Current point and gradient.
    f : float
    s, y : list of (N,) float64
        Correction pairs, oldest first.
    nit, nfev : int
    f_history : list of float
        Energies after each iteration (for the relative-change test).
    """

    x: np.ndarray
    f: float
    g: np.ndarray
    s: list = field(default_factory=list)
    y: list = field(default_factory=list)
    nit: int = 0
    nfev: int = 1
    f_history: list = field(default_factory=list)

    def to_arrays(self):
        """Flat dict of arrays (for ``np.savez``)."""
        n = len(self.x)
        k = len(self.s)
        return {
            "x": self.x, "g": self.g, "f": np.array(self.f),
            "s": np.array(self.s).reshape(k, n), "y": np.array(self.y).reshape(k, n),
            "nit": np.array(self.nit), "nfev": np.array(self.nfev),
            "f_history": np.array(self.f_history, dtype=np.float64),
        }

    @classmethod
    def from_arrays(cls, a):
        return cls(x=np.array(a["x"], dtype=np.float64), f=float(a["f"]), g=np.array(a["g"], dtype=np.float64),
                   s=[np.array(r) for r in a["s"]], y=[np.array(r) for r in a["y"]],
                   nit=int(a["nit"]), nfev=int(a["nfev"]), f_history=[float(v) for v in a["f_history"]])


def new_state(fun, x0):
    """Evaluate ``fun`` at ``x0`` and start an empty memory."""
    x = np.array(x0, dtype=np.float64)
    f, g = fun(x)
    if not np.isfinite(f):
        raise ValueError(f"the energy is not finite at the starting point (got {f})")
    return LBFGSState(x=x, f=float(f), g=np.asarray(g, dtype=np.float64).copy(), f_history=[float(f)])


def _direction(g, s_list, y_list, mask, precondition=None):
    """Two-loop recursion ``-H g``; the initial inverse Hessian is ``γ I`` or ``γ P⁻¹``.

    With ``precondition`` (``q -> P⁻¹ q``), ``H₀ = γ P⁻¹`` and
    ``γ = sᵀy / yᵀP⁻¹y`` from the newest pair (1 without pairs).
    """
    q = np.where(mask, -g, 0.0)
    alphas = []
    rhos = []
    for s, y in zip(reversed(s_list), reversed(y_list)):
        rho = 1.0 / float(np.dot(y, s))
        a = rho * float(np.dot(s, q))
        q -= a * y
        alphas.append(a)
        rhos.append(rho)
    if precondition is not None:
        q = np.where(mask, precondition(np.where(mask, q, 0.0)), 0.0)
        if s_list:
            s, y = s_list[-1], y_list[-1]
            Py = precondition(np.where(mask, y, 0.0))
            q *= float(np.dot(s, y)) / float(np.dot(np.where(mask, y, 0.0), Py))
    elif s_list:
        s, y = s_list[-1], y_list[-1]
        q *= float(np.dot(s, y)) / float(np.dot(y, y))
    for (s, y), a, rho in zip(zip(s_list, y_list), reversed(alphas), reversed(rhos)):
        b = rho * float(np.dot(y, q))
        q += (a - b) * s
    return np.where(mask, q, 0.0)


def lbfgs_step(fun, state: LBFGSState, opts: LBFGSOptions, project=None, free_mask=None, precondition=None):
    """Take one L-BFGS iteration in place.

    ``precondition(q) -> P⁻¹ q`` (optional) is the initial inverse Hessian's
    shape (see :func:`_direction`); ``project`` and ``free_mask`` as in the
    module docstring.

    Returns
    -------
    ok : bool
        False when the line search failed to decrease the energy.
    """
    x, f, g = state.x, state.f, state.g
    mask = np.ones_like(x, dtype=bool) if free_mask is None else free_mask(x, g)
    d = _direction(g, state.s, state.y, mask, precondition)
    slope = float(np.dot(np.where(mask, g, 0.0), d))
    if not slope < 0:  # memory gave an ascent direction: reset to steepest descent
        state.s.clear()
        state.y.clear()
        d = np.where(mask, -g, 0.0)
        if precondition is not None:
            d = np.where(mask, precondition(d), 0.0)
        slope = float(np.dot(np.where(mask, g, 0.0), d))
        if slope == 0:
            return False
    dmax = float(np.max(np.abs(d)))
    alpha = 1.0
    if not state.s:
        alpha = min(1.0, opts.max_step / max(dmax, 1e-300))
    elif alpha * dmax > opts.max_step:
        alpha = opts.max_step / dmax
    for _ in range(opts.max_linesearch):
        xt = x + alpha * d
        if project is not None:
            xt = project(xt)
        ft, gt = fun(xt)
        state.nfev += 1
        if np.isfinite(ft) and ft <= f + opts.c1 * float(np.dot(np.where(mask, g, 0.0), xt - x)):
            break
        alpha *= 0.5
    else:
        return False
    gt = np.asarray(gt, dtype=np.float64)
    s = xt - x
    y = gt - g
    sy = float(np.dot(s, y))
    if sy > 1e-12 * float(np.dot(y, y)) and sy > 0:
        state.s.append(s)
        state.y.append(y)
        if len(state.s) > opts.memory:
            state.s.pop(0)
            state.y.pop(0)
    state.x, state.f, state.g = xt, float(ft), gt.copy()
    state.nit += 1
    state.f_history.append(float(ft))
    return True


def converged(state: LBFGSState, opts: LBFGSOptions, gnorm):
    """Return a status code 0/1 when a stopping test holds, else None."""
    if gnorm <= opts.gtol:
        return 0
    h = state.f_history
    w = opts.ftol_window
    if len(h) > w:
        f0, f1 = h[-1 - w], h[-1]
        if (f0 - f1) <= opts.ftol * max(abs(f0), abs(f1), 1.0):
            return 1
    return None
