"""Sparse LDL^T factorisations of symmetric positive definite matrices, and their solves.

The factor is SuperLU's (:func:`scipy.sparse.linalg.splu`) of the matrix in a given elimination
order (e.g. :func:`relax.linalg.ordering.nested_dissection_order`) with no column permutation,
no row pivoting and no equilibration: for an SPD matrix that is ``L U`` with ``U = D L^T``, so
SuperLU's unit lower factor ``L`` and the diagonal ``D`` of ``U`` are an ``L D L^T`` factor,
which the compiled sweep :func:`relax.linalg.sparse.ldl_solve` applies to blocks of columns.

- :func:`natural_superlu`: the SuperLU object of a matrix already in elimination order;
- :func:`ldl_arrays`: ``(Lp, Li, Lx, Dinv)`` of that factor for the compiled kernels;
- :class:`SPDFactor`: both for a matrix and an order, with solves of (n,) or (n, r) blocks;
- :func:`spd_factor_pair`: two of them in one order, factorised side by side on two threads.
"""
from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from .sparse import ldl_solve, sorted_diagonal_first

__all__ = ["SPDFactor", "spd_factor_pair", "side_executor", "side_threads_allowed", "side_threads_here",
           "side_by_side", "side_after", "natural_superlu", "ldl_arrays"]

_side = None
_side_lock = threading.Lock()


def side_executor():
    """The process's side threads (two), for work that runs outside the GIL: SuperLU factorisations
    (:func:`spd_factor_pair`) and sparse solves started ahead of need.  Made on first use and kept for
    the process's life, so no SuperLU object outlives the thread that made it."""
    global _side
    with _side_lock:
        if _side is None:
            _side = ThreadPoolExecutor(max_workers=2, thread_name_prefix="relax-side")
        return _side


def side_threads_allowed():
    """Whether this process may put work on a side thread: numba allows it two threads or more (a sweep
    worker, held to one, never does; its rows then do not depend on the side threads)."""
    return numba.get_num_threads() >= 2


def side_threads_here():
    """Whether the calling thread may hand work to the side threads and wait for it: the process may use
    them (:func:`side_threads_allowed`) and this is its main thread (work already on a side thread never
    waits for the side threads: with two of them, two such waits could block each other)."""
    return side_threads_allowed() and threading.current_thread() is threading.main_thread()


def side_by_side(main, side):
    """``(main(), side())`` with ``side()`` run on a side thread (:func:`side_executor`) while ``main()``
    runs on this one; the side's work is waited for even when ``main()`` raises."""
    fut = side_executor().submit(side)
    try:
        a = main()
    finally:
        b = fut.result()
    return a, b


def side_after(first, fn, *args):
    """A future of ``fn(*args)`` run on a side thread once the future ``first`` is done (whatever its
    outcome; at once when ``first`` is None).

    For work needed later that would otherwise share the cores with ``first`` while something waits for
    ``first``: the Hessian colouring of a new mesh after its metric's factorisation, which the relaxer's
    first iteration waits for (on 2 cores the colouring beside it stretched the factorisation from 0.25 s
    to 0.4-0.5 s at 40,962 vertices).
    """
    if first is None:
        return side_executor().submit(fn, *args)
    out = Future()

    def relay(inner):
        if inner.cancelled():
            out.cancel()
        elif inner.exception() is not None:
            out.set_exception(inner.exception())
        else:
            out.set_result(inner.result())

    def start(_):
        try:
            side_executor().submit(fn, *args).add_done_callback(relay)
        except BaseException as exc:      # the executor is shut down: report it where the result is taken
            out.set_exception(exc)

    first.add_done_callback(start)
    return out


def natural_superlu(A):
    """SuperLU factorisation of the SPD matrix ``A`` in its own order, without pivoting.

    Parameters
    ----------
    A : (n, n) scipy.sparse CSC matrix, float64
        Symmetric positive definite, already permuted into its elimination order.

    Returns
    -------
    scipy.sparse.linalg.SuperLU
        ``A = L U`` with ``perm_r = perm_c = identity`` (for an SPD matrix and no pivoting).
    """
    return spl.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                    options=dict(SymmetricMode=True, Equil=False))


def ldl_arrays(lu):
    """``(Lp, Li, Lx, Dinv)`` of :func:`natural_superlu`'s factor, or None when SuperLU permuted.

    ``Lp, Li`` (int32) and ``Lx`` (float64) are the unit lower factor in CSC form with ascending
    rows and the diagonal first in each column; ``Dinv = 1 / diag(U)``, so that
    ``A = L D L^T`` with ``D = diag(U)``: the arguments of :func:`relax.linalg.sparse.ldl_solve`.
    None when SuperLU pivoted (rows or columns permuted: then only its own solve is valid).
    """
    ident = np.arange(lu.shape[0])
    if not (np.array_equal(lu.perm_r, ident) and np.array_equal(lu.perm_c, ident)):
        return None
    L = lu.L
    if not sorted_diagonal_first(L.indptr, L.indices):
        L.sort_indices()
    if not sorted_diagonal_first(L.indptr, L.indices):
        return None
    # int32 indices, as SuperLU gives them: one compiled specialisation of ldl_solve serves all callers
    return (np.ascontiguousarray(L.indptr, dtype=np.int32), np.ascontiguousarray(L.indices, dtype=np.int32),
            np.ascontiguousarray(L.data, dtype=np.float64),
            np.ascontiguousarray(1.0 / lu.U.diagonal(), dtype=np.float64))


