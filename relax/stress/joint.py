"""The joint iteration of a gradient call: sigma0, sigma1 and their adjoint pieces in one PCG.

The stress solver's reuse path (:class:`relax.stress.poisson.StressSolver`) solves, with a
factor ``L D L^T`` of a nearby matrix as preconditioner, four pinned systems of one matrix ``M``
in one four-column block ``X`` (N, 4):

- columns 0, 1: ``M x_c = B[:, c]``, the pinned sigma0, sigma1 before their zero-mean shift;
- columns 2, 3: ``M y_c = G x_c`` with ``G u = a * (u - (a . u) / atot)`` (``a`` the pinned
  rows' areas, ``atot`` the total area, pinned vertex included).  ``G x_c`` is ``A sigma_c`` on
  the pinned rows (``sigma_c`` the zero-mean shifted piece), so the adjoint right-hand side
  ``A sigma`` of ``sigma = sigma0 + phi sigma1`` is ``G x_0 + phi G x_1`` and the adjoint is
  ``p = y_0 + phi y_1``.  Each ``G x_c`` sums to zero, as the pinned system needs.

The x columns run the CG of :func:`relax.linalg.sparse.pcg`.  The y right-hand sides follow the
current x: every change ``dx`` of ``x_c`` adds ``G dx`` to the y residual (which stays exact),
the y step is the exact line search ``p.r / p.Mp`` (with the right-hand side after the x step),
and the y directions restart from ``z`` while their right-hand sides move.  Once ``x_c`` has
converged and received its final correction, ``y_c`` goes on as plain CG.  When both have, the
adjoint itself is tested at each sweep whose ``z`` saw the final right-hand sides, like an x
column: ``|z_p| min(1, 10 rho) <= tol_y |p|`` with ``z_p = z_y0 + phi z_y1``, ``phi`` the flux
of the outer code (fixed, or the optimal one from the converged x) and ``rho`` the larger of the
contractions measured on the x columns (same matrix and preconditioner) and on the y columns'
plain-CG steps.  So the adjoint ends at best one sweep after sigma; sweeps after sigma's last
work on the two y columns only.

One sweep of the iteration, in the order :func:`_pcg_joint` calls them:

1. :func:`_z_statistics` — the sums of the new preconditioned residuals ``z``;
2. :func:`_x_tests` — the stopping test and CG coefficient of the x columns;
3. :func:`_adjoint_test` — the test of ``p`` once both y right-hand sides are final;
4. :func:`_y_directions` — the CG coefficients (or restarts) of the y columns;
5. :func:`_correct_and_turn` — final corrections ``x += z`` and the new directions;
6. :func:`_optimal_flux` — once, when both x columns are done and no flux is fixed;
7. :func:`_joint_step` — the step along the directions and the next ``z`` (one sweep of the
   factor, on the y columns only once sigma is done).

Loops over the rows are fused across the columns (x column ``c`` and y column ``c + 2`` side by
side; per-column sums in tuples, as in :mod:`relax.linalg.sparse`).  Compiled with
``numba.njit(cache=True)``, no fastmath.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.tuple import tuple_setitem
from numba.np.unsafe.ndarray import to_fixed_tuple

from ..linalg.sparse import ldl_solve, spmv

__all__ = []


@njit(cache=True)
def _joint_residuals(indptr, indices, data, B, a, atot, X, Q, R, Z, xy):
    """Initial residuals of the four columns into ``R`` and a copy into ``Z`` (``Q`` is scratch)."""
    N = B.shape[0]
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


@njit(cache=True)
def _z_statistics(Z, R, X, a):
    """``(z . z, r . z)`` of the four columns and ``(x . x, a . z)`` of the two x columns, one pass."""
    zz = (0.0, 0.0, 0.0, 0.0)           # z . z
    ss = (0.0, 0.0, 0.0, 0.0)           # r . z
    xx = (0.0, 0.0)                     # x . x
    az = (0.0, 0.0)                     # a . z of the x columns
    for i in range(Z.shape[0]):
        for c in range(4):
            z = Z[i, c]
            zz = tuple_setitem(zz, c, zz[c] + z * z)
            ss = tuple_setitem(ss, c, ss[c] + R[i, c] * z)
        for c in range(2):
            xx = tuple_setitem(xx, c, xx[c] + X[i, c] * X[i, c])
            az = tuple_setitem(az, c, az[c] + a[i] * Z[i, c])
    return zz, ss, xx, az


@njit(cache=True)
def _x_tests(zz, ss, xx, first, tol, ratio, done, fixed, corr, rz, zprev, beta):
    """The x columns' stopping test and CG coefficient (:func:`relax.linalg.sparse.pcg`'s).

    A column that passes is marked ``done`` and ``fixed`` (its y right-hand side is final) and
    gets ``corr = 1`` (add ``z`` now); the others get their ``beta``.  Returns the worst
    contraction measured so far on the x columns (``ratio`` on entry: the previous worst).
    """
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
    return ratio


@njit(cache=True)
def _adjoint_test(Z, X, zz, ratio, phi, tol_y, rz, zprev, done, corr):
    """The test of the adjoint ``p = y0 + phi y1`` as a whole; marks both y columns done when it passes.

    ``rho`` is the larger of the x columns' worst contraction ``ratio`` and the y columns' last
    plain-CG contraction (1 when neither was measured).
    """
    rho_y = 0.0
    for c in range(2, 4):
        if rz[c] != 0.0 and zprev[c] > 0.0:
            rho_y = max(rho_y, np.sqrt(zz[c]) / zprev[c])
    rho = max(ratio, rho_y)
    if rho == 0.0:
        rho = 1.0
    zp = 0.0
    yp = 0.0
    for i in range(Z.shape[0]):
        zp += (Z[i, 2] + phi * Z[i, 3]) ** 2
        yp += (X[i, 2] + phi * X[i, 3]) ** 2
    est = np.sqrt(zp) * min(1.0, 10.0 * rho)
    if est * est <= tol_y * tol_y * yp or zp == 0.0:
        done[2] = True
        done[3] = True
        corr[2] = 1.0
        corr[3] = 1.0


@njit(cache=True)
def _y_directions(zz, ss, done, fixed, fresh, rz, zprev, beta):
    """The y columns' CG coefficient, or a restart while their right-hand side still moves.

    ``rz = 0`` marks a direction from a ``z`` that did not see the final right-hand side;
    ``fresh[c]`` becomes true once y column ``c + 2``'s next ``z`` is computed from a final one.
    """
    for c in range(2, 4):
        if done[c]:
            continue
        zprev[c] = np.sqrt(zz[c])
        if fresh[c - 2] and rz[c] != 0.0:
            beta[c] = ss[c] / rz[c]
            rz[c] = ss[c]
        else:
            beta[c] = 0.0
            rz[c] = ss[c] if fresh[c - 2] else 0.0
        if fixed[c - 2]:
            fresh[c - 2] = True


@njit(cache=True)
def _correct_and_turn(Z, X, R, P, a, az, atot, corr, beta):
    """Final corrections ``x += z`` where ``corr`` says so, and the new directions ``p = z + beta p``.

    A finished x column also moves its y column's right-hand side (by ``G z``, into the
    residual); the adjoint's two columns end together (``corr[3] == corr[2]``).
    """
    mz = (az[0] / atot, az[1] / atot)
    cr = to_fixed_tuple(corr, 4)
    bt = to_fixed_tuple(beta, 4)
    for i in range(Z.shape[0]):
        for c in range(2):
            if cr[c] != 0.0:
                X[i, c] += Z[i, c]
                R[i, c + 2] += a[i] * (Z[i, c] - mz[c])
        if cr[2] != 0.0:
            X[i, 2] += Z[i, 2]
            X[i, 3] += Z[i, 3]
        for c in range(4):
            P[i, c] = Z[i, c] + bt[c] * P[i, c]


@njit(cache=True)
def _optimal_flux(X, a, atot):
    """``-<s0, s1> / <s1, s1>`` (area-weighted) of the zero-mean shifted x columns; 0 if ``s1`` is 0."""
    m0 = 0.0
    m1 = 0.0
    s01 = 0.0
    s11 = 0.0
    for i in range(X.shape[0]):
        m0 += a[i] * X[i, 0]
        m1 += a[i] * X[i, 1]
        s01 += a[i] * X[i, 0] * X[i, 1]
        s11 += a[i] * X[i, 1] * X[i, 1]
    m0 /= atot
    m1 /= atot
    s01 -= atot * m0 * m1
    s11 -= atot * m1 * m1
    return -s01 / s11 if s11 > 1e-300 else 0.0


@njit(cache=True)
def _joint_step(indptr, indices, data, Lp, Li, Lx, Dinv, a, atot, X, R, Z, P, Q, done, rz, alpha, xy, y):
    """One step along the directions ``P`` and the next ``Z = (L D L^T)^-1 R``.

    x columns: the CG step ``rz / p.Mp``; y columns: the exact line search against the
    right-hand side after this x step, ``p_y . (r_y + alpha_x G p_x) / p_y.M p_y`` (a zero
    direction stays).  Once both x columns are done the products and the sweep of the factor
    run on the y columns only.
    """
    N = X.shape[0]
    xact = not (done[0] and done[1])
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


@njit(cache=True)
def _pcg_joint(indptr, indices, data, Lp, Li, Lx, Dinv, B, a, atot, phi_fixed, X, tol, tol_y, max_apply):
    """Sigma's pinned pieces and their adjoint pieces in one preconditioned CG iteration (module doc).

    Parameters
    ----------
    indptr, indices, data : CSC arrays of the (N, N) SPD matrix ``M``
    Lp, Li, Lx, Dinv : the preconditioner's ``L D L^T`` factor (:func:`relax.linalg.ldl_arrays`)
    B : (N, 2) float64
        Right-hand sides of the x columns.
    a : (N,) float64
        Areas of the pinned rows; ``atot`` (float) the total area, pinned vertex included.
    phi_fixed : float
        The flux the adjoint is tested at; nan for the optimal flux of the converged x.
    X : (N, 4) float64
        Initial guesses on entry (x0, x1, y0, y1), the solutions on exit.
    tol, tol_y : float
        Relative accuracy of the x columns and of the adjoint ``y0 + phi y1``.
    max_apply : int
        Sweeps of the factor allowed.

    Returns
    -------
    (int, float, bool)
        Sweeps of the factor, worst contraction of the x columns, converged.
    """
    N = B.shape[0]
    xy = (np.int64(0), np.int64(1), np.int64(2), np.int64(3))   # the block's columns, and the y ones
    y = (np.int64(2), np.int64(3))                               # (int64 tuples, not literal ones)
    R = np.empty((N, 4))
    Z = np.empty((N, 4))
    P = np.zeros((N, 4))
    Q = np.empty((N, 4))
    _joint_residuals(indptr, indices, data, B, a, atot, X, Q, R, Z, xy)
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
        zz, ss, xx, az = _z_statistics(Z, R, X, a)
        for c in range(4):
            corr[c] = 0.0
        ratio = _x_tests(zz, ss, xx, first, tol, ratio, done, fixed, corr, rz, zprev, beta)
        if fresh[0] and fresh[1] and not done[2]:
            _adjoint_test(Z, X, zz, ratio, phi, tol_y, rz, zprev, done, corr)
        _y_directions(zz, ss, done, fixed, fresh, rz, zprev, beta)
        _correct_and_turn(Z, X, R, P, a, az, atot, corr, beta)
        first = False
        if done[0] and done[1] and not have_phi:
            have_phi = True
            phi = phi_fixed if np.isfinite(phi_fixed) else _optimal_flux(X, a, atot)
        if done[2] or napply >= max_apply:
            break
        _joint_step(indptr, indices, data, Lp, Li, Lx, Dinv, a, atot, X, R, Z, P, Q, done, rz, alpha, xy, y)
        napply += 1
    return napply, ratio, bool(done[0] and done[1] and done[2])
