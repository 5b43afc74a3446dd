"""Geometric energy terms: values, gradients, invariances, fused kernel."""
import functools
import os
import sys

import numba
import numpy as np
import pytest
import trimesh

from relax.mesh import geometry
from relax.energy.buoyancy import buoyancy_energy, buoyancy_energy_and_gradient
from relax.energy.capillary import capillary_energy, capillary_energy_and_gradient
from relax.energy.fused import FUSED_OUTPUTS, FusedWorkspace, geometric_energies_and_gradients
from relax.energy.spontaneous import (
    spontaneous_curvature_energy,
    spontaneous_curvature_energy_and_gradient,
)
from relax.energy.volume import volume, volume_and_gradient
from relax.energy.willmore import willmore_energy, willmore_energy_and_gradient

sys.path.insert(0, os.path.dirname(__file__))
import reference_energy as ref  # noqa: E402


# ----------------------------------------------------------------------------
# meshes and the terms, as (name, value(v, f), value_and_gradient(v, f))
# ----------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _ico(k):
    m = trimesh.creation.icosphere(subdivisions=k)
    return np.array(m.vertices, dtype=np.float64), np.array(m.faces, dtype=np.int64)


def icosphere(k):
    v, f = _ico(k)
    return v.copy(), f.copy()


def noisy_sphere(k=2, rel_noise=0.02, seed=0):
    """Icosphere with Gaussian noise of ``rel_noise`` times the mean edge length."""
    v, f = icosphere(k)
    h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    return v + rel_noise * h * np.random.default_rng(seed).normal(size=v.shape), f


def squashed_sphere(k=2, offset=(0.3, -0.2, 1.5)):
    """Icosphere scaled by (1, 1, 0.3) and moved off the origin: many obtuse faces."""
    v, f = icosphere(k)
    return v * np.array([1.0, 1.0, 0.3]) + np.array(offset), f


def flat_cap(k=3, z_cap=0.6, rel_noise=1e-3, seed=0):
    """Icosphere with the cap ``z > z_cap`` flattened onto the plane ``z = z_cap``.

    With ``rel_noise`` times the mean edge length of Gaussian noise.  On the
    flat patch ``Y_i`` is ~0 and ``Y_i . N_i`` has either sign (rounding noise
    when ``rel_noise == 0``): the old ``sign(Y.N) |Y|`` was discontinuous there.
    """
    v, f = icosphere(k)
    v[v[:, 2] > z_cap, 2] = z_cap
    h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    return v + rel_noise * h * np.random.default_rng(seed).normal(size=v.shape), f


def noisy_box(subdivisions=2, rel_noise=1e-3, seed=0):
    """Subdivided box (six exactly flat faces, right-angled triangles) plus noise."""
    b = trimesh.creation.box(extents=(1.0, 1.5, 0.8))
    for _ in range(subdivisions):
        b = b.subdivide()
    v, f = np.array(b.vertices, dtype=np.float64), np.array(b.faces, dtype=np.int64)
    h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    return v + rel_noise * h * np.random.default_rng(seed).normal(size=v.shape), f


def _fixed_wall(fun):
    return lambda v, f: fun(v, f, z_wall=0.9)


TERMS_GRAD = [
    ("willmore", willmore_energy, willmore_energy_and_gradient),
    ("spontaneous", spontaneous_curvature_energy, spontaneous_curvature_energy_and_gradient),
    ("capillary", capillary_energy, capillary_energy_and_gradient),
    ("buoyancy", buoyancy_energy, buoyancy_energy_and_gradient),
    ("buoyancy_fixed_wall", _fixed_wall(buoyancy_energy), _fixed_wall(buoyancy_energy_and_gradient)),
    ("volume", volume, volume_and_gradient),
]
IDS = [t[0] for t in TERMS_GRAD]

MESHES = {"noisy_sphere": noisy_sphere, "squashed_sphere": squashed_sphere, "flat_cap": flat_cap}


