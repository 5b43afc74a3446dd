"""Resolution metric and refinement (relax.mesh.refine): validity, volume, defects, budget, convergence."""
import numpy as np
import pytest
import trimesh

from relax.mesh import Mesh, signed_volume, unique_edges, validate_closed_surface
from relax.mesh import refine as rf
from relax.mesh import remesh as rm
from relax.mesh.quality import mesh_quality
from relax.mesh.descriptors import shape_descriptors
from relax.mesh.geometry import surface_area, vertex_normals
from shapes.templates import make_template

NAMES = ("sphere", "icosahedron", "platelet")
# a target each 642-vertex template misses (H_edge there: 0.165, 0.420, 0.966) but meets
# within a few thousand vertices
TARGET = {"sphere": 0.12, "icosahedron": 0.3, "platelet": 0.5}
BUDGET = 20000


@pytest.fixture(scope="module", params=NAMES)
def template(request):
    t = make_template(request.param, n_vertices=642)
    return request.param, t.mesh.vertices, t.mesh.faces, np.asarray(t.defect_vertices, np.int64)


@pytest.fixture(scope="module")
def adaptive(template):
    name, v, f, d = template
    return name, rf.refine_adaptive(v, f, d, target=TARGET[name], max_vertices=BUDGET)


def icosphere(level):
    s = trimesh.creation.icosphere(level)
    return np.array(s.vertices, dtype=np.float64), np.array(s.faces, dtype=np.int64)


def assert_valid(v, f):
    """Closed, edge-manifold, consistently oriented, one component, outward, genus 0."""
    validate_closed_surface(v, f)
    Mesh(v, f)
    e = unique_edges(f)[0]
    assert len(v) - len(e) + len(f) == 2
    assert signed_volume(v, f) > 0


def mean_edge(v, f):
    e = unique_edges(f)[0]
    return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())


def min_angle_deg(v, f):
    return mesh_quality(v, f)["min_angle_deg"]


# ----------------------------------------------------------------------------
# the metric
# ----------------------------------------------------------------------------
def test_metric_definitions(template):
    """Per edge max(|H_i|, |H_j|) |x_i - x_j|; global = descriptors' H_edge; scale-free."""
    name, v, f, _ = template
    res = rf.resolution_metric(v, f)
    e = unique_edges(f)[0]
    assert np.array_equal(res.edges, e)
    L = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    aH = np.abs(res.H)
    np.testing.assert_allclose(res.per_edge, np.maximum(aH[e[:, 0]], aH[e[:, 1]]) * L, rtol=1e-14)
    assert res.H_edge_local == res.per_edge.max()
    assert res.H_edge_global == pytest.approx(shape_descriptors(v, f)["H_edge"], rel=1e-12)
    big = rf.resolution_metric(7.0 * v, f)
    np.testing.assert_allclose(big.per_edge, res.per_edge, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(big.H, res.H / 7.0, rtol=1e-9, atol=1e-12)


def test_metric_sphere_value():
    """Unit icosphere: H = 1 to the discretisation, so H_edge_local is about the longest edge."""
    v, f = icosphere(3)
    res = rf.resolution_metric(v, f)
    np.testing.assert_allclose(res.H, 1.0, atol=0.01)
    assert res.H_edge_local == pytest.approx(res.lengths.max(), rel=0.01)


# ----------------------------------------------------------------------------
# surface-following points
# ----------------------------------------------------------------------------
def test_smooth_midpoints_match_remesh_split():
    """The same point as relax.mesh.remesh.split_long_edges(smooth=True) and its Hermite kernel."""
    rng = np.random.default_rng(3)
    v, f = icosphere(2)
    n = vertex_normals(v, f)
    d = rng.normal(size=v.shape) * 0.02
    d -= np.einsum("ij,ij->i", d, n)[:, None] * n
    v = v + d
    e = unique_edges(f)[0]
    L = np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1)
    o = np.argsort(L)
    longest = e[o[-1]]
    v2, _, ns = rm.split_long_edges(v, f, 0.5 * (L[o[-1]] + L[o[-2]]), smooth=True)
    assert ns == 1
    p = rf.smooth_midpoints(v, f, longest[None])
    np.testing.assert_allclose(v2[-1], p[0], rtol=0, atol=1e-15)
    # the compiled Hermite offset, edge by edge
    n = vertex_normals(v, f)
    P = rf.smooth_midpoints(v, f, e)
    out = np.empty(3)
    for a, b in e[rng.choice(len(e), 20, replace=False)]:
        rm._hermite_offset(v, n, a, b, out)
        k = np.flatnonzero((e[:, 0] == a) & (e[:, 1] == b))[0]
        np.testing.assert_allclose(P[k], 0.5 * (v[a] + v[b]) + out, rtol=0, atol=1e-15)


