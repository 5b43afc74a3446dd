"""Second derivatives of the droplet energy with respect to normal displacements.

Two routes, checked against each other in the tests:

- :func:`hessian_vector_fd` — ``H v`` of the whole objective ``F(u)`` (every
  term, the exact-volume map, the wall's fixed height) by central differences
  of its analytic gradient, ``(g(u + εv) − g(u − εv)) / 2ε``.  Exact to
  O(ε²) and general; it costs two gradient evaluations.
- :func:`assemble_geometric_hessian` — the sparse Hessian of the *local*
  Lagrangian ``E_W − r E_H + Γ r² E_C + Π r⁴ E_G − p V`` (p the pressure,
  the volume multiplier), assembled column by column by differences
  of the fused gradient kernel with a star colouring of the 2-ring pattern's
  graph (the gradient at a vertex depends on its 2-ring only): every entry of
  the symmetric matrix is the only one of its colour in its row or in its
  column, so it is read off one compressed column (:func:`recovery_index`).
  28-29 colours on these meshes, whatever their size (a distance-4 colouring,
  no two columns of a colour sharing a row, needs 35-37):
  about 58 kernel calls (central differences, two per colour: the certificate's
  choice, since forward ones' rounding grows with the largest eigenvalue) or 30
  (forward, one per colour and one at the point) give the whole matrix.  At a stationary point, restricted
  to the constraint space S (:mod:`relax.optimize.metric`), it *is* the
  Hessian of the volume-constrained energy (the Hessian of the exact-volume
  objective there equals the Lagrangian Hessian on the constraint's tangent
  space).  Stretching (a global Poisson problem) is not local; its part is
  added matrix-free (:class:`HessianOperator`).

All displacements are along fixed unit normals ``n`` (the base mesh's).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from ..energy.fused import FusedWorkspace, geometric_energies_and_gradients

__all__ = ["hessian_vector_fd", "hessian_colouring", "recovery_index", "assembly_index", "assemble_geometric_hessian",
           "HessianOperator", "MidpointWarmStart", "FD_STEP", "ASSEMBLY_STEP", "STRETCHING_STEP"]

#: central-difference step, as a fraction of the mean edge length per unit of max|v|
FD_STEP = 1e-6
#: forward-difference step of the sparse assembly, as a fraction of the mean edge length
ASSEMBLY_STEP = 1e-8
#: central-difference step of the stretching part of a certificate's products (same units as
#: :data:`FD_STEP`).  The stretching gradient carries the stress solves' error (relative ~1e-13 of
#: the solution, amplified by the Laplacian's conditioning), so a difference quotient's noise grows
#: as 1/step and with the mesh: at 20,470 vertices (the sphere at r 1, Γ 0.796, Υ 4, λ_min 15.13)
#: the products at steps 1e-6, 1e-5, 1e-4, 1e-3 differ from those at 3.2 times the step by 14.5,
#: 2.9, 0.29, 0.039 in the residual's M⁻¹ norm, and the eigensolver stalls at 1e-6 (60 iterations)
#: where it converges in 6 at steps 3e-5 to 3e-3.  A larger step crosses more kinks of the
#: piecewise-smooth energy (the mixed areas switch branch where a triangle is right-angled): before
#: the relaxer held the branches (StressSolver.held_branches), the 4,863-vertex platelet at r 10,
#: Γ 0.33 certified in 23 iterations at steps 1e-6 to 1e-4 (λ_min 29.4821), in 60 at 1e-3.
STRETCHING_STEP = 1e-4


def _fd_scale(v, edge, step=FD_STEP):
    vmax = float(np.max(np.abs(v)))
    return 0.0 if vmax == 0 else step * edge / vmax


class MidpointWarmStart:
    """Initial guesses of an iterative stress solver for central differences about one point.

    Taken when the solver's last call was at the midpoint ``u`` (its kept solution is then
    ``x(u)``): the ``+`` evaluation starts from ``x(u)`` (error ``O(s)``), the ``−`` one from
    ``2 x(u) − x(u + s v)`` (error ``O(s²)``, below the solver's tolerance), instead of each from
    the previous call's solution.  Only the solver's starting points change, so the results
    change within its tolerance while the ``−`` solves need fewer sweeps.

    Parameters
    ----------
    solver : relax.stress.StressSolver or None
        None (no stretching): both methods do nothing.
    """

    def __init__(self, solver):
        self.solver = solver
        self.mid = None if solver is None else solver.warm_start()

    def plus(self):
        if self.mid is not None:
            self.solver.set_warm_start(self.mid)

    def minus(self):
        if self.mid is None:
            return
        cur = self.solver.warm_start()
        if cur is None:
            return
        W, have_p = cur
        W0, have_p0 = self.mid
        cols = 4 if (have_p and have_p0) else 2
        W[:, :cols] = 2.0 * W0[:, :cols] - W[:, :cols]
        self.solver.set_warm_start((W, have_p))


def hessian_vector_fd(fun, u, v, edge, warm=None, g0=None):
    """``H v`` of ``fun(u) -> (f, g)`` by differences of the gradient.

    Parameters
    ----------
    fun : callable
        ``fun(u) -> (f, g)`` on flat arrays.
    u, v : (N,) float64
    edge : float
        Length scale of the variables (the mean edge length): the step is
        ``FD_STEP * edge`` for the largest component of ``v``.
    warm : MidpointWarmStart, optional
        Initial guesses of the objective's stress solver about ``u``.
    g0 : (N,) float64, optional
        The gradient at ``u``.  Given: forward differences ``(g(u + εv) − g0) / ε``, one
        evaluation (truncation O(ε) ≈ 1e-6 relative, what a Newton step or an eigenvalue to
        1e-4 needs); else central differences ``(g(u + εv) − g(u − εv)) / 2ε``, two.

    Returns
    -------
    (N,) float64
    """
    return gradient_difference(lambda x: fun(x)[1], u, v, edge, warm=warm, g0=g0)


def gradient_difference(grad, u, v, edge, warm=None, g0=None, step=FD_STEP):
    """The difference quotient of :func:`hessian_vector_fd` for ``grad(u) -> g`` (same arguments;
    ``step`` in place of :data:`FD_STEP`).

    One piece for both users: the whole objective's products (:func:`hessian_vector_fd`) and the
    stretching part of :class:`HessianOperator`.
    """
    s = _fd_scale(v, edge, step)
    if s == 0.0:
        return np.zeros_like(v)
    if warm is not None:
        warm.plus()
    gp = grad(u + s * v)
    if g0 is not None:
        return (gp - g0) / s
    if warm is not None:
        warm.minus()
    gm = grad(u - s * v)
    return (gp - gm) / (2.0 * s)


@njit(cache=True, nogil=True)
def _distance4_degree(indptr, indices):
    """Vertices within two steps of the 2-ring pattern ``(indptr, indices)`` (itself included), per vertex:
    the row counts of the pattern's square, without forming it."""
    n = len(indptr) - 1
    mark = -np.ones(n, np.int64)
    deg = np.zeros(n, np.int64)
    for i in range(n):
        d = 0
        for a in range(indptr[i], indptr[i + 1]):
            j = indices[a]
            for b in range(indptr[j], indptr[j + 1]):
                k = indices[b]
                if mark[k] != i:
                    mark[k] = i
                    d += 1
        deg[i] = d
    return deg


@njit(cache=True, nogil=True)
def _distance4_colour(indptr, indices, order):
    """Greedy colouring in ``order``: each vertex takes the smallest colour that no vertex within two steps
    of the 2-ring pattern ``(indptr, indices)`` has."""
    n = len(order)
    colour = -np.ones(n, np.int64)
    mark = -np.ones(n + 1, np.int64)
    for t in range(n):
        i = order[t]
        for a in range(indptr[i], indptr[i + 1]):
            j = indices[a]
            for b in range(indptr[j], indptr[j + 1]):
                c = colour[indices[b]]
                if c >= 0:
                    mark[c] = i
        c = 0
        while mark[c] == i:
            c += 1
        colour[i] = c
    return colour


@njit(cache=True, nogil=True)
def _star_colour(indptr, indices, order, max_colours):
    """Greedy star colouring of the graph ``(indptr, indices)`` (self loops ignored) in ``order``.

    A star colouring is a proper colouring in which every path on four vertices has at least three
    colours.  Each vertex ``v`` takes the smallest colour not forbidden by a path it would close with
    vertices coloured before it: the colour of every coloured neighbour ``w`` (proper); for a coloured
    neighbour ``x`` of ``w`` (``x`` ≠ ``v``), the colour of ``x`` when ``x`` has another neighbour of
    ``w``'s colour (the path ``v w x y`` would be two-coloured) or ``v`` has (``y v w x``).  Every path
    on four vertices is checked when its last vertex is coloured, so the result is a star colouring.
    ``count[v, c]``: coloured neighbours of ``v`` of colour ``c``.  Returns -1 colours if more than
    ``max_colours`` were needed.
    """
    n = len(order)
    colour = -np.ones(n, np.int64)
    count = np.zeros((n, max_colours), np.int16)
    mark = -np.ones(max_colours + 1, np.int64)
    for t in range(n):
        v = order[t]
        for a in range(indptr[v], indptr[v + 1]):
            w = indices[a]
            cw = colour[w]
            if w == v or cw < 0:
                continue
            mark[cw] = v
            both = count[v, cw] >= 2
            for b in range(indptr[w], indptr[w + 1]):
                x = indices[b]
                cx = colour[x]
                if x == v or x == w or cx < 0:
                    continue
                if both or count[x, cw] >= 2:
                    mark[cx] = v
        c = 0
        while mark[c] == v:
            c += 1
        if c >= max_colours:
            return -np.ones(n, np.int64)
        colour[v] = c
        for a in range(indptr[v], indptr[v + 1]):
            w = indices[a]
            if w != v:
                count[w, c] += 1
    return colour


def hessian_colouring(faces, n, kind="star"):
    """2-ring sparsity pattern of the local Hessian and a colouring of its columns.

    Parameters
    ----------
    faces : (m, 3) int64
    n : int
        Vertex count.
    kind : {"star", "distance4"}
        ``"star"`` (default): a star colouring of the pattern's graph (:func:`_star_colour`), 28-29
        colours against the 35-37 of ``"distance4"`` on these meshes; every entry of the symmetric Hessian is still read off
        one compressed column directly (:func:`recovery_index`).  ``"distance4"``: two vertices of
        one colour are more than four edges apart (no two share a row of the pattern).

    Returns
    -------
    pattern : (n, n) csr_matrix
        Nonzero where two vertices are at most two edges apart.
    colour : (n,) int64
        Greedy, the vertices with the most neighbours within four edges first (the square of the
        pattern is never formed: 0.27 s at 40,962 vertices).

    Its kernels and sparse products run outside the GIL: the relaxer computes it on a side thread
    while it relaxes (:class:`relax.optimize.relaxation.Relaxation`).
    """
    if kind not in ("star", "distance4"):
        raise ValueError(f"kind must be 'star' or 'distance4', got {kind!r}")
    f = np.asarray(faces, np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0], np.arange(n)])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2], np.arange(n)])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    A.data[:] = 1.0
    A2 = (A @ A).tocsr()
    A2.data[:] = 1.0
    A2.sort_indices()
    indptr, indices = A2.indptr.astype(np.int64), A2.indices.astype(np.int64)
    deg4 = _distance4_degree(indptr, indices)
    order = np.argsort(-deg4, kind="stable").astype(np.int64)
    if kind == "star":
        # never more colours than the distance-4 colouring could need (its bound: the largest 4-ring)
        colour = _star_colour(indptr, indices, order, int(deg4.max()) + 1)
        if colour[0] >= 0:
            return A2, colour
    return A2, _distance4_colour(indptr, indices, order)