def _central_fd(value, v, f, d, h):
    return (value(v + h * d, f) - value(v - h * d, f)) / (2.0 * h)


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# ----------------------------------------------------------------------------
# analytic values on the unit sphere, with the convergence rate
# ----------------------------------------------------------------------------
SPHERE = [
    ("willmore", willmore_energy, 8 * np.pi),
    ("spontaneous", spontaneous_curvature_energy, 16 * np.pi),
    ("spontaneous_paper", lambda v, f: spontaneous_curvature_energy(v, f, "paper"), 16 * np.pi),
    ("capillary", capillary_energy, 4 * np.pi),
    ("buoyancy", buoyancy_energy, 4 * np.pi / 3),
    ("volume", volume, 4 * np.pi / 3),
]


@pytest.mark.parametrize("name, value, exact", SPHERE, ids=[s[0] for s in SPHERE])
def test_unit_sphere_convergence(name, value, exact):
    hs, errs = [], []
    for k in (3, 4, 5):
        v, f = icosphere(k)
        hs.append(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean())
        errs.append(abs(value(v, f) - exact) / exact)
    rate = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    # measured: 2.00 for every term (the inscribed polyhedron loses O(h^2))
    assert 1.9 < rate < 2.1, rate
    assert errs[-1] < 1e-3


# ----------------------------------------------------------------------------
# gradients: finite differences, complex-step reference
# ----------------------------------------------------------------------------
def test_squashed_mesh_exercises_obtuse_branch():
    v, f = squashed_sphere()
    cot = geometry.cotangents(v, f)
    n_obtuse = int((cot < 0).any(axis=1).sum())
    assert 0.2 * len(f) < n_obtuse < len(f)
    # far enough from right angles that +-1e-6 steps never switch branch
    assert np.abs(cot).min() > 1e-2


def test_noisy_mesh_has_stable_signs():
    v, f = noisy_sphere()
    Y = geometry.mean_curvature_vectors(v, f)
    N = geometry.vertex_normals(v, f)
    cos = np.einsum("ij,ij->i", Y, N) / np.linalg.norm(Y, axis=1)
    assert cos.min() > 0.5     # a mesh on which even sign(Y.N) |Y| was smooth
    assert np.abs(v - icosphere(2)[0]).max() > 1e-3


@pytest.mark.parametrize("rel_noise", [0.0, 1e-3])
def test_flat_cap_mesh_flips_signs(rel_noise):
    v, f = flat_cap(rel_noise=rel_noise)
    cap = np.flatnonzero(np.abs(v[:, 2] - 0.6) < 1e-2)
    assert len(cap) > 50
    Y = geometry.mean_curvature_vectors(v, f)
    N = geometry.vertex_normals(v, f)
    yn = np.einsum("ij,ij->i", Y, N)[cap]
    if rel_noise == 0.0:
        # exactly flat: Y.N = 0 and Y ~ rounding, where sign(Y.N) |Y| has its kink
        assert (yn == 0.0).sum() > 20
    else:
        # Y.N takes both signs on the flat patch, so sign(Y.N) |Y| would jump
        assert (yn > 0).sum() > 5 and (yn < 0).sum() > 5
    # no vertex near a mixed-area branch switch within a FD step
    assert np.abs(geometry.cotangents(v, f)).min() > 1e-2


@pytest.mark.parametrize("mesh", list(MESHES))
@pytest.mark.parametrize("name, value, value_grad", TERMS_GRAD, ids=IDS)
def test_gradient_finite_differences(name, value, value_grad, mesh):
    v, f = MESHES[mesh]()
    e, g = value_grad(v, f)
    assert g.shape == v.shape and g.dtype == np.float64
    assert e == pytest.approx(value(v, f), rel=1e-13)
    rng = np.random.default_rng(1234)
    worst = 0.0
    for _ in range(5):
        d = rng.normal(size=v.shape)
        fd = _central_fd(value, v, f, d, 1e-6)
        an = float(np.sum(g * d))
        worst = max(worst, abs(fd - an) / max(abs(fd), abs(an)))
    assert worst <= 1e-6, worst