def test_smooth_points_closer_to_sphere_than_midpoints():
    """On the unit icosphere (642 vertices, all on the sphere) the new vertices of a 1-to-4 split
    lie within 4.6e-4 of the sphere (mean 1.2e-4); plain midpoints are off by the sagitta, 3.4e-3
    (mean 2.9e-3): at least 5 times closer at worst, 20 times on average."""
    v, f = icosphere(3)
    n = len(v)
    s = rf.uniform_refine(v, f, keep_volume=False).vertices[n:]
    m = rf.uniform_refine(v, f, keep_volume=False, smooth=False).vertices[n:]
    es = np.abs(np.linalg.norm(s, axis=1) - 1.0)
    em = np.abs(np.linalg.norm(m, axis=1) - 1.0)
    assert es.max() < 0.2 * em.max()
    assert es.mean() < 0.05 * em.mean()
    # the midpoint error is the sagitta 1 - sqrt(1 - (l/2)^2) of each chord
    e = unique_edges(f)[0]
    l = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    np.testing.assert_allclose(em, 1 - np.sqrt(1 - (l / 2) ** 2), rtol=1e-9)


# ----------------------------------------------------------------------------
# splitting given edges
# ----------------------------------------------------------------------------
def test_split_edges_random_sets_valid_and_plain_midpoints_keep_polyhedron(template):
    """Random edge sets (faces with one, two and three split edges): valid mesh; with plain
    midpoints the polyhedron, hence area and volume, is unchanged."""
    name, v, f, _ = template
    rng = np.random.default_rng(7)
    e = unique_edges(f)[0]
    for frac in (0.05, 0.3, 0.7):
        pick = e[rng.random(len(e)) < frac]
        v2, f2 = rf.split_edges(v, f, pick, smooth=False)
        assert len(v2) == len(v) + len(pick)
        assert np.array_equal(v2[: len(v)], v)
        assert_valid(v2, f2)
        assert signed_volume(v2, f2) == pytest.approx(signed_volume(v, f), rel=1e-13)
        assert surface_area(v2, f2) == pytest.approx(surface_area(v, f), rel=1e-13)
        v3, f3 = rf.split_edges(v, f, pick[::-1, ::-1], smooth=False)     # order does not matter
        assert np.array_equal(v3, v2) and np.array_equal(f3, f2)
        v4, f4 = rf.split_edges(v, f, pick)                                # smooth points
        assert_valid(v4, f4)
        assert np.array_equal(v4[: len(v)], v)
    with pytest.raises(ValueError):
        rf.split_edges(v, f, [[0, 0]])


# ----------------------------------------------------------------------------
# uniform refinement
# ----------------------------------------------------------------------------
def test_uniform_refine_counts_and_indices(template):
    """n -> 4n - 6 vertices, m -> 4m faces; old vertices and protected indices unchanged."""
    name, v, f, d = template
    r = rf.uniform_refine(v, f, d, keep_volume=False)
    assert r.n_vertices == 4 * len(v) - 6
    assert len(r.faces) == 4 * len(f)
    assert np.array_equal(r.vertices[: len(v)], v)
    assert np.array_equal(r.protected, d)
    assert np.array_equal(r.old_to_new, np.arange(len(v)))
    assert_valid(r.vertices, r.faces)
    assert r.H_edge_after < 0.75 * r.H_edge_before


def test_prolong_uniform_is_the_plain_midpoint_subdivision(template):
    """Carried over, the coordinates themselves give the plain-midpoint subdivision's vertices exactly (a
    linear function is interpolated exactly), row by row for (n, k) values, and each new value lies on its
    edge's segment; bad faces are refused by name."""
    name, v, f, d = template
    plain = rf.uniform_refine(v, f, d, keep_volume=False, smooth=False)
    np.testing.assert_array_equal(rf.prolong_uniform(v, f), plain.vertices)
    g = np.random.default_rng(3).standard_normal(len(v))
    pg = rf.prolong_uniform(g, f)
    assert pg.shape == (4 * len(v) - 6,)
    np.testing.assert_array_equal(pg[:len(v)], g)
    E = unique_edges(f)[0]
    np.testing.assert_allclose(pg[len(v):], 0.5 * (g[E[:, 0]] + g[E[:, 1]]), rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="faces"):
        rf.prolong_uniform(g[:10], f)


