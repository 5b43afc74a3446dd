"""Fill-reducing elimination orders of sparse symmetric matrices on geometric graphs.

:func:`nested_dissection_order` orders the vertices of a graph embedded in space (a surface
mesh's vertex graph) for a sparse Cholesky or LDL^T factorisation: recursive bisection at the
median along the principal axis, separators numbered after both halves.
"""
from __future__ import annotations

import numpy as np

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
    dissection down to ``coarse_leaf`` leaves whole while this one splits it (none without ``coarse_leaf``)."""
    v = np.asarray(vertices, dtype=np.float64)
    n = len(v)
    label = np.zeros(n, np.int8)
    out = []
    blocks = []
    pos = 0
    coarse = -1 if coarse_leaf is None else coarse_leaf
    stack = [(np.arange(n), np.asarray(edges, dtype=np.int64), 0, False)]
    # iterative post-order: (idx, edges, state, inside a coarse leaf); separators appended after children
    while stack:
        idx, e, state, inside = stack.pop()
        if state == 1 or len(idx) <= leaf or len(e) == 0:
            out.append(idx)
            pos += len(idx)
            continue
        if not inside and len(idx) <= coarse:      # its subtree is the next len(idx) of the order
            blocks.append((pos, idx))
            inside = True
        c = v[idx]
        c0 = c - c.mean(axis=0)
        _, vecs = np.linalg.eigh(c0.T @ c0)
        proj = c0 @ vecs[:, -1]
        inA = proj < np.median(proj)
        if not inA.any() or inA.all():
            out.append(idx)
            pos += len(idx)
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
        stack.append((sep, None, 1, inside))
        stack.append((B_, eB, 0, inside))
        stack.append((A2, eA, 0, inside))
    perm = np.concatenate(out).astype(np.int64)
    return perm, blocks