FLAT = {
    "flat_cap_exact": lambda: flat_cap(rel_noise=0.0),
    "flat_cap_noisy": lambda: flat_cap(rel_noise=1e-3),
    "flat_cap_tiny_noise": lambda: flat_cap(rel_noise=1e-7),
    "box_noisy": noisy_box,
}


@pytest.mark.parametrize("mesh", list(FLAT))
def test_spontaneous_gradient_on_flat_patches(mesh):
    # the signed E_H is smooth through the sign changes of Y.N on flat patches
    v, f = FLAT[mesh]()
    e, g = spontaneous_curvature_energy_and_gradient(v, f)
    assert e == pytest.approx(spontaneous_curvature_energy(v, f), rel=1e-13)
    rng = np.random.default_rng(1234)
    worst = 0.0
    for _ in range(5):
        d = rng.normal(size=v.shape)
        fd = _central_fd(spontaneous_curvature_energy, v, f, d, 1e-6)
        an = float(np.sum(g * d))
        worst = max(worst, abs(fd - an) / max(abs(fd), abs(an)))
    assert worst <= 1e-6, worst
    # and the fused kernel carries the same gradient
    w = np.array([0.0, 1.0, 0.0, 0.0])
    values, gf, _ = geometric_energies_and_gradients(v, f, *w)
    assert values[1] == pytest.approx(e, rel=1e-13)
    np.testing.assert_allclose(gf, g, atol=1e-13 * np.abs(g).max())


def test_spontaneous_is_continuous_through_a_flat_vertex():
    # push one vertex of the exactly flat cap through the plane of its neighbours
    v, f = flat_cap(rel_noise=0.0)
    i = int(np.flatnonzero(np.abs(v[:, 2] - 0.6) < 1e-12)[0])
    E = []
    for dz in (-1e-9, 1e-9):
        w = v.copy()
        w[i, 2] += dz
        E.append(spontaneous_curvature_energy(w, f))
    assert abs(E[1] - E[0]) < 1e-12
    # the projection equals the old signed magnitude where Y is parallel to N
    w = v.copy()
    w[i, 2] += 1e-3
    Y = geometry.mean_curvature_vectors(w, f)[i]
    N = geometry.vertex_normals(w, f)[i]
    assert abs(abs(Y @ N) - np.linalg.norm(Y)) < 1e-6 * np.linalg.norm(Y)


REF = [
    ("willmore", ref.willmore, willmore_energy_and_gradient, {}),
    ("spontaneous", ref.spontaneous, spontaneous_curvature_energy_and_gradient, {}),
    ("capillary", ref.capillary, capillary_energy_and_gradient, {}),
    ("volume", ref.volume, volume_and_gradient, {}),
    ("buoyancy", ref.buoyancy, buoyancy_energy_and_gradient, {}),
    ("buoyancy_fixed_wall", ref.buoyancy, buoyancy_energy_and_gradient, {"z_wall": 0.7}),
]


@pytest.mark.parametrize("mesh", ["noisy", "squashed", "flat_cap"])
@pytest.mark.parametrize("name, ref_value, value_grad, kw", REF, ids=[r[0] for r in REF])
def test_against_numpy_reference(name, ref_value, value_grad, kw, mesh):
    if mesh == "noisy":
        v, f = noisy_sphere(k=1, rel_noise=0.05, seed=3)
    elif mesh == "squashed":
        v, f = squashed_sphere(k=1, offset=(0.1, 0.2, -0.3))
    else:
        v, f = flat_cap(k=2, z_cap=0.5, rel_noise=1e-3, seed=4)
    e, g = value_grad(v, f, **kw)
    assert e == pytest.approx(float(ref_value(v, f, **kw)), rel=1e-12)
    g_ref = ref.complex_step_gradient(ref_value, v, f, **kw)
    assert np.abs(g - g_ref).max() <= 1e-11 * np.abs(g_ref).max()