def test_uniform_refine_keeps_volume(template):
    name, v, f, d = template
    r = rf.uniform_refine(v, f, d)
    assert abs(signed_volume(r.vertices, r.faces) / signed_volume(v, f) - 1) < 1e-12
    # the smooth points add volume (the coarse polyhedron lies inside its smooth surface) ...
    free = rf.uniform_refine(v, f, d, keep_volume=False)
    assert 0 < free.relative_volume_change < 0.02
    # ... which the similarity about the volume centroid takes back, defects included
    w, s = r.volume_center, r.volume_scale
    assert s == pytest.approx((1 + free.relative_volume_change) ** (-1 / 3), rel=1e-12)
    np.testing.assert_allclose(r.vertices, w + s * (free.vertices - w), rtol=0, atol=1e-14)


def test_uniform_refine_area_converges_at_second_order():
    """Unit icospheres of 162, 642, 2562 vertices (h 0.30, 0.15, 0.075), refined once: the relative
    area error is 5.2e-3, 1.24e-3, 3.0e-4 (the bases: 1.9e-2, 4.8e-3, 1.2e-3); log-log rate 2.05.
    Repeated refinement of one base converges to its own smooth limit at second order (successive
    area differences fall by 3.9-4.0 per level); that limit is 4.8e-4 from 4 pi for the 162-vertex
    base: refinement cannot add information the coarse mesh lacks."""
    hs, errs = [], []
    for level in (2, 3, 4):
        v, f = icosphere(level)
        r = rf.uniform_refine(v, f, keep_volume=False)
        assert r.n_vertices == 4 * len(v) - 6
        base = abs(surface_area(v, f) / (4 * np.pi) - 1)
        err = abs(surface_area(r.vertices, r.faces) / (4 * np.pi) - 1)
        assert err < 0.35 * base
        hs.append(mean_edge(v, f))
        errs.append(err)
    rate = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert rate == pytest.approx(2.0, abs=0.15)
    # self-convergence of repeated refinement
    v, f = icosphere(2)
    areas = [surface_area(v, f)]
    for _ in range(3):
        r = rf.uniform_refine(v, f, keep_volume=False)
        v, f = r.vertices, r.faces
        areas.append(surface_area(v, f))
    d = np.diff(areas)
    order = np.log2(d[:-1] / d[1:])
    np.testing.assert_allclose(order, 2.0, atol=0.15)
    limit = areas[-1] + d[-1] / 3            # Richardson
    assert abs(limit / (4 * np.pi) - 1) < 1e-3


# ----------------------------------------------------------------------------
# adaptive refinement
# ----------------------------------------------------------------------------
def test_adaptive_reaches_target(adaptive, template):
    """Within a 20,000-vertex budget the 642-vertex templates reach H_edge <= target
    (sphere 0.165 -> <= 0.12, icosahedron 0.420 -> <= 0.3, platelet rim 0.966 -> <= 0.5)."""
    name, r = adaptive
    _, v, f, _ = template
    assert r.reached
    assert r.H_edge_after <= TARGET[name] < r.H_edge_before
    assert rf.resolution_metric(r.vertices, r.faces).H_edge_local == pytest.approx(r.H_edge_after, rel=1e-9)
    assert len(v) < r.n_vertices <= BUDGET
    assert r.n_split == r.n_vertices - len(v)
    assert "reached" in r.message


def test_adaptive_keeps_mesh_valid(adaptive):
    name, r = adaptive
    assert_valid(r.vertices, r.faces)
    assert min_angle_deg(r.vertices, r.faces) > 10.0


def test_adaptive_keeps_volume(adaptive, template):
    name, r = adaptive
    _, v, f, _ = template
    assert abs(signed_volume(r.vertices, r.faces) / signed_volume(v, f) - 1) < 1e-12
    assert abs(r.relative_volume_change) < 1e-12
    assert 0.98 < r.volume_scale < 1.0          # smooth points added volume; it was taken back


def test_adaptive_keeps_defects(adaptive, template):
    """Same vertices, same positions up to the one similarity x -> w + s (x - w); without
    keep_volume bit for bit."""
    name, r = adaptive
    _, v, f, d = template
    assert np.array_equal(r.protected, d)          # no coarsening: indices unchanged
    w, s = r.volume_center, r.volume_scale
    np.testing.assert_allclose(r.vertices[r.protected], w + s * (v[d] - w), rtol=0, atol=1e-14)
    free = rf.refine_adaptive(v, f, d, target=TARGET[name], max_vertices=BUDGET, keep_volume=False)
    assert np.array_equal(free.vertices[free.protected], v[d])
    assert np.array_equal(free.vertices[: len(v)], v)   # splits and flips move no vertex


