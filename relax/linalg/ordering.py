"""Fill-reducing elimination orders of sparse symmetric matrices on geometric graphs.

:func:`nested_dissection_order` orders the vertices of a graph embedded in space (a surface
mesh's vertex graph) for a sparse Cholesky or LDL^T factorisation: recursive bisection at the
median along the principal axis, separators numbered after both halves.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["nested_dissection_order", "nested_dissection_orders"]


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
    return _dissect(vertices, edges, leaf, None)[0]


def nested_dissection_orders(vertices, edges, leaf, coarse_leaf):
    """:func:`nested_dissection_order` for two leaf sizes from one dissection (the same two orders).

    The dissection down to ``coarse_leaf`` is the first part of the one down to ``leaf``: each part
    it leaves whole is a contiguous block of the finer order, in increasing index order.  So both
    come at the cost of the finer one (the stress solver's and the metric's orders of one mesh).

    Parameters
    ----------
    vertices : (n, 3) float64
    edges : (e, 2) int64
    leaf, coarse_leaf : int
        ``leaf <= coarse_leaf``.

    Returns
    -------
    order_leaf, order_coarse_leaf : (n,) int64
        Equal to ``nested_dissection_order(vertices, edges, leaf)`` and ``(..., coarse_leaf)``.
    """
    if not leaf <= coarse_leaf:
        raise ValueError(f"need leaf <= coarse_leaf, got {leaf} and {coarse_leaf}")
    perm, blocks = _dissect(vertices, edges, leaf, coarse_leaf)
    coarse = perm.copy()
    for start, idx in blocks:
        coarse[start:start + len(idx)] = idx
    return perm, coarse


def _dissect(vertices, edges, leaf, coarse_leaf):
    """The dissection down to ``leaf``: ``(perm, blocks)``, ``blocks`` the ``(start, idx)`` of each part the
    dissection down to ``coarse_leaf`` leaves whole while this one splits it (none without ``coarse_leaf``).

    The compiled kernel :func:`_dissect_kernel` on the graph's adjacency (outside the GIL: a side thread's
    order runs beside the caller's Python; 8-10 x faster than the same steps in numpy at 40,962 vertices).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    n = len(v)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    # the undirected adjacency in CSR form (each edge both ways)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    ordr = np.argsort(rows, kind="stable")
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    adj = np.ascontiguousarray(cols[ordr])
    perm, bstart, bptr, bidx = _dissect_kernel(v, indptr, adj, int(leaf), -1 if coarse_leaf is None else int(coarse_leaf))
    blocks = [(int(bstart[k]), bidx[bptr[k]:bptr[k + 1]]) for k in range(len(bstart))]
    return perm, blocks


@njit(cache=True, nogil=True)
def _principal_split(v, idx):
    """``proj < median(proj)`` for the projections of the part ``idx``'s vertices on their principal axis
    (about their centroid)."""
    m = len(idx)
    c = np.zeros(3)
    for a in range(m):
        for k in range(3):
            c[k] += v[idx[a], k]
    c /= m
    C = np.zeros((3, 3))
    d = np.empty((m, 3))
    for a in range(m):
        for k in range(3):
            d[a, k] = v[idx[a], k] - c[k]
        for k in range(3):
            for q in range(3):
                C[k, q] += d[a, k] * d[a, q]
    _, vecs = np.linalg.eigh(C)
    proj = d @ np.ascontiguousarray(vecs[:, 2])
    return proj < np.median(proj)


@njit(cache=True, nogil=True)
def _dissect_kernel(v, indptr, adj, leaf, coarse):
    """Recursive bisection of the graph ``(indptr, adj)`` (undirected, CSR) in post-order, iteratively.

    A part with at most ``leaf`` vertices, or no edge inside it, or whose split leaves a side empty, is
    numbered as it stands; otherwise it is split at the median along its principal axis
    (:func:`_principal_split`), the vertices of the lower side with a neighbour on the upper side form
    the separator, and the order is: the lower side's order, the upper side's, the separator.  Parts of at
    most ``coarse`` vertices (``coarse`` < 0: none) met first on the way down are recorded as blocks
    ``(start, idx)``: the contiguous piece of the order their subtree fills (flattened: ``bstart``, the
    CSR pointer ``bptr`` into ``bidx``).
    """
    n = len(v)
    member = np.zeros(n, np.int64)      # the token of the part a vertex was last seen in
    side = np.zeros(n, np.int8)         # 1 lower side, 2 upper, 3 separator, within the part being split
    perm = np.empty(n, np.int64)
    pos = 0
    token = 0
    bstart = []
    bparts = []
    stack = [(np.arange(n), False, False)]
    while len(stack) > 0:
        idx, done, inside = stack.pop()
        m = len(idx)
        if not done and m > leaf:
            token += 1
            for a in range(m):
                member[idx[a]] = token
            inner = False
            for a in range(m):
                i = idx[a]
                for t in range(indptr[i], indptr[i + 1]):
                    if member[adj[t]] == token:
                        inner = True
                        break
                if inner:
                    break
            if inner:
                if not inside and m <= coarse:          # its subtree is the next m of the order
                    bstart.append(pos)
                    bparts.append(idx.copy())
                    inside = True
                low = _principal_split(v, idx)
                nl = 0
                for a in range(m):
                    if low[a]:
                        nl += 1
                if 0 < nl < m:
                    for a in range(m):
                        side[idx[a]] = 1 if low[a] else 2
                    ns = 0
                    for a in range(m):
                        i = idx[a]
                        if side[i] == 1:
                            for t in range(indptr[i], indptr[i + 1]):
                                j = adj[t]
                                if member[j] == token and side[j] == 2:
                                    side[i] = 3
                                    ns += 1
                                    break
                    A = np.empty(nl - ns, np.int64)
                    B = np.empty(m - nl, np.int64)
                    S = np.empty(ns, np.int64)
                    ka = kb = ks = 0
                    for a in range(m):
                        i = idx[a]
                        if side[i] == 1:
                            A[ka] = i
                            ka += 1
                        elif side[i] == 2:
                            B[kb] = i
                            kb += 1
                        else:
                            S[ks] = i
                            ks += 1
                        side[i] = 0
                    # processed A, B, then the separator: pushed in reverse
                    stack.append((S, True, inside))
                    stack.append((B, False, inside))
                    stack.append((A, False, inside))
                    continue
        perm[pos:pos + m] = idx
        pos += m
    nb = len(bstart)
    bs = np.empty(nb, np.int64)
    bptr = np.zeros(nb + 1, np.int64)
    for k in range(nb):
        bs[k] = bstart[k]
        bptr[k + 1] = bptr[k] + len(bparts[k])
    bidx = np.empty(bptr[nb], np.int64)
    for k in range(nb):
        bidx[bptr[k]:bptr[k + 1]] = bparts[k]
    return perm, bs, bptr, bidx