def test_reference_mixed_areas_sum_to_area():
    # sanity of the reference itself (circumcentre Voronoi cells tile each face)
    v, f = squashed_sphere(k=1)
    assert ref.mixed_areas(v, f).sum() == pytest.approx(ref.capillary(v, f), rel=1e-13)
    np.testing.assert_allclose(ref.mixed_areas(v, f), geometry.mixed_voronoi_areas(v, f), rtol=1e-12)


def test_capillary_gradient_is_half_mean_curvature_vector():
    v, f = noisy_sphere()
    _, g = capillary_energy_and_gradient(v, f)
    np.testing.assert_allclose(2 * g, geometry.mean_curvature_vectors(v, f), atol=1e-13)


def test_volume_gradient_is_normal_sum_over_six():
    v, f = squashed_sphere()
    _, g = volume_and_gradient(v, f)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    N = np.zeros_like(v)
    for k in range(3):
        np.add.at(N, f[:, k], cross)
    np.testing.assert_allclose(g, N / 6, atol=1e-14)


def test_buoyancy_top_vertex_carries_volume_and_tie_is_one_sided():
    v, f = squashed_sphere()
    _, g_free = buoyancy_energy_and_gradient(v, f)
    _, g_fixed = buoyancy_energy_and_gradient(v, f, z_wall=v[:, 2].max())
    top = int(np.argmax(v[:, 2]))
    diff = g_free - g_fixed
    assert diff[top, 2] == pytest.approx(volume(v, f), rel=1e-13)
    diff[top, 2] = 0.0
    assert np.abs(diff).max() < 1e-15

    # a box: four vertices tie for the top; the derivative is for moving the first one up
    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    bv, bf = np.array(box.vertices), np.array(box.faces)
    zmax = bv[:, 2].max()
    tops = np.flatnonzero(bv[:, 2] == zmax)
    assert len(tops) == 4
    _, g = buoyancy_energy_and_gradient(bv, bf)
    h = 1e-7
    up = bv.copy()
    up[tops[0], 2] += h
    down = bv.copy()
    down[tops[0], 2] -= h
    e0 = buoyancy_energy(bv, bf)
    fd_up = (buoyancy_energy(up, bf) - e0) / h
    fd_down = (e0 - buoyancy_energy(down, bf)) / h
    assert g[tops[0], 2] == pytest.approx(fd_up, rel=1e-5)
    assert abs(g[tops[0], 2] - fd_down) > 0.5     # the other side differs by V = 1
    assert np.all(g[tops[1:], 2] < g[tops[0], 2] - 0.5)


# ----------------------------------------------------------------------------
# invariances
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("name, value, value_grad", TERMS_GRAD, ids=IDS)
def test_translation_invariance(name, value, value_grad):
    v, f = squashed_sphere()
    shift = np.array([0.7, -1.3, 0.4])
    e, g = value_grad(v, f)
    e2, g2 = value_grad(v + shift, f)
    scale = np.abs(g).max()
    if name == "buoyancy_fixed_wall":
        # the wall does not move with the mesh: E changes by -V dz, sum dE/dz = -V
        assert e2 == pytest.approx(e - volume(v, f) * shift[2], rel=1e-12)
        total = g.sum(axis=0)
        assert np.abs(total[:2]).max() < 1e-12 * scale * len(v)
        assert total[2] == pytest.approx(-volume(v, f), rel=1e-12)
        return
    assert e2 == pytest.approx(e, rel=1e-12)
    np.testing.assert_allclose(g2, g, atol=1e-11 * scale)
    assert np.abs(g.sum(axis=0)).max() < 1e-12 * scale * len(v)


