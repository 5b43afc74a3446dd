"""Stress solver and stretching energy E_S (issue 2).

References: the Bowick–Nelson–Travesset spherical-harmonic values for a unit
sphere with 12 icosahedral disclinations (SPEC.md section 2), and the values
the authors' own meshes give (shared/reference/README.md).
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from relax.mesh.defects import Defects, snap_to_vertices
from relax.energy.stretching import stretching_energy, stretching_energy_and_gradient
from relax.mesh.geometry import angle_deficit, cotan_laplacian, mixed_voronoi_areas
from relax.mesh import orient_outward, signed_volume
from relax.stress import StressError, StressSolver, charge_density, solve_stress
from shapes.polyhedra import icosahedron

REF = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "reference")
if not os.path.isdir(REF):
    REF = "/work/shared/reference"

# Bowick–Nelson–Travesset, unit sphere, 12 icosahedral point disclinations
BNT_C = 0.052733          # int sigma^2 dA, unscreened
BNT_A = 0.10319           # coefficient of Phi^2
BNT_B = -0.13687          # coefficient of Phi
BNT_MIN = 0.007347        # minimum over Phi
BNT_PHI = 0.6632          # optimal Phi
BNT_GAUSS_C = 0.045912    # Gaussian cores r0 = 0.04, unscreened


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------
def ico_defects(core=0.0):
    """12 disclinations at the sharp icosahedron's vertices, 20 sinks at its face centroids."""
    v, _, cen = icosahedron()
    pos = np.vstack([v, cen])
    q = np.r_[np.ones(12), np.zeros(20)]
    q_off = np.r_[-np.ones(12), np.full(20, 12.0 / 20.0)]
    return Defects(pos, q, q_off, core)


def _rotation_onto_icosahedron():
    """Proper rotation taking trimesh's icosahedron onto shapes.polyhedra.icosahedron()."""
    src = np.asarray(trimesh.creation.icosphere(0).vertices)
    tgt, tf, _ = icosahedron()
    tgt = tgt / np.linalg.norm(tgt, axis=1)[:, None]

    def frame(p, q):
        e1 = p / np.linalg.norm(p)
        e2 = q - e1 * (e1 @ q)
        e2 /= np.linalg.norm(e2)
        return np.column_stack([e1, e2, np.cross(e1, e2)])

    d = src @ src[0]
    j = int(np.argsort(-d)[1])             # a neighbour of vertex 0
    Rm = frame(tgt[tf[0, 0]], tgt[tf[0, 1]]) @ frame(src[0], src[j]).T
    return Rm


def unit_sphere(k):
    """Icosphere of subdivision k, rotated so its 12 fivefold vertices sit on the defects."""
    m = trimesh.creation.icosphere(k)
    v = np.asarray(m.vertices) @ _rotation_onto_icosahedron().T
    return np.ascontiguousarray(v), np.asarray(m.faces, dtype=np.int64)


_SPHERES = {}


def sphere_result(k, core, phi=None):
    key = (k, core, phi)
    if key not in _SPHERES:
        v, f = unit_sphere(k)
        d = ico_defects(core)
        _SPHERES[key] = solve_stress(v, f, d, snap_to_vertices(d.positions, v), phi=phi)
    return _SPHERES[key]


def read_reference(name):
    path = os.path.join(REF, name)
    if not os.path.isfile(path):
        pytest.skip(f"reference file {name} not available")
    meshio = pytest.importorskip("meshio")
    m = meshio.read(path)
    v = np.ascontiguousarray(m.points[:, :3], dtype=np.float64)
    f = np.ascontiguousarray(m.cells_dict["triangle"], dtype=np.int64)
    f, _ = orient_outward(v, f)
    return v, f


def reference_defects():
    path = os.path.join(REF, "def_faces.tmp")
    if not os.path.isfile(path):
        pytest.skip("reference defect file not available")
    from relax.mesh.defects import read_defects
    return read_defects(path)


# ----------------------------------------------------------------------------
# set-up sanity
# ----------------------------------------------------------------------------
def test_icosphere_fivefold_vertices_sit_on_defects():
    v, f = unit_sphere(3)
    d = ico_defects()
    dv = snap_to_vertices(d.positions, v)
    val = np.bincount(f.ravel(), minlength=len(v))
    assert np.all(val[dv[:12]] == 5)
    pos = d.positions[:12] / np.linalg.norm(d.positions[:12], axis=1)[:, None]
    assert np.allclose(v[dv[:12]], pos, atol=1e-12)


