"""Certified minima: Hessian–vector products, the H² metric, the sphere's spectrum, saddles and escapes.

References: SPEC section 6 (the sphere's spectrum ``λ_l = (l−1)(l+2)[l(l+1) − 4r + Γr²]``, each
(2l+1)-fold, in the area metric), central differences of the analytic gradient, dense
eigendecompositions (an independent solver), and second-order mesh convergence (Richardson).
"""
import numpy as np
import pytest
import scipy.linalg as sla

from relax.energy.total import Parameters
from relax.mesh import geometry as geo
from relax.optimize import RelaxOptions, relax_droplet
from relax.optimize import minimize as mz
from relax.optimize.hessian import (FD_STEP, MidpointWarmStart, assemble_geometric_hessian, hessian_colouring,
                                   hessian_vector_fd)
from relax.optimize.metric import BendingMetric
from relax.optimize.objective import DropletObjective
from relax.optimize.stability import harmonic_degrees, lowest_eigenpairs
from shapes.templates import make_template

V0 = 4 * np.pi / 3


def sphere_lambda(l, r, gamma):
    return (l - 1) * (l + 2) * (l * (l + 1) - 4 * r + gamma * r * r)


def relaxed(name, n, params, **opts):
    t = make_template(name, n_vertices=n)
    stretch = params.upsilon > 0
    return relax_droplet(t.mesh.vertices, t.mesh.faces, t.defects if stretch else None,
                         t.defect_vertices if stretch else None, params, RelaxOptions(**opts))


def cluster_means(lam, degrees):
    """Mean eigenvalue and multiplicity of each harmonic degree among the computed eigenvalues."""
    out = {}
    for l in sorted(set(degrees)):
        sel = [x for x, d in zip(lam, degrees) if d == l]
        out[l] = (float(np.mean(sel)), len(sel))
    return out