def test_adaptive_is_deterministic(template):
    name, v, f, d = template
    a = rf.refine_adaptive(v, f, d, target=TARGET[name], max_vertices=BUDGET)
    b = rf.refine_adaptive(v.copy(), f.copy(), d.copy(), target=TARGET[name], max_vertices=BUDGET)
    assert a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()


@pytest.mark.parametrize("budget", [650, 1000, 1500])
def test_adaptive_budget_too_small(budget):
    """The platelet at 642 vertices needs about 2,100 vertices for H_edge <= 0.5: with less the run
    ends reached=False, reports the H_edge it got (lower than the 0.966 it started from), and never
    exceeds the budget."""
    t = make_template("platelet", n_vertices=642)
    v, f, d = t.mesh.vertices, t.mesh.faces, t.defect_vertices
    r = rf.refine_adaptive(v, f, d, target=0.5, max_vertices=budget)
    assert not r.reached
    assert r.n_vertices <= budget
    assert r.H_edge_after > 0.5
    assert r.H_edge_after == pytest.approx(rf.resolution_metric(r.vertices, r.faces).H_edge_local, rel=1e-9)
    assert "budget" in r.message
    assert_valid(r.vertices, r.faces)
    assert abs(signed_volume(r.vertices, r.faces) / signed_volume(v, f) - 1) < 1e-12
    if budget >= 1000:
        assert r.H_edge_after < r.H_edge_before


def test_adaptive_input_over_budget_is_an_error(template):
    name, v, f, d = template
    with pytest.raises(ValueError):
        rf.refine_adaptive(v, f, d, max_vertices=len(v) - 1)


def test_adaptive_already_resolved_is_a_no_op(template):
    name, v, f, d = template
    r = rf.refine_adaptive(v, f, d, target=1.0, max_vertices=len(v))
    assert r.reached and r.passes == 0 and r.n_split == 0
    assert np.array_equal(r.vertices, v) and np.array_equal(r.faces, f)


def pressed_sphere():
    """The 642-vertex sphere template cut flat by the wall z = 0.8 max z: a contact patch whose rim
    is a crease (37 degrees)."""
    t = make_template("sphere", n_vertices=642)
    v = t.mesh.vertices.copy()
    wall = 0.8 * v[:, 2].max()
    v[:, 2] = np.minimum(v[:, 2], wall)
    return v, t.mesh.faces, np.asarray(t.defect_vertices, np.int64), wall


def test_adaptive_spike_does_not_converge():
    """At a spike on a kept vertex (one sphere vertex pulled out to 1.6 R, protected) |H| grows like
    1/edge, so |H| x edge stays put: the run stops on its own, far below a 400,000-vertex budget,
    reached=False."""
    t = make_template("sphere", n_vertices=642)
    v = t.mesh.vertices.copy()
    v[0] *= 1.6
    r = rf.refine_adaptive(v, t.mesh.faces, np.array([0]), target=0.12, max_vertices=400_000)
    assert not r.reached
    assert r.n_vertices < 20_000
    assert "not converging" in r.message
    assert r.H_edge_after > 1.0
    assert_valid(r.vertices, r.faces)


def test_adaptive_contact_line_leaves_the_wall_tangentially():
    """New points on edges leaving the wall follow a surface tangent to it (the droplet is pressed on
    the wall): the pressed sphere's 37-degree contact rim is rounded off and refinement converges to a
    target of 0.12, wall vertices on the wall and nothing above it; the platelet template pressed on
    the wall resolves to 0.3 at the same count as away from it (plain midpoints on those edges kept the
    rim a crease: 16,381 vertices and not converging)."""
    v, f, d, wall = pressed_sphere()
    r = rf.refine_adaptive(v, f, d, target=0.12, max_vertices=400_000, wall_z=wall)
    assert r.reached and r.n_vertices < 20_000
    V = np.asarray(r.vertices)
    assert V[:, 2].max() <= wall and np.sum(V[:, 2] == wall) > np.sum(v[:, 2] == wall)
    assert_valid(r.vertices, r.faces)
    p = make_template("platelet", n_vertices=642)
    pv, pf, pd = p.mesh.vertices, p.mesh.faces, np.asarray(p.defect_vertices, np.int64)
    top = float(pv[:, 2].max())
    free = rf.refine_adaptive(pv, pf, pd, target=0.3, max_vertices=16384)
    pressed = rf.refine_adaptive(pv, pf, pd, target=0.3, max_vertices=16384, wall_z=top)
    assert free.reached and pressed.reached
    assert abs(pressed.n_vertices - free.n_vertices) < 0.01 * free.n_vertices
    assert np.asarray(pressed.vertices)[:, 2].max() <= top