# ----------------------------------------------------------------------------
# charge density
# ----------------------------------------------------------------------------
def test_point_charges_sit_on_their_vertices():
    v, f = unit_sphere(3)
    d = ico_defects(0.0)
    dv = snap_to_vertices(d.positions, v)
    e0, e1 = charge_density(v, f, d, dv)
    ref0 = np.zeros(len(v))
    ref1 = np.zeros(len(v))
    np.add.at(ref0, dv, np.pi / 3 * d.q)
    np.add.at(ref1, dv, d.q_off)
    assert np.array_equal(e0, ref0) and np.array_equal(e1, ref1)


def test_gaussian_charge_matches_numpy_reference():
    v, f = unit_sphere(4)
    v = 1.7 * v + np.array([0.3, -0.2, 0.5])       # R = 1.7: cores scale with R
    d = ico_defects(0.04)
    dv = snap_to_vertices(d.positions, v)
    e0, e1 = charge_density(v, f, d, dv)
    A = mixed_voronoi_areas(v, f)
    R = np.cbrt(3 * signed_volume(v, f) / (4 * np.pi))
    r0, r1 = np.zeros(len(v)), np.zeros(len(v))
    for a in range(len(d)):
        w = np.exp(-((v - v[dv[a]]) ** 2).sum(1) / (2 * (0.04 * R) ** 2)) * A
        w /= w.sum()
        r0 += np.pi / 3 * d.q[a] * w
        r1 += d.q_off[a] * w
    assert np.allclose(e0, r0, rtol=0, atol=1e-13)
    assert np.allclose(e1, r1, rtol=0, atol=1e-13)
    assert e0.sum() == pytest.approx(4 * np.pi, rel=1e-13)
    assert abs(e1.sum()) < 1e-12
    # the charge really is spread: the carrying vertex holds well under the full charge
    assert 0 < e0[dv[0]] < 0.75 * np.pi / 3


# ----------------------------------------------------------------------------
# solver against a dense reference
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("core", [0.0, 0.3])
def test_sparse_solver_matches_dense_bordered_solve(core):
    rng = np.random.default_rng(1)
    v, f = unit_sphere(2)
    v = v * (1 + 0.05 * rng.standard_normal((len(v), 1)))
    d = ico_defects(core)
    dv = snap_to_vertices(d.positions, v)
    phi = 0.4
    res = solve_stress(v, f, d, dv, phi=phi)
    # independent dense path
    L = cotan_laplacian(v, f).toarray()
    A = mixed_voronoi_areas(v, f)
    K = angle_deficit(v, f)
    R = np.cbrt(3 * signed_volume(v, f) / (4 * np.pi))
    eta = np.zeros(len(v))
    for a in range(len(d)):
        s = np.pi / 3 * d.q[a] + d.q_off[a] * phi
        if core == 0:
            eta[dv[a]] += s
        else:
            w = np.exp(-((v - v[dv[a]]) ** 2).sum(1) / (2 * (core * R) ** 2)) * A
            eta += s * w / w.sum()
    n = len(v)
    B = np.zeros((n + 1, n + 1))
    B[:n, :n] = L
    B[:n, n] = A
    B[n, :n] = A
    x = np.linalg.solve(B, np.r_[K - eta, 0.0])
    sig = x[:n]
    assert abs(x[n]) < 1e-12                      # multiplier vanishes: sum(K - eta) = 0
    assert np.allclose(res.sigma, sig, rtol=0, atol=1e-10 * np.abs(sig).max())
    assert res.energy == pytest.approx(0.5 * A @ sig ** 2, rel=1e-10)
    assert np.allclose(res.eta, eta, atol=1e-13)
    # quadratic in phi: value at another flux from the coefficients
    other = solve_stress(v, f, d, dv, phi=-1.3)
    assert other.energy == pytest.approx(res.energy_at(-1.3), rel=1e-10)
    opt = solve_stress(v, f, d, dv)
    assert opt.phi_optimal
    for p in (opt.phi - 0.01, opt.phi + 0.01):
        assert solve_stress(v, f, d, dv, phi=p).energy > opt.energy