def recovery_index(pattern, colour):
    """Where each entry of a symmetric matrix with ``pattern`` stands in its compressed columns.

    ``D[:, c] = H s_c`` with ``s_c`` the indicator of colour ``c``: ``D[i, c] = Σ H_ik`` over the
    ``k`` of colour ``c`` in row ``i``.  ``H_ij = D[i, colour[j]]`` when ``j`` is the only vertex of
    its colour in row ``i``, else ``D[j, colour[i]]`` (for a star colouring, ``i`` is then the only
    one of its colour in row ``j``; for a distance-4 colouring the first case always holds).

    Parameters
    ----------
    pattern : (n, n) csr_matrix, sorted indices
    colour : (n,) int64

    Returns
    -------
    rows, cols : (nnz,) int64
        The pattern's entries, row by row.
    src_row, src_col : (nnz,) int64
        ``H[rows, cols] = D[src_row, src_col]``.

    Raises
    ------
    ValueError
        If some entry can be read from neither column (not a star colouring of the pattern).
    """
    n = pattern.shape[0]
    nc = int(colour.max()) + 1
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(pattern.indptr))
    cols = pattern.indices.astype(np.int64)
    src_row, src_col, bad = _recovery_sources(pattern.indptr.astype(np.int64), cols, np.asarray(colour, np.int64), nc)
    if bad >= 0:
        raise ValueError(f"the colouring is not a star colouring of the pattern: entry ({rows[bad]}, {cols[bad]}) "
                         "shares both its compressed columns")
    return rows, cols, src_row, src_col