@pytest.mark.parametrize("name, value, value_grad", TERMS_GRAD, ids=IDS)
def test_rotation_invariance(name, value, value_grad):
    v, f = squashed_sphere()
    rng = np.random.default_rng(7)
    if name.startswith("buoyancy"):
        # only rotations about the vertical keep the wall's meaning
        a = rng.uniform(0, 2 * np.pi)
        Q = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    else:
        Q = _random_rotation(rng)
    e, g = value_grad(v, f)
    e2, g2 = value_grad(v @ Q.T, f)
    scale = np.abs(g).max()
    assert e2 == pytest.approx(e, rel=1e-12)
    np.testing.assert_allclose(g2, g @ Q.T, atol=1e-11 * scale)
    torque = np.cross(v, g).sum(axis=0)
    tscale = scale * np.abs(v).max() * len(v)
    if name.startswith("buoyancy"):
        assert abs(torque[2]) < 1e-12 * tscale
    else:
        assert np.abs(torque).max() < 1e-12 * tscale


def test_scaling():
    v, f = squashed_sphere()
    s = 1.7
    assert willmore_energy(s * v, f) == pytest.approx(willmore_energy(v, f), rel=1e-12)
    assert spontaneous_curvature_energy(s * v, f) == pytest.approx(
        s * spontaneous_curvature_energy(v, f), rel=1e-12)
    assert capillary_energy(s * v, f) == pytest.approx(s**2 * capillary_energy(v, f), rel=1e-12)
    assert volume(s * v, f) == pytest.approx(s**3 * volume(v, f), rel=1e-12)
    assert buoyancy_energy(s * v, f) == pytest.approx(s**4 * buoyancy_energy(v, f), rel=1e-12)


# ----------------------------------------------------------------------------
# consistency with relax.mesh.geometry
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("mesh", list(MESHES))
def test_values_match_geometry(mesh):
    v, f = MESHES[mesh]()
    H = geometry.mean_curvature(v, f)
    A = geometry.mixed_voronoi_areas(v, f)
    Y = geometry.mean_curvature_vectors(v, f)
    # E_W uses |Y|, signed H only the normal part of Y
    assert willmore_energy(v, f) == pytest.approx(np.sum(np.sum(Y * Y, axis=1) / (8 * A)), rel=1e-13)
    assert 2 * np.sum(H**2 * A) <= willmore_energy(v, f) * (1 + 1e-13)
    assert spontaneous_curvature_energy(v, f) == pytest.approx(4 * np.sum(H * A), rel=1e-13)
    assert spontaneous_curvature_energy(v, f) == pytest.approx(
        4 * geometry.integrated_mean_curvature_vertex(v, f, signed=True), rel=1e-13)
    assert spontaneous_curvature_energy(v, f, convention="paper") == pytest.approx(
        4 * geometry.integrated_mean_curvature_vertex(v, f, signed=False), rel=1e-13)
    assert capillary_energy(v, f) == pytest.approx(geometry.surface_area(v, f), rel=1e-13)
    assert volume(v, f) == pytest.approx(geometry.enclosed_volume(v, f), rel=1e-13)
    assert buoyancy_energy(v, f) == pytest.approx(geometry.buoyancy_integral(v, f), rel=1e-12)
    assert buoyancy_energy(v, f, z_wall=2.5) == pytest.approx(
        geometry.buoyancy_integral(v, f, z_wall=2.5), rel=1e-12)


def test_paper_convention_differs_where_curvature_is_negative():
    # a dimpled sphere: pushing one vertex in makes H < 0 around it
    v, f = icosphere(3)
    v[0] *= 0.8
    H = geometry.mean_curvature(v, f)
    assert (H < 0).any()
    signed = spontaneous_curvature_energy(v, f)
    paper = spontaneous_curvature_energy(v, f, convention="paper")
    A = geometry.mixed_voronoi_areas(v, f)
    Y = geometry.mean_curvature_vectors(v, f)
    # paper - signed = sum_i (|Y_i| - Y_i . u_i) >= 2 sum_{H_i < 0} |Y_i| >= 8 sum_{H_i < 0} |H_i| A_i
    assert paper - signed == pytest.approx(np.sum(np.linalg.norm(Y, axis=1) - 4 * H * A), rel=1e-12)
    neg = 8 * np.sum(np.abs(H[H < 0]) * A[H < 0])
    assert neg <= paper - signed
    # most of it is the dimple: Y is nearly normal there
    assert paper - signed == pytest.approx(neg, rel=0.2)