def test_solution_invariants():
    res = sphere_result(4, 0.04)
    assert res.curvature.sum() == pytest.approx(4 * np.pi, rel=1e-12)      # Gauss–Bonnet
    assert res.eta.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    assert abs(res.areas @ res.sigma) < 1e-12
    assert res.sigma.dtype == np.float64 and res.sigma.shape == res.areas.shape
    assert res.energy == pytest.approx(0.5 * res.areas @ res.sigma ** 2, rel=1e-13)


@pytest.mark.parametrize("k", [2, 4])
def test_gauss_bonnet_on_perturbed_meshes(k):
    rng = np.random.default_rng(k)
    v, f = unit_sphere(k)
    v = v * (1 + 0.1 * rng.random((len(v), 1)))
    assert angle_deficit(v, f).sum() == pytest.approx(4 * np.pi, rel=1e-12)


# ----------------------------------------------------------------------------
# Bowick–Nelson–Travesset references and convergence
# ----------------------------------------------------------------------------
def _bnt_errors(k):
    r0 = sphere_result(k, 0.0)
    a, b, c = r0.coeffs
    g = sphere_result(k, 0.04).coeffs[2]
    mn = c - b * b / (4 * a)
    return {
        "c": abs(c / BNT_C - 1), "a": abs(a / BNT_A - 1), "b": abs(b / BNT_B - 1),
        "min": abs(mn / BNT_MIN - 1), "phi": abs(r0.phi / BNT_PHI - 1),
        "gauss_c": abs(g / BNT_GAUSS_C - 1),
    }


def test_bnt_icosphere6():
    """icosphere 6 (40,962 vertices): every reference quantity within 3 %, the minimum within 4 %.

    The minimum ``c - b^2/4a`` is a difference of nearly equal numbers (its
    relative error is ~7x that of a, b, c), and it depends at the percent level
    on which of the three vertices equidistant from each face centroid the sink
    snaps to (an exact tie on an icosphere, broken by round-off: 2.7-3.6 % over
    the choices at this level).  It is within 1 % on icosphere 7 (slow test).
    """
    err = _bnt_errors(6)
    strict = {k: e for k, e in err.items() if k != "min"}
    assert max(strict.values()) < 0.03, err
    assert err["min"] < 0.04, err
    assert 2 * sphere_result(6, 0.0, phi=0.0).energy == pytest.approx(BNT_C, rel=0.03)
    assert 2 * sphere_result(6, 0.0).energy == pytest.approx(BNT_MIN, rel=0.04)


def test_bnt_coarse_and_convergence():
    """Errors fall monotonically with refinement at a rate of about h^2."""
    errs = [_bnt_errors(k) for k in (3, 4, 5, 6)]
    for key in errs[0]:
        seq = [e[key] for e in errs]
        assert all(x > y for x, y in zip(seq, seq[1:])), (key, seq)
    # the smooth quantities converge at ~h^2 (x4 per level); allow >= h^1.5
    for key in ("c", "a", "gauss_c"):
        rate = np.log2(errs[2][key] / errs[3][key])
        assert rate > 1.5, (key, rate)
    assert errs[2]["c"] < 0.03 and errs[2]["gauss_c"] < 0.02     # icosphere 5


@pytest.mark.slow
def test_bnt_icosphere7():
    """icosphere 7 (163,842 vertices): every quantity within 3 % (measured: all < 0.9 %)."""
    err = _bnt_errors(7)
    assert max(err.values()) < 0.015, err


# ----------------------------------------------------------------------------
# the authors' meshes
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("name, e_opt, phi_opt, e_unscreened", [
    ("ico5.msh", 0.00133, 0.1785, 0.00305),
    ("ico12.msh", 0.00279, 0.663, 0.0231),
])
def test_authors_meshes(name, e_opt, phi_opt, e_unscreened):
    v, f = read_reference(name)
    d = reference_defects()
    dv = snap_to_vertices(d.positions, v)
    solver = StressSolver(v, f, d, dv)
    res = solver.solve(v)
    R2 = res.radius ** 2
    assert res.energy / R2 == pytest.approx(e_opt, rel=0.01)
    assert res.phi == pytest.approx(phi_opt, rel=0.01)
    assert solver.solve(v, phi=0.0).energy / R2 == pytest.approx(e_unscreened, rel=0.01)
    assert res.curvature.sum() == pytest.approx(4 * np.pi, rel=1e-10)


