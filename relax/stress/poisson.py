"""Stress from topological defects: the Poisson problem of SPEC.md section 2.

On a closed triangulated surface the trace of the stress (divided by Y) solves

    lap sigma = eta - K,        int sigma dA = 0,

with ``K`` the Gaussian curvature and ``eta`` the defect charge density.  The
discretisation is the one that reproduces the authors' numbers:

- ``lap`` is the cotangent Laplacian: with the PSD stiffness matrix ``L`` of
  :func:`relax.mesh.geometry.cotan_laplacian`, ``(L u)_i ~ -A_i (lap u)_i``;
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

Repeated evaluations (:class:`StressSolver`, as the relaxer calls it through
:mod:`relax.energy.stretching`).  A fresh factorisation costs ~30 ms at 10k
vertices, far more than everything else.  The solver keeps the factorisation
``L D L^T`` of the matrix at some earlier *anchor* positions and solves the
current (SPD) systems by conjugate gradients preconditioned with it, from the
previous call's solutions.  A gradient call solves sigma0, sigma1 and the
adjoint together, in one four-column iteration (:func:`_pcg_joint`): the
adjoint right-hand side ``A sigma`` (pinned rows, ``sigma`` zero-mean
shifted) is ``G x0 + Phi G x1`` with ``x_c`` the pinned solutions and
``G u = A (u - <u, 1>_A / sum A)``, so ``p = y0 + Phi y1`` with
``L y_c = G x_c``; the y right-hand sides follow the x iterates, and the
adjoint finishes one or two sweeps after sigma instead of a whole second
iteration (~6.5 sweeps of the factor per call in a 10k relaxation, instead
of ~10.6 for sigma then p).  Because the preconditioner
is a nearby exact factor, ``z = (L D L^T)^-1 r`` is the error itself up to a
relative ``e = |I - (L D L^T)^-1 M|`` (CG contracts ``|z|`` by ``~e / 2`` per
step), so the stopping test is on the error, not the residual, and ``z`` is
added to the returned solution.  Results agree with the direct solve to
~1e-14 (energy) and ~1e-12 (gradient); the refactorisation policy and the
determinism rules are in :class:`StressSolver`.  :func:`solve_stress` is one
direct solve, unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from numba import njit
from numba.cpython.unsafe.tuple import tuple_setitem
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..mesh.defects import Defects
from ..mesh.geometry import _face_geometry, enclosed_volume, equivalent_radius
from ..mesh.measures import as_mesh_arrays
from ..mesh.topology import Topology
from .sparse import ldl_solve, pcg, sorted_diagonal_first, spmv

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


# -- the joint iteration of a gradient call (the generic kernels are in .sparse) ----
@njit(cache=True)
def _pcg_joint(indptr, indices, data, Lp, Li, Lx, Dinv, B, a, atot, phi_fixed, X, tol, tol_y, max_apply):
    """The stress pieces and their adjoint pieces in one preconditioned CG iteration.

    Columns 0, 1 of ``X`` (N, 4) solve ``M x_c = B[:, c]`` (the pinned sigma0,
    sigma1 before their zero-mean shift); columns 2, 3 solve
    ``M y_c = G x_c`` with ``G u = a * (u - (a . u) / atot)`` (``a`` the pinned
    rows' areas, ``atot`` the total area, pinned vertex included): ``G x_c`` is
    ``A sigma_c`` on the pinned rows (``sigma_c`` the zero-mean shifted
    piece, zero at the pinned vertex before the shift), so the adjoint
    right-hand side ``A sigma`` of ``sigma = sigma0 + phi sigma1`` is
    ``G x_0 + phi G x_1`` and the adjoint is ``p = y_0 + phi y_1``.  Each
    ``G x_c`` sums to zero, as the pinned system needs.  ``X`` holds the
    initial guesses on entry and the solutions on exit.

    The x columns run the CG of :func:`relax.stress.sparse.pcg`.  The y right-hand sides follow
    the current x: every change ``dx`` of ``x_c`` adds ``G dx`` to the y
    residual (which stays exact), the y step is the exact line search
    ``p.r / p.Mp`` (with the right-hand side after the x step), and the y
    directions restart from ``z`` while their right-hand sides move.  Once
    ``x_c`` has converged and received its final correction, ``y_c`` goes on
    as plain CG.  When both have, the adjoint itself is tested at each sweep
    whose ``z`` saw the final right-hand sides, like an x column:
    ``|z_p| min(1, 10 rho) <= tol_y |p|`` with ``z_p = z_y0 + phi z_y1``,
    ``phi`` the flux of the outer code (``phi_fixed``, or the optimal one
    from the converged x when ``phi_fixed`` is nan) and ``rho`` the larger of
    the contractions measured on the x columns (same matrix and
    preconditioner) and on the y columns' plain-CG steps.  So the adjoint
    ends at best one sweep after sigma; sweeps after sigma's last work on the
    two y columns only.  Loops over the rows are fused across the columns (x column ``c`` and
    y column ``c + 2`` side by side; per-column sums in tuples, as in :mod:`relax.stress.sparse`).

    Returns (sweeps of the factor, worst contraction of the x columns,
    converged).
    """
    N = B.shape[0]
    xy = (np.int64(0), np.int64(1), np.int64(2), np.int64(3))   # the block's columns, and the y ones
    y = (np.int64(2), np.int64(3))                               # (int64 tuples, not literal ones)
    R = np.empty((N, 4))
    Z = np.empty((N, 4))
    P = np.zeros((N, 4))
    Q = np.empty((N, 4))
    spmv(indptr, indices, data, X, Q, xy)
    m = (0.0, 0.0)
    for i in range(N):
        for c in range(2):
            m = tuple_setitem(m, c, m[c] + a[i] * X[i, c])
    m = (m[0] / atot, m[1] / atot)
    for i in range(N):
        for c in range(2):
            R[i, c] = B[i, c] - Q[i, c]
            R[i, c + 2] = a[i] * (X[i, c] - m[c]) - Q[i, c + 2]
        for c in range(4):
            Z[i, c] = R[i, c]
    ldl_solve(Lp, Li, Lx, Dinv, Z, xy)
    napply = 1
    done = np.zeros(4, dtype=np.bool_)
    fixed = np.zeros(2, dtype=np.bool_)     # y_c's right-hand side is final
    fresh = np.zeros(2, dtype=np.bool_)     # ... and the next z of y_c is computed from it
    rz = np.zeros(4)
    zprev = np.zeros(4)
    beta = np.zeros(4)
    corr = np.zeros(4)                      # 1: add z to the column now (its final correction)
    alpha = np.zeros(4)
    ratio = 0.0        # worst contraction measured on the x columns (0: none yet; reported, for
                       # the refactorisation policy: the y steps after a restart contract less)
    phi = 0.0
    have_phi = False
    first = True
    while True:
        # -- statistics of the new z (one pass for all columns; x column c, y column c + 2) -----
        zz = (0.0, 0.0, 0.0, 0.0)           # z . z
        ss = (0.0, 0.0, 0.0, 0.0)           # r . z
        xx = (0.0, 0.0)                     # x . x
        az = (0.0, 0.0)                     # a . z of the x columns
        for i in range(N):
            for c in range(4):
                z = Z[i, c]
                zz = tuple_setitem(zz, c, zz[c] + z * z)
                ss = tuple_setitem(ss, c, ss[c] + R[i, c] * z)
            for c in range(2):
                xx = tuple_setitem(xx, c, xx[c] + X[i, c] * X[i, c])
                az = tuple_setitem(az, c, az[c] + a[i] * Z[i, c])
        for c in range(4):
            corr[c] = 0.0
        # -- x columns: the test and the CG direction of sparse.pcg -------------------------
        for c in range(2):
            if done[c]:
                continue
            zn = np.sqrt(zz[c])
            if first:
                conv = zz[c] <= tol * tol * xx[c] and xx[c] > 0.0 or zz[c] == 0.0
            else:
                rho = zn / zprev[c] if zprev[c] > 0.0 else 1.0
                ratio = max(ratio, rho)
                est = zn * min(1.0, 10.0 * rho)
                conv = est * est <= tol * tol * xx[c]
            zprev[c] = zn
            if conv:
                done[c] = True
                fixed[c] = True
                corr[c] = 1.0
            elif first:
                rz[c] = ss[c]
                beta[c] = 0.0
            else:
                beta[c] = ss[c] / rz[c]
                rz[c] = ss[c]
        # -- the adjoint test, once both z saw the final right-hand sides ----------------------
        if fresh[0] and fresh[1] and not done[2]:
            rho_y = 0.0
            for c in range(2, 4):
                if rz[c] != 0.0 and zprev[c] > 0.0:
                    rho_y = max(rho_y, np.sqrt(zz[c]) / zprev[c])
            rho = max(ratio, rho_y)
            if rho == 0.0:
                rho = 1.0
            zp = 0.0
            yp = 0.0
            for i in range(N):
                zp += (Z[i, 2] + phi * Z[i, 3]) ** 2
                yp += (X[i, 2] + phi * X[i, 3]) ** 2
            est = np.sqrt(zp) * min(1.0, 10.0 * rho)
            if est * est <= tol_y * tol_y * yp or zp == 0.0:
                done[2] = True
                done[3] = True
                corr[2] = 1.0
                corr[3] = 1.0
        # -- y directions -------------------------------------------------------------------
        for c in range(2, 4):
            if done[c]:
                continue
            zprev[c] = np.sqrt(zz[c])
            if fresh[c - 2] and rz[c] != 0.0:
                beta[c] = ss[c] / rz[c]
                rz[c] = ss[c]
            else:
                # restart: the right-hand side moved since the last direction (rz = 0 marks a
                # direction from a z that did not see the final right-hand side)
                beta[c] = 0.0
                rz[c] = ss[c] if fresh[c - 2] else 0.0
            if fixed[c - 2]:
                fresh[c - 2] = True
        # -- final corrections (a finished x_c also moves y_c's right-hand side) and directions
        mz = (az[0] / atot, az[1] / atot)
        cr = to_fixed_tuple(corr, 4)        # corr[3] == corr[2]: the adjoint ends as a whole
        bt = to_fixed_tuple(beta, 4)
        for i in range(N):
            for c in range(2):
                if cr[c] != 0.0:
                    X[i, c] += Z[i, c]
                    R[i, c + 2] += a[i] * (Z[i, c] - mz[c])
            if cr[2] != 0.0:
                X[i, 2] += Z[i, 2]
                X[i, 3] += Z[i, 3]
            for c in range(4):
                P[i, c] = Z[i, c] + bt[c] * P[i, c]
        first = False
        if done[0] and done[1] and not have_phi:
            have_phi = True
            if np.isfinite(phi_fixed):
                phi = phi_fixed
            else:
                # the optimal flux of the outer code, -<s0, s1> / <s1, s1> with s_c the shifted x_c
                m0 = 0.0
                m1 = 0.0
                s01 = 0.0
                s11 = 0.0
                for i in range(N):
                    m0 += a[i] * X[i, 0]
                    m1 += a[i] * X[i, 1]
                    s01 += a[i] * X[i, 0] * X[i, 1]
                    s11 += a[i] * X[i, 1] * X[i, 1]
                m0 /= atot
                m1 /= atot
                s01 -= atot * m0 * m1
                s11 -= atot * m1 * m1
                phi = -s01 / s11 if s11 > 1e-300 else 0.0
        if done[2] or napply >= max_apply:
            break
        # -- one step along the directions ----------------------------------------------------
        xact = not (done[0] and done[1])      # else the sweep works on the two y columns only
        if xact:
            spmv(indptr, indices, data, P, Q, xy)
        else:
            spmv(indptr, indices, data, P, Q, y)
        pq = (0.0, 0.0, 0.0, 0.0)           # p . Mp
        ap = (0.0, 0.0, 0.0, 0.0)           # a . p
        pr = (0.0, 0.0)                     # p . r of the y columns
        gp = (0.0, 0.0)                     # p_y . G p_x without the mean: sum a p_y p_x
        for i in range(N):
            for c in range(4):
                p = P[i, c]
                pq = tuple_setitem(pq, c, pq[c] + p * Q[i, c])
                ap = tuple_setitem(ap, c, ap[c] + a[i] * p)
            for c in range(2):
                p = P[i, c + 2]
                pr = tuple_setitem(pr, c, pr[c] + p * R[i, c + 2])
                gp = tuple_setitem(gp, c, gp[c] + a[i] * p * P[i, c])
        for c in range(2):
            alpha[c] = rz[c] / pq[c] if not done[c] and pq[c] > 0.0 else 0.0
        for c in range(2):
            # y: exact line search against the right-hand side after this x step,
            # p_y . (r_y + alpha_x G p_x); a zero direction (a zero start whose x is still zero) stays
            p_r = pr[c] + alpha[c] * (gp[c] - ap[c] * ap[c + 2] / atot)
            alpha[c + 2] = p_r / pq[c + 2] if pq[c + 2] > 0.0 else 0.0
        al = to_fixed_tuple(alpha, 4)
        mp = (al[0] * ap[0] / atot, al[1] * ap[1] / atot)
        for i in range(N):
            for c in range(2):
                d = al[c] * P[i, c]
                X[i, c] += d
                X[i, c + 2] += al[c + 2] * P[i, c + 2]
                rx = R[i, c] - al[c] * Q[i, c]
                ry = R[i, c + 2] - al[c + 2] * Q[i, c + 2] + a[i] * d - a[i] * mp[c]
                R[i, c] = rx
                R[i, c + 2] = ry
                Z[i, c] = rx
                Z[i, c + 2] = ry
        if xact:
            ldl_solve(Lp, Li, Lx, Dinv, Z, xy)
        else:
            ldl_solve(Lp, Li, Lx, Dinv, Z, y)
        napply += 1
    return napply, ratio, bool(done[0] and done[1] and done[2])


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


@njit(cache=True)
def _geometry_adjoint(v, f, sigma, p, wA, cvol, g):
    """Add to ``g`` the gradient of ``-p.(L sigma) + p.K + wA.A + cvol V``.

    Here the stiffness ``L``, the angle deficit ``K``, the mixed areas ``A``
    and the enclosed volume ``V`` are functions of ``v``; ``sigma``, ``p``,
    ``wA`` and ``cvol`` are held fixed.  Per corner ``k`` with edges
    ``u = x_b - x_a``, ``w = x_c - x_a``, ``s = |u x w|`` (twice the area),
    ``cot = u.w / s`` and ``angle = atan2(s, u.w)``, a coefficient ``C`` of
    ``d cot`` and ``G`` of ``d angle`` (and ``S`` of ``d s``) give
    ``d/du = alpha w + beta ds/du`` and ``d/dw = alpha u + beta ds/dw`` with
    ``alpha = C / s - G s / (s^2 + (u.w)^2)`` and
    ``beta = -C cot / s + G u.w / (s^2 + (u.w)^2) + S``.
    """
    cotv = np.empty(3)
    dotv = np.empty(3)
    for t in range(f.shape[0]):
        i0 = f[t, 0]; i1 = f[t, 1]; i2 = f[t, 2]
        # u, w of corner 0; the unit normal and s are shared by the corners
        ux = v[i1, 0] - v[i0, 0]; uy = v[i1, 1] - v[i0, 1]; uz = v[i1, 2] - v[i0, 2]
        wx = v[i2, 0] - v[i0, 0]; wy = v[i2, 1] - v[i0, 1]; wz = v[i2, 2] - v[i0, 2]
        nx = uy * wz - uz * wy; ny = uz * wx - ux * wz; nz = ux * wy - uy * wx
        s = np.sqrt(nx * nx + ny * ny + nz * nz)
        nx /= s; ny /= s; nz /= s
        obtuse = -1
        for k in range(3):
            a = f[t, k]; b = f[t, (k + 1) % 3]; c = f[t, (k + 2) % 3]
            dotv[k] = ((v[b, 0] - v[a, 0]) * (v[c, 0] - v[a, 0]) + (v[b, 1] - v[a, 1]) * (v[c, 1] - v[a, 1])
                       + (v[b, 2] - v[a, 2]) * (v[c, 2] - v[a, 2]))
            cotv[k] = dotv[k] / s
            if cotv[k] < 0.0:
                obtuse = k
        sarea = 0.0
        if obtuse >= 0:
            # obtuse triangle: area split 1/2 (obtuse corner), 1/4, 1/4; area = s / 2
            wsum = 0.0
            for m in range(3):
                if m == obtuse:
                    wsum += 0.5 * wA[f[t, m]]
                else:
                    wsum += 0.25 * wA[f[t, m]]
            sarea = 0.5 * wsum
        for k in range(3):
            a = f[t, k]; b = f[t, (k + 1) % 3]; c = f[t, (k + 2) % 3]
            ux = v[b, 0] - v[a, 0]; uy = v[b, 1] - v[a, 1]; uz = v[b, 2] - v[a, 2]
            wx = v[c, 0] - v[a, 0]; wy = v[c, 1] - v[a, 1]; wz = v[c, 2] - v[a, 2]
            dot = dotv[k]
            cot = cotv[k]
            # Laplacian term -1/2 (p_b - p_c)(sigma_b - sigma_c) per unit cot; K_a = 2 pi - sum angles
            C = -0.5 * (p[b] - p[c]) * (sigma[b] - sigma[c])
            G = -p[a]
            if obtuse < 0:
                # Voronoi: A_b, A_c += |x_b - x_c|^2 cot_k / 8
                ex = wx - ux; ey = wy - uy; ez = wz - uz
                wbc = (wA[b] + wA[c]) * 0.125
                C += wbc * (ex * ex + ey * ey + ez * ez)
                ce = 2.0 * wbc * cot
                g[c, 0] += ce * ex; g[c, 1] += ce * ey; g[c, 2] += ce * ez
                g[b, 0] -= ce * ex; g[b, 1] -= ce * ey; g[b, 2] -= ce * ez
            den = s * s + dot * dot
            alpha = C / s - G * s / den
            beta = -C * cot / s + G * dot / den
            if k == 0:
                beta += sarea
            # ds/du = w x nh, ds/dw = nh x u
            dux = wy * nz - wz * ny; duy = wz * nx - wx * nz; duz = wx * ny - wy * nx
            dwx = ny * uz - nz * uy; dwy = nz * ux - nx * uz; dwz = nx * uy - ny * ux
            gbx = alpha * wx + beta * dux; gby = alpha * wy + beta * duy; gbz = alpha * wz + beta * duz
            gcx = alpha * ux + beta * dwx; gcy = alpha * uy + beta * dwy; gcz = alpha * uz + beta * dwz
            g[b, 0] += gbx; g[b, 1] += gby; g[b, 2] += gbz
            g[c, 0] += gcx; g[c, 1] += gcy; g[c, 2] += gcz
            g[a, 0] -= gbx + gcx; g[a, 1] -= gby + gcy; g[a, 2] -= gbz + gcz
            if cvol != 0.0:
                q = cvol / 6.0
                g[a, 0] += q * (v[b, 1] * v[c, 2] - v[b, 2] * v[c, 1])
                g[a, 1] += q * (v[b, 2] * v[c, 0] - v[b, 0] * v[c, 2])
                g[a, 2] += q * (v[b, 0] * v[c, 1] - v[b, 1] * v[c, 0])


@njit(cache=True)
def _gaussian_adjoint(v, A, dv, core, R, s, Z, p, start, idx, wt, wA, g):
    """Add the Gaussian-core part of ``-p . d eta`` to ``wA`` and ``g``.

    ``s`` are the charges at the current flux; ``start, idx, wt`` the weights
    of :func:`_charge_kernel`.  Returns the coefficient of ``dR`` (the core
    sizes are ``core * R``).
    """
    cR = 0.0
    for a in range(dv.shape[0]):
        if core[a] <= 0.0:
            continue
        r0 = core[a] * R
        c = dv[a]
        cx = v[c, 0]; cy = v[c, 1]; cz = v[c, 2]
        # pbar = sum_j p_j w_j A_j / Z
        pbar = 0.0
        for q in range(start[a], start[a + 1]):
            j = idx[q]
            pbar += p[j] * wt[q] * A[j]
        pbar /= Z[a]
        fac = -s[a] / Z[a]
        for q in range(start[a], start[a + 1]):
            j = idx[q]
            w = wt[q]
            dx = v[j, 0] - cx; dy = v[j, 1] - cy; dz = v[j, 2] - cz
            d2 = dx * dx + dy * dy + dz * dz
            h = fac * (p[j] - pbar)
            wA[j] += h * w
            G = h * w * A[j]          # coefficient of d ln w_j
            qq = -G / (r0 * r0)       # d ln w / d x_j = -(x_j - x_c) / r0^2
            g[j, 0] += qq * dx; g[j, 1] += qq * dy; g[j, 2] += qq * dz
            g[c, 0] -= qq * dx; g[c, 1] -= qq * dy; g[c, 2] -= qq * dz
            cR += G * d2 / (r0 * r0 * r0) * core[a]
    return cR


# ----------------------------------------------------------------------------
# ordering
# ----------------------------------------------------------------------------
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
        areas = _face_geometry(v, f)[1]
    areas = np.ascontiguousarray(areas, dtype=np.float64)
    if areas.shape != (len(v),):
        raise StressError(f"areas must have shape ({len(v)},), got {areas.shape}")
    R, _ = _radius(v, f)
    eta0, eta1 = _charge_kernel(v, areas, dv, defects.core * R, s0, s1, GAUSS_CUTOFF)[:2]
    return eta0, eta1


class StressSolver:
    """Stress solver for a fixed connectivity and defect assignment.

    Construction does the symbolic work once (edge list, nested-dissection
    ordering, sparsity pattern of the pinned stiffness matrix).  Each call to
    :meth:`solve` or :meth:`energy_and_gradient` assembles the matrix for the
    given positions and solves with it in one of two ways:

    - *direct*: a sparse LU factorisation of the current matrix (SuperLU) and
      triangular solves.  The first call, and the first after :meth:`reset`,
      is always direct, so a one-shot solve (:func:`solve_stress`) is exactly
      one factorisation.
    - *reuse* (``reuse=True``, the default): the factorisation kept from the
      last direct call (of the matrix at the *anchor* positions) preconditions
      conjugate gradients on the current, nearby matrix.  Each system is solved
      until the preconditioned residual, which is the error up to a relative
      ``|I - (L D L^T)^-1 M|``, predicts an error below ``tol`` (``tol_adjoint``
      for the adjoint) times the solution once it is added.  The previous
      call's solutions are the initial guesses.  :meth:`solve` solves sigma0
      and sigma1 together (one sweep of the factor for both);
      :meth:`energy_and_gradient` solves them and the two pieces of the
      adjoint in one four-column iteration (see the module docstring), the
      adjoint ``y0 + Phi y1`` being tested as a whole.  On the direct path
      the adjoint is one more triangular solve, bit-identical to
      ``reuse=False``, and (with ``reuse``) one more gives the pieces for the
      next call's initial guess.

    Refactorisation policy (a deterministic function of the call sequence
    since construction or :meth:`reset`):

    - a call on the reuse path whose CG contracted the error by less than
      ``refactor_contraction`` per step (the contraction measures how far the
      matrix has drifted from the anchor: ~1e-3 after steps of 1e-4 edge,
      ~1e-2 after 1e-3), or that needed more than ``refactor_apply``
      sweeps of the preconditioner (for the joint iteration of a gradient
      call, sigma's count plus the one or two the adjoint lags behind),
      marks the factor stale;
      the *next* call factorises (and is direct);
    - a system that does not converge within ``max_apply`` applications is
      re-solved directly at once (refactorising at the current positions).

    Results therefore depend on the solver's history (elimination order,
    anchor, initial guesses) at the ~1e-13 level, and are a deterministic
    function of the construction positions and the call sequence.  For
    bit-identical restarts save :meth:`get_state` with a checkpoint and rebuild
    with :meth:`from_state` (it refactorises at the saved anchor, bit for bit).
    The wrappers of :mod:`relax.energy.stretching` do this for their cache.
    :attr:`stats` counts calls, factorisations and preconditioner applications;
    :attr:`last` describes the last call.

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
    reuse : bool
        Reuse factorisations across calls (default True); False factorises
        every call (the old behaviour).
    tol : float
        Relative accuracy of sigma0, sigma1 on the reuse path (default 1e-13;
        the energy then agrees with the direct solve to ~1e-14).
    tol_adjoint : float
        The same for the adjoint ``p = y0 + Phi y1`` (default 1e-12: the
        gradient agrees with the direct solve of the same elimination order
        to ~6e-13 on 10k random walks, 1e-13 gives ~3e-13 for ~0.25 more
        sweeps per call; both are far below the ~5e-11 by which direct solves
        with two different elimination orders differ.  It does not touch the
        energy, which depends on ``tol`` only).
    refactor_contraction : float
        Mark the factor stale when the worst CG contraction of a call (of the
        sigma columns) exceeds this (default 0.03: on the 160 evaluations of a
        150-iteration relaxation at 10k vertices, 0.05 / 0.03 / 0.02 / 0.01
        give 3 / 6 / 7 / 12 factorisations and 7.0 / 6.45 / 6.44 / 6.11
        sweeps per reuse call; 0.03 is the cheapest in total, a
        factorisation costing ~20 sweeps).
    refactor_apply : int
        Mark the factor stale when a system needed more preconditioner
        sweeps than this (default 10).
    max_apply : int
        Give up conjugate gradients after this many applications and solve
        directly (default 25).
    perm : (n,) int64, optional
        Elimination order to use instead of computing the nested dissection
        (as :attr:`perm` of another solver; ``vertices`` is then unused).
    """

    def __init__(self, vertices, faces, defects, defect_vertices, leaf=64, reuse=True, tol=1e-13,
                 tol_adjoint=1e-12, refactor_contraction=0.03, refactor_apply=10, max_apply=25, perm=None):
        v, f = _checked_arrays(vertices, faces)
        self.n = n = len(v)
        self.faces = f = f.copy()          # own copies: callers may reuse their arrays
        self.defects = defects
        dv, self.s0, self.s1 = _check_defects(defects, defect_vertices, n)
        self.dv = dv.copy()
        self.core = np.ascontiguousarray(defects.core, dtype=np.float64)
        for name, t in (("tol", tol), ("tol_adjoint", tol_adjoint)):
            if not (np.isfinite(t) and 0.0 < t < 1e-6):
                raise StressError(f"{name} must be in (0, 1e-6), got {t}")
        if int(refactor_apply) < 1 or int(max_apply) < int(refactor_apply):
            raise StressError(f"need 1 <= refactor_apply <= max_apply, got {refactor_apply}, {max_apply}")
        if not 0.0 < refactor_contraction < 1.0:
            raise StressError(f"refactor_contraction must be in (0, 1), got {refactor_contraction}")
        self.reuse = bool(reuse)
        self.tol = float(tol)
        self.tol_adjoint = float(tol_adjoint)
        self.refactor_contraction = float(refactor_contraction)
        self.refactor_apply = int(refactor_apply)
        self.max_apply = int(max_apply)
        topo = Topology(f, n)
        edges, corner_edge = topo.edges, topo.corner_edge
        if perm is None:
            perm = nested_dissection_order(v, edges, leaf=leaf)
        perm = np.array(perm, dtype=np.int64)
        if perm.shape != (n,) or not np.array_equal(np.sort(perm), np.arange(n)):
            raise StressError("perm is not a permutation of the vertices" if perm is not None else
                              "internal error: nested dissection did not return a permutation")
        self.perm = perm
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
        self.stats = {"calls": 0, "factorizations": 0, "applications": 0, "fallbacks": 0}
        self.last = {}
        self.reset()

    # -- reuse state ----------------------------------------------------------
    def reset(self):
        """Forget the kept factorisation and initial guesses: the next call factorises."""
        self._lu = None          # SuperLU of the matrix at the anchor
        self._ldl = None         # (Lp, Li, Lx, Dinv) of the same factor
        self._anchor = None      # positions it was computed at
        self._stale = False      # factorise at the next call
        self._warm = None        # (N, 4): last sigma0, sigma1 (pinned) and their adjoint pieces
        self._have_p = False     # whether columns 2, 3 of _warm hold adjoint pieces

    def get_state(self):
        """The history the results depend on, as plain arrays (for ``np.savez``).

        Returns
        -------
        dict
            ``perm`` (n,) int64 elimination order; ``anchor`` (n, 3) positions
            of the kept factor (shape (0, 3) when none); ``warm`` (n - 1, 4)
            initial guesses: sigma0, sigma1 (pinned, before the zero-mean
            shift) and their adjoint pieces (shape (0, 4) when none);
            ``flags`` (2,) int64: stale, adjoint guesses valid.
        """
        return {"perm": self.perm.copy(),
                "anchor": np.zeros((0, 3)) if self._anchor is None else self._anchor.copy(),
                "warm": np.zeros((0, 4)) if self._warm is None else self._warm.copy(),
                "flags": np.array([int(self._stale), int(self._have_p)], dtype=np.int64)}

    def set_state(self, state):
        """Restore :meth:`get_state` of a solver with the same ``perm``.

        The kept factor is recomputed from the saved anchor positions, which
        reproduces it bit for bit; later calls then give bit-identical results.
        (A ``warm`` of shape (n - 1, 3), from the solver before the joint
        adjoint iteration, is accepted: its sigma guesses are kept, the
        adjoint guess is dropped.)
        """
        perm = np.asarray(state["perm"])
        if not np.array_equal(perm, self.perm):
            raise StressError("state is from a solver with a different elimination order (use from_state)")
        self.reset()
        anchor = np.asarray(state["anchor"], dtype=np.float64)
        warm = np.asarray(state["warm"], dtype=np.float64)
        flags = np.asarray(state["flags"])
        if len(anchor):
            v = self._check_vertices(anchor)
            cot, _, _ = self._geometry(v)
            self._set_factor(self._assemble(cot), v)
        have_p = bool(flags[1])
        if len(warm):
            if warm.shape == (self.N, 3):
                warm = np.column_stack([warm[:, :2], np.zeros((self.N, 2))])
                have_p = False
            if warm.shape != (self.N, 4):
                raise StressError(f"warm start must have shape ({self.N}, 4), got {warm.shape}")
            self._warm = np.array(warm)
        self._stale = bool(flags[0])
        self._have_p = have_p and self._warm is not None

    def warm_start(self):
        """A copy of the initial guesses of the next call: ``(warm (N, 4), adjoint guesses valid)`` or None."""
        return None if self._warm is None else (self._warm.copy(), self._have_p)

    def set_warm_start(self, warm):
        """Replace the initial guesses by ``warm`` (from :meth:`warm_start`, or None: leave them).

        Only where the next call starts its iteration changes (not the kept factor): the results
        change within the solver's tolerance and the number of sweeps can fall.
        """
        if warm is None or self._warm is None:
            return
        W, have_p = warm
        if W.shape != self._warm.shape:
            raise StressError(f"warm start must have shape {self._warm.shape}, got {W.shape}")
        self._warm[:, :] = W
        self._have_p = bool(have_p)

    @classmethod
    def from_state(cls, faces, defects, defect_vertices, state, **kwargs):
        """A solver for ``faces`` in the state :meth:`get_state` returned."""
        perm = np.asarray(state["perm"], dtype=np.int64)
        dummy = np.zeros((len(perm), 3))
        s = cls(dummy, faces, defects, defect_vertices, perm=perm, **kwargs)
        s.set_state(state)
        return s

    # -- internals ------------------------------------------------------------
    def _geometry(self, v):
        return _face_geometry(v, self.faces)

    def _assemble(self, cot):
        return _fill_laplacian(cot, self.faces, self.slot_ij, self.slot_ji, self.slot_diag, self.nnz)

    def _splu(self, data):
        M = sp.csc_matrix((data, self.indices, self.indptr), shape=(self.N, self.N))
        return spl.splu(M, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                        options=dict(SymmetricMode=True, Equil=False))

    def _factorize(self, cot):
        return self._splu(self._assemble(cot))

    def _set_factor(self, data, v):
        """Factorise the matrix ``data`` (at positions ``v``) and keep it."""
        lu = self._splu(data)
        self.stats["factorizations"] += 1
        self._lu = lu
        self._anchor = v.copy()
        self._stale = False
        self._ldl = None
        if self.reuse:
            ident = np.arange(self.N)
            if np.array_equal(lu.perm_r, ident) and np.array_equal(lu.perm_c, ident):
                L = lu.L
                if not sorted_diagonal_first(L.indptr, L.indices):
                    L.sort_indices()
                if sorted_diagonal_first(L.indptr, L.indices):   # unit diagonal first in each column
                    self._ldl = (L.indptr, L.indices, L.data, 1.0 / lu.U.diagonal())
            # otherwise (never seen: no pivoting, natural order) every call stays direct
        return lu

    def _solve(self, lu, rhs):
        """Pinned solve of ``L x = rhs`` for (n,) or (n, r) right-hand sides."""
        x = np.zeros(rhs.shape)
        x[self.keep] = lu.solve(np.ascontiguousarray(rhs[self.keep]))
        return x

    def _pcg_call(self, ctx, kernel, *args):
        """Run one stale-factor CG kernel on the call's matrix; on failure refactorise here."""
        Lp, Li, Lx, Dinv = self._ldl
        napply, ratio, ok = kernel(self.indptr, self.indices, ctx["data"], Lp, Li, Lx, Dinv, *args)
        self.stats["applications"] += napply
        ctx["applications"].append(int(napply))
        ctx["contraction"] = max(ctx["contraction"], float(ratio))
        if not ok:
            # too far from the anchor: refactorise here and solve directly
            self.stats["fallbacks"] += 1
            self._set_factor(ctx["data"], ctx["v"])
            ctx["direct"] = True
            ctx["fallback"] = True
        return ok

    def _stress_pieces(self, ctx, b, A, joint):
        """Pinned sigma0, sigma1 (N, 2) and, with ``joint``, the adjoint pieces (N, 2) or None.

        ``joint`` (reuse path of a gradient call): the four systems in one CG
        iteration (:func:`_pcg_joint`); otherwise sigma0, sigma1 alone
        (:func:`relax.stress.sparse.pcg`, or the kept factor on the direct path).
        """
        Y = None
        if not ctx["direct"]:
            if joint:
                X = np.empty((self.N, 4))
                X[:, :2] = self._warm[:, :2]
                X[:, 2:] = self._warm[:, 2:] if self._have_p else 0.0
                a = np.ascontiguousarray(A[self.keep])
                phi_fixed = np.nan if ctx["phi"] is None else ctx["phi"]
                if self._pcg_call(ctx, _pcg_joint, b, a, float(A.sum()), phi_fixed, X, self.tol,
                                  self.tol_adjoint, self.max_apply):
                    Y = X[:, 2:]
                X = np.ascontiguousarray(X[:, :2])
            else:
                X = np.array(self._warm[:, :2])
                self._pcg_call(ctx, pcg, b, X, (0, 1), self.tol, self.max_apply)
        if ctx["direct"]:
            X = self._lu.solve(b)
        if self.reuse:
            if self._warm is None:
                self._warm = np.zeros((self.N, 4))
            self._warm[:, :2] = X
            if Y is not None:
                self._warm[:, 2:] = Y
                self._have_p = True
        return X, Y

    def _check_vertices(self, vertices):
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        if v.shape != (self.n, 3):
            raise StressError(f"vertices must have shape ({self.n}, 3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise StressError("non-finite vertex coordinates")
        return v

    def _run(self, vertices, phi, gradient=False):
        v = self._check_vertices(vertices)
        f = self.faces
        cot, A, K = self._geometry(v)
        R, _ = _radius(v, f)
        eta0, eta1, Z, *wts = _charge_kernel(v, A, self.dv, self.core * R, self.s0, self.s1, GAUSS_CUTOFF)
        gb = K.sum() - eta0.sum()
        if abs(gb) > 1e-8 * 4.0 * np.pi:
            raise StressError(
                f"sum of angle deficits is {K.sum():.12g}, not 4 pi: the mesh is not a closed genus-0 surface")
        if phi is not None:
            phi = float(phi)
            if not np.isfinite(phi):
                raise StressError(f"flux phi must be finite, got {phi}")
        data = self._assemble(cot)
        self.stats["calls"] += 1
        direct = (not self.reuse or self._lu is None or self._stale or self._ldl is None
                  or self._warm is None)
        if direct:
            self._set_factor(data, v)
        ctx = {"data": data, "v": v, "direct": direct, "factorized": direct, "fallback": False,
               "applications": [], "contraction": 0.0, "phi": phi}
        b = np.ascontiguousarray(np.column_stack([K - eta0, -eta1])[self.keep])
        X, Y = self._stress_pieces(ctx, b, A, gradient and not direct)
        ctx["adjoint_pieces"] = Y
        S = np.zeros((self.n, 2))
        S[self.keep] = X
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
        sigma = s0v + phi * s1v
        energy = 0.5 * float(A @ (sigma * sigma))
        res = StressResult(sigma=sigma, phi=float(phi), energy=energy, eta=eta0 + phi * eta1,
                           coeffs=(a, b, c), areas=A, curvature=K, sigma0=s0v, sigma1=s1v,
                           phi_optimal=optimal, radius=R)
        return res, ctx, v, (Z, *wts)

    def _finish(self, ctx):
        """Apply the refactorisation policy after a call."""
        if not ctx["direct"] and (max(ctx["applications"], default=0) > self.refactor_apply
                                  or ctx["contraction"] > self.refactor_contraction):
            self._stale = True
        self.last = {"factorized": ctx["factorized"] or ctx["fallback"], "fallback": ctx["fallback"],
                     "applications": tuple(ctx["applications"]), "contraction": ctx["contraction"],
                     "stale": self._stale}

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
        res, ctx, _, _ = self._run(vertices, phi)
        self._finish(ctx)
        return res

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
        res, ctx, v, (Z, start, idx, wt) = self._run(vertices, phi, gradient=True)
        f = self.faces
        A = res.areas
        sigma = res.sigma
        Y = ctx["adjoint_pieces"]
        p = np.zeros(self.n)
        if Y is not None:
            # adjoint of sigma = sigma0 + phi sigma1 from the pieces of the joint iteration
            p[self.keep] = Y[:, 0] + res.phi * Y[:, 1]
        else:
            # direct path: the adjoint itself (bit-identical to reuse=False) ...
            p[self.keep] = self._lu.solve(np.ascontiguousarray((A * sigma)[self.keep][:, None]))[:, 0]
            if self.reuse:
                # ... and, as initial guesses for the next joint iteration, its two pieces
                y1 = self._lu.solve(np.ascontiguousarray((A * res.sigma1)[self.keep]))
                self._warm[:, 3] = y1
                self._warm[:, 2] = p[self.keep] - res.phi * y1
                self._have_p = True
        self._finish(ctx)
        p -= p.mean()
        wA = 0.5 * sigma * sigma
        g = np.zeros((self.n, 3))
        s = self.s0 + res.phi * self.s1
        cR = _gaussian_adjoint(v, A, self.dv, self.core, res.radius, s, Z, p, start, idx, wt, wA, g)
        # R = (3 V / 4 pi)^(1/3): dR = R dV / (3 V)
        cvol = cR * res.radius / (3.0 * (4.0 * np.pi / 3.0 * res.radius ** 3)) if cR != 0.0 else 0.0
        _geometry_adjoint(v, f, sigma, p, wA, cvol, g)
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