# --------------------------------------------------------------------------- Hessian–vector products
def _objective(name, upsilon, pi, seed=3):
    t = make_template(name, n_vertices=642)
    rng = np.random.default_rng(seed)
    v = t.mesh.vertices + 0.002 * rng.standard_normal(t.mesh.vertices.shape)
    params = Parameters(r=2.0, gamma=1.2, upsilon=upsilon, pi=pi)
    obj = DropletObjective(v, t.mesh.faces, t.defects if upsilon else None, t.defect_vertices if upsilon else None,
                           params, V0, v[:, 2].max() + 0.05)
    edge = float(np.mean(np.linalg.norm(v[t.mesh.faces[:, 0]] - v[t.mesh.faces[:, 1]], axis=1)))
    return obj, edge, rng


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
@pytest.mark.parametrize("upsilon, pi", [(0.0, 0.0), (4.0, 0.0), (0.0, 0.5)], ids=["bending", "stretching", "wall"])
def test_hessian_vector_product_is_symmetric_and_matches_second_differences(name, upsilon, pi):
    obj, edge, rng = _objective(name, upsilon, pi)
    u = 0.001 * rng.standard_normal(len(obj.base))
    v, w = rng.standard_normal(len(u)), rng.standard_normal(len(u))
    Hv = hessian_vector_fd(obj, u, v, edge)
    Hw = hessian_vector_fd(obj, u, w, edge)
    assert abs(w @ Hv - v @ Hw) <= 1e-6 * max(abs(w @ Hv), abs(v @ Hw))
    # against the second difference of the energy itself along v (no gradient involved); the mixed
    # Voronoi areas switch formula when a triangle turns obtuse, so the energy is only piecewise smooth:
    # the difference must stay inside one piece (on the perturbed platelet a switch lies within 1e-4 edge)
    h = 1e-5 * edge / np.abs(v).max()
    d2 = (obj(u + h * v)[0] - 2 * obj(u)[0] + obj(u - h * v)[0]) / h**2
    assert abs(v @ Hv - d2) <= 1e-4 * abs(d2)


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
@pytest.mark.parametrize("upsilon, pi", [(0.0, 0.0), (4.0, 0.0), (0.0, 0.5)], ids=["bending", "stretching", "wall"])
def test_forward_hessian_vector_product_matches_central(name, upsilon, pi):
    """The relaxer's default products (one gradient evaluation from the known gradient) agree with
    the central ones to O(step) = 1e-6 relative (asserted 1e-5: the third derivative's scale) and are
    symmetric to the same order."""
    obj, edge, rng = _objective(name, upsilon, pi)
    u = 0.001 * rng.standard_normal(len(obj.base))
    v, w = rng.standard_normal(len(u)), rng.standard_normal(len(u))
    g0 = obj(u)[1]
    Hv, Hw = hessian_vector_fd(obj, u, v, edge, g0=g0), hessian_vector_fd(obj, u, w, edge, g0=g0)
    Hv_c = hessian_vector_fd(obj, u, v, edge)
    assert np.max(np.abs(Hv - Hv_c)) <= 1e-5 * np.max(np.abs(Hv_c))
    assert abs(w @ Hv - v @ Hw) <= 1e-5 * max(abs(w @ Hv), abs(v @ Hw))


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_central_stretching_products_converge_at_second_order(name):
    """The certificate's stretching products (central differences at STRETCHING_STEP, the mixed areas held
    on the point's branches): their error against a product at a tenth of the step falls as step²
    (fitted log-log slope 2 ± 0.15 over steps 3e-4 to 3e-3), and at the default step it is below 1e-6
    relative.  The perturbed platelet's rim has a triangle 0.001° from a right angle: without the held
    branches, the product at 3e-4 crosses it and is off by 0.12 of its largest entry (the jump of the
    gradient divided by the step), 0.04 at 1e-3, 0.013 at 3e-3."""
    import scipy.sparse as sp

    from relax.optimize.hessian import STRETCHING_STEP, HessianOperator

    obj, edge, rng = _objective(name, 4.0, 0.0)
    P = obj.physical(0.001 * rng.standard_normal(len(obj.base)))
    n = len(P)

    branch = geo._mixed_area_branches(P, obj.faces)

    def grad_s(v, held=True):
        if not held:
            return np.einsum("ij,ij->i", obj.stretching_gradient(P + v[:, None] * obj.normals), obj.normals)
        with obj.stress_solver.held_branches(branch):
            return grad_s(v, held=False)

    V = rng.standard_normal((n, 2))
    zero = sp.csr_matrix((n, n))

    def product(step, held=True):
        return HessianOperator(zero, lambda v: grad_s(v, held), edge=edge, central=True, step=step)(V)

    ref = product(STRETCHING_STEP / 10)
    scale = np.max(np.abs(ref))
    steps = np.array([3e-4, 1e-3, 3e-3])
    err = np.array([np.max(np.abs(product(h) - ref)) / scale for h in steps])
    slope = np.polyfit(np.log(steps), np.log(err), 1)[0]
    assert abs(slope - 2.0) <= 0.15
    assert np.max(np.abs(product(STRETCHING_STEP) - ref)) <= 1e-6 * scale
    if name == "platelet":
        assert np.max(np.abs(product(3e-4, held=False) - ref)) > 0.05 * scale


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_hessian_operator_stretching_forward_matches_central(name):
    """HessianOperator's stretching part: forward differences (one stress solve per product) against
    central ones (two), 1e-5 relative, on a block of three vectors."""
    import scipy.sparse as sp

    from relax.optimize.hessian import HessianOperator

    obj, edge, rng = _objective(name, 4.0, 0.0)
    P = obj.physical(0.001 * rng.standard_normal(len(obj.base)))
    n = len(P)

    def grad_s(v):
        return np.einsum("ij,ij->i", obj.stretching_gradient(P + v[:, None] * obj.normals), obj.normals)

    V = rng.standard_normal((n, 3))
    zero = sp.csr_matrix((n, n))
    fwd = HessianOperator(zero, grad_s, edge=edge)(V)
    # at the forward step: the certificate's larger one crosses the kink of a right-angled rim triangle
    # of this platelet (test_central_stretching_products_converge_at_second_order)
    cen = HessianOperator(zero, grad_s, edge=edge, central=True, step=FD_STEP)(V)
    assert np.max(np.abs(fwd - cen)) <= 1e-5 * np.max(np.abs(cen))
    # symmetry on the operator's scale (these random pairings nearly cancel: |v1 . H v0| << |v1| |H v0|)
    scale = np.linalg.norm(V[:, 1]) * np.linalg.norm(cen[:, 0])
    assert abs(V[:, 1] @ fwd[:, 0] - V[:, 0] @ fwd[:, 1]) <= 1e-6 * scale


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_midpoint_warm_start_changes_hessian_vector_products_within_the_stress_tolerance(name):
    """Warm starts about u (MidpointWarmStart) move H v by no more than the stress solver's tolerance
    allows (1e-13 on sigma, amplified by 1/step ~ 1e7) and never take more sweeps on the minus side
    (here 3 either way; on the relaxed 2,562-vertex sphere at the paper's point half the minus solves drop
    from 4 sweeps to 3)."""
    obj, edge, rng = _objective(name, 4.0, 0.0)
    u = 0.001 * rng.standard_normal(len(obj.base))
    vs = [rng.standard_normal(len(u)) for _ in range(3)]
    solver = obj.stress_solver
    obj(u)
    cold, cold_sweeps = [], []
    for v in vs:
        cold.append(hessian_vector_fd(obj, u, v, edge))
        cold_sweeps.append(max(solver.last["applications"], default=0))
    sweeps = []
    obj(u)
    warm = MidpointWarmStart(solver)
    hot = []
    for v in vs:
        hot.append(hessian_vector_fd(obj, u, v, edge, warm=warm))
        sweeps.append(max(solver.last["applications"], default=0))
    for a, b in zip(cold, hot):
        assert np.max(np.abs(a - b)) <= 1e-5 * np.max(np.abs(a))
    assert all(h <= c for h, c in zip(sweeps, cold_sweeps)), (sweeps, cold_sweeps)


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_assembled_local_hessian_matches_gradient_differences(name):
    """The coloured sparse assembly equals central differences of the local Lagrangian's gradient."""
    from relax.energy.fused import geometric_energies_and_gradients

    t = make_template(name, n_vertices=642)
    X, F = t.mesh.vertices, t.mesh.faces
    N = geo.vertex_normals(X, F)
    weights, p = (1.0, -2.0, 1.2 * 4.0, 0.0), 0.7
    pattern, colour = hessian_colouring(F, len(X))
    assert colour.max() + 1 < 60      # bounded by the 4-ring size, whatever the mesh size
    H, calls = assemble_geometric_hessian(X, F, N, weights, p, pattern, colour)
    assert calls == colour.max() + 2      # forward differences: one call per colour and one at X
    Hc, calls_c = assemble_geometric_hessian(X, F, N, weights, p, pattern, colour, scheme="central")
    assert calls_c == 2 * (colour.max() + 1)
    assert abs(H - Hc).max() <= 1e-6 * abs(Hc).max()
    rng = np.random.default_rng(1)

    def gl(u):
        _, g, gV = geometric_energies_and_gradients(X + u[:, None] * N, F, *weights)
        return np.einsum("ij,ij->i", g - p * gV, N)

    for _ in range(2):
        v = rng.standard_normal(len(X))
        e = 1e-6
        fd = (gl(e * v) - gl(-e * v)) / (2 * e)
        assert np.abs(H @ v - fd).max() <= 1e-6 * np.abs(fd).max()
    assert abs(H - H.T).max() == 0