def test_authors_icosahedron_from_raw_arrays():
    """E_S at optimal Phi on the 22k-vertex mesh from raw arrays (its time: scripts/benchmark.py stress22k)."""
    v, f = read_reference("ico5.msh")
    d = reference_defects()
    dv = snap_to_vertices(d.positions, v)
    assert stretching_energy(v, f, d, dv, cache=False) == pytest.approx(0.00133, rel=0.01)


# ----------------------------------------------------------------------------
# invariance
# ----------------------------------------------------------------------------
def _random_rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


@pytest.mark.parametrize("core", [0.0, 0.04])
def test_rigid_and_scale_invariance(core):
    rng = np.random.default_rng(7)
    v, f = unit_sphere(4)
    v = v * (1 + 0.03 * rng.standard_normal((len(v), 1)))
    d = ico_defects(core)
    dv = snap_to_vertices(d.positions, v)
    base = solve_stress(v, f, d, dv)
    Q = _random_rotation(rng)
    moved = [v + np.array([3.0, -2.0, 5.0]), v @ Q.T, 2.7 * v, 0.31 * (v @ Q.T) - 4.0]
    for w in moved:
        # the solver's invariance is at fixed defect vertices (carried by the mesh)
        r = solve_stress(w, f, d, dv)
        s = r.radius / base.radius
        assert r.energy / s ** 2 == pytest.approx(base.energy, rel=1e-9)
        assert r.phi == pytest.approx(base.phi, rel=1e-9)
        assert np.allclose(r.sigma, base.sigma, atol=1e-9 * np.abs(base.sigma).max())


# ----------------------------------------------------------------------------
# API and validation
# ----------------------------------------------------------------------------
def test_wrappers_agree():
    v, f = unit_sphere(3)
    d = ico_defects(0.04)
    dv = snap_to_vertices(d.positions, v)
    e = stretching_energy(v, f, d, dv)
    e2, g = stretching_energy_and_gradient(v, f, d, dv)
    assert e == pytest.approx(solve_stress(v, f, d, dv).energy, rel=1e-14)
    assert e2 == pytest.approx(e, rel=1e-14)
    assert g.shape == v.shape and g.dtype == np.float64
    solver = StressSolver(v, f, d, dv)
    assert stretching_energy(v, f, d, dv, phi=0.2, solver=solver) == pytest.approx(
        solve_stress(v, f, d, dv, phi=0.2).energy, rel=1e-14)
    with pytest.raises(StressError, match="different connectivity"):
        stretching_energy(v, f[:, ::-1], d, dv, solver=solver)


def test_wrapper_cache_follows_connectivity():
    import relax.energy.stretching as st
    v, f = unit_sphere(3)
    d = ico_defects(0.04)
    dv = snap_to_vertices(d.positions, v)
    e1 = stretching_energy(v, f, d, dv)
    s1 = st._LAST["solver"]
    assert stretching_energy(1.1 * v, f, d, dv) == pytest.approx(1.21 * e1, rel=1e-10)
    assert st._LAST["solver"] is s1                       # same faces: reused
    g = f.copy()
    f[:, [1, 2]] = f[:, [2, 1]]                           # caller mutates its array in place
    with pytest.raises(StressError, match="oriented outward"):
        stretching_energy(v, f, d, dv)                    # not served from the stale solver
    assert st._LAST["solver"] is not s1
    assert stretching_energy(v, g, d, dv) == pytest.approx(e1, rel=1e-14)
    assert stretching_energy(v, g, d, dv, cache=False) == pytest.approx(e1, rel=1e-14)


