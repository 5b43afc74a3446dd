"""The H² metric of normal displacements: preconditioner, constraints, projections.

The relaxer's variables are normal displacements ``u`` (one per vertex) of a
base mesh.  Bending dominates the stiffness at short wavelengths and grows
like h⁻⁴; its natural metric is the bi-Laplacian (H²).  With ``L`` the
cotangent stiffness matrix, ``M`` the mixed Voronoi vertex areas and ``τ₊``
the positive part of the effective tension ``Γ r² − 4 r`` (the sphere's
spectrum, SPEC section 6, is ``(l−1)(l+2)[l(l+1) − 4r + Γr²]``), the metric is

    P = (L + α₁ M) M⁻¹ (L + α₂ M) = L M⁻¹ L + (α₁ + α₂) L + α₁ α₂ M,

with ``α₁ + α₂ = max(τ₊, 2√c)`` and ``α₁ α₂ = c``: two sparse
SPD factorisations, each of a screened Laplacian.  ``P⁻¹ = (L + α₂M)⁻¹ M (L +
α₁M)⁻¹`` (the two factors commute).  ``c = 1/R²``, plus ``Υ r²`` with stretching: on
the sphere the stretching Hessian is nearly ``Υ r² M`` at every degree (at r 10, Γ 0.33, Υ 4
it lifts λ_2 from −4 to +378 and λ_3 from 50 to 446), a zeroth-order term.  On the relaxed sphere at r 0.5, Γ 3 the
condition number of ``P⁻¹ H`` is about 2.3 at every resolution, which is what
makes the iteration counts independent of the mesh.

Constraints.  Steps, Newton solves and the stability eigenproblem live in

    S = { v : Yᵀ M v = 0 },

the M-orthogonal complement of the volume change (``a / M`` with ``a = ∂V/∂u``:
the linearised volume constraint) and of the rigid motions' normal parts
(translations ``n · e``; rotations ``n · (e × (x − c))`` where they are not
negligible — on a near-sphere they are, and are dropped).  With a wall, the
vertices held on it are excluded (``free``) and only x, y translations and the
rotation about z remain.

- :meth:`BendingMetric.proj` — M-orthogonal projection of a displacement on S;
- :meth:`BendingMetric.projT` — its transpose, for forces (removes the
  pressure and the net force and torque from a gradient);
- :meth:`BendingMetric.solve` — ``P_S⁻¹ g``: the inverse of ``P`` restricted to
  S (the P-orthogonal projection, not the M-orthogonal one: only this keeps
  ``gᵀ P_S⁻¹ g = dᵀ P d`` and so the preconditioned step's scale right).
"""
from __future__ import annotations

import threading
from concurrent.futures import Future

import numpy as np
import scipy.sparse as sp

from ..energy.volume import volume_and_gradient
from ..mesh import geometry as geo
from ..mesh.base import unique_edges
from ..linalg.factor import SPDFactor, side_executor, side_threads_here, spd_factor_pair
from ..linalg.ordering import nested_dissection_order

__all__ = ["BendingMetric", "constraint_basis"]

#: a rotation whose normal part has less than this fraction of the rigid rotation's M-norm is dropped
ROTATION_CUTOFF = 0.1
#: nested-dissection leaf size of the metric's elimination order
LEAF = 64


def _graph_order(vertices, faces, keep=None):
    """Nested-dissection order of the vertex graph of ``faces`` (of the ``keep`` vertices only, if given)."""
    edges = unique_edges(faces)[0]
    if keep is None:
        return nested_dissection_order(vertices, edges, leaf=LEAF)
    idx = -np.ones(len(vertices), np.int64)
    idx[keep] = np.arange(int(keep.sum()))
    e = idx[edges]
    e = e[(e[:, 0] >= 0) & (e[:, 1] >= 0)]
    return nested_dissection_order(vertices[keep], e, leaf=LEAF)