def _distance4_colouring_reference(F, n):
    """The obvious colouring: the pattern's square formed by sparse products, greedy in the order of its
    row counts (the pre-kernel implementation)."""
    import scipy.sparse as sp

    rows = np.concatenate([F[:, 0], F[:, 1], F[:, 2], F[:, 1], F[:, 2], F[:, 0], np.arange(n)])
    cols = np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0], F[:, 1], F[:, 2], np.arange(n)])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    A.data[:] = 1.0
    A2 = (A @ A).tocsr()
    A2.data[:] = 1.0
    A4 = (A2 @ A2).tocsr()
    colour = -np.ones(n, np.int64)
    for i in np.argsort(-np.diff(A4.indptr), kind="stable"):
        used = set(colour[A4.indices[A4.indptr[i]:A4.indptr[i + 1]]].tolist())
        colour[i] = next(c for c in range(n) if c not in used)
    return A2, colour, A4


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_hessian_colouring_equals_the_sparse_product_reference(name):
    """The compiled distance-4 colouring is the reference's, colour for colour, and it is valid: no two
    vertices of one colour share a row of the 2-ring pattern."""
    t = make_template(name, n_vertices=2562)
    F = np.asarray(t.mesh.faces)
    n = len(t.mesh.vertices)
    pattern, colour = hessian_colouring(F, n, kind="distance4")
    A2, ref, A4 = _distance4_colouring_reference(F, n)
    assert (pattern != A2).nnz == 0
    np.testing.assert_array_equal(colour, ref)
    r, c = A4.nonzero()
    off = r != c
    assert not np.any(colour[r[off]] == colour[c[off]])
    assert 30 <= colour.max() + 1 < 60


