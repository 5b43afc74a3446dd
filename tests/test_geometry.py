"""Geometry kernels against the slow numpy reference and analytic values."""
import numpy as np
import pytest
import trimesh

from relax.mesh import geometry as g
from relax.mesh import Mesh
import reference as ref


def _perturbed_sphere(level, seed, noise=0.02, squash=(1.0, 1.0, 1.0)):
    s = trimesh.creation.icosphere(level)
    rng = np.random.default_rng(seed)
    v = np.array(s.vertices) * np.array(squash)
    v = v + noise * rng.standard_normal(v.shape)
    return Mesh(v, s.faces)


@pytest.fixture(params=[(0, (1, 1, 1)), (1, (1, 1, 0.3))], ids=["noisy", "squashed-obtuse"])
def small_mesh(request):
    seed, squash = request.param
    return _perturbed_sphere(2, seed, squash=squash)


def test_held_mixed_area_branches_match_the_reference_formula(small_mesh):
    """Mixed areas held on one shape's branches: at that shape the same digits as the decided ones; at a
    perturbed shape (where some triangles have crossed a right angle) the held formula of the reference."""
    v, f = small_mesh.vertices, small_mesh.faces
    f = np.asarray(f, dtype=np.int64)
    branch = g._mixed_area_branches(v, f)
    assert np.array_equal(branch >= 0, np.any(ref.angles(v, f) > np.pi / 2, axis=1))
    assert np.array_equal(g._cotangents_and_areas_on(v, f, branch)[1], g._cotangents_and_areas(v, f)[1])
    w = v + 0.03 * np.random.default_rng(5).standard_normal(v.shape)
    crossed = g._mixed_area_branches(w, f) != branch
    assert crossed.sum() >= 5
    held = g._cotangents_and_areas_on(w, f, branch)[1]
    assert np.allclose(held, ref.mixed_areas(w, f, branch), rtol=1e-12, atol=1e-14)
    assert not np.allclose(held, g.mixed_voronoi_areas(w, f), rtol=1e-6)
    # either formula splits each triangle's whole area among its corners
    assert abs(held.sum() - g.face_areas(w, f).sum()) <= 1e-12 * held.sum()


def test_kernels_match_reference(small_mesh):
    v, f = small_mesh.vertices, small_mesh.faces
    ang = ref.angles(v, f)
    assert np.allclose(g.cotangents(v, f), 1 / np.tan(ang), rtol=1e-10, atol=1e-12)
    A = g.mixed_voronoi_areas(v, f)
    assert np.allclose(A, ref.mixed_areas(v, f), rtol=1e-12, atol=1e-14)
    assert A.sum() == pytest.approx(g.surface_area(v, f), rel=1e-12)
    L = g.cotan_laplacian(v, f).toarray()
    assert np.allclose(L, ref.laplacian_dense(v, f), atol=1e-12)
    assert np.allclose(g.mean_curvature(v, f), ref.mean_curvature(v, f), rtol=1e-9, atol=1e-12)
    assert np.allclose(g.angle_deficit(v, f), ref.angle_deficit(v, f), atol=1e-12)
    assert g.integrated_mean_curvature_edges(v, f) == pytest.approx(ref.dihedral_sum(v, f), rel=1e-10)
    vol, wall = ref.volume_and_wall(v, f)
    assert g.enclosed_volume(v, f) == pytest.approx(vol, rel=1e-12)
    from relax.mesh.measures import enclosed_volume as numpy_volume   # the plain-numpy twin
    assert numpy_volume(v, f) == pytest.approx(vol, rel=1e-12)
    assert g.buoyancy_integral(v, f) == pytest.approx(wall, rel=1e-10)
    # the per-edge resolution measure max(|H_i|, |H_j|) |x_i - x_j| of the compiled edge pass
    from relax.mesh.base import unique_edges
    from relax.mesh.refine import edge_curvature
    E = unique_edges(f)[0]
    per_edge, L = edge_curvature(v, f, E)
    H = ref.mean_curvature(v, f)
    L_ref = np.array([np.linalg.norm(v[i] - v[j]) for i, j in E])
    assert np.allclose(L, L_ref, rtol=1e-14, atol=0)
    assert np.allclose(per_edge, [max(abs(H[i]), abs(H[j])) * l for (i, j), l in zip(E, L_ref)], rtol=1e-9, atol=1e-12)


def test_squashed_mesh_exercises_obtuse_branch():
    m = _perturbed_sphere(2, 1, squash=(1, 1, 0.3))
    assert (g.cotangents(m.vertices, m.faces) < 0).any()


def test_gauss_bonnet_exact():
    m = _perturbed_sphere(3, 2, noise=0.05)
    assert g.angle_deficit(m.vertices, m.faces).sum() == pytest.approx(4 * np.pi, abs=1e-10)


def test_polyhedron_edge_formula_is_exact():
    # cube of side a: int H dA = 1/2 sum l theta = 12 * a * (pi/2) / 2 = 3 pi a
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    v, f = np.array(box.vertices), np.array(box.faces)
    assert g.integrated_mean_curvature_edges(v, f) == pytest.approx(6 * np.pi, rel=1e-12)
    # buoyancy of a cube below its top face: V * a / 2
    assert g.buoyancy_integral(v, f) == pytest.approx(8.0, rel=1e-12)


def test_invariance_translation_rotation():
    m = _perturbed_sphere(3, 3)
    v, f = m.vertices, m.faces
    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    w = v @ q.T + rng.standard_normal(3)
    for fn in (g.mixed_voronoi_areas, g.mean_curvature, g.angle_deficit):
        assert np.allclose(fn(v, f), fn(w, f), rtol=1e-9, atol=1e-11)
    assert g.integrated_mean_curvature_edges(w, f) == pytest.approx(g.integrated_mean_curvature_edges(v, f), rel=1e-10)
    # buoyancy is invariant under translations, and rotations about z
    qz = np.array([[np.cos(0.7), -np.sin(0.7), 0], [np.sin(0.7), np.cos(0.7), 0], [0, 0, 1]])
    wz = v @ qz.T + rng.standard_normal(3)
    assert g.buoyancy_integral(wz, f) == pytest.approx(g.buoyancy_integral(v, f), rel=1e-10)


def test_uniform_scaling_laws():
    m = _perturbed_sphere(3, 5)
    v, f = m.vertices, m.faces
    s = 2.7
    A, A2 = g.mixed_voronoi_areas(v, f), g.mixed_voronoi_areas(s * v, f)
    H, H2 = g.mean_curvature(v, f), g.mean_curvature(s * v, f)
    assert np.allclose(A2, s**2 * A) and np.allclose(H2, H / s)
    assert g.buoyancy_integral(s * v, f) == pytest.approx(s**4 * g.buoyancy_integral(v, f), rel=1e-10)
