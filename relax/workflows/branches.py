"""Branches of certified minima in one parameter: predictor, corrector, critical points, jumps.

The numerical core of the continuation (:mod:`relax.workflows.continuation` adds the folder,
the outputs and resume).  A branch is a sequence of certified minima ``(p_k, X_k)`` of the energy
at parameter values ``p_k`` (SPEC section 7):

- **predictor**: the secant ``X = X_k + (p − p_k) (X_k − X_{k−1}) / (p_k − p_{k−1})`` on a common
  mesh (the last state where the mesh changed), scaled to the droplet's volume;
- **corrector**: the relaxer from the prediction, with saddle escape off, so a state that lost
  its stability is seen as a saddle instead of being left;
- **step control**: the step grows after an easy corrector and shrinks after a failed, slow or
  class-changing one;
- **critical points** (:func:`locate_critical`): where ``λ_min`` changes sign between two steps
  (the branch continues as a saddle: a symmetry-breaking point) the root of ``λ_min(p)`` is found by
  regula falsi with the Illinois modification; where the branch ends (no minimum near the
  prediction past a point: a fold) by bisection accelerated by the secant of ``λ_min |λ_min|``,
  which is linear in ``p`` near a fold where ``λ_min`` goes like ``√(p − p_c)``;
- **jumps** (:func:`jump`): past a critical point the saddle is pushed along ± the critical mode
  (for a degenerate ``l = 2`` mode along ±Y₂₀ about z, the prolate and oblate sides) and relaxed
  with escape on; what it falls to (a certified minimum, a runaway, ...) is the answer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..energy.total import Parameters
from ..mesh import geometry as geo
from ..optimize import RelaxOptions, relax_droplet

__all__ = ["Point", "Corrector", "predict", "multiplicity", "locate_critical", "jump", "with_param",
           "on_branch", "Located"]


def with_param(params, name, value):
    """``params`` with one field replaced (``name`` one of gamma, r, upsilon, pi)."""
    d = {"r": params.r, "gamma": params.gamma, "upsilon": params.upsilon, "pi": params.pi}
    d[name] = float(value)
    return Parameters(d["r"], d["gamma"], d["upsilon"], d["pi"])


@dataclass
class Point:
    """One state on a branch: the parameter value and the relaxation that reached it.

    Attributes
    ----------
    value : float
    result : relax.optimize.RelaxResult
    branch : int
        Branch number (0 for the first, one more after every jump).
    """

    value: float
    result: object
    branch: int = 0

    @property
    def x(self):
        return self.result.x

    @property
    def faces(self):
        return self.result.faces

    @property
    def lambda_min(self):
        st = self.result.stability
        return float(st["lambda_min"]) if st else math.nan

    @property
    def eigenvalues(self):
        st = self.result.stability
        return list(st["eigenvalues"]) if st else []


def _same_mesh(a, b):
    return a.shape == b.shape and np.array_equal(a, b)


def scale_to_volume(X, faces, volume, wall):
    """``X`` scaled about its centroid (on the wall: about the point of the wall above it) to ``volume``."""
    V = geo.enclosed_volume(X, faces)
    c = X.mean(axis=0)
    if wall:
        c = np.array([c[0], c[1], float(X[:, 2].max())])
    return c + np.cbrt(volume / V) * (X - c)


def predict(prev, cur, value, volume, wall=False):
    """The secant predictor at ``value`` from the last two points (the last one alone when they have
    different meshes or there is no earlier point), at the droplet's volume."""
    if prev is None or not _same_mesh(prev.faces, cur.faces) or prev.value == cur.value:
        X = np.array(cur.x)
    else:
        t = (value - cur.value) / (cur.value - prev.value)
        X = cur.x + t * (cur.x - prev.x)
    return scale_to_volume(X, cur.faces, volume, wall)


def on_branch(result, X_pred, cls, drift):
    """Whether a corrector stayed on the branch: a stationary state of the same class whose vertices
    moved at most ``drift`` (RMS, R) from the prediction (same mesh), or any such state when the
    mesh was refined."""
    if result.final["family"] != cls:
        return False
    if len(result.x) == len(X_pred):
        return float(np.sqrt(np.mean(np.sum((result.x - X_pred) ** 2, axis=1)))) <= drift
    n = len(X_pred)
    return len(result.x) >= n and float(np.sqrt(np.mean(np.sum((result.x[:n] - X_pred) ** 2, axis=1)))) <= drift


