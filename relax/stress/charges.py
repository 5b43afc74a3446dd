"""The defect charges of the stress problem, integrated per vertex, and the checks of its input.

Defect ``a`` (snapped to vertex ``c_a``) carries ``s_a(Phi) = (pi/3) q_a + q_off_a Phi``.  A
point charge (``core == 0``) puts all of ``s_a`` on ``c_a``.  A Gaussian core of size
``r0 = core * R`` (``R = (3 V / 4 pi)^(1/3)`` of the current mesh) spreads it as a density
proportional to ``w_j = exp(-|x_j - x_c|^2 / (2 r0^2))``, normalised over the surface:

    eta_j += s_a * w_j A_j / sum_k w_k A_k.

Weights with ``|x_j - x_c| > 10 r0`` (``w < e^-50``) are dropped (:data:`GAUSS_CUTOFF`); the energy
this discards is below 1e-20 relative.
Because ``s_a`` is linear in the screening flux, so is the charge: ``eta = eta0 + Phi eta1``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.defects import Defects
from ..mesh.geometry import enclosed_volume, equivalent_radius, mixed_voronoi_areas
from ..mesh.measures import as_mesh_arrays
from .result import StressError

__all__ = ["GAUSS_CUTOFF", "charge_density"]

#: Gaussian weights beyond this many standard deviations are dropped (exp(-50)).
GAUSS_CUTOFF = 10.0


@njit(cache=True)
def _charge_kernel(v, A, dv, core_abs, s0, s1, cut):
    """Integrated charge per vertex, split as eta0 + Phi * eta1.

    Returns eta0 (n,), eta1 (n,), Z (k,) the normalisers ``sum_j w_j A_j``
    (1 for point charges), and the Gaussian weights kept for the adjoint:
    defect ``a`` has vertices ``idx[start[a]:start[a+1]]`` (ascending) with
    weights ``w`` (``exp(-d^2 / 2 r0^2)``, without the area).
    """
    n = v.shape[0]
    k = dv.shape[0]
    eta0 = np.zeros(n)
    eta1 = np.zeros(n)
    Z = np.ones(k)
    start = np.zeros(k + 1, dtype=np.int64)
    cap = 4 * n
    idx = np.empty(cap, dtype=np.int64)
    wt = np.empty(cap)
    m = 0
    for a in range(k):
        start[a] = m
        c = dv[a]
        r0 = core_abs[a]
        if r0 <= 0.0:
            eta0[c] += s0[a]
            eta1[c] += s1[a]
            continue
        inv = 1.0 / (2.0 * r0 * r0)
        lim = (cut * r0) ** 2
        cx = v[c, 0]; cy = v[c, 1]; cz = v[c, 2]
        if m + n > cap:
            cap = 2 * cap + n
            idx2 = np.empty(cap, dtype=np.int64)
            wt2 = np.empty(cap)
            idx2[:m] = idx[:m]
            wt2[:m] = wt[:m]
            idx = idx2
            wt = wt2
        z = 0.0
        m0 = m
        for j in range(n):
            d2 = (v[j, 0] - cx) ** 2 + (v[j, 1] - cy) ** 2 + (v[j, 2] - cz) ** 2
            if d2 < lim:
                w = np.exp(-d2 * inv)
                z += w * A[j]
                idx[m] = j
                wt[m] = w
                m += 1
        Z[a] = z
        f0 = s0[a] / z
        f1 = s1[a] / z
        for q in range(m0, m):
            j = idx[q]
            g = wt[q] * A[j]
            eta0[j] += f0 * g
            eta1[j] += f1 * g
    start[k] = m
    return eta0, eta1, Z, start, idx[:m].copy(), wt[:m].copy()


def _check_defects(defects, defect_vertices, n):
    if not isinstance(defects, Defects):
        raise StressError(f"defects must be a relax.mesh.defects.Defects, got {type(defects).__name__}")
    dv = np.asarray(defect_vertices)
    if dv.ndim != 1:
        raise StressError(f"defect_vertices must be 1-D, got shape {dv.shape}")
    if dv.size and not np.issubdtype(dv.dtype, np.integer):
        raise StressError(f"defect_vertices must be integer vertex indices, got dtype {dv.dtype}")
    if len(dv) != len(defects):
        raise StressError(f"{len(dv)} defect vertices for {len(defects)} defects")
    if len(dv) and (dv.min() < 0 or dv.max() >= n):
        bad = int(np.flatnonzero((dv < 0) | (dv >= n))[0])
        raise StressError(f"defect {bad} snapped to vertex {int(dv[bad])}, outside 0..{n - 1}")
    s0 = np.pi / 3.0 * defects.q
    s1 = np.ascontiguousarray(defects.q_off, dtype=np.float64)
    if abs(s0.sum() - 4.0 * np.pi) > 1e-9 * 4.0 * np.pi:
        raise StressError(
            f"total disclination charge {s0.sum():.12g} != 4 pi (sum q = {defects.q.sum():.12g}, needs 12)")
    if abs(s1.sum()) > 1e-9 * max(1.0, np.abs(s1).sum()):
        raise StressError(f"screening coefficients q_off sum to {s1.sum():.3g}, must be 0")
    return np.ascontiguousarray(dv, dtype=np.int64), np.ascontiguousarray(s0), s1


def _checked_arrays(vertices, faces):
    v, f = as_mesh_arrays(vertices, faces, StressError)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise StressError("faces refer to vertices out of range")
    return v, f


def _radius(v, f):
    vol = enclosed_volume(v, f)
    if not vol > 0:
        raise StressError(f"enclosed volume is {vol:.3g}; faces must be oriented outward")
    return equivalent_radius(vol), vol


def charge_density(vertices, faces, defects, defect_vertices, areas=None):
    """Integrated charge per vertex, ``eta = eta0 + Phi * eta1``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Outward oriented (positive enclosed volume; it sets ``R``).
    defects : Defects
    defect_vertices : (k,) int64
        Vertex carrying each defect (e.g. from :func:`relax.mesh.defects.snap_to_vertices`).
    areas : (n,) float64, optional
        Mixed Voronoi areas, computed when omitted.

    Returns
    -------
    eta0 : (n,) float64
        Disclination part, ``sum = 4 pi``.
    eta1 : (n,) float64
        Flux coefficient, ``sum = 0``.
    """
    v, f = _checked_arrays(vertices, faces)
    dv, s0, s1 = _check_defects(defects, defect_vertices, len(v))
    if areas is None:
        areas = mixed_voronoi_areas(v, f)
    areas = np.ascontiguousarray(areas, dtype=np.float64)
    if areas.shape != (len(v),):
        raise StressError(f"areas must have shape ({len(v)},), got {areas.shape}")
    R, _ = _radius(v, f)
    eta0, eta1 = _charge_kernel(v, areas, dv, defects.core * R, s0, s1, GAUSS_CUTOFF)[:2]
    return eta0, eta1