def constraint_basis(vertices, faces, normals, areas, free, wall, volume=True):
    """M-orthonormal columns spanning the constrained directions of normal displacements.

    Parameters
    ----------
    vertices, normals : (n, 3) float64
        Positions and the unit normals the displacements are measured along.
    faces : (m, 3) int64
    areas : (n,) float64
        Vertex areas M.
    free : (n,) bool
        Vertices that may move (False: held on the wall).
    wall : bool
        With a wall only x, y translations and the rotation about z are rigid motions.
    volume : bool
        Include the linearised volume change.

    Returns
    -------
    Y : (n, k) float64
        ``Yᵀ M Y = I``; zero on held vertices.
    dropped : int
        Rotations dropped because their normal part is negligible (near-spheres).
    """
    M = areas
    X = vertices
    c = X[free].mean(axis=0) if free.any() else X.mean(axis=0)
    cols, refs = [], []
    if volume:
        _, gV = volume_and_gradient(X, faces)
        a = np.einsum("ij,ij->i", gV, normals)
        cols.append(a / M)
        refs.append(None)
    trans = (0, 1) if wall else (0, 1, 2)
    rots = (2,) if wall else (0, 1, 2)
    eye = np.eye(3)
    for k in trans:
        cols.append(normals @ eye[k])
        refs.append(None)
    for k in rots:
        rv = np.cross(eye[k], X - c)
        cols.append(np.einsum("ij,ij->i", normals, rv))
        refs.append(np.sqrt(np.sum(M[free] * np.einsum("ij,ij->i", rv[free], rv[free]))))
    Y = np.stack(cols, axis=1)
    Y[~free] = 0.0
    nrm = np.sqrt(np.einsum("ij,ij->j", Y, M[:, None] * Y))
    keep = np.array([nrm[j] > 0 if refs[j] is None else nrm[j] > ROTATION_CUTOFF * refs[j]
                     for j in range(len(cols))])
    Y = Y[:, keep]
    for _ in range(2):   # two Cholesky passes: orthonormal to rounding
        G = Y.T @ (M[:, None] * Y)
        Lc = np.linalg.cholesky(0.5 * (G + G.T))
        Y = np.linalg.solve(Lc, Y.T).T
    return Y, int((~keep).sum())