class Corrector:
    """The relaxer as a corrector at given parameter values (counts its solves).

    Parameters
    ----------
    defects : Defects or None
    defect_vertices : (k,) int64 or None
        Of the first state's mesh (refinements carry them in each result).
    params : Parameters
        The fixed parameters; one field is replaced per call.
    name : str
        The parameter followed.
    options : RelaxOptions
    """

    def __init__(self, defects, params, name, options, warm=None):
        self.defects = defects
        self.params = params
        self.name = name
        self.options = options
        self.solves = 0
        self.warm = warm

    def __call__(self, point, value, X, escape=False):
        """Relax from ``X`` (on ``point``'s mesh) at ``value``; escape off unless asked.

        Every call starts from the last one's :class:`~relax.optimize.minimize.WarmStart` when it is
        on the same mesh: the stress solver (its kept factor and guesses), the metric's elimination
        order, the Hessian colouring and the certificate's modes (its eigensolver starts from them,
        so a small step is certified in one or two iterations).  The warm start is part of the
        branch's state (:meth:`warm_state`), so a resumed branch repeats the same arithmetic.
        """
        self.solves += 1
        opts = replace(self.options, escape=bool(escape))
        res = relax_droplet(X, point.faces, self.defects, point.result.defect_vertices,
                            with_param(self.params, self.name, value), opts, warm=self.warm)
        self.warm = getattr(res, "warm", None)
        return res

    def warm_state(self):
        """The warm start as plain arrays (for a checkpoint), or an empty dict."""
        w = self.warm
        if w is None:
            return {}
        out = {"faces": np.array(w.faces)}
        for key, a in (("dv", w.defect_vertices), ("order", w.metric_order), ("modes", w.modes)):
            if a is not None:
                out[key] = np.array(a)
        if w.stress_solver is not None:
            out.update({f"solver_{k}": np.asarray(v) for k, v in w.stress_solver.get_state().items()})
        return out

    def set_warm_state(self, arrays):
        """Rebuild the warm start from :meth:`warm_state` (none when empty)."""
        if "faces" not in arrays:
            self.warm = None
            return
        from ..energy.stretching import LEAF
        from ..optimize.minimize import WarmStart
        from ..stress.poisson import StressSolver

        def get(key, dtype):
            return np.array(arrays[key], dtype=dtype) if key in arrays else None

        faces, dv = get("faces", np.int64), get("dv", np.int64)
        solver = None
        if "solver_perm" in arrays:   # the kept factor is recomputed from its anchor, bit for bit
            state = {k[7:]: np.asarray(v) for k, v in arrays.items() if k.startswith("solver_")}
            solver = StressSolver.from_state(faces, self.defects, dv, state, leaf=LEAF)
        self.warm = WarmStart(faces=faces, defect_vertices=dv, defects=self.defects, stress_solver=solver,
                              metric_order=get("order", np.int64), colouring=None,
                              modes=get("modes", np.float64))


def multiplicity(eigenvalues, rtol, atol):
    """Number of the lowest eigenvalues within ``atol + rtol max(|λ_i|, |λ_1|)`` of the lowest."""
    lam = np.asarray(eigenvalues, dtype=float)
    if lam.size == 0:
        return 0
    tol = atol + rtol * np.maximum(np.abs(lam), abs(lam[0]))
    return int(np.sum(np.abs(lam - lam[0]) <= tol))


@dataclass
class Located:
    """A located critical value: ``value``, ``kind`` (``"symmetry-breaking"`` or ``"fold"``), the
    bracket it lies in, the solves used and every evaluation ``(value, λ_min or None)``."""

    value: float
    kind: str
    bracket: tuple
    solves: int
    evaluations: list
    converged: bool


def _secant_root(a, fa, b, fb):
    return b - fb * (b - a) / (fb - fa)