def test_adaptive_smooths_an_input_crease_off_the_wall():
    """Away from a wall the surface-following points round an input crease off (a cube's edges
    bulge outward), so even the cube meets the target: the refinement interpolates a smooth
    surface through the input vertices; it does not keep sharp features."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0)).subdivide().subdivide()
    v = np.array(box.vertices, dtype=np.float64)
    f = np.array(box.faces, dtype=np.int64)
    r = rf.refine_adaptive(v, f, None, target=0.3, max_vertices=50_000)
    assert r.reached
    assert_valid(r.vertices, r.faces)


def test_adaptive_wall_contact_stays_on_wall():
    """A sphere pressed flat against the wall z = wall_z: every wall vertex stays exactly on the
    wall (z == wall_z, also after the volume similarity centred on the wall), new points on the
    contact patch lie on it, nothing goes above it."""
    v, f, d, wall = pressed_sphere()
    on = np.flatnonzero(v[:, 2] == wall)
    assert len(on) > 20
    for kw in ({}, {"smoothing_iterations": 2}):
        r = rf.refine_adaptive(v, f, d, target=0.12, max_vertices=3000, wall_z=wall, **kw)
        assert_valid(r.vertices, r.faces)
        assert r.vertices[:, 2].max() <= wall
        assert np.all(r.vertices[r.old_to_new[on], 2] == wall)
        # new vertices inside the contact patch (both neighbours-to-be on the wall) are on it
        new_on = np.flatnonzero(r.vertices[:, 2] == wall)
        assert len(new_on) > len(on)
        assert r.volume_center[2] == wall
        assert abs(signed_volume(r.vertices, r.faces) / signed_volume(v, f) - 1) < 1e-12
    r = rf.uniform_refine(v, f, wall_z=wall)
    assert r.vertices[:, 2].max() <= wall
    assert np.all(r.vertices[on, 2] == wall)


def test_adaptive_smoothing_keeps_defects_fixed(template):
    name, v, f, d = template
    r = rf.refine_adaptive(v, f, d, target=TARGET[name], max_vertices=BUDGET, smoothing_iterations=2,
                           keep_volume=False)
    assert_valid(r.vertices, r.faces)
    assert np.array_equal(r.vertices[r.protected], v[d])


# ----------------------------------------------------------------------------
# coarsening
# ----------------------------------------------------------------------------
def test_coarsen_where_flat_keeps_defects_and_angles():
    """The platelet refined 1-to-4 (2,562 vertices), then coarsened where flat back to the 642-mesh's
    longest edge: hundreds of collapses, all on the flat hexagons (|H| tiny), none of the 8 defects
    (two of them in the middle of the flat faces) removed or moved; no angle below
    min(20 deg, the input's smallest); then refinement meets the target again."""
    t = make_template("platelet", n_vertices=642)
    v0, f0, d0 = t.mesh.vertices, t.mesh.faces, np.asarray(t.defect_vertices, np.int64)
    u = rf.uniform_refine(v0, f0, d0)
    v, f, d = u.vertices, u.faces, u.protected
    lmax = rf.resolution_metric(v0, f0).lengths.max()
    H = rf.resolution_metric(v, f).H
    v2, f2, o2n, nc, nf = rf.coarsen_flat(v, f, d, below=0.05, max_edge=lmax)
    assert nc > 200
    assert len(v2) == len(v) - nc
    assert_valid(v2, f2)
    assert np.all(o2n[d] >= 0)
    assert np.array_equal(v2[o2n[d]], v[d])
    removed = o2n < 0
    assert np.all(np.abs(H[removed]) * lmax < 0.05)
    assert min_angle_deg(v2, f2) >= min(20.0, min_angle_deg(v, f)) - 1e-9
    r = rf.refine_adaptive(v, f, d, target=0.5, max_vertices=BUDGET, coarsen_below=0.05,
                           coarsen_max_edge=lmax)
    assert r.reached and r.n_collapsed == nc
    assert_valid(r.vertices, r.faces)
    np.testing.assert_allclose(r.vertices[r.protected], r.volume_center + r.volume_scale * (v[d] - r.volume_center),
                               rtol=0, atol=1e-14)
    assert abs(signed_volume(r.vertices, r.faces) / signed_volume(v, f) - 1) < 1e-12
    plain = rf.refine_adaptive(v, f, d, target=0.5, max_vertices=BUDGET)
    assert r.n_vertices < plain.n_vertices


def test_coarsen_nothing_flat_is_identity():
    v, f = icosphere(3)
    v2, f2, o2n, nc, nf = rf.coarsen_flat(v, f, None, below=0.05)
    assert nc == 0 and v2 is v or np.array_equal(v2, v)
    assert np.array_equal(o2n, np.arange(len(v)))


def test_restore_volume_exact_and_on_wall():
    rng = np.random.default_rng(5)
    v, f = icosphere(2)
    v = v * (1 + 0.05 * rng.random((len(v), 1)))
    for wall in (None, float(v[:, 2].max())):
        w2, s, c = rf.restore_volume(v, f, 3.0, wall_z=wall)
        assert abs(signed_volume(w2, f) / 3.0 - 1) < 1e-14
        if wall is not None:
            assert c[2] == wall and w2[:, 2].max() == pytest.approx(wall, abs=1e-15)


def crowd_towards(v, c, s=0.02, rho=1.2):
    """Unit-sphere vertices ``v`` pulled towards the point ``c`` along the sphere (a radial map with gain
    ``s + (1 - s) (d / rho)^3``, the identity beyond ``rho``): a crowd like the one normal motion leaves at a
    contracting rim, on a surface whose |H| is 1 everywhere."""
    t = np.clip(np.linalg.norm(v - c, axis=1) / rho, 0.0, 1.0)
    w = c + (v - c) * (s + (1.0 - s) * t ** 3)[:, None]
    return w / np.linalg.norm(w, axis=1)[:, None]


def _crowded_sphere(level=3):
    """An icosphere crowded towards its vertex 0 (:func:`crowd_towards`)."""
    v, f = icosphere(level)
    return crowd_towards(v, v[0]), f


def test_collapse_crowded_removes_the_crowd_and_nothing_else():
    """The crowded icosphere (642 v; 95 edges below 0.02 R, the shortest 0.003 R, where 0.19 R is allowed):
    the crowd is collapsed, onto the protected centre where it touches it; vertices beyond the crowd keep their
    positions; the mesh stays closed and manifold, no new edge exceeds the allowance, the volume moves by
    less than 1 %."""
    v, f = _crowded_sphere()
    allow = np.full(len(v), np.mean(rf.resolution_metric(*icosphere(3)).lengths))
    edges = unique_edges(f)[0]
    L = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    crowded = L < 0.125 * allow[0]
    assert crowded.sum() == 95
    v2, f2, o2n, nc, nf = rf.collapse_crowded(v, f, [0], allowance=allow, factor=0.125)
    assert nc > 20 and len(v2) == len(v) - nc
    assert_valid(v2, f2)
    e2 = unique_edges(f2)[0]
    L2 = np.linalg.norm(v2[e2[:, 0]] - v2[e2[:, 1]], axis=1)
    assert L2.min() >= 0.125 * allow[0] * 0.5           # within the grouping's factor of 2
    assert L2.max() <= max(L.max(), allow[0]) + 1e-12
    assert o2n[0] >= 0 and np.array_equal(v2[o2n[0]], v[0])
    far = np.linalg.norm(v - v[0], axis=1) > 1.2
    assert np.all(o2n[far] >= 0) and np.array_equal(v2[o2n[far]], v[far])
    assert abs(signed_volume(v2, f2) / signed_volume(v, f) - 1) < 0.01


def test_collapse_crowded_leaves_a_mesh_that_is_not_crowded_alone():
    v, f = icosphere(3)
    v2, f2, o2n, nc, nf = rf.collapse_crowded(v, f, None, allowance=np.full(len(v), 0.2))
    assert nc == 0 and nf == 0 and np.array_equal(v2, v) and np.array_equal(f2, f)
    assert np.array_equal(o2n, np.arange(len(v)))


@pytest.mark.parametrize("kwargs, match", [({"allowance": np.ones(3)}, "one value per vertex"),
                                           ({"allowance": np.ones(642), "factor": 0.5}, "factor")])
def test_collapse_crowded_bad_input(kwargs, match):
    v, f = icosphere(3)
    with pytest.raises(ValueError, match=match):
        rf.collapse_crowded(v, f, None, **kwargs)
