"""The pinned cotangent stiffness matrix of the stress problem, in a fixed CSC pattern.

With ``L`` the PSD cotangent stiffness matrix (:func:`relax.mesh.geometry.cotan_laplacian`:
``L_ij = -(cot a_ij + cot b_ij) / 2`` off the diagonal, rows summing to zero), the stress
problem is solved in its pinned form: one vertex is held at zero and the remaining
``N = n - 1`` rows and columns, in elimination order, form an SPD matrix.  Its pattern (the
diagonal and both directions of every edge that does not touch the pinned vertex) depends on the
connectivity only; :class:`PinnedLaplacian` builds it once and maps every face corner to its two
off-diagonal slots, so that each new set of positions costs one pass over the faces
(:func:`_fill_laplacian`).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from .result import StressError

__all__ = ["PinnedLaplacian"]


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


class PinnedLaplacian:
    """Sparsity pattern of the pinned stiffness matrix and the map from face corners to its slots.

    Parameters
    ----------
    faces : (m, 3) int64
    edges : (e, 2) int64
        The unique edges of ``faces`` (:attr:`relax.mesh.topology.Topology.edges`).
    corner_edge : (m, 3) int64
        Edge opposite each face corner (:attr:`relax.mesh.topology.Topology.corner_edge`).
    keep : (N,) int64
        The unpinned vertices in elimination order (row ``r`` of the matrix is vertex ``keep[r]``).
    n : int
        Number of vertices.

    Attributes
    ----------
    indptr, indices : (N + 1,), (nnz,) int32
        The CSC pattern (rows ascending in each column; symmetric).
    nnz : int
    """

    def __init__(self, faces, edges, corner_edge, keep, n):
        self.faces = faces
        N = len(keep)
        red = np.full(n, -1, dtype=np.int64)
        red[keep] = np.arange(N)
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
        self.slot_diag[keep] = slot_of[:N]
        lo = np.full(len(edges), -1, dtype=np.int64)   # entry (i, j), i < j
        hi = np.full(len(edges), -1, dtype=np.int64)   # entry (j, i)
        lo[ok] = slot_of[N:N + ne]
        hi[ok] = slot_of[N + ne:]
        f = faces
        first = np.roll(f, -1, axis=1) < np.roll(f, -2, axis=1)   # f[k+1] < f[k+2]
        self.slot_ij = np.ascontiguousarray(np.where(first, lo[corner_edge], hi[corner_edge]))
        self.slot_ji = np.ascontiguousarray(np.where(first, hi[corner_edge], lo[corner_edge]))
        self.N = N

    def fill(self, cot):
        """Values (nnz,) float64 of the matrix for the corner cotangents ``cot`` (m, 3) of the faces."""
        return _fill_laplacian(cot, self.faces, self.slot_ij, self.slot_ji, self.slot_diag, self.nnz)

    def matrix(self, data):
        """The (N, N) CSC matrix with values ``data`` (from :meth:`fill`) in this pattern."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.N, self.N))