def _two_coloured_paths(pattern, colour):
    """Paths a-b-c-d of the pattern's graph on two colours, by plain enumeration (the reference)."""
    nbrs = [set(pattern.indices[pattern.indptr[i]:pattern.indptr[i + 1]].tolist()) - {i}
            for i in range(pattern.shape[0])]
    bad = []
    for b in range(len(nbrs)):
        for c in nbrs[b]:
            for a in nbrs[b] - {c}:
                if colour[a] != colour[c]:
                    continue
                for d in nbrs[c] - {b, a}:
                    if colour[d] == colour[b]:
                        bad.append((a, b, c, d))
    return bad


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_star_colouring_is_a_star_colouring_and_recovers_every_entry(name):
    """The default colouring is proper with no two-coloured path on four vertices (plain enumeration), has
    fewer colours than the distance-4 one, and a random symmetric matrix with the pattern is recovered
    exactly from its compressed columns ``H S`` (S the colours' indicators)."""
    import scipy.sparse as sp
    from relax.optimize.hessian import recovery_index

    t = make_template(name, n_vertices=642)
    F = np.asarray(t.mesh.faces)
    n = len(t.mesh.vertices)
    pattern, colour = hessian_colouring(F, n)
    _, colour4 = hessian_colouring(F, n, kind="distance4")
    r, c = pattern.nonzero()
    assert not np.any(colour[r[r != c]] == colour[c[r != c]])
    assert _two_coloured_paths(pattern, colour) == []
    nc = colour.max() + 1
    assert nc <= 0.85 * (colour4.max() + 1)
    rng = np.random.default_rng(3)
    B = pattern.astype(np.float64)
    B.data = rng.standard_normal(B.nnz)
    H = (B + B.T).tocsr()
    S = sp.csr_matrix((np.ones(n), (np.arange(n), colour)), shape=(n, nc))
    D = (H @ S).toarray()
    rows, cols, src_row, src_col = recovery_index(pattern, colour)
    assert abs(sp.csr_matrix((D[src_row, src_col], (rows, cols)), shape=(n, n)) - H).max() == 0.0
    # the assembly's index: the same entries, flat, and each entry's transpose in the pattern's CSR order
    from relax.optimize.hessian import assembly_index

    src, transpose = assembly_index(pattern, colour)
    np.testing.assert_array_equal(D.T.ravel()[src], np.asarray(H[rows, cols]).ravel())   # one colour per row
    b = np.asarray(B[rows, cols]).ravel()             # not symmetric: its symmetric part, entry by entry
    np.testing.assert_array_equal(0.5 * (b + b[transpose]), np.asarray((0.5 * (B + B.T))[rows, cols]).ravel())
    # a distance-4 colouring reads every entry from its own row; a bad colouring is refused
    _, _, src_row4, _ = recovery_index(pattern, colour4)
    np.testing.assert_array_equal(src_row4, rows)
    with pytest.raises(ValueError, match="not a star colouring"):
        recovery_index(pattern, colour % 3)


def _recovery_reference(pattern, colour):
    """The recovery index the slow, obvious way: count the colours of each row, read an entry from its
    own row when its column is alone of its colour there, else from the mirror row."""
    n = pattern.shape[0]
    P = pattern.tocsr()
    rows, cols, src_row, src_col = [], [], [], []
    for i in range(n):
        ri = P.indices[P.indptr[i]:P.indptr[i + 1]]
        for j in ri:
            rj = P.indices[P.indptr[j]:P.indptr[j + 1]]
            rows.append(i)
            cols.append(j)
            if np.sum(colour[ri] == colour[j]) == 1:
                src_row.append(i)
                src_col.append(colour[j])
            else:
                assert np.sum(colour[rj] == colour[i]) == 1
                src_row.append(j)
                src_col.append(colour[i])
    return tuple(np.array(a, np.int64) for a in (rows, cols, src_row, src_col))


@pytest.mark.parametrize("name", ["sphere", "platelet"])
def test_recovery_and_transpose_index_match_slow_references(name):
    """The compiled recovery sources equal the row-by-row reference, the mirror positions equal a lexsort
    of the entries by (column, row), for the star and distance-4 colourings; an unsymmetric pattern is
    refused."""
    import scipy.sparse as sp
    from relax.optimize.hessian import assembly_index, recovery_index

    t = make_template(name, n_vertices=642)
    F = np.asarray(t.mesh.faces)
    n = len(t.mesh.vertices)
    for kind in ("star", "distance4"):
        pattern, colour = hessian_colouring(F, n, kind=kind)
        ref = _recovery_reference(pattern, colour)
        for a, b in zip(recovery_index(pattern, colour), ref):
            np.testing.assert_array_equal(a, b)
        src, transpose = assembly_index(pattern, colour)
        rows, cols = ref[0], ref[1]
        np.testing.assert_array_equal(transpose, np.lexsort((rows, cols)))
        np.testing.assert_array_equal(src, ref[3] * n + ref[2])
    lower = sp.tril(pattern, format="csr")
    lower.sort_indices()
    with pytest.raises(ValueError, match="not symmetric"):
        assembly_index(lower, colour)          # the distance-4 colouring: every entry read from its own row


# --------------------------------------------------------------------------- the metric
def test_metric_inverse_lives_in_the_constraint_space_and_is_symmetric():
    t = make_template("icosahedron", n_vertices=642)
    X, F = t.mesh.vertices, t.mesh.faces
    N = geo.vertex_normals(X, F)
    m = BendingMetric(X, F, N, Parameters(0.5, 3.0))
    rng = np.random.default_rng(0)
    g, h = rng.standard_normal(len(X)), rng.standard_normal(len(X))
    d = m.solve(g)
    assert np.abs(m.MY.T @ d).max() < 1e-12 * np.abs(d).max()            # in S
    assert abs(h @ m.solve(g) - g @ m.solve(h)) < 1e-10 * abs(h @ m.solve(g))
    assert g @ m.solve(g) > 0
    np.testing.assert_allclose(m.proj(m.proj(d)), m.proj(d), atol=1e-14)
    assert m.Y.shape[1] == 7    # volume + 3 translations + 3 rotations (a faceted shape keeps them)


