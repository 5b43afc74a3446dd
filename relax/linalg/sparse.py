"""Compiled sparse kernels on blocks of right-hand sides: LDL^T sweeps, SpMV, preconditioned CG.

Nothing here knows about meshes or stress: a symmetric matrix ``M`` in CSC form
(``indptr, indices, data``), a Cholesky-type factor ``L D L^T`` of a nearby matrix
(``Lp, Li, Lx`` unit lower triangular CSC with the diagonal stored first in each column, and
``Dinv = 1 / diag(D)``), and blocks ``X (n, w)`` of vectors stored row by row, of which the
kernels work on the columns ``cols`` (a tuple of column indices, e.g. ``(0, 1)``).

- :func:`ldl_solve`: ``B[:, cols] <- (L D L^T)^-1 B[:, cols]``, one sweep of the factor for all
  the columns;
- :func:`spmv`: ``Y[:, cols] <- M X[:, cols]``, gathered dot products (``M`` symmetric, so
  column ``j`` is row ``j``);
- :func:`pcg`: conjugate gradients on ``M X = B`` column by column, preconditioned by the factor,
  with the error-based stopping test that a nearby exact factor allows.

Speed.  ``r = len(cols)`` is part of the tuple's type, so numba compiles one specialisation per
``r`` (one for each of the solver's 2- and 4-column blocks) with the column loops unrolled and
the per-column values of a row held in registers (tuples rebuilt with ``tuple_setitem``); rows
and columns are indexed unsigned (no negative-index wraparound code in the inner loops).  Give
``cols`` as int64 values: from Python a tuple of ints is that; inside a compiled caller write
``(np.int64(0), np.int64(1))``, since a tuple of integer literals there has literal element
types, whose runtime indexing is slower.

Each column's arithmetic is the same, in the same order, whatever the block and the other
columns: a column's result does not depend on ``cols`` beyond its own index.  Compiled with
``numba.njit(cache=True)``, no fastmath.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.tuple import tuple_setitem
from numba.extending import overload
from numba.np.unsafe.ndarray import to_fixed_tuple

__all__ = ["ldl_solve", "spmv", "pcg", "sorted_diagonal_first"]


def _zeros_like(cols):
    """``(0.0,) * len(cols)``: a float tuple as long as ``cols`` (the per-column accumulators).

    Compiled, it allocates a small array: call it once per kernel call, not in a loop.
    """
    return (0.0,) * len(cols)


@overload(_zeros_like)
def _zeros_like_jit(cols):
    n = len(cols)

    def impl(cols):
        return to_fixed_tuple(np.zeros(n), n)
    return impl


@njit(cache=True)
def sorted_diagonal_first(Lp, Li):
    """Whether each CSC column has ascending rows starting with its diagonal."""
    for j in range(Lp.shape[0] - 1):
        if Lp[j + 1] <= Lp[j] or Li[Lp[j]] != j:
            return False
        for k in range(Lp[j] + 1, Lp[j + 1]):
            if Li[k] <= Li[k - 1]:
                return False
    return True


@njit(cache=True, nogil=True)
def ldl_solve(Lp, Li, Lx, Dinv, B, cols):
    """In place ``B[:, cols] <- (L D L^T)^-1 B[:, cols]`` for an (N, w) block ``B``.

    ``L`` is unit lower triangular in CSC form with the diagonal stored first in each column (it
    is skipped); ``Dinv`` is ``1 / diag(D)``.  Forward substitution scatters column ``j`` of
    ``L`` (rows below ``j``), the backward one gathers it, for all the columns in one sweep of
    the factor.  Runs outside the GIL: two threads may sweep disjoint columns of one ``B``.
    """
    N = B.shape[0]
    r = len(cols)
    zero = _zeros_like(cols)
    for j in range(N):
        ju = np.uint64(j)
        b = zero
        for q in range(r):
            b = tuple_setitem(b, q, B[ju, np.uint64(cols[q])])
        for k in range(Lp[j] + 1, Lp[j + 1]):
            i = np.uint64(Li[k])
            l = Lx[k]
            for q in range(r):
                B[i, np.uint64(cols[q])] -= l * b[q]
    for j in range(N - 1, -1, -1):
        ju = np.uint64(j)
        d = Dinv[j]
        s = zero
        for q in range(r):
            s = tuple_setitem(s, q, B[ju, np.uint64(cols[q])] * d)
        for k in range(Lp[j] + 1, Lp[j + 1]):
            i = np.uint64(Li[k])
            l = Lx[k]
            for q in range(r):
                s = tuple_setitem(s, q, s[q] - l * B[i, np.uint64(cols[q])])
        for q in range(r):
            B[ju, np.uint64(cols[q])] = s[q]


@njit(cache=True)
def spmv(indptr, indices, data, X, Y, cols):
    """``Y[:, cols] <- M X[:, cols]`` for the symmetric matrix ``M`` in CSC form, (N, w) blocks.

    Column ``j`` of ``M`` is its row ``j``: each entry of ``Y`` is a gathered dot product (no
    scattered stores).
    """
    N = X.shape[0]
    r = len(cols)
    zero = _zeros_like(cols)
    for j in range(N):
        acc = zero
        for k in range(indptr[j], indptr[j + 1]):
            i = np.uint64(indices[k])
            m = data[k]
            for q in range(r):
                acc = tuple_setitem(acc, q, acc[q] + m * X[i, np.uint64(cols[q])])
        ju = np.uint64(j)
        for q in range(r):
            Y[ju, np.uint64(cols[q])] = acc[q]


@njit(cache=True)
def _z_sums(Z, X, R, c):
    """``(z . z, x . x, r . z)`` of column ``c``."""
    zz = 0.0
    xx = 0.0
    s = 0.0
    for i in range(Z.shape[0]):
        zz += Z[i, c] * Z[i, c]
        xx += X[i, c] * X[i, c]
        s += R[i, c] * Z[i, c]
    return zz, xx, s


@njit(cache=True)
def pcg(indptr, indices, data, Lp, Li, Lx, Dinv, B, X, cols, tol, max_apply):
    """Conjugate gradients on ``M X[:, c] = B[:, c]`` for each ``c`` in ``cols`` (shared preconditioner).

    ``X`` holds the initial guesses on entry and the solutions on exit (other columns are left
    alone).  The preconditioner is a Cholesky factor ``L D L^T`` of a nearby matrix, so the
    preconditioned residual ``z = (L D L^T)^-1 r`` is the error ``M^-1 r`` up
    to a relative ``e = |I - (L D L^T)^-1 M|``, and ``x + z`` has error
    ``<= e |z|``.  CG contracts ``|z|`` by ``rho ~ e / 2`` per step, so a
    column stops when ``min(1, 10 rho) |z| <= tol |x|`` (``rho`` the last
    contraction, 1 before the first step) and returns ``x + z``.  Returns
    (preconditioner applications, worst contraction, converged).
    """
    N, w = X.shape
    R = np.empty((N, w))
    Z = np.empty((N, w))
    P = np.empty((N, w))
    Q = np.empty((N, w))
    spmv(indptr, indices, data, X, Q, cols)
    for i in range(N):
        for c in cols:
            R[i, c] = B[i, c] - Q[i, c]
            Z[i, c] = R[i, c]
    ldl_solve(Lp, Li, Lx, Dinv, Z, cols)
    napply = 1
    done = np.ones(w, dtype=np.bool_)       # columns outside cols count as done
    for c in cols:
        done[c] = False
    rz = np.zeros(w)
    zprev = np.zeros(w)
    ratio = 0.0
    for c in cols:
        zz, xx, s = _z_sums(Z, X, R, c)
        zprev[c] = np.sqrt(zz)
        rz[c] = s
        # a zero initial guess has nothing to compare with: iterate at least once
        if zz <= tol * tol * xx and xx > 0.0 or zz == 0.0:
            done[c] = True
            for i in range(N):
                X[i, c] += Z[i, c]
        for i in range(N):
            P[i, c] = Z[i, c]
    while not done.all() and napply < max_apply:
        spmv(indptr, indices, data, P, Q, cols)
        for c in cols:
            if done[c]:
                for i in range(N):
                    R[i, c] = 0.0
                continue
            pq = 0.0
            for i in range(N):
                pq += P[i, c] * Q[i, c]
            alpha = rz[c] / pq
            for i in range(N):
                X[i, c] += alpha * P[i, c]
                R[i, c] -= alpha * Q[i, c]
        for i in range(N):
            for c in cols:
                Z[i, c] = R[i, c]
        ldl_solve(Lp, Li, Lx, Dinv, Z, cols)
        napply += 1
        for c in cols:
            if done[c]:
                continue
            zz, xx, s = _z_sums(Z, X, R, c)
            zn = np.sqrt(zz)
            rho = zn / zprev[c] if zprev[c] > 0.0 else 1.0
            ratio = max(ratio, rho)
            zprev[c] = zn
            # error left after adding z: |E z| with |E| ~ 2 rho; trusted while rho < 0.1
            est = zn * min(1.0, 10.0 * rho)
            if est * est <= tol * tol * xx:
                done[c] = True
                for i in range(N):
                    X[i, c] += Z[i, c]
            else:
                beta = s / rz[c]
                rz[c] = s
                for i in range(N):
                    P[i, c] = Z[i, c] + beta * P[i, c]
    return napply, ratio, done.all()