class BendingMetric:
    """``P = (L + α₁M) M⁻¹ (L + α₂M)`` on the free vertices, with the constraint projections.

    Parameters
    ----------
    vertices : (n, 3) float64
        The base positions (the metric is built there).
    faces : (m, 3) int64
    normals : (n, 3) float64
        Unit normals of the displacements.
    params : relax.energy.total.Parameters
    free : (n,) bool, optional
        Vertices that may move (default all).
    wall : bool
    volume : bool
        Constrain the linearised volume (default True).
    order : (n_free,) int64, optional
        Elimination order to reuse (else nested dissection of the free graph).
    stretching : bool
        The energy has a stretching term (adds ``Υ r²`` to ``c``).
    reuse : BendingMetric, optional
        A metric of the same mesh, free set and ``α`` whose factorisation is kept: ``P`` is then the
        one of ``reuse``'s base (a preconditioner a re-base within the quadratic basin does not need
        to refactorise), while ``M``, the constraints and the projections are this base's.
    background : bool
        Order and factorise on the side threads (:func:`relax.linalg.factor.side_executor`; only from
        the main thread of a process allowed two): the constructor returns once the matrices are
        assembled, :attr:`order` waits for the order and the first solve for the factors, so the
        caller's next work (a relaxation's first evaluation and start record) runs beside nested
        dissection and SuperLU.  The same order and factors, the same digits.
    """

    def __init__(self, vertices, faces, normals, params, free=None, wall=False, volume=True, order=None,
                 stretching=False, reuse=None, background=False):
        X = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        n = len(X)
        self.n = n
        # what it was made of, for fits(): own copies of the arrays (the caller may change its own)
        self._made_of = (np.array(X), np.array(f), np.array(normals, dtype=np.float64), params, bool(wall),
                         bool(volume), bool(stretching), None if order is None else np.array(order), reuse is None)
        self.free = np.ones(n, bool) if free is None else np.asarray(free, bool).copy()
        self.M = geo.mixed_voronoi_areas(X, f)
        r, gamma = params.r, params.gamma
        c = 1.0 + (params.upsilon * r * r if stretching else 0.0)
        tau = max(gamma * r * r - 4.0 * r, 2.0 * np.sqrt(c))
        disc = max(tau * tau - 4.0 * c, 0.0)
        self.alphas = (0.5 * (tau + np.sqrt(disc)), 0.5 * (tau - np.sqrt(disc)))
        fr = self.free
        if reuse is not None:
            if reuse.n != n or not np.array_equal(reuse.free, fr) or reuse.alphas != self.alphas:
                raise ValueError("reuse: the metric to keep the factorisation of has another mesh size, free set or "
                                 f"alphas ({reuse.n} vertices, alphas {reuse.alphas}; here {n}, {self.alphas})")
            reuse._factors_ready()
            self._order, self._f1, self._f2 = reuse.order, reuse._f1, reuse._f2
            self._free_order, self._M_order = reuse._free_order, reuse._M_order
        else:
            L = geo.cotan_laplacian(X, f)
            Lf = L[fr][:, fr]
            Mf = sp.diags(self.M[fr])
            same = abs(self.alphas[0] - self.alphas[1]) <= 1e-12 * self.alphas[0]
            A1 = (Lf + self.alphas[0] * Mf).tocsc()
            A2 = None if same else (Lf + self.alphas[1] * Mf).tocsc()
            keep = fr if not fr.all() else None
            if background and side_threads_here():
                # the elimination order too, then the factors (the second one beside the first)
                self._order_made = threading.Event()
                self._pending = side_executor().submit(self._order_and_factors, X, f, keep, order, A1, A2)
                self.factorised = Future()
                self._pending.add_done_callback(self._relay_factorised)
            else:
                self._order = _graph_order(X, f, keep) if order is None else order
                if same:
                    self._set_factors(SPDFactor(A1, self._order), None)
                else:      # the two factors side by side on two threads (same digits)
                    self._set_factors(*spd_factor_pair(A1, A2, self._order))
        self.Y, self.dropped = constraint_basis(X, f, normals, self.M, fr, wall, volume=volume)
        self.MY = self.M[:, None] * self.Y
        self._PC = self._CPC = None         # P⁻¹ M Y and Yᵀ M P⁻¹ M Y, on the first constrained solve

    def fits(self, vertices, faces, normals, params, free=None, wall=False, volume=True, order=None, stretching=False):
        """Whether this metric is the one ``BendingMetric(vertices, faces, normals, params, free, wall, volume,
        order, stretching)`` would make (equal arrays and parameters, its own factorisation): a metric made
        ahead (a coarse-to-fine run's fine start, factorised while the caller writes its outputs) stands for it,
        digit for digit."""
        X, f, N, p, w, vol, st, o, own = self._made_of
        fr = np.ones(self.n, bool) if free is None else np.asarray(free, bool)
        return (own and p == params and w == bool(wall) and vol == bool(volume) and st == bool(stretching)
                and np.array_equal(self.free, fr) and np.array_equal(X, vertices) and np.array_equal(f, faces)
                and np.array_equal(N, normals)
                and ((order is None and o is None)      # a given order: the one it was made with or made
                     or (order is not None and np.array_equal(self.order if o is None else o, order))))

    _pending = None     # the future of the order and factors being made on the side threads (``background``)
    #: a background factorisation's side work as one future: done once the order and both factors are made
    #: (or failed: their error is raised by the first solve); None when factorised in place
    factorised = None

    def _relay_factorised(self, pending):
        try:
            f2 = pending.result()[1]
        except BaseException:
            f2 = None
        if f2 is None:
            self.factorised.set_result(None)
        else:
            f2.add_done_callback(lambda _: self.factorised.set_result(None))

    @property
    def order(self):
        """(n_free,) int64: the elimination order (of a background factorisation: once it is made; the
        factors may still be under way)."""
        if self._pending is not None:
            self._order_made.wait()
            if self._order is None:           # the order's step failed: its error
                self._factors_ready()
        return self._order

    _order = None

    def _order_and_factors(self, X, faces, keep, order, A1, A2):
        """A side thread's share of a background factorisation: ``(factor 1, factor 2's future or None)``,
        the order made first when none is given (and published at once); the second factor runs on the
        other side thread."""
        try:
            self._order = _graph_order(X, faces, keep) if order is None else order
        finally:
            self._order_made.set()
        f2 = None if A2 is None else side_executor().submit(SPDFactor, A2, self._order)
        return SPDFactor(A1, self._order), f2

    def _set_factors(self, f1, f2):
        self._f1 = f1
        self._f2 = f1 if f2 is None else f2
        self._free_order = np.flatnonzero(self.free)[f1.order]
        self._M_order = np.ascontiguousarray(self.M[self._free_order])

    def _factors_ready(self):
        """Wait for a background factorisation (its error, if any, is raised here)."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            f1, f2 = pending.result()
            self._set_factors(f1, None if f2 is None else f2.result())

    # -- P^-1 ------------------------------------------------------------------
    def solve_unconstrained(self, g):
        """``P⁻¹ g`` on the free vertices (zero on held ones), (n,) or (n, r)."""
        self._factors_ready()
        g = np.asarray(g, dtype=np.float64)
        idx = self._free_order          # free vertices in elimination order
        B = np.ascontiguousarray(g[idx].reshape(len(idx), -1))
        self._f1.solve_ordered(B)
        B *= self._M_order[:, None]
        self._f2.solve_ordered(B)
        out = np.zeros((self.n, B.shape[1]))
        out[idx] = B
        return out.reshape(g.shape)

    def solve(self, g):
        """``P_S⁻¹ g``: the inverse of P restricted to S (the output is in S)."""
        w = self.solve_unconstrained(g)
        if self.Y.shape[1] == 0:
            return w
        if self._PC is None:
            self._PC = self.solve_unconstrained(self.MY)
            self._CPC = self.MY.T @ self._PC
        mu = np.linalg.solve(self._CPC, self.MY.T @ w)
        return w - self._PC @ mu

    # -- projections -----------------------------------------------------------
    def _mask(self, x):
        fr = self.free if x.ndim == 1 else self.free[:, None]
        return np.where(fr, x, 0.0)

    def proj(self, x):
        """M-orthogonal projection of displacements onto S."""
        x = self._mask(x)
        return x - self.Y @ (self.MY.T @ x)

    def projT(self, g):
        """Transpose of :meth:`proj`, for forces: removes pressure, net force and torque."""
        g = self._mask(g)
        return g - self.MY @ (self.Y.T @ g)

    def norm(self, x):
        """M-norm ``sqrt(xᵀ M x)``."""
        return float(np.sqrt(np.dot(x, self.M * x)))