def test_a_kept_factorisation_is_the_old_bases_preconditioner_on_the_new_bases_constraints():
    """``BendingMetric(reuse=old)``: ``solve`` applies the old base's ``P`` (so on the same base it is
    bit-identical to a fresh metric), projected P-orthogonally onto the new base's S; ``M`` and the
    constraints are the new base's; a metric of another free set is refused."""
    t = make_template("icosahedron", n_vertices=642)
    X, F = t.mesh.vertices, t.mesh.faces
    p = Parameters(0.5, 3.0, 0.0, 0.0)
    rng = np.random.default_rng(3)
    old = BendingMetric(X, F, geo.vertex_normals(X, F), p)
    same = BendingMetric(X, F, geo.vertex_normals(X, F), p, reuse=old)
    g = rng.standard_normal(len(X))
    assert np.array_equal(same.solve(g), old.solve(g))
    X2 = X + 0.02 * rng.standard_normal(X.shape)
    N2 = geo.vertex_normals(X2, F)
    kept, fresh = BendingMetric(X2, F, N2, p, reuse=old), BendingMetric(X2, F, N2, p)
    assert np.array_equal(kept.M, fresh.M) and np.array_equal(kept.Y, fresh.Y)
    d = kept.solve(g)
    assert np.abs(kept.MY.T @ d).max() < 1e-12 * np.abs(d).max()          # in the new base's S
    h = rng.standard_normal(len(X))
    assert abs(h @ kept.solve(g) - g @ kept.solve(h)) < 1e-10 * abs(h @ kept.solve(g))
    # the old P: its unconstrained inverse is the old metric's, not the fresh one's
    assert np.array_equal(kept.solve_unconstrained(g), old.solve_unconstrained(g))
    assert np.abs(fresh.solve_unconstrained(g) - old.solve_unconstrained(g)).max() > 1e-6
    free = np.ones(len(X), bool)
    free[:5] = False
    with pytest.raises(ValueError, match="free set"):
        BendingMetric(X2, F, N2, p, free=free, reuse=old)


@pytest.mark.parametrize("params", [Parameters(0.5, 3.0), Parameters(0.5, 30.0)])
def test_a_background_factorisation_gives_the_same_digits(params):
    """``BendingMetric(background=True)`` (one factor at r 0.5, Γ 3; two at Γ 30, where α₁ ≠ α₂):
    the constructor returns before the factors exist (the side threads make them) and the solves equal
    those of a metric factorised in place, bit for bit."""
    import numba

    t = make_template("icosahedron", n_vertices=2562)
    X, F = t.mesh.vertices, t.mesh.faces
    N = geo.vertex_normals(X, F)
    g = np.random.default_rng(4).standard_normal((len(X), 3))
    here = BendingMetric(X, F, N, params, stretching=params.upsilon > 0)
    bg = BendingMetric(X, F, N, params, stretching=params.upsilon > 0, background=True)
    assert (here._f1 is here._f2) == (params.gamma == 3.0)          # one factor, or two
    if numba.get_num_threads() >= 2:
        assert bg._pending is not None
    assert np.array_equal(bg.solve(g), here.solve(g)) and np.array_equal(bg.solve(g[:, 0]), here.solve(g[:, 0]))
    assert bg._pending is None


def test_metric_conditions_the_sphere_hessian_independently_of_resolution():
    """cond(P_S⁻¹ H) on S, dense, on relaxed geodesic spheres of 362 and 1,442 vertices at r 0.5, Γ 3.

    The metric's whole point: the condition number (about 2.3) does not grow when h halves,
    while that of the area metric (H against M) grows like h⁻⁴.
    """
    from relax.energy.total import normalise_to_unit_radius
    from shapes.polyhedra import geodesic_sphere

    p = Parameters(0.5, 3.0)
    conds, conds_M = [], []
    for freq in (6, 12):
        v, F = geodesic_sphere(freq)
        v, _ = normalise_to_unit_radius(v, F)
        res = relax_droplet(v, F, None, None, p, RelaxOptions(certify=False))
        P = res.x
        obj = DropletObjective(P, F, None, None, p, V0, None)
        m = BendingMetric(P, F, obj.normals, p)
        edge = float(np.mean(np.linalg.norm(P[F[:, 0]] - P[F[:, 1]], axis=1)))
        u0 = obj.initial_u()
        H = np.column_stack([hessian_vector_fd(obj, u0, e, edge) for e in np.eye(len(P))])
        H = 0.5 * (H + H.T)
        Z = sla.null_space(m.MY.T)
        Pinv = np.column_stack([m.solve(e) for e in np.eye(len(P))])
        Pz = sla.inv(Z.T @ Pinv @ Z)       # P restricted to S
        Hz = Z.T @ H @ Z
        w = sla.eigvalsh(Hz, 0.5 * (Pz + Pz.T))
        conds.append(w.max() / w.min())
        wm = sla.eigvalsh(Hz, Z.T @ (m.M[:, None] * Z))
        conds_M.append(wm.max() / wm.min())
    assert max(conds) < 3.0 and abs(conds[1] / conds[0] - 1) < 0.1, conds
    assert conds_M[1] / conds_M[0] > 8, conds_M      # without it: grows like h^-4 (x16 here)