def locate_critical(lam, a, la, b, lb, tol, max_solves, a_prev=None, la_prev=None):
    """The parameter value where the branch loses stability, between ``a`` (stable, ``la > 0``) and ``b``.

    Parameters
    ----------
    lam : callable
        ``lam(p) -> λ_min`` of the branch's stationary state at ``p`` (escape off), or None when the
        branch has no state there (past a fold).
    a, la : float
        The last stable point and its lowest eigenvalue (> 0).
    b : float
        The first point past it; ``lb`` its ``λ_min`` (< 0: the branch continues as a saddle), or
        None (no state: a fold).
    tol : float
        Relative accuracy: the search stops when the bracket is below ``tol × |p|``.
    max_solves : int
        Calls of ``lam`` at most.
    a_prev, la_prev : float, optional
        An earlier stable point (for the fold's secant on ``λ |λ|``).

    Returns
    -------
    Located
    """
    evals = []
    kind = "symmetry-breaking" if lb is not None else "fold"
    if lb is not None:
        lb = min(lb, 0.0)   # a lost end not certified unstable (marginal, λ within its margin): at the root
    side = 0          # Illinois: which end was kept last (-1 a, +1 b)
    fa, fb = la, lb
    prev = (a_prev, la_prev) if a_prev is not None and la_prev is not None and la_prev > 0 else None
    while len(evals) < max_solves and abs(b - a) > tol * max(abs(a), abs(b), 1e-300):
        if fb is not None:
            p = _secant_root(a, fa, b, fb)
        else:
            p = _fold_guess(a, la, prev, b)
        lo, hi = min(a, b), max(a, b)
        margin = 0.02 * (hi - lo)
        p = min(max(p, lo + margin), hi - margin)
        lp = lam(p)
        evals.append((float(p), None if lp is None else float(lp)))
        if lp is not None and abs(lp) <= 1e-12 * abs(la):      # on the root itself
            return Located(value=float(p), kind=kind if lb is None else "symmetry-breaking", bracket=(float(p), float(p)),
                           solves=len(evals), evaluations=evals, converged=True)
        if lp is not None and lp > 0:
            prev = (a, la)
            a, la, fa = p, lp, lp
            if side == -1 and fb is not None:
                fb *= 0.5
            side = -1
        else:
            if lp is not None:
                kind = "symmetry-breaking"
            b, lb, fb = p, lp, lp
            if side == 1:
                fa *= 0.5
            side = 1
    value = _secant_root(a, la, b, lb) if lb is not None else _fold_guess(a, la, prev, b)
    value = min(max(value, min(a, b)), max(a, b))      # the critical value lies in its bracket
    converged = abs(b - a) <= tol * max(abs(a), abs(b), 1e-300)
    return Located(value=float(value), kind=kind, bracket=(float(a), float(b)), solves=len(evals),
                   evaluations=evals, converged=bool(converged))


def _fold_guess(a, la, prev, b):
    """Past a fold: the root of the secant of ``λ |λ|`` through the last two stable points, else the midpoint."""
    if prev is not None:
        p0, l0 = prev
        g0, g1 = l0 * abs(l0), la * abs(la)
        if g0 != g1:
            return a - g1 * (a - p0) / (g1 - g0)
    return 0.5 * (a + b)


def _cluster_direction(result, count, vertices):
    """The push direction in the critical cluster's span: Y₂₀ about z projected on it for a
    degenerate l = 2 cluster (prolate/oblate), else the lowest mode; normal displacements."""
    vectors, normals = result.modes
    W = vectors[:, :max(count, 1)]
    st = result.stability or {}
    degrees = (st.get("mode") or {}).get("degrees", [])
    if count >= 3 and degrees and degrees[0] == 2:
        c = vertices.mean(axis=0)
        d = vertices - c
        d /= np.linalg.norm(d, axis=1)[:, None]
        y20 = 1.5 * d[:, 2] ** 2 - 0.5
        M = geo.mixed_voronoi_areas(vertices, result.faces)
        v = W @ (W.T @ (M * y20))
        if float(np.max(np.abs(v))) > 1e-12:
            return v, normals, "Y20 (prolate +, oblate -)"
    return W[:, 0], normals, "lowest mode"


def jump(corrector, point, value, count, amplitude):
    """Push a saddle along ± its critical mode and relax (escape on) at ``value``.

    Parameters
    ----------
    corrector : Corrector
    point : Point
        The branch's stationary state past the critical point (with ``result.modes``).
    value : float
    count : int
        The critical cluster's multiplicity.
    amplitude : float
        Largest vertex displacement of the push (R).

    Returns
    -------
    list of (sign, direction name, RelaxResult)
        Both signs, ``+`` first.
    """
    res = point.result
    if res.modes is None:
        return []
    v, normals, name = _cluster_direction(res, count, res.x)
    v = v / max(float(np.max(np.abs(v))), 1e-300)
    out = []
    V0 = geo.enclosed_volume(res.x, res.faces)
    for sign in (1.0, -1.0):
        X = scale_to_volume(res.x + sign * amplitude * v[:, None] * normals, res.faces, V0,
                            corrector.params.pi > 0 or (corrector.name == "pi" and value > 0))
        out.append(("+" if sign > 0 else "-", name, corrector(point, value, X, escape=True)))
    return out
