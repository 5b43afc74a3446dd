"""Stress from topological defects: the Poisson problem of SPEC.md section 2.

On a closed triangulated surface the trace of the stress (divided by Y) solves

    lap sigma = eta - K,        int sigma dA = 0,

with ``K`` the Gaussian curvature and ``eta`` the defect charge density.  The
discretisation is the one that reproduces the authors' numbers:

- ``lap`` is the cotangent Laplacian: with the PSD stiffness matrix ``L`` of
  :func:`relax.geometry.cotan_laplacian`, ``(L u)_i ~ -A_i (lap u)_i``;
- ``A_i`` are the mixed Voronoi areas (Meyer et al. 2003);
- ``K_i`` is the angle deficit, the *integrated* curvature of vertex ``i``;
- the charge is integrated per vertex, ``eta_i`` (sum over vertices = charge).

The discrete system is therefore

    L sigma = K - eta,          sum_i A_i sigma_i = 0,

consistent because ``sum_i K_i = 4 pi = sum_i eta_i`` on a closed genus-0 mesh.
It is solved in the pinned SPD form: one vertex is set to zero, the remaining
``(n - 1) x (n - 1)`` block of ``L`` is factorised once (SuperLU, on a
nested-dissection ordering computed from the geometry), and the constant shift
that makes ``sum A sigma = 0`` is added afterwards.  Because ``sum (K - eta)``
vanishes, the pinned solution differs from the bordered one only by that
constant.

Charges.  Defect ``a`` (snapped to vertex ``c_a``) carries
``s_a(Phi) = (pi/3) q_a + q_off_a Phi``.  A point charge (``core == 0``) puts
all of ``s_a`` on ``c_a``.  A Gaussian core of size ``r0 = core * R``
(``R = (3 V / 4 pi)^(1/3)`` of the current mesh) spreads it as a density
proportional to ``w_j = exp(-|x_j - x_c|^2 / (2 r0^2))``, normalised over the
surface:

    eta_j += s_a * w_j A_j / sum_k w_k A_k.

Weights with ``|x_j - x_c| > 10 r0`` (``w < e^-50``) are dropped; the energy
this discards is below 1e-20 relative.  The alternative normalisation
``w_j / sum_k w_k`` (no areas) changes the authors'-mesh values by < 0.5 %
(ico5 at optimal flux: 0.0013352 with areas, 0.0013405 without; their
README quotes 0.00133, Phi* = 0.1785).

Because ``eta = eta0 + Phi eta1`` is linear in the screening flux, so is
``sigma = sigma0 + Phi sigma1``, and

    int sigma^2 dA = a Phi^2 + b Phi + c,   a = <s1, s1>, b = 2 <s0, s1>, c = <s0, s0>

with ``<u, v> = sum_i A_i u_i v_i``.  The optimal flux is ``Phi* = -b / 2a``
and ``E_S = (1/2) int sigma^2 dA`` (raw, in the mesh's units; divide by
``R^2`` for the R-normalised value of SPEC.md).

Gradient (:meth:`StressSolver.energy_and_gradient`).  With ``p`` the adjoint,
``L p = A sigma`` (one more solve with the same factorisation),

    dE = sum_i (sigma_i^2 / 2) dA_i + p . (dK - d eta) - p . (dL) sigma,

exactly: the Lagrange multiplier of the bordered system is identically zero
(``sum (K - eta) = 0`` for every ``x``) and the area dependence of the
zero-mean constraint drops out because ``sum_i A_i sigma_i = 0`` is also the
derivative of the energy along a constant shift.  Every geometric quantity is
differentiated: cotangent weights, mixed areas (both the Voronoi and the
obtuse-triangle branch), the angle deficit, and the Gaussian weights (the
distance to the carrying vertex, the area normalisation and the core size
through ``R``).  At the optimal flux the flux dependence drops out by
stationarity, so the same formula holds with ``sigma = sigma0 + Phi* sigma1``.
The mixed areas are only piecewise smooth (they switch branch when a triangle
becomes right-angled), and so is the energy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from numba import njit

from .defects import Defects
from .geometry import _angle_sums, _cotangents, _face_cross, _mixed_areas

__all__ = [
    "StressResult",
    "StressSolver",
    "StressError",
    "charge_density",
    "solve_stress",
    "nested_dissection_order",
]

#: Gaussian weights beyond this many standard deviations are dropped (exp(-50)).
GAUSS_CUTOFF = 10.0


class StressError(ValueError):
    """Inconsistent input to the stress solver."""


# ----------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------
@njit(cache=True)
def _charge_kernel(v, A, dv, core_abs, s0, s1, cut):
    """Integrated charge per vertex, split as eta0 + Phi * eta1.

    Returns eta0 (n,), eta1 (n,), Z (k,) the normalisers ``sum_j w_j A_j``
    (1 for point charges).
    """
    n = v.shape[0]
    k = dv.shape[0]
    eta0 = np.zeros(n)
    eta1 = np.zeros(n)
    Z = np.ones(k)
    for a in range(k):
        c = dv[a]
        r0 = core_abs[a]
        if r0 <= 0.0:
            eta0[c] += s0[a]
            eta1[c] += s1[a]
            continue
        inv = 1.0 / (2.0 * r0 * r0)
        lim = (cut * r0) ** 2
        cx = v[c, 0]; cy = v[c, 1]; cz = v[c, 2]
        z = 0.0
        for j in range(n):
            d2 = (v[j, 0] - cx) ** 2 + (v[j, 1] - cy) ** 2 + (v[j, 2] - cz) ** 2
            if d2 < lim:
                z += np.exp(-d2 * inv) * A[j]
        Z[a] = z
        f0 = s0[a] / z
        f1 = s1[a] / z
        for j in range(n):
            d2 = (v[j, 0] - cx) ** 2 + (v[j, 1] - cy) ** 2 + (v[j, 2] - cz) ** 2
            if d2 < lim:
                g = np.exp(-d2 * inv) * A[j]
                eta0[j] += f0 * g
                eta1[j] += f1 * g
    return eta0, eta1, Z


@njit(cache=True)
def _fill_laplacian(cot, f, slot_ij, slot_ji, slot_diag, nnz):
    """Values of the pinned, permuted stiffness matrix in its fixed CSC pattern."""
    data = np.zeros(nnz)
    for t in range(f.shape[0]):
        for k in range(3):
            w = 0.5 * cot[t, k]
            i = f[t, (k + 1) % 3]
            j = f[t, (k + 2) % 3]
            s = slot_ij[t, k]
            if s >= 0:
                data[s] -= w
                data[slot_ji[t, k]] -= w
            s = slot_diag[i]
            if s >= 0:
                data[s] += w
            s = slot_diag[j]
            if s >= 0:
                data[s] += w
    return data


@njit(cache=True)
def _corner_derivs(v, a, b, c, out):
    """Derivatives of cot, angle and |cross| at corner a of triangle (a, b, c).

    ``out[q, m, d]``: quantity q (0 cot, 1 angle, 2 |u x w|) w.r.t. vertex m
    (0: a, 1: b, 2: c), component d.  Returns (cot, angle, |u x w|).
    """
    ux = v[b, 0] - v[a, 0]; uy = v[b, 1] - v[a, 1]; uz = v[b, 2] - v[a, 2]
    wx = v[c, 0] - v[a, 0]; wy = v[c, 1] - v[a, 1]; wz = v[c, 2] - v[a, 2]
    dot = ux * wx + uy * wy + uz * wz
    nx = uy * wz - uz * wy
    ny = uz * wx - ux * wz
    nz = ux * wy - uy * wx
    s = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx /= s; ny /= s; nz /= s
    # ds/du = w x nh, ds/dw = nh x u
    dsu0 = wy * nz - wz * ny; dsu1 = wz * nx - wx * nz; dsu2 = wx * ny - wy * nx
    dsw0 = ny * uz - nz * uy; dsw1 = nz * ux - nx * uz; dsw2 = nx * uy - ny * ux
    cot = dot / s
    den = s * s + dot * dot
    du = (dsu0, dsu1, dsu2)
    dw = (dsw0, dsw1, dsw2)
    uu = (ux, uy, uz)
    ww = (wx, wy, wz)
    for d in range(3):
        # cot = dot / s
        gcu = (ww[d] - cot * du[d]) / s
        gcw = (uu[d] - cot * dw[d]) / s
        # angle = atan2(s, dot)
        gau = (dot * du[d] - s * ww[d]) / den
        gaw = (dot * dw[d] - s * uu[d]) / den
        out[0, 1, d] = gcu; out[0, 2, d] = gcw; out[0, 0, d] = -gcu - gcw
        out[1, 1, d] = gau; out[1, 2, d] = gaw; out[1, 0, d] = -gau - gaw
        out[2, 1, d] = du[d]; out[2, 2, d] = dw[d]; out[2, 0, d] = -du[d] - dw[d]
    return cot, np.arctan2(s, dot), s


@njit(cache=True)
def _geometry_adjoint(v, f, sigma, p, wA):
    """Gradient of ``-p.(L sigma) + p.K + wA.A`` with respect to the vertices.

    Here the stiffness ``L``, the angle deficit ``K`` and the mixed areas ``A``
    are functions of ``v``; ``sigma``, ``p`` and ``wA`` are held fixed.
    """
    n = v.shape[0]
    g = np.zeros((n, 3))
    out = np.empty((3, 3, 3))
    cotv = np.empty(3)
    for t in range(f.shape[0]):
        # corner quantities
        obtuse = -1
        for k in range(3):
            a = f[t, k]
            b = f[t, (k + 1) % 3]
            c = f[t, (k + 2) % 3]
            ux = v[b, 0] - v[a, 0]; uy = v[b, 1] - v[a, 1]; uz = v[b, 2] - v[a, 2]
            wx = v[c, 0] - v[a, 0]; wy = v[c, 1] - v[a, 1]; wz = v[c, 2] - v[a, 2]
            nx = uy * wz - uz * wy; ny = uz * wx - ux * wz; nz = ux * wy - uy * wx
            cotv[k] = (ux * wx + uy * wy + uz * wz) / np.sqrt(nx * nx + ny * ny + nz * nz)
            if cotv[k] < 0.0:
                obtuse = k
        for k in range(3):
            a = f[t, k]
            b = f[t, (k + 1) % 3]
            c = f[t, (k + 2) % 3]
            cot, ang, s = _corner_derivs(v, a, b, c, out)
            # coefficient of d cot_k: Laplacian term -1/2 (p_b - p_c)(sigma_b - sigma_c)
            ccot = -0.5 * (p[b] - p[c]) * (sigma[b] - sigma[c])
            # coefficient of d angle_k: K_a = 2 pi - sum angles
            cang = -p[a]
            carea = 0.0
            if obtuse < 0:
                # Voronoi: A_b, A_c += |x_b - x_c|^2 cot_k / 8
                ex = v[c, 0] - v[b, 0]; ey = v[c, 1] - v[b, 1]; ez = v[c, 2] - v[b, 2]
                e2 = ex * ex + ey * ey + ez * ez
                wbc = (wA[b] + wA[c]) * 0.125
                ccot += wbc * e2
                ce = 2.0 * wbc * cot
                g[c, 0] += ce * ex; g[c, 1] += ce * ey; g[c, 2] += ce * ez
                g[b, 0] -= ce * ex; g[b, 1] -= ce * ey; g[b, 2] -= ce * ez
            elif k == 0:
                # obtuse triangle: area split 1/2 (obtuse corner), 1/4, 1/4; S = s / 2
                wsum = 0.0
                for m in range(3):
                    if m == obtuse:
                        wsum += 0.5 * wA[f[t, m]]
                    else:
                        wsum += 0.25 * wA[f[t, m]]
                carea = 0.5 * wsum
            idx = (a, b, c)
            for m in range(3):
                vm = idx[m]
                for d in range(3):
                    g[vm, d] += ccot * out[0, m, d] + cang * out[1, m, d] + carea * out[2, m, d]
    return g


@njit(cache=True)
def _gaussian_adjoint(v, A, dv, core, R, s, Z, p, cut, wA, g):
    """Add the Gaussian-core part of ``-p . d eta`` to ``wA`` and ``g``.

    ``s`` are the charges at the current flux.  Returns the coefficient of
    ``dR`` (the core sizes are ``core * R``).
    """
    n = v.shape[0]
    cR = 0.0
    for a in range(dv.shape[0]):
        if core[a] <= 0.0:
            continue
        r0 = core[a] * R
        inv = 1.0 / (2.0 * r0 * r0)
        lim = (cut * r0) ** 2
        c = dv[a]
        cx = v[c, 0]; cy = v[c, 1]; cz = v[c, 2]
        # pbar = sum_j p_j w_j A_j / Z
        pbar = 0.0
        for j in range(n):
            d2 = (v[j, 0] - cx) ** 2 + (v[j, 1] - cy) ** 2 + (v[j, 2] - cz) ** 2
            if d2 < lim:
                pbar += p[j] * np.exp(-d2 * inv) * A[j]
        pbar /= Z[a]
        fac = -s[a] / Z[a]
        for j in range(n):
            dx = v[j, 0] - cx; dy = v[j, 1] - cy; dz = v[j, 2] - cz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < lim:
                w = np.exp(-d2 * inv)
                h = fac * (p[j] - pbar)
                wA[j] += h * w
                G = h * w * A[j]          # coefficient of d ln w_j
                q = -G / (r0 * r0)        # d ln w / d x_j = -(x_j - x_c) / r0^2
                g[j, 0] += q * dx; g[j, 1] += q * dy; g[j, 2] += q * dz
                g[c, 0] -= q * dx; g[c, 1] -= q * dy; g[c, 2] -= q * dz
                cR += G * d2 / (r0 * r0 * r0) * core[a]
    return cR


@njit(cache=True)
def _volume_gradient(v, f):
    n = v.shape[0]
    g = np.zeros((n, 3))
    for t in range(f.shape[0]):
        for k in range(3):
            a = f[t, k]
            b = f[t, (k + 1) % 3]
            c = f[t, (k + 2) % 3]
            g[a, 0] += (v[b, 1] * v[c, 2] - v[b, 2] * v[c, 1]) / 6.0
            g[a, 1] += (v[b, 2] * v[c, 0] - v[b, 0] * v[c, 2]) / 6.0
            g[a, 2] += (v[b, 0] * v[c, 1] - v[b, 1] * v[c, 0]) / 6.0
    return g


@njit(cache=True)
def _signed_volume(v, f):
    vol = 0.0
    for t in range(f.shape[0]):
        a = v[f[t, 0]]; b = v[f[t, 1]]; c = v[f[t, 2]]
        vol += (a[0] * (b[1] * c[2] - b[2] * c[1])
                - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
    return vol / 6.0


# ----------------------------------------------------------------------------
# ordering
# ----------------------------------------------------------------------------
def _edges(f, n):
    """Unique undirected edges and the edge of each face corner.

    Returns
    -------
    edges : (e, 2) int64
        ``(i < j)``, sorted.
    corner_edge : (m, 3) int64
        Edge opposite corner ``k`` of each face (joining ``f[k+1]``, ``f[k+2]``).
    """
    a = np.roll(f, -1, axis=1).ravel()
    b = np.roll(f, -2, axis=1).ravel()
    key = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.empty(len(ks), dtype=bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    eid = np.empty(len(ks), dtype=np.int64)
    eid[order] = np.cumsum(new) - 1
    uk = ks[new]
    return np.column_stack([uk // n, uk % n]), eid.reshape(f.shape)


def nested_dissection_order(vertices, edges, leaf=64):
    """Geometric nested-dissection ordering of a surface mesh graph.

    Each part is split at the median of its vertices' projection on their
    principal axis; the vertices of one side adjacent to the other form the
    separator, numbered after both halves.  On a surface the separators are
    closed curves of O(sqrt n) vertices, which keeps the Cholesky/LU fill near
    O(n log n) (SuperLU's own minimum-degree ordering is far slower to compute).

    Parameters
    ----------
    vertices : (n, 3) float64
    edges : (e, 2) int64
        Undirected edges, each once.
    leaf : int
        Parts of at most this many vertices are not split further.

    Returns
    -------
    (n,) int64
        A permutation of ``range(n)`` (elimination order).
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = len(v)
    label = np.zeros(n, np.int8)
    out = []
    stack = [(np.arange(n), np.asarray(edges, dtype=np.int64), 0)]
    # iterative post-order: (idx, edges, state); separators appended after children
    while stack:
        idx, e, state = stack.pop()
        if state == 1:
            out.append(idx)
            continue
        if len(idx) <= leaf or len(e) == 0:
            out.append(idx)
            continue
        c = v[idx]
        c0 = c - c.mean(axis=0)
        _, vecs = np.linalg.eigh(c0.T @ c0)
        proj = c0 @ vecs[:, -1]
        inA = proj < np.median(proj)
        if not inA.any() or inA.all():
            out.append(idx)
            continue
        A_ = idx[inA]
        B_ = idx[~inA]
        label[A_] = 1
        label[B_] = 2
        la = label[e[:, 0]]
        lb = label[e[:, 1]]
        cr = e[la != lb]
        label[np.where(label[cr[:, 0]] == 1, cr[:, 0], cr[:, 1])] = 3
        sep = A_[label[A_] == 3]
        la = label[e[:, 0]]
        lb = label[e[:, 1]]
        eA = e[(la == 1) & (lb == 1)]
        eB = e[(la == 2) & (lb == 2)]
        A2 = A_[label[A_] == 1]
        label[idx] = 0
        # processed in order A2, B, sep: push in reverse
        stack.append((sep, None, 1))
        stack.append((B_, eB, 0))
        stack.append((A2, eA, 0))
    perm = np.concatenate(out).astype(np.int64)
    return perm


# ----------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StressResult:
    """Solution of the stress problem on one mesh.

    Attributes
    ----------
    sigma : (n,) float64
        Trace of the stress / Y at each vertex, ``sum A sigma = 0``.
    phi : float
        Screening flux used (optimal unless it was given).
    energy : float
        ``E_S = 1/2 sum_i A_i sigma_i^2`` (raw; divide by ``R^2`` for R = 1 units).
    eta : (n,) float64
        Integrated charge per vertex used, ``eta0 + phi * eta1``; sums to 4 pi.
    coeffs : tuple of float
        ``(a, b, c)`` with ``int sigma^2 dA = a phi^2 + b phi + c``.
    areas : (n,) float64
        Mixed Voronoi areas.
    curvature : (n,) float64
        Angle deficit (integrated Gaussian curvature) per vertex.
    sigma0, sigma1 : (n,) float64
        ``sigma = sigma0 + phi * sigma1``.
    phi_optimal : bool
        Whether ``phi`` is the minimiser ``-b / 2a``.
    radius : float
        ``R = (3 V / 4 pi)^(1/3)`` of the mesh.
    """

    sigma: np.ndarray
    phi: float
    energy: float
    eta: np.ndarray
    coeffs: tuple
    areas: np.ndarray
    curvature: np.ndarray
    sigma0: np.ndarray
    sigma1: np.ndarray
    phi_optimal: bool
    radius: float

    def energy_at(self, phi):
        """``E_S`` at another flux from the quadratic, ``(a phi^2 + b phi + c) / 2``."""
        a, b, c = self.coeffs
        return 0.5 * (a * phi * phi + b * phi + c)


def _check_defects(defects, defect_vertices, n):
    if not isinstance(defects, Defects):
        raise StressError(f"defects must be a relax.defects.Defects, got {type(defects).__name__}")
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


def _arrays(vertices, faces):
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise StressError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise StressError(f"faces must have shape (m, 3), got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise StressError("faces refer to vertices out of range")
    return v, f


def _radius(v, f):
    vol = _signed_volume(v, f)
    if not vol > 0:
        raise StressError(f"enclosed volume is {vol:.3g}; faces must be oriented outward")
    return float(np.cbrt(3.0 * vol / (4.0 * np.pi))), vol


def charge_density(vertices, faces, defects, defect_vertices, areas=None):
    """Integrated charge per vertex, ``eta = eta0 + Phi * eta1``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Outward oriented (positive enclosed volume; it sets ``R``).
    defects : Defects
    defect_vertices : (k,) int64
        Vertex carrying each defect (e.g. from :func:`relax.defects.snap_to_vertices`).
    areas : (n,) float64, optional
        Mixed Voronoi areas, computed when omitted.

    Returns
    -------
    eta0 : (n,) float64
        Disclination part, ``sum = 4 pi``.
    eta1 : (n,) float64
        Flux coefficient, ``sum = 0``.
    """
    v, f = _arrays(vertices, faces)
    dv, s0, s1 = _check_defects(defects, defect_vertices, len(v))
    if areas is None:
        cot = _cotangents(v, f)
        areas = _mixed_areas(v, f, cot, 0.5 * np.sqrt((_face_cross(v, f) ** 2).sum(axis=1)))
    areas = np.ascontiguousarray(areas, dtype=np.float64)
    if areas.shape != (len(v),):
        raise StressError(f"areas must have shape ({len(v)},), got {areas.shape}")
    R, _ = _radius(v, f)
    eta0, eta1, _ = _charge_kernel(v, areas, dv, defects.core * R, s0, s1, GAUSS_CUTOFF)
    return eta0, eta1


class StressSolver:
    """Stress solver for a fixed connectivity and defect assignment.

    Construction does the symbolic work once (edge list, nested-dissection
    ordering, sparsity pattern of the pinned stiffness matrix); each call to
    :meth:`solve` or :meth:`energy_and_gradient` assembles the matrix for the
    given positions and does one sparse LU factorisation.

    Parameters
    ----------
    vertices : (n, 3) float64
        Positions used for the ordering only (any positions of the same
        connectivity give a valid, if possibly worse, ordering).
    faces : (m, 3) int64
        Closed, outward-oriented, genus-0 triangulation.
    defects : Defects
    defect_vertices : (k,) int64
        Vertex carrying each defect; fixed for the solver's life.
    leaf : int
        Leaf size of the nested dissection.
    """

    def __init__(self, vertices, faces, defects, defect_vertices, leaf=64):
        v, f = _arrays(vertices, faces)
        self.n = n = len(v)
        self.faces = f = f.copy()          # own copies: callers may reuse their arrays
        self.defects = defects
        dv, self.s0, self.s1 = _check_defects(defects, defect_vertices, n)
        self.dv = dv.copy()
        self.core = np.ascontiguousarray(defects.core, dtype=np.float64)
        edges, corner_edge = _edges(f, n)
        perm = nested_dissection_order(v, edges, leaf=leaf)
        if len(perm) != n or not np.array_equal(np.sort(perm), np.arange(n)):
            raise StressError("internal error: nested dissection did not return a permutation")
        # pin the last vertex in the elimination order
        self.pinned = int(perm[-1])
        self.keep = np.ascontiguousarray(perm[:-1])
        self.N = N = n - 1
        red = np.full(n, -1, dtype=np.int64)
        red[self.keep] = np.arange(N)
        # pattern: diagonal + both directions of every edge not touching the pinned vertex;
        # entry ids ride through scipy's COO -> CSC conversion as the data
        ri = red[edges[:, 0]]
        rj = red[edges[:, 1]]
        ok = np.flatnonzero((ri >= 0) & (rj >= 0))
        ne = len(ok)
        rows = np.concatenate([np.arange(N), ri[ok], rj[ok]])
        cols = np.concatenate([np.arange(N), rj[ok], ri[ok]])
        ids = np.arange(len(rows), dtype=np.float64)
        M = sp.coo_matrix((ids, (rows, cols)), shape=(N, N)).tocsc()
        M.sort_indices()
        if M.nnz != len(rows):
            raise StressError("internal error: repeated entries in the stiffness pattern")
        slot_of = np.empty(len(rows), dtype=np.int64)
        slot_of[M.data.astype(np.int64)] = np.arange(M.nnz)
        self.indices = M.indices.copy()
        self.indptr = M.indptr.copy()
        self.nnz = M.nnz
        self.slot_diag = np.full(n, -1, dtype=np.int64)
        self.slot_diag[self.keep] = slot_of[:N]
        lo = np.full(len(edges), -1, dtype=np.int64)   # entry (i, j), i < j
        hi = np.full(len(edges), -1, dtype=np.int64)   # entry (j, i)
        lo[ok] = slot_of[N:N + ne]
        hi[ok] = slot_of[N + ne:]
        first = np.roll(f, -1, axis=1) < np.roll(f, -2, axis=1)   # f[k+1] < f[k+2]
        self.slot_ij = np.ascontiguousarray(np.where(first, lo[corner_edge], hi[corner_edge]))
        self.slot_ji = np.ascontiguousarray(np.where(first, hi[corner_edge], lo[corner_edge]))

    # -- internals ------------------------------------------------------------
    def _geometry(self, v):
        f = self.faces
        cot = _cotangents(v, f)
        cross = _face_cross(v, f)
        farea = 0.5 * np.sqrt((cross ** 2).sum(axis=1))
        A = _mixed_areas(v, f, cot, farea)
        K = 2.0 * np.pi - _angle_sums(v, f, cot)
        return cot, A, K

    def _factorize(self, cot):
        data = _fill_laplacian(cot, self.faces, self.slot_ij, self.slot_ji, self.slot_diag, self.nnz)
        M = sp.csc_matrix((data, self.indices, self.indptr), shape=(self.N, self.N))
        return spl.splu(M, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                        options=dict(SymmetricMode=True, Equil=False))

    def _solve(self, lu, rhs):
        """Pinned solve of ``L x = rhs`` for (n,) or (n, r) right-hand sides."""
        x = np.zeros(rhs.shape)
        x[self.keep] = lu.solve(np.ascontiguousarray(rhs[self.keep]))
        return x

    def _check_vertices(self, vertices):
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        if v.shape != (self.n, 3):
            raise StressError(f"vertices must have shape ({self.n}, 3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise StressError("non-finite vertex coordinates")
        return v

    def _run(self, vertices, phi):
        v = self._check_vertices(vertices)
        f = self.faces
        cot, A, K = self._geometry(v)
        R, _ = _radius(v, f)
        eta0, eta1, Z = _charge_kernel(v, A, self.dv, self.core * R, self.s0, self.s1, GAUSS_CUTOFF)
        gb = K.sum() - eta0.sum()
        if abs(gb) > 1e-8 * 4.0 * np.pi:
            raise StressError(
                f"sum of angle deficits is {K.sum():.12g}, not 4 pi: the mesh is not a closed genus-0 surface")
        lu = self._factorize(cot)
        S = self._solve(lu, np.column_stack([K - eta0, -eta1]))
        Atot = A.sum()
        S -= (A @ S) / Atot
        s0v = np.ascontiguousarray(S[:, 0])
        s1v = np.ascontiguousarray(S[:, 1])
        a = float(A @ (s1v * s1v))
        b = float(2.0 * (A @ (s0v * s1v)))
        c = float(A @ (s0v * s0v))
        if phi is None:
            optimal = True
            phi = -b / (2.0 * a) if a > 1e-300 else 0.0
        else:
            optimal = False
            phi = float(phi)
            if not np.isfinite(phi):
                raise StressError(f"flux phi must be finite, got {phi}")
        sigma = s0v + phi * s1v
        energy = 0.5 * float(A @ (sigma * sigma))
        res = StressResult(sigma=sigma, phi=float(phi), energy=energy, eta=eta0 + phi * eta1,
                           coeffs=(a, b, c), areas=A, curvature=K, sigma0=s0v, sigma1=s1v,
                           phi_optimal=optimal, radius=R)
        return res, lu, v, Z

    # -- public ---------------------------------------------------------------
    def solve(self, vertices, phi=None):
        """Stress and stretching energy at the given positions.

        Parameters
        ----------
        vertices : (n, 3) float64
        phi : float, optional
            Screening flux; the optimal ``-b / 2a`` when omitted.

        Returns
        -------
        StressResult
        """
        return self._run(vertices, phi)[0]

    def energy_and_gradient(self, vertices, phi=None):
        """``E_S`` and its gradient with respect to all vertex positions.

        Parameters
        ----------
        vertices : (n, 3) float64
        phi : float, optional
            Fixed flux; when omitted the optimal flux, whose own dependence on
            the positions does not enter the gradient (stationarity).

        Returns
        -------
        energy : float
            Raw ``E_S`` (as :attr:`StressResult.energy`).
        gradient : (n, 3) float64
        result : StressResult
        """
        res, lu, v, Z = self._run(vertices, phi)
        f = self.faces
        A = res.areas
        sigma = res.sigma
        p = self._solve(lu, A * sigma)
        p -= p.mean()
        wA = 0.5 * sigma * sigma
        g = np.zeros((self.n, 3))
        s = self.s0 + res.phi * self.s1
        cR = _gaussian_adjoint(v, A, self.dv, self.core, res.radius, s, Z, p, GAUSS_CUTOFF, wA, g)
        g += _geometry_adjoint(v, f, sigma, p, wA)
        if cR != 0.0:
            vol = 4.0 * np.pi / 3.0 * res.radius ** 3
            g += (cR * res.radius / (3.0 * vol)) * _volume_gradient(v, f)
        return res.energy, g, res


def solve_stress(vertices, faces, defects, defect_vertices, phi=None):
    """Solve ``lap sigma = eta - K``, ``int sigma dA = 0`` on a closed mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, outward-oriented, genus-0 triangulation.
    defects : Defects
        Disclinations and sinks (``core`` in units of R; 0 for point charges).
    defect_vertices : (k,) int64
        Vertex carrying each defect.
    phi : float, optional
        Screening flux; optimal when omitted.

    Returns
    -------
    StressResult
    """
    return StressSolver(vertices, faces, defects, defect_vertices).solve(vertices, phi)