# --------------------------------------------------------------------------- eigenpairs
def _dense_problem():
    """The relaxed 642-v sphere at r 0.5, Γ 3: its dense FD Hessian, metric and constrained spectrum."""
    res = relaxed("sphere", 642, Parameters(0.5, 3.0), certify=False)
    P, F = res.x, res.faces
    obj = DropletObjective(P, F, None, None, Parameters(0.5, 3.0), V0, None)
    m = BendingMetric(P, F, obj.normals, Parameters(0.5, 3.0))
    edge = float(np.mean(np.linalg.norm(P[F[:, 0]] - P[F[:, 1]], axis=1)))
    u0 = obj.initial_u()
    H = np.column_stack([hessian_vector_fd(obj, u0, e, edge) for e in np.eye(len(P))])
    H = 0.5 * (H + H.T)
    Z = sla.null_space(m.MY.T)
    w, C = sla.eigh(Z.T @ H @ Z, Z.T @ (m.M[:, None] * Z))
    return H, m, w, Z @ C


def test_lobpcg_matches_a_dense_generalized_eigendecomposition():
    H, m, dense, _ = _dense_problem()
    lam, vec, resid, _ = lowest_eigenpairs(lambda V: H @ V, m, 12, tol=1e-8, decide=None, maxiter=200)
    np.testing.assert_allclose(lam, dense[:12], rtol=1e-6)
    np.testing.assert_allclose(vec.T @ (m.M[:, None] * vec), np.eye(12), atol=1e-8)


def test_a_warm_start_from_nearby_modes_certifies_in_one_iteration():
    """From the modes of a perturbed Hessian (a continuation's previous step) the block is decided after
    one iteration, at a third of the cold products, with every eigenvalue within its residual bound."""
    H, m, dense, vecs = _dense_problem()
    rng = np.random.default_rng(7)
    E = rng.standard_normal(H.shape)
    d = np.sqrt(m.M)        # a perturbation of about 3 % of λ_1 in the area metric
    Hn = H + 0.02 * abs(dense[0]) * d[:, None] * (E + E.T) / (2.0 * np.sqrt(len(H))) * d[None, :]
    count = {"n": 0}

    def hv(V):
        count["n"] += V.shape[1]
        return Hn @ V

    Zn = sla.null_space(m.MY.T)
    exact = sla.eigvalsh(Zn.T @ Hn @ Zn, Zn.T @ (m.M[:, None] * Zn))[:8]
    lam_c, _, res_c, it_c = lowest_eigenpairs(hv, m, 8, tol=1e-4, decide=0.0)
    cold = count["n"]
    count["n"] = 0
    lam_w, _, res_w, it_w = lowest_eigenpairs(hv, m, 8, tol=1e-4, decide=0.0, start=vecs[:, :8])
    assert it_w == 1 and it_c >= 5
    assert count["n"] <= 0.4 * cold, (count["n"], cold)
    assert abs(lam_w[0] - exact[0]) <= res_w[0] and abs(lam_c[0] - exact[0]) <= res_c[0]
    assert res_w[0] < 0.05 * abs(exact[0])       # the sign decided with a wide margin


def test_a_mode_missing_from_the_start_block_is_still_found():
    """Started from the modes 2-9 (the lowest left out), the random columns and the iterations find the
    lowest eigenvalue: the warm start steers, it does not decide."""
    H, m, dense, vecs = _dense_problem()
    lam, _, _, _ = lowest_eigenpairs(lambda V: H @ V, m, 8, tol=1e-8, decide=None, maxiter=200,
                                     start=vecs[:, 1:9])
    np.testing.assert_allclose(lam, dense[:8], rtol=1e-6)


def test_harmonic_degrees_of_exact_harmonics():
    from scipy.special import sph_harm_y

    t = make_template("sphere", n_vertices=2562)
    X = t.mesh.vertices
    M = geo.mixed_voronoi_areas(X, t.mesh.faces)
    d = X / np.linalg.norm(X, axis=1)[:, None]
    th, ph = np.arccos(d[:, 2]), np.arctan2(d[:, 1], d[:, 0])
    V = np.stack([sph_harm_y(l, m, th, ph).real for l, m in ((2, 1), (3, 0), (5, 2))], axis=1)
    power = harmonic_degrees(X, V, M)
    assert list(np.argmax(power, axis=1)) == [2, 3, 5]
    assert power[[0, 1, 2], [2, 3, 5]].min() > 0.999


