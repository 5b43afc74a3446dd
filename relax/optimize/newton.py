"""A truncated-Newton step: preconditioned conjugate gradients in a trust region (Steihaug–Toint).

Solves ``min_p  gᵀp + ½ pᵀHp`` over the constraint space S with ``‖p‖_M ≤ Δ``
by conjugate gradients preconditioned with ``P_S⁻¹``
(:class:`relax.optimize.metric.BendingMetric`), from ``p = 0``:

- stops when the residual force density ``max|r_i| / a`` reaches ``target``
  (the max norm is the one the relaxer's convergence test uses; the
  preconditioned norm that CG minimises weighs the mesh-scale residual by h⁴
  and would stop too early);
- at negative curvature ``dᵀHd ≤ 0`` it returns to the trust-region boundary
  along ``d`` and reports the direction and its Rayleigh quotient in the area
  metric (a saddle seen on the way);
- at the boundary it stops there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NewtonStep", "truncated_newton_step"]


@dataclass
class NewtonStep:
    """Result of :func:`truncated_newton_step`.

    Attributes
    ----------
    p : (N,) float64
        The step (in S).
    info : str
        ``"converged"``, ``"boundary"``, ``"negative_curvature"`` or ``"maxiter"``.
    cg_iterations : int
        Hessian–vector products used.
    predicted : float
        ``gᵀp + ½ pᵀHp``, the model's energy change.
    curvature : float or None
        At negative curvature, ``dᵀHd / dᵀMd`` of the direction found.
    direction : (N,) float64 or None
        That direction.
    """

    p: np.ndarray
    info: str
    cg_iterations: int
    predicted: float
    curvature: float | None = None
    direction: np.ndarray | None = None


def _to_boundary(z, d, radius, M):
    a = float(np.dot(d, M * d))
    b = 2.0 * float(np.dot(z, M * d))
    c = float(np.dot(z, M * z)) - radius * radius
    return (-b + np.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a)


def truncated_newton_step(hessp, g, metric, area, target, radius, max_iter=100):
    """One trust-region Newton step on the constraint space.

    Parameters
    ----------
    hessp : callable
        ``v -> H v`` for (N,) vectors.
    g : (N,) float64
        Gradient at the current point.
    metric : BendingMetric
        Preconditioner ``solve`` and projections ``proj``/``projT``; ``M``.
    area : float or (N,) float64
        Vertex areas (the force density is ``max_i |r_i| / area_i``).
    target : float
        Residual force density at which CG stops.
    radius : float
        Trust-region radius in the M-norm.
    max_iter : int

    Returns
    -------
    NewtonStep
    """
    M = metric.M
    z = np.zeros_like(g)
    r = metric.projT(g)
    y = metric.solve(r)
    d = -y
    ry = float(np.dot(r, y))
    Hz = np.zeros_like(g)

    def model(p, Hp):
        return float(np.dot(g, p) + 0.5 * np.dot(p, Hp))

    for it in range(max_iter):
        if np.max(np.abs(r) / area) <= target or ry <= 0:
            return NewtonStep(z, "converged", it, model(z, Hz))
        Hd = metric.projT(hessp(d))
        dHd = float(np.dot(d, Hd))
        if dHd <= 0:
            tau = _to_boundary(z, d, radius, M)
            p = z + tau * d
            curv = dHd / float(np.dot(d, M * d))
            return NewtonStep(p, "negative_curvature", it + 1, model(p, Hz + tau * Hd), curv, d.copy())
        alpha = ry / dHd
        zn = z + alpha * d
        if np.sqrt(np.dot(zn, M * zn)) >= radius:
            tau = _to_boundary(z, d, radius, M)
            p = z + tau * d
            return NewtonStep(p, "boundary", it + 1, model(p, Hz + tau * Hd))
        z = zn
        Hz = Hz + alpha * Hd
        r = r + alpha * Hd
        y = metric.solve(r)
        ryn = float(np.dot(r, y))
        d = -y + (ryn / ry) * d
        ry = ryn
    return NewtonStep(z, "maxiter", max_iter, model(z, Hz))
