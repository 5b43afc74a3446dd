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

Charges (:mod:`relax.stress.charges`).  Defect ``a`` carries ``s_a(Phi) = (pi/3) q_a + q_off_a
Phi``, on its vertex (point charges) or spread over a Gaussian core of size ``core * R``.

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
:mod:`relax.energy.stretching`).  A fresh factorisation is the dominant cost of
an evaluation, so the solver keeps the factorisation
``L D L^T`` of the matrix at some earlier *anchor* positions and solves the
current (SPD) systems by conjugate gradients preconditioned with it, from the
previous call's solutions.  A gradient call solves sigma0, sigma1 and the
adjoint together, in one four-column iteration (:mod:`relax.stress.joint`): the
adjoint right-hand side ``A sigma`` (pinned rows, ``sigma`` zero-mean
shifted) is ``G x0 + Phi G x1`` with ``x_c`` the pinned solutions and
``G u = A (u - <u, 1>_A / sum A)``, so ``p = y0 + Phi y1`` with
``L y_c = G x_c``; the y right-hand sides follow the x iterates, and the
adjoint finishes one or two sweeps after sigma instead of a whole second
iteration.  Because the preconditioner
is a nearby exact factor, ``z = (L D L^T)^-1 r`` is the error itself up to a
relative ``e = |I - (L D L^T)^-1 M|`` (CG contracts ``|z|`` by ``~e / 2`` per
step), so the stopping test is on the error, not the residual, and ``z`` is
added to the returned solution.  The results agree with the direct solve to
the solver's tolerances (``tol`` for sigma and the energy, ``tol_adjoint`` for
the gradient); the refactorisation policy and the determinism rules are in
:class:`StressSolver`.  :func:`solve_stress` is one direct solve.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from ..linalg.factor import ldl_arrays, natural_superlu
from ..linalg.ordering import nested_dissection_order
from ..linalg.sparse import pcg
from ..mesh.geometry import _face_geometry_on
from ..mesh.topology import Topology
from .adjoint import _gaussian_adjoint, _geometry_adjoint
from .charges import GAUSS_CUTOFF, _charge_kernel, _check_defects, _checked_arrays, _radius, charge_density
from .joint import _pcg_joint
from .laplacian import PinnedLaplacian
from .result import StressError, StressResult