# --------------------------------------------------------------------------- the sphere's spectrum
def test_sphere_spectrum_converges_to_the_analytic_one():
    """r 0.5, Γ 3 (SPEC section 6): λ_2, λ_3, λ_4 = 19, 107.5, 337.5, multiplicities 5, 7, 9.

    The discrete eigenvalues converge at second order in h (at 642 and 2,562 vertices they are
    4.3 % and 1.1 % low for l = 2), so the test asserts the multiplicities at 2,562, a 2.5 %
    tolerance there, and the Richardson extrapolation (4 λ_2562 − λ_642) / 3 within 0.5 %.
    """
    p = Parameters(0.5, 3.0)
    means = {}
    for n in (642, 2562):
        res = relaxed("sphere", n, p, eigenvalues=21, eig_decide=False, eig_tol=1e-6)
        assert res.status == "minimum", res.message
        st = res.stability
        means[n] = cluster_means(st["eigenvalues"], st["mode"]["degrees"])
    assert {l: c for l, (_, c) in means[2562].items()} == {2: 5, 3: 7, 4: 9}
    for l in (2, 3, 4):
        exact = sphere_lambda(l, 0.5, 3.0)
        fine, coarse = means[2562][l][0], means[642][l][0]
        assert abs(fine / exact - 1) < 0.025, (l, fine, exact)
        assert abs((4 * fine - coarse) / 3 / exact - 1) < 0.005, (l, coarse, fine, exact)


def test_certificate_eigenvalue_keeps_second_order_at_large_n():
    """λ_2 = 19 (r 0.5, Γ 3) from the certificate at 10,242 and 40,962 vertices: error ratio 4 (order 2).

    The assembled Hessian's forward differences lose the smallest eigenvalues' digits as N grows
    (their rounding is relative to the largest eigenvalue, ~N²): forward, λ_2 reads 18.943 and
    18.958, an error ratio of 1.3; central (the certificate's default) 18.947 and 18.987, 4.0.
    """
    p, exact = Parameters(0.5, 3.0), sphere_lambda(2, 0.5, 3.0)
    err = {}
    for n in (10242, 40962):
        res = relaxed("sphere", n, p, eigenvalues=6)
        assert res.status == "minimum", res.message
        lam = [x for x, d in zip(res.stability["eigenvalues"], res.stability["mode"]["degrees"]) if d == 2]
        assert len(lam) == 5
        err[n] = exact - float(np.mean(lam))
    assert err[40962] > 0 and 3.2 < err[10242] / err[40962] < 5.0, err


def test_sphere_without_stretching_is_a_saddle_at_the_papers_point():
    """r 10, Γ 0.33, Υ 0: λ_2 = −4 (five-fold); the run ends `saddle` with escape off.

    λ_2 is a small difference of large terms (−4 = 24 − 160 + 132), so its discretisation error is
    large: measured +2.1 at 642 and −2.44 at 2,562 (and −3.61 at 10,242). At 2,562 it is negative and
    five-fold; the Richardson extrapolation from 642 and 2,562 is within 15 % of −4.
    """
    p = Parameters(10.0, 0.33)
    lam2 = {}
    for n in (642, 2562):
        res = relaxed("sphere", n, p, escape=False, eigenvalues=8)
        st = res.stability
        lam2[n] = cluster_means(st["eigenvalues"], st["mode"]["degrees"])[2]
        if n == 2562:
            assert res.status == "saddle", res.message
            assert res.saddles and res.saddles[0]["l"] == 2 and res.saddles[0]["lambda"] < 0
            assert lam2[n][1] == 5 and lam2[n][0] < -1.0
    ext = (4 * lam2[2562][0] - lam2[642][0]) / 3
    assert abs(ext / -4.0 - 1) < 0.15, (lam2, ext)


def test_icosahedron_without_stretching_escapes_the_spherical_saddle():
    """r 10, Γ 0.33, Υ 0 from the icosahedron at 2,562: never `minimum`; the sphere is recorded as a saddle."""
    res = relaxed("icosahedron", 2562, Parameters(10.0, 0.33))
    assert res.status != "minimum"
    assert res.saddles and res.saddles[0]["lambda"] < 0 and res.saddles[0]["l"] == 2 and res.saddles[0]["escaped"]
    assert res.status in ("unbounded", "under_resolved", "saddle", "mesh_failure", "marginal") and res.message
    assert res.fun < res.saddles[0]["energy"]


# --------------------------------------------------------------------------- the run
def test_energy_never_rises_inside_a_segment():
    """Within one mesh the energy only falls (up to the rounding of the energy sum, energy_noise)."""
    for name, params, stretch in (("icosahedron", Parameters(0.5, 3.0), False),
                                  ("sphere", Parameters(10.0, 0.33, 4.0), True)):
        res = relaxed(name, 642, params, certify=False)
        h = res.history
        assert len(h) > 5
        scale = abs(res.final["E_W"]) + params.r * abs(res.final["E_H"]) + params.gamma * params.r**2 * res.final["E_C"]
        for a, b in zip(h, h[1:]):
            if a["segment"] == b["segment"]:
                assert b["energy"] <= a["energy"] + mz.energy_noise(scale), (name, a, b)