def test_unknown_convention_raises():
    v, f = icosphere(1)
    with pytest.raises(ValueError, match="convention"):
        spontaneous_curvature_energy(v, f, convention="unsigned")


# ----------------------------------------------------------------------------
# fused kernel against the per-term modules
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("mesh", list(MESHES))
@pytest.mark.parametrize("z_wall", [None, 2.0])
def test_fused_matches_terms(mesh, z_wall):
    v, f = MESHES[mesh]()
    w = np.random.default_rng(5).normal(size=4)
    values, g, gV = geometric_energies_and_gradients(v, f, *w, z_wall=z_wall)
    per = [willmore_energy_and_gradient(v, f), spontaneous_curvature_energy_and_gradient(v, f),
           capillary_energy_and_gradient(v, f), buoyancy_energy_and_gradient(v, f, z_wall=z_wall),
           volume_and_gradient(v, f)]
    assert FUSED_OUTPUTS == ("willmore", "spontaneous", "capillary", "buoyancy", "volume")
    np.testing.assert_allclose(values, [p[0] for p in per], rtol=1e-12)
    g_ref = sum(wi * p[1] for wi, p in zip(w, per[:4]))
    np.testing.assert_allclose(g, g_ref, atol=1e-12 * np.abs(g_ref).max())
    np.testing.assert_allclose(gV, per[4][1], atol=1e-13 * np.abs(gV).max())


def test_fused_workspace_reuse_and_zero_weights():
    v, f = noisy_sphere()
    ws = FusedWorkspace(len(v), len(f))
    values0, g0, _ = geometric_energies_and_gradients(v, f, 0.0, 0.0, 0.0, 0.0)
    assert np.all(g0 == 0.0)
    v1 = v * 1.1
    _, g1, _ = geometric_energies_and_gradients(v1, f, 1.0, 0.0, 0.0, 0.0, workspace=ws)
    g1 = g1.copy()
    values, g, _ = geometric_energies_and_gradients(v, f, 0.0, 1.0, 0.0, 0.0, workspace=ws)
    assert g is ws.gradient
    np.testing.assert_allclose(values, values0, rtol=1e-15)
    np.testing.assert_allclose(g, spontaneous_curvature_energy_and_gradient(v, f)[1], atol=1e-13)
    np.testing.assert_allclose(g1, willmore_energy_and_gradient(v1, f)[1], atol=1e-12)
    with pytest.raises(ValueError, match="workspace"):
        geometric_energies_and_gradients(*icosphere(1), workspace=ws)


# ----------------------------------------------------------------------------
# fused kernel: numba threads (parallel kernel) against one thread (serial)
# ----------------------------------------------------------------------------
def _with_threads(nt, fun, *args, **kwargs):
    """``fun(*args, **kwargs)`` with ``nt`` numba threads; copies of the returned arrays."""
    old = numba.get_num_threads()
    numba.set_num_threads(nt)
    try:
        return [np.array(a, copy=True) for a in fun(*args, **kwargs)]
    finally:
        numba.set_num_threads(old)


THREADS = sorted({2, numba.config.NUMBA_NUM_THREADS}) if numba.config.NUMBA_NUM_THREADS > 1 else []
THREAD_MESHES = dict(MESHES, big_noisy_sphere=lambda: noisy_sphere(k=4, rel_noise=0.05, seed=3),
                     tiny=lambda: icosphere(0))