#: entries (rows x columns) from which a block's solve is split between two threads
SPLIT_MIN = 100_000


def _sweep(ldl, B, lo, hi):
    """Columns ``lo .. hi-1`` of ``B`` through the factor ``ldl``: eights, then fours, then ones."""
    Lp, Li, Lx, Dinv = ldl
    j = lo
    while j + 8 <= hi:
        ldl_solve(Lp, Li, Lx, Dinv, B, (j, j + 1, j + 2, j + 3, j + 4, j + 5, j + 6, j + 7))
        j += 8
    while j + 4 <= hi:
        ldl_solve(Lp, Li, Lx, Dinv, B, (j, j + 1, j + 2, j + 3))
        j += 4
    while j < hi:
        ldl_solve(Lp, Li, Lx, Dinv, B, (j,))
        j += 1


class SPDFactor:
    """Sparse ``L D L^T`` factorisation of a symmetric positive definite matrix in a given order.

    SuperLU without pivoting in that order (:func:`natural_superlu`); solves run the compiled sweep
    :func:`relax.linalg.sparse.ldl_solve` on its factor (blocks of eight columns, then four, then single ones),
    free of BLAS threads, and only the ``L D L^T`` arrays are kept (SuperLU's own ``L`` and ``U``
    are released).  Should SuperLU ever permute, it is kept and its own solve is used.

    Parameters
    ----------
    A : (n, n) scipy.sparse matrix, float64
        Symmetric positive definite.
    order : (n,) int64
        Elimination order (a permutation of ``range(n)``).

    Attributes
    ----------
    order : (n,) int64
    lu : scipy.sparse.linalg.SuperLU or None
        The factor of ``A[order][:, order]`` when SuperLU permuted (its solve is used); else None.
    n : int
    """

    def __init__(self, A, order):
        self.order = np.asarray(order, np.int64)
        Ap = sp.csc_matrix(A)[self.order][:, self.order].tocsc()
        lu = natural_superlu(Ap)
        self.n = A.shape[0]
        self._ldl = ldl_arrays(lu)
        self.lu = lu if self._ldl is None else None

    def solve_ordered(self, B):
        """``B <- Aₚ⁻¹ B`` in place for an (n, r) C-contiguous float64 block already in elimination order.

        Eight columns per sweep of the factor (one cache line of a row of ``B``), then four, then one
        (8 columns: 0.32 s for 16 at 163,842 vertices, against 0.43 s in fours, 1.45 s one by one).
        A block of four columns or more and at least :data:`SPLIT_MIN` entries, solved from the main
        thread of a process allowed two, is split in two: the second part is swept on a side thread
        at the same time (the sweep runs outside the GIL).  Each column's arithmetic is the same
        whatever its group and thread, so are its digits.
        """
        if self._ldl is None:
            B[...] = self.lu.solve(B)
            return B
        r = B.shape[1]
        h = min(r, 4 * ((r + 7) // 8))        # the first part: about half, in whole fours
        if h < r and B.shape[0] * r >= SPLIT_MIN and side_threads_here():
            side_by_side(lambda: _sweep(self._ldl, B, 0, h), lambda: _sweep(self._ldl, B, h, r))
        else:
            _sweep(self._ldl, B, 0, r)
        return B

    def solve(self, b):
        """``A⁻¹ b`` for (n,) or (n, r) ``b``."""
        b = np.asarray(b, dtype=np.float64)
        B = np.ascontiguousarray(b[self.order].reshape(self.n, -1))
        self.solve_ordered(B)
        out = np.empty((self.n, B.shape[1]))
        out[self.order] = B
        return out.reshape(b.shape)


def spd_factor_pair(A1, A2, order, threads=None):
    """``(SPDFactor(A1, order), SPDFactor(A2, order))``, the second factorised on a second thread.

    SuperLU releases the GIL while it factorises (its version 5 is thread-safe), so two
    factorisations run side by side: 3.3-3.4 s against 5.1-5.6 s one after the other for two
    screened Laplacians at 163,842 vertices on 2 cores, with the same digits (each factor is computed
    exactly as alone).  The peak memory is then both factorisations' at once.

    Parameters
    ----------
    A1, A2 : (n, n) scipy.sparse matrices, float64
        Symmetric positive definite.
    order : (n,) int64
        Their common elimination order.
    threads : int, optional
        Threads allowed (default: two when :func:`side_threads_allowed`; a process held to one thread, e.g. a
        sweep worker, factorises one after the other).

    Returns
    -------
    (SPDFactor, SPDFactor)
    """
    if not (side_threads_allowed() if threads is None else int(threads) >= 2):
        return SPDFactor(A1, order), SPDFactor(A2, order)
    return side_by_side(lambda: SPDFactor(A1, order), lambda: SPDFactor(A2, order))