def test_icosahedron_to_sphere_is_a_certified_minimum_in_few_iterations():
    res = relaxed("icosahedron", 2562, Parameters(0.5, 3.0))
    assert res.status == "minimum" and res.gnorm <= 1e-6, res.message
    assert res.nit <= 60
    assert res.work["newton_steps"] >= 1 and res.work["hessian_vector_products"]["newton"] > 0
    assert abs(res.stability["lambda_min"] / sphere_lambda(2, 0.5, 3.0) - 1) < 0.025
    assert res.upkeep["count"] == 0 and res.volume_error < 1e-12


@pytest.mark.slow
def test_iterations_do_not_grow_with_resolution():
    counts = {}
    for n in (2562, 10242, 40962):
        res = relaxed("icosahedron", n, Parameters(0.5, 3.0))
        assert res.status == "minimum" and res.gnorm <= 1e-6, (n, res.message)
        assert res.nit <= 60
        counts[n] = res.nit
    assert counts[40962] <= 1.5 * counts[2562], counts


@pytest.mark.slow
def test_sphere_spectrum_at_10242():
    res = relaxed("sphere", 10242, Parameters(0.5, 3.0), eigenvalues=21, eig_decide=False, eig_tol=1e-6)
    means = cluster_means(res.stability["eigenvalues"], res.stability["mode"]["degrees"])
    assert {l: c for l, (_, c) in means.items()} == {2: 5, 3: 7, 4: 9}
    for l in (2, 3, 4):
        assert abs(means[l][0] / sphere_lambda(l, 0.5, 3.0) - 1) < 0.02
    res = relaxed("sphere", 10242, Parameters(10.0, 0.33), escape=False, eigenvalues=8)
    lam = [x for x, d in zip(res.stability["eigenvalues"], res.stability["mode"]["degrees"]) if d == 2]
    assert len(lam) == 5 and all(abs(x / -4.0 - 1) < 0.15 for x in lam), lam


def test_real_harmonics_match_scipy_up_to_sign():
    """Our plain-numpy real harmonics against scipy.special.sph_harm_y, degree by degree to l = 8."""
    from scipy.special import sph_harm_y

    from relax.optimize.stability import real_harmonics

    rng = np.random.default_rng(11)
    d = rng.standard_normal((400, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    Y, deg = real_harmonics(d, 8)
    th, ph = np.arccos(d[:, 2]), np.arctan2(d[:, 1], d[:, 0])
    k = 0
    for l in range(9):
        for m in range(-l, l + 1):
            S = sph_harm_y(l, abs(m), th, ph)
            ref = S.real if m == 0 else np.sqrt(2.0) * (S.imag if m < 0 else S.real)
            assert deg[k] == l
            assert min(np.abs(Y[:, k] - ref).max(), np.abs(Y[:, k] + ref).max()) < 1e-12
            k += 1
    assert Y.shape == (400, 81)


def test_certificate_tilt_default_agrees_with_a_tight_rebase():
    """Certifying within certify_tilt (1e-3 rad) of the shape's normals gives the eigenvalues and the
    energy of a run that re-bases until the tilt is below 1e-6 rad, to 0.5 % and 1e-8 relative."""
    params = Parameters(r=3.16, gamma=0.05, upsilon=4.0)
    loose = relaxed("sphere", 642, params, eig_decide=False)
    tight = relaxed("sphere", 642, params, eig_decide=False, certify_tilt=1e-6)
    assert loose.status == tight.status == "minimum"
    assert loose.work["rebases"] <= tight.work["rebases"]
    assert abs(loose.fun - tight.fun) <= 1e-8 * abs(tight.fun)
    a, b = np.array(loose.stability["eigenvalues"]), np.array(tight.stability["eigenvalues"])
    assert np.max(np.abs(a - b) / np.abs(b)) < 5e-3


def test_harmonic_basis_ahead_gives_the_same_powers():
    """The fit's basis made apart (as the certificate makes it on a side thread) gives the powers of the
    one-call fit, digit for digit; a sphere's l = 2 harmonic has all its power in l = 2."""
    from relax.optimize.stability import harmonic_basis, real_harmonics

    t = make_template("sphere", n_vertices=2562)
    X, F = np.asarray(t.mesh.vertices), np.asarray(t.mesh.faces)
    M = geo.mixed_voronoi_areas(X, F)
    rng = np.random.default_rng(11)
    V = rng.standard_normal((len(X), 3))
    Y, deg = real_harmonics(X / np.linalg.norm(X, axis=1)[:, None], 8)
    V[:, 0] = Y[:, np.flatnonzero(deg == 2)[1]]
    p1 = harmonic_degrees(X, V, M)
    p2 = harmonic_degrees(X, V, M, basis=harmonic_basis(X, M, 8))
    assert np.array_equal(p1, p2)
    assert p1[0, 2] > 0.999 and p1.sum(axis=1).max() <= 1 + 1e-12    # white noise: most power above l = 8