__all__ = ["StressResult", "StressSolver", "StressError", "charge_density", "solve_stress"]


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
      matrix has drifted from the anchor: it grows with the displacement since
      the anchor), or that needed more than ``refactor_apply``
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
        every call.
    tol : float
        Relative accuracy of sigma0, sigma1 on the reuse path (default 1e-13).
    tol_adjoint : float
        The same for the adjoint ``p = y0 + Phi y1`` (default 1e-12).  It does
        not touch the energy, which depends on ``tol`` only.
    refactor_contraction : float
        Mark the factor stale when the worst CG contraction of a call (of the
        sigma columns) exceeds this (default 0.03, the cheapest in total
        sweeps plus factorisations over a relaxation; docs/notes.md).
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
        self.N = n - 1
        self.laplacian = lap = PinnedLaplacian(f, edges, corner_edge, self.keep, n)
        self.indptr, self.indices, self.nnz = lap.indptr, lap.indices, lap.nnz
        self.stats = {"calls": 0, "factorizations": 0, "applications": 0, "fallbacks": 0}
        self.last = {}
        self._branch = np.empty(0, dtype=np.int64)   # the mixed areas' branches, when held (held_branches)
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
        (A ``warm`` of shape (n - 1, 3), the layout of states that hold a single
        adjoint guess, is accepted: its sigma guesses are kept, the adjoint
        guess is dropped.)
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

    @contextmanager
    def unchanged(self):
        """A block of calls after which the solver is as before it (kept factor, guesses, flags, ``last``):
        a measurement inside a run (e.g. the force floor) leaves the run's arithmetic as it was."""
        kept = (self._lu, self._ldl, self._anchor, None if self._warm is None else self._warm.copy(),
                self._have_p, self._stale, dict(self.last))
        try:
            yield self
        finally:
            self._lu, self._ldl, self._anchor, self._warm, self._have_p, self._stale, self.last = kept

    @contextmanager
    def held_branches(self, branch):
        """A block of calls in which every face's mixed areas keep a given branch.

        Meyer's mixed areas, and with them E_S and its gradient, are only piecewise smooth: they switch
        formula where a triangle turns right-angled.  A difference quotient of the gradient about a
        shape whose step crosses such a switch picks up the jump of the gradient divided by the step.
        Held on the shape's branches, the energy is smooth about it, and the quotient tends to the
        Hessian of the piece the shape is on.  Only the areas' formula changes (not the kept factor or
        the initial guesses); at the shape itself the results are the same.

        Parameters
        ----------
        branch : (m,) int64
            Each face's obtuse corner or -1, as :func:`relax.mesh.geometry._mixed_area_branches` of the
            shape (computed once by the caller for all the calls about it).
        """
        b = np.ascontiguousarray(branch, dtype=np.int64)
        if b.shape != (len(self.faces),) or b.min(initial=-1) < -1 or b.max(initial=-1) > 2:
            raise StressError(f"branch must be ({len(self.faces)},) of -1, 0, 1, 2, got shape {b.shape}")
        kept = self._branch
        self._branch = b
        try:
            yield self
        finally:
            self._branch = kept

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
        return _face_geometry_on(v, self.faces, self._branch)

    def _assemble(self, cot):
        return self.laplacian.fill(cot)

    def _set_factor(self, data, v):
        """Factorise the matrix ``data`` (at positions ``v``) and keep it."""
        lu = natural_superlu(self.laplacian.matrix(data))
        self.stats["factorizations"] += 1
        self._lu = lu
        self._anchor = v.copy()
        self._stale = False
        # the L D L^T arrays for the reuse path; None (SuperLU permuted, which an SPD matrix in
        # natural order without pivoting does not make it do) keeps every call direct
        self._ldl = ldl_arrays(lu) if self.reuse else None
        return lu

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
        iteration (:func:`relax.stress.joint._pcg_joint`); otherwise sigma0, sigma1 alone
        (:func:`relax.linalg.sparse.pcg`, or the kept factor on the direct path).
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
        _geometry_adjoint(v, f, sigma, p, wA, cvol, g, self._branch)
        return res.energy, g, res


def solve_stress(vertices, faces, defects, defect_vertices, phi=None, perm=None):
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
    perm : (n,) int64, optional
        An elimination order of this mesh to use (e.g. a solver's ``perm`` on the same faces)
        instead of computing one by nested dissection; the solution changes only by rounding.

    Returns
    -------
    StressResult

    Examples
    --------
    The unit sphere's 12 icosahedral disclinations with the authors' Gaussian cores
    (r0 = 0.04 R), unscreened (Φ = 0): SPEC section 2 gives ∫σ² dA = 0.045912, so
    E_S = 0.022956, which the 10,242-vertex sphere reproduces to about 1 %:

    >>> import numpy as np
    >>> from shapes.templates import make_template
    >>> v, f, defects, dv = make_template("sphere", n_vertices=10242, core=0.04).arrays()
    >>> res = solve_stress(v, f, defects, dv, phi=0.0)
    >>> round(res.energy, 3)
    0.023

    The charge sums to 4π (Gauss–Bonnet) and σ has zero mean.  At the optimal flux the 20 sinks
    screen the disclinations and E_S drops about sevenfold (point charges on the continuum sphere:
    Φ* = 0.6632); ``energy_at`` gives E_S at any other flux from the quadratic ``coeffs``:

    >>> float(round(res.eta.sum() / np.pi, 9)), bool(abs(res.areas @ res.sigma) < 1e-12)
    (4.0, True)
    >>> opt = solve_stress(v, f, defects, dv)
    >>> round(opt.phi, 2), round(opt.energy, 4), round(opt.energy_at(0.0), 3)
    (0.65, 0.0031, 0.023)
    """
    # one solve: the direct path only (no L D L^T arrays for later reuse, 0.4 s at 163,842 vertices)
    return StressSolver(vertices, faces, defects, defect_vertices, perm=perm, reuse=False).solve(vertices, phi)