@njit(cache=True, nogil=True)
def _recovery_sources(indptr, indices, colour, nc):
    """:func:`recovery_index`'s sources ``(src_row, src_col, bad)``: ``count[i, c]`` is the number of
    vertices of colour ``c`` in row ``i``; entry ``(i, j)`` is read from row ``i`` when ``j`` is alone of its
    colour there, else from row ``j``; ``bad`` is the first entry alone in neither (-1: none)."""
    n = len(indptr) - 1
    count = np.zeros((n, nc), np.int32)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            count[i, colour[indices[k]]] += 1
    src_row = np.empty(len(indices), np.int64)
    src_col = np.empty(len(indices), np.int64)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if count[i, colour[j]] == 1:
                src_row[k] = i
                src_col[k] = colour[j]
            elif count[j, colour[i]] == 1:
                src_row[k] = j
                src_col[k] = colour[i]
            else:
                return src_row, src_col, k
    return src_row, src_col, -1


@njit(cache=True, nogil=True)
def _mirror_positions(indptr, indices):
    """Each entry's mirror in a symmetric CSR pattern with sorted rows: ``t[k]`` is the place of ``(j, i)``
    for the entry ``k = (i, j)``, or -1 everywhere when some mirror is missing (not symmetric).

    Rows are visited in increasing ``i``, so the entries ``(j, i)`` of a row ``j`` are met in its own
    (sorted) order: a cursor per row finds each in O(1), O(nnz) in all (a lexsort of the entries by
    column, then row, gives the same permutation in 5-10 × the time at 40,962 vertices).
    """
    n = len(indptr) - 1
    nxt = indptr[:-1].copy()
    t = np.empty(len(indices), np.int64)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            m = nxt[j]
            if m >= indptr[j + 1] or indices[m] != i:
                t[:] = -1
                return t
            t[k] = m
            nxt[j] = m + 1
    return t