def test_validation_errors():
    v, f = unit_sphere(2)
    d = ico_defects()
    dv = snap_to_vertices(d.positions, v)
    with pytest.raises(StressError, match="31 defect vertices for 32"):
        solve_stress(v, f, d, dv[:-1])
    bad = dv.copy()
    bad[3] = len(v)
    with pytest.raises(StressError, match="defect 3 snapped to vertex"):
        solve_stress(v, f, d, bad)
    with pytest.raises(StressError, match="integer"):
        solve_stress(v, f, d, dv.astype(float))
    d11 = Defects(d.positions, np.r_[np.ones(11), 0.0, np.zeros(20)], d.q_off, 0.0, check=False)
    with pytest.raises(StressError, match="4 pi"):
        solve_stress(v, f, d11, dv)
    dq = Defects(d.positions, d.q, np.r_[-np.ones(12), np.full(20, 0.5)], 0.0, check=False)
    with pytest.raises(StressError, match="q_off sum"):
        solve_stress(v, f, dq, dv)
    with pytest.raises(StressError, match="oriented outward"):
        solve_stress(v, f[:, ::-1], d, dv)
    with pytest.raises(StressError, match="finite"):
        solve_stress(v, f, d, dv, phi=np.nan)
    # an open mesh (one face removed) breaks Gauss–Bonnet
    with pytest.raises(StressError, match="genus-0"):
        solve_stress(v, f[1:], d, dv)
    with pytest.raises(StressError, match="shape"):
        StressSolver(v, f, d, dv).solve(v[:-1])


# ----------------------------------------------------------------------------
# BNT on geodesic spheres whose vertices include every defect direction exactly
# ----------------------------------------------------------------------------
def _geodesic_bnt(nu):
    from relax.mesh import Mesh
    from shapes.defects import icosahedral_defects
    from shapes.polyhedra import geodesic_sphere

    m = Mesh(*geodesic_sphere(nu))
    d0 = icosahedral_defects(core=0.0)
    dv = snap_to_vertices(d0.positions, m.vertices, center=np.zeros(3))
    p = d0.positions / np.linalg.norm(d0.positions, axis=1)[:, None]
    assert np.abs(np.einsum("ij,ij->i", m.vertices[dv], p) - 1).max() < 1e-12   # exactly on the directions
    unscreened = 2 * solve_stress(m.vertices, m.faces, d0, dv, phi=0.0).energy
    opt = solve_stress(m.vertices, m.faces, d0, dv)
    cores = 2 * solve_stress(m.vertices, m.faces, icosahedral_defects(core=0.04), dv, phi=0.0).energy
    return {"c": abs(unscreened / BNT_C - 1), "min": abs(2 * opt.energy / BNT_MIN - 1),
            "phi": abs(opt.phi / BNT_PHI - 1), "gauss_c": abs(cores / BNT_GAUSS_C - 1)}, len(m.vertices)


def test_bnt_geodesic_sphere_with_exact_defect_positions():
    """Frequency 63 (39,692 vertices, sinks exactly on vertices): every BNT value within 3 %.

    Measured: unscreened 0.50 %, minimum over Phi 1.8 %, Phi* 0.12 %, Gaussian cores 0.21 %.
    Coarser frequencies (21, 33) converge to it monotonically.
    """
    errs = [_geodesic_bnt(nu) for nu in (21, 33, 63)]
    final, n = errs[-1]
    assert n == 10 * 63**2 + 2
    assert max(final.values()) < 0.03, final
    for key in final:
        seq = [e[key] for e, _ in errs]
        assert seq[0] > seq[1] > seq[2], (key, seq)


def test_a_block_of_calls_inside_unchanged_leaves_the_solver_as_it_was():
    """Calls inside ``StressSolver.unchanged()`` (one far enough to refactorise) leave the next call's result
    bit for bit that of a solver which never made them, and the same state."""
    rng = np.random.default_rng(3)
    v, f = unit_sphere(3)
    d = ico_defects(0.04)
    dv = snap_to_vertices(d.positions, v)
    near = v + 1e-4 * rng.standard_normal(v.shape)
    far = v * (1.0 + 0.2 * rng.standard_normal((len(v), 1)))
    a, b = StressSolver(v, f, d, dv), StressSolver(v, f, d, dv)
    a.solve(v)
    b.solve(v)
    factorizations = a.stats["factorizations"]
    with a.unchanged():
        a.solve(far)
        a.solve(near + 1e-3)
    assert a.stats["factorizations"] > factorizations      # the block did refactorise
    ra, rb = a.solve(near), b.solve(near)
    assert ra.energy == rb.energy and ra.phi == rb.phi
    assert np.array_equal(ra.sigma, rb.sigma)
    sa, sb = a.get_state(), b.get_state()
    assert all(np.array_equal(sa[k], sb[k]) for k in sb)