@pytest.mark.skipif(not THREADS, reason="numba has a single thread here")
@pytest.mark.parametrize("nt", THREADS)
@pytest.mark.parametrize("mesh", list(THREAD_MESHES))
@pytest.mark.parametrize("z_wall", [None, 2.0])
def test_fused_threads_match_one_thread_and_are_deterministic(nt, mesh, z_wall):
    v, f = THREAD_MESHES[mesh]()
    w = np.random.default_rng(7).normal(size=4)
    values1, g1, gV1 = _with_threads(1, geometric_energies_and_gradients, v, f, *w, z_wall=z_wall)
    ws = FusedWorkspace(len(v), len(f))
    runs = [_with_threads(nt, geometric_energies_and_gradients, v, f, *w, z_wall=z_wall,
                          workspace=ws if k else None) for k in range(4)]
    # deterministic for a fixed thread count, with or without a (reused) workspace
    for run in runs[1:]:
        for a, b in zip(runs[0], run):
            np.testing.assert_array_equal(a, b)
    values, g, gV = runs[0]
    np.testing.assert_allclose(values, values1, rtol=1e-12)
    np.testing.assert_allclose(g, g1, rtol=0, atol=1e-12 * np.abs(g1).max())
    # each vertex sum is made by one task from the same terms in the same order:
    # only the global sums (values, and through V the top vertex at a free wall) may differ
    np.testing.assert_array_equal(gV, gV1)
    if z_wall is not None:
        np.testing.assert_array_equal(g, g1)


@pytest.mark.skipif(not THREADS, reason="numba has a single thread here")
def test_fused_threads_weights_and_errors_as_one_thread():
    v, f = noisy_sphere(k=3)
    for w in [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0), (0.0, 1.0, 0.0, 0.0), (1.0, 0.0, 0.5, 0.0)]:
        one = _with_threads(1, geometric_energies_and_gradients, v, f, *w)
        many = _with_threads(THREADS[-1], geometric_energies_and_gradients, v, f, *w)
        np.testing.assert_allclose(many[0], one[0], rtol=1e-12)
        np.testing.assert_allclose(many[1], one[1], rtol=0, atol=1e-12 * max(np.abs(one[1]).max(), 1e-300))
    # an unused vertex has no mixed area: both paths raise (not NaN from the threads)
    v_extra = np.vstack([v, [[0.0, 0.0, 0.1]]])
    for nt in (1, THREADS[-1]):
        with pytest.raises(ZeroDivisionError):
            _with_threads(nt, geometric_energies_and_gradients, v_extra, f)


def test_kernel_face_order_changes_only_rounding():
    """The fused kernel visits the faces by their lowest vertex (kernel_faces): the rows and their orientation
    are the given ones, and the values and gradients equal those computed in the given order (a kernel call on
    faces already sorted) to rounding, with or without a workspace, bit for bit between the two."""
    from relax.energy.fused import FusedWorkspace, geometric_energies_and_gradients, kernel_faces
    from shapes.templates import make_template

    t = make_template("icosahedron", n_vertices=2562)
    X, F = np.asarray(t.mesh.vertices), np.asarray(t.mesh.faces, np.int64)
    fs = kernel_faces(F)
    assert sorted(map(tuple, fs)) == sorted(map(tuple, F))                 # the same oriented rows
    assert np.all(np.diff(fs.min(axis=1)) >= 0)
    rng = np.random.default_rng(2)
    P = X + 0.01 * rng.standard_normal(X.shape)
    a = geometric_energies_and_gradients(P, F, 1.0, -2.0, 3.0, 0.5)
    ws = FusedWorkspace(len(P), len(F))
    b = geometric_energies_and_gradients(P, F, 1.0, -2.0, 3.0, 0.5, workspace=ws)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    # the faces given in a random order: faces with the same lowest vertex meet in another order, so the
    # per-vertex sums are the same to rounding
    perm = rng.permutation(len(F))
    c = geometric_energies_and_gradients(P, kernel_faces(F[perm]), 1.0, -2.0, 3.0, 0.5)
    np.testing.assert_allclose(c[0], a[0], rtol=1e-13)
    np.testing.assert_allclose(c[1], a[1], rtol=1e-11, atol=1e-12 * np.abs(a[1]).max())