def assembly_index(pattern, colour):
    """What an assembly on ``pattern`` and ``colour`` reads: ``(src, transpose)``, (nnz,) int64 each.

    ``src``: each entry's place in the compressed columns stored one colour per row, ``D`` (colours,
    n) in C order, i.e. ``src_col · n + src_row`` of :func:`recovery_index`; ``transpose``: the place of the
    entry ``(j, i)`` of each ``(i, j)`` in the pattern's CSR order (the pattern is symmetric, its rows
    sorted; :func:`_mirror_positions`).  It depends on the mesh only: the relaxer computes it with the
    colouring, once per mesh.
    """
    _, _, src_row, src_col = recovery_index(pattern, colour)
    transpose = _mirror_positions(pattern.indptr.astype(np.int64), pattern.indices.astype(np.int64))
    if len(transpose) and transpose[0] < 0:
        raise ValueError("the pattern is not symmetric")
    return src_col * pattern.shape[0] + src_row, transpose


def assemble_geometric_hessian(X, faces, normals, weights, pressure, pattern, colour, z_wall=None, edge=None,
                               scheme="forward", index=None):
    """Sparse Hessian of the local Lagrangian ``Σ w_k E_k − p V`` in normal displacements.

    Parameters
    ----------
    X : (n, 3) float64
        Positions where the Hessian is taken.
    faces : (m, 3) int64
    normals : (n, 3) float64
        Unit directions of the displacements.
    weights : (4,) float
        Weights of E_W, E_H (signed), E_C, E_G.
    pressure : float
        The volume multiplier p.
    pattern, colour : from :func:`hessian_colouring`
    z_wall : float, optional
        Fixed wall height for E_G (None: the highest vertex).
    edge : float, optional
        Length scale of the differences (default the mean edge length).
    scheme : {"forward", "central"}
        ``"forward"`` (default): ``(g(X + εn) − g(X)) / ε`` with ``ε = ASSEMBLY_STEP · edge``
        (≈ √machine-ε, the textbook optimum of a one-sided difference): one kernel call per
        colour plus one at X, entries within ~1e-7 of the central ones relative to the largest
        (measured on all three templates at 642 vertices).  That is relative to the largest
        eigenvalue, which grows like N²: the smallest eigenvalues lose digits with N (the sphere's
        l = 2 eigenvalue 10 % low at 655,362 vertices).  ``"central"``: ``FD_STEP`` both ways, two
        calls per colour, the smallest eigenvalues converge at h² (the certificate's choice,
        ``RelaxOptions.certify_central``).
    index : tuple, optional
        :func:`assembly_index` of ``pattern`` and ``colour``, if already computed.

    Returns
    -------
    H : (n, n) csr_matrix, symmetric
    calls : int
        Kernel calls used.
    """
    if scheme not in ("forward", "central"):
        raise ValueError(f"scheme must be 'forward' or 'central', got {scheme!r}")
    X = np.ascontiguousarray(X, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    n = len(X)
    if edge is None:
        edge = float(np.mean(np.linalg.norm(X[f[:, 0]] - X[f[:, 1]], axis=1)))
    central = scheme == "central"
    eps = (FD_STEP if central else ASSEMBLY_STEP) * edge
    nc = int(colour.max()) + 1
    D = np.empty((nc, n))                   # the compressed columns, one row per colour
    w = [float(x) for x in weights]
    N = np.ascontiguousarray(normals, dtype=np.float64)
    # the vertices of each colour, and the one position array they are moved in (and put back)
    by_colour = np.argsort(colour, kind="stable")
    starts = np.searchsorted(colour[by_colour], np.arange(nc + 1))
    P = X.copy()
    tmp = np.empty((n, 3))

    ws = FusedWorkspace(n, len(f))          # one set of buffers for the 1 + colours (x 2) calls

    def normal_force(P):
        _, g, gv = geometric_energies_and_gradients(P, f, *w, z_wall=z_wall, workspace=ws)
        np.multiply(pressure, gv, out=tmp)
        np.subtract(g, tmp, out=tmp)
        return np.einsum("ij,ij->i", tmp, N)

    l0 = None if central else normal_force(X)
    for c in range(nc):
        sel = by_colour[starts[c]:starts[c + 1]]
        dX = N[sel] * eps                   # the other vertices stay where they are
        P[sel] = X[sel] + dX
        lp = normal_force(P)
        if central:
            P[sel] = X[sel] - dX
            np.divide(lp - normal_force(P), 2.0 * eps, out=D[c])
        else:
            np.divide(lp - l0, eps, out=D[c])
        P[sel] = X[sel]
    src, transpose = assembly_index(pattern, colour) if index is None else index
    h = D.ravel()[src]
    # (H + Hᵀ) / 2 on the pattern itself (symmetric): the same sums, in CSR order
    data = 0.5 * (h + h[transpose])
    H = sp.csr_matrix((data, pattern.indices.copy(), pattern.indptr.copy()), shape=(n, n))
    return H, (2 * nc if central else nc + 1)


class HessianOperator:
    """``H v`` of the volume-constrained energy at one point, for blocks of vectors.

    ``H = H_local + w_S H_S``: the assembled sparse geometric Lagrangian
    Hessian, plus (with stretching) the stretching energy's Hessian applied
    matrix-free by (central or forward) differences of its analytic gradient along the
    normals.

    Parameters
    ----------
    H_local : (n, n) sparse
    stretching_gradient : callable or None
        ``u -> (n,)``: the weighted stretching gradient along the normals at
        displacement ``u`` from the point (None without stretching).
    edge : float
        Length scale of the central differences.
    warm : MidpointWarmStart, optional
        Initial guesses of the stress solver about the point.
    central : bool
        Central differences of the stretching gradient (two stress solves per product), at
        :data:`STRETCHING_STEP`; default forward differences from the gradient at the point (one
        solve per product, plus one for that gradient) at :data:`FD_STEP`, O(FD_STEP) ≈ 1e-6 relative.
    step : float, optional
        The difference step instead (same units).
    """

    def __init__(self, H_local, stretching_gradient=None, edge=1.0, warm=None, central=False, step=None):
        self.H = H_local.tocsr()
        self.grad_s = stretching_gradient
        self.edge = float(edge)
        self.warm = warm
        self.central = bool(central)
        self.step = float(step if step is not None else (STRETCHING_STEP if self.central else FD_STEP))
        self._g0 = None
        self.n_products = 0

    def __call__(self, V):
        V = np.asarray(V, dtype=np.float64)
        one = V.ndim == 1
        V2 = V[:, None] if one else V
        out = np.asarray(self.H @ V2)
        if self.grad_s is not None:
            zero = np.zeros(V2.shape[0])
            if not self.central and self._g0 is None:
                self._g0 = np.asarray(self.grad_s(zero), dtype=np.float64)
            for j in range(V2.shape[1]):
                out[:, j] += gradient_difference(self.grad_s, zero, V2[:, j], self.edge, warm=self.warm,
                                                 g0=None if self.central else self._g0, step=self.step)
        self.n_products += V2.shape[1]
        return out[:, 0] if one else out
