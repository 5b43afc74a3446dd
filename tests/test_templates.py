"""Templates of Table 1: analytic sphere values, Steiner closed forms, defects, orientation."""
import numpy as np
import pytest

from relax.mesh import geometry as g
from relax.mesh.defects import snap_to_vertices
from shapes import rounding as rnd
from shapes import templates as tp
from shapes.defects import icosahedral_defects, platelet_defects

NS = (642, 2562, 10242)
V0 = 4.0 * np.pi / 3.0
_CACHE = {}


def build(name, n):
    key = (name, n)
    if key not in _CACHE:
        _CACHE[key] = tp.make_template(name, n_vertices=n)
    return _CACHE[key]


def energies(t):
    v, f = t.mesh.vertices, t.mesh.faces
    A = g.mixed_voronoi_areas(v, f)
    H = g.mean_curvature(v, f, A)
    return {
        "E_W": 2.0 * np.sum(H * H * A),
        "E_H": 4.0 * np.sum(H * A),
        "E_H_edges": 4.0 * g.integrated_mean_curvature_edges(v, f),
        "E_C": g.surface_area(v, f),
        "E_G": g.buoyancy_integral(v, f),
    }


def rate(ns, errs):
    """Convergence order p in |err| ~ h^p with h ~ n^(-1/2)."""
    slope = np.polyfit(np.log(np.asarray(ns, float)), np.log(np.abs(errs)), 1)[0]
    return -2.0 * slope


SPHERE_EXACT = {"E_W": 8 * np.pi, "E_H": 16 * np.pi, "E_H_edges": 16 * np.pi, "E_C": 4 * np.pi, "E_G": V0}


@pytest.mark.parametrize("key", sorted(SPHERE_EXACT))
def test_sphere_analytic_and_rate(key):
    errs = [energies(build("sphere", n))[key] / SPHERE_EXACT[key] - 1 for n in NS]
    assert abs(errs[-1]) < 3e-3
    assert abs(errs[2]) < abs(errs[1]) < abs(errs[0])
    assert rate(NS, errs) > 1.7   # second order


# (key, minimum fitted order, tolerance at 10242 vertices)
ROUNDED_CHECKS = [
    ("E_C", 1.5, 5e-4),
    ("E_G", 1.5, 1e-3),
    ("E_H_edges", 1.5, 1e-3),
    ("E_H", 1.2, 3e-3),
    ("E_W", 0.7, 9e-2),        # first order: curvature jumps at the face/rim junctions
]


@pytest.mark.parametrize("name", ["icosahedron", "platelet"])
@pytest.mark.parametrize("key,p_min,tol", ROUNDED_CHECKS)
def test_rounded_converge_to_steiner(name, key, p_min, tol):
    st = build(name, NS[0]).meta["steiner"]
    exact = st["E_H"] if key == "E_H_edges" else st[key]
    errs = [energies(build(name, n))[key] / exact - 1 for n in NS]
    assert abs(errs[-1]) < tol
    if name == "platelet" and key == "E_H":
        # at 642 vertices the platelet rim (diameter 0.23) is narrower than an edge, and the
        # signed sum H A is small there by cancellation (-0.4 %); asymptotic from 2562 on
        assert abs(errs[2]) < abs(errs[1]) and abs(errs[2]) < abs(errs[0])
        assert rate(NS[1:], errs[1:]) > p_min
        return
    assert abs(errs[2]) < abs(errs[1]) < abs(errs[0])
    assert rate(NS, errs) > p_min


@pytest.mark.parametrize("name", tp.TEMPLATE_NAMES)
def test_volume_orientation_centre(name):
    t = build(name, 2562)
    v, f = t.mesh.vertices, t.mesh.faces
    assert abs(g.enclosed_volume(v, f) / V0 - 1) < 1e-10
    assert g.face_areas(v, f).min() > 0
    # outward: area-weighted normals point away from the centre
    n = g.face_normals(v, f)
    assert np.all(np.einsum("ij,ij->i", n, v[f].mean(axis=1)) > 0)
    assert np.abs(v.mean(axis=0)).max() < 1e-2
    if name != "sphere":
        st = t.meta["steiner"]
        top = v[:, 2] > v[:, 2].max() - 1e-9
        assert top.sum() >= 10                       # a flat face against the wall
        assert abs(v[:, 2].max() - st["z_top"]) < 5e-3
        assert abs(v[:, 2].min() + v[:, 2].max()) < 1e-5   # z -> -z symmetric extent
        nt = n[np.all(top[f], axis=1)]
        assert len(nt) > 0 and np.allclose(nt, [0, 0, 1], atol=1e-9)


def test_icosahedron_core_orientation():
    v = rnd.icosahedron_core(tp.ICOSAHEDRON_ROUNDING)["vertices"]
    top = v[np.isclose(v[:, 2], v[:, 2].max())]
    assert len(top) == 3                                  # a face normal to +z
    k = np.argmax(top[:, 1])
    assert abs(top[k, 0]) < 1e-12 and top[k, 1] > 0      # its corner along +y
    assert np.allclose(np.sort(v[:, 2]), -np.sort(v[:, 2])[::-1])


def test_vertices_on_offset_surface():
    for name in ("icosahedron", "platelet"):
        t = build(name, 2562)
        core = (rnd.icosahedron_core(t.meta["rounding"]) if name == "icosahedron"
                else rnd.prism_core(t.meta["rounding"], t.meta["aspect"]))
        x = t.mesh.vertices / t.meta["mesh_scale"] + np.asarray(t.meta["centroid_shift"])
        _, d, _ = rnd.closest_point_convex(x, core["vertices"], core["faces"])
        assert np.abs(d - t.meta["rounding"]).max() < 1e-12
        assert abs(t.meta["mesh_scale"] - 1) < 5e-3


@pytest.mark.parametrize("name,q,qoff,k", [("sphere", 12, 0, 32), ("icosahedron", 12, 0, 32), ("platelet", 12, 0, 8)])
def test_defect_charges_and_snapping(name, q, qoff, k):
    t = build(name, 2562)
    d = t.defects
    assert len(d) == k and len(t.defect_vertices) == k
    assert np.isclose(d.q.sum(), q) and abs(d.q_off.sum() - qoff) < 1e-12
    assert np.allclose(d.core, 0.04)
    assert np.array_equal(t.defect_vertices, snap_to_vertices(d.positions, t.mesh.vertices, center=np.zeros(3)))
    assert len(np.unique(t.defect_vertices)) == k
    assert t.meta["snap_distance_max"] < t.meta["quality"]["edge_max"]


def test_defect_layouts_exact():
    d = icosahedral_defects()
    assert np.allclose(np.linalg.norm(d.positions[:12], axis=1), np.linalg.norm(d.positions[0]))
    assert np.allclose(d.q_off[12:], 0.6) and np.allclose(d.q_off[:12], -1)
    p = platelet_defects(0.1)
    assert np.allclose(p.positions[:6, 2], 0) and np.allclose(p.positions[6:, :2], 0)
    assert np.allclose(p.q, [2] * 6 + [0, 0]) and np.allclose(p.q_off, [-1] * 6 + [3, 3])
    assert np.isclose(p.positions[0, 0], 2.526, atol=1e-3) and np.isclose(p.positions[6, 2], 0.2526 / 2, atol=1e-4)


def test_sphere_disclinations_on_fivefold_vertices():
    t = build("sphere", 2562)
    val = np.bincount(t.mesh.faces.ravel())
    dv = t.defect_vertices[:12]
    assert np.all(val[dv] == 5) and np.sum(val == 5) == 12
    d = t.mesh.vertices[dv] / np.linalg.norm(t.mesh.vertices[dv], axis=1)[:, None]
    p = t.defects.positions[:12] / np.linalg.norm(t.defects.positions[:12], axis=1)[:, None]
    assert np.allclose(d, p, atol=1e-12)


@pytest.mark.parametrize("name,bound", [("sphere", 0.0), ("icosahedron", 0.01), ("platelet", 0.02)])
def test_obtuse_fraction(name, bound):
    t = build(name, 10242)
    assert t.meta["obtuse_fraction"] <= bound
    assert t.meta["quality"]["min_angle_deg"] > (40 if name != "platelet" else 25)


# coarse-to-fine platelet meshing: (vertices, max obtuse fraction, min angle in degrees)
@pytest.mark.parametrize("n,obtuse,angle", [(642, 0.10, 25.0), (2562, 0.04, 25.0)])
def test_platelet_quality_coarse(n, obtuse, angle):
    q = build("platelet", n).meta["quality"]
    assert q["obtuse_fraction"] <= obtuse and q["min_angle_deg"] > angle
    assert q["grading"] < 2.0


# Table 1 of the paper (R = 1) and the sphere's analytic values
TABLE1 = {
    "sphere": {"E_W": 25.4, "E_C": 12.6, "E_G": 4.19},
    "icosahedron": {"E_W": 49.2, "E_C": 12.9, "E_G": 4.00},
    "platelet": {"E_W": 209.6, "E_C": 34.6, "E_G": 0.555},
}
# tolerance against Table 1 at 40,962 vertices: 2 % except the platelet's E_W, whose stated
# residual (shapes.templates docstring) is < 0.01 % at the calibration; 0.5 % leaves room
# for round-off in the mesher across platforms
MUST_SHOW_TOL = {"sphere": {"E_W": 0.02, "E_C": 0.02, "E_G": 0.02},
                 "icosahedron": {"E_W": 0.02, "E_C": 0.02, "E_G": 0.02},
                 "platelet": {"E_W": 0.005, "E_C": 0.02, "E_G": 0.02}}


@pytest.mark.slow
@pytest.mark.parametrize("name", tp.TEMPLATE_NAMES)
def test_must_show_table1_at_40962(name):
    from relax.tables.table1 import table_row

    t = build(name, 40962)
    assert t.mesh.n_vertices == 40962
    row = table_row(t.mesh.vertices, t.mesh.faces)
    for k, ref in TABLE1[name].items():
        assert abs(row[k] / ref - 1) < MUST_SHOW_TOL[name][k], (name, k, row[k], ref)
    if name == "sphere":
        for k, ref in (("E_W", 8 * np.pi), ("E_C", 4 * np.pi), ("E_G", V0)):
            assert abs(row[k] / ref - 1) < 0.02
    else:
        # the mesh values agree with the closed forms except for E_W (first order)
        st = t.meta["steiner"]
        assert abs(row["E_C"] / st["E_C"] - 1) < 1e-3 and abs(row["E_G"] / st["E_G"] - 1) < 1e-3
    q = t.meta["quality"]
    assert q["min_angle_deg"] > 20 and q["obtuse_fraction"] < 0.01


def test_steiner_closed_forms():
    # sphere limit of the icosahedron family and exact volume normalisation
    c = rnd.icosahedron_core(0.999)
    assert abs(c["steiner"]["V"] / V0 - 1) < 1e-12
    assert abs(c["steiner"]["E_W"] - 8 * np.pi) / (8 * np.pi) < 0.01
    c = rnd.icosahedron_core(0.35)      # SPEC: E_W ~ 49.5, E_C ~ 12.96, E_G ~ 3.96
    assert abs(c["steiner"]["E_W"] - 49.79) < 0.01 and abs(c["steiner"]["E_C"] - 12.961) < 1e-3
    assert abs(c["steiner"]["E_G"] - 3.9616) < 1e-4 and abs(c["edge"] - 0.788) < 1e-3
    # closed-form optimum of the platelet family (step 1 of scripts/calibrate_templates.py)
    p = rnd.prism_core(0.12062, 0.10648)
    assert abs(p["steiner"]["V"] / V0 - 1) < 1e-12
    for k, ref in (("E_W", 209.6), ("E_C", 34.6), ("E_G", 0.555)):
        assert abs(p["steiner"][k] / ref - 1) < 2e-3
    # the defaults are fitted on the 40,962-vertex meshes: their closed-form E_W lies above
    # Table 1 by the mesh's first-order deficit, E_C and E_G stay close
    p = rnd.prism_core(tp.PLATELET_ROUNDING, tp.PLATELET_ASPECT)
    assert abs(p["steiner"]["V"] / V0 - 1) < 1e-12
    assert 0.03 < p["steiner"]["E_W"] / 209.6 - 1 < 0.05
    for k, ref in (("E_C", 34.6), ("E_G", 0.555)):
        assert abs(p["steiner"][k] / ref - 1) < 3e-3
    c = rnd.icosahedron_core(tp.ICOSAHEDRON_ROUNDING)["steiner"]
    assert 0.01 < c["E_W"] / 49.2 - 1 < 0.03
    assert abs(c["E_C"] / 12.9 - 1) < 0.01 and abs(c["E_G"] / 4.0 - 1) < 0.015
    # flat-hexagon limit: E_G = V * rho exactly
    rmax = rnd._max_prism_rho(0.1, V0)
    f = rnd.prism_core(rmax * (1 - 1e-13), 0.1)
    assert f["flat"] and abs(f["steiner"]["E_G"] - V0 * rmax) < 1e-9


def test_closest_point_box(seed=0):
    rng = np.random.default_rng(seed)
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    from scipy.spatial import ConvexHull

    hull = ConvexHull(v)
    f = hull.simplices.copy()
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", cr, v[f].mean(1)) < 0
    f[flip] = f[flip][:, ::-1]
    p = rng.uniform(-3, 3, size=(2000, 3))
    q, d, n = rnd.closest_point_convex(p, v, f)
    outside = np.any(np.abs(p) > 1, axis=1)
    ref = np.clip(p, -1, 1)
    assert np.allclose(q[outside], ref[outside], atol=1e-12)
    assert np.allclose(d[outside], np.linalg.norm(p - ref, axis=1)[outside], atol=1e-12)
    assert np.all(d[~outside] <= 0)
    assert np.allclose(-d[~outside], (1 - np.abs(p[~outside])).min(axis=1), atol=1e-12)
    x, nn = rnd.offset_project(p, v, f, 0.3)
    _, d2, _ = rnd.closest_point_convex(x[outside], v, f)
    assert np.allclose(d2, 0.3, atol=1e-12)


def test_subdivision_levels():
    assert [rnd.subdivision_level(n) for n in (12, 42, 162, 642, 2562, 10242, 40962)] == [0, 1, 2, 3, 4, 5, 6]
    assert rnd.subdivision_level(1000) is None and rnd.subdivision_level(82) is None


def test_fibonacci_count():
    t = tp.sphere(n_vertices=1000)
    assert t.mesh.n_vertices == 1000 and t.meta["level"] is None
    assert abs(t.mesh.volume / V0 - 1) < 1e-10


@pytest.mark.parametrize("kw", [
    {"name": "cube"}, {"name": 3},
    {"name": "sphere", "n_vertices": -5}, {"name": "sphere", "n_vertices": 100},
    {"name": "sphere", "n_vertices": 3.5}, {"name": "sphere", "n_vertices": True},
    {"name": "sphere", "n_vertices": "642"}, {"name": "sphere", "rounding": 0.3},
    {"name": "icosahedron", "rounding": -0.1}, {"name": "icosahedron", "rounding": 1.0},
    {"name": "icosahedron", "rounding": float("nan")}, {"name": "icosahedron", "rounding": "big"},
    {"name": "platelet", "rounding": 0.2, "aspect": 0.1}, {"name": "platelet", "aspect": 0.0},
    {"name": "platelet", "rounding": 0.0}, {"name": "icosahedron", "core": -1.0},
])
def test_bad_inputs(kw):
    kw = dict(kw)
    name = kw.pop("name")
    kw.setdefault("n_vertices", 642)
    with pytest.raises(ValueError):
        tp.make_template(name, **kw)


def test_template_meta_records_parameters():
    t = build("platelet", 642)
    m = t.meta
    for k in ("rounding", "rounding_before_scaling", "side", "height", "side_before_scaling",
              "height_before_scaling", "level", "n_vertices", "obtuse_fraction", "quality"):
        assert k in m
    assert m["level"] == 3 and m["n_vertices"] == 642
    assert np.isclose(m["height"] / m["side"], m["aspect"])
    assert np.isclose(m["rounding"] / m["rounding_before_scaling"], m["side"] / m["side_before_scaling"])
    ti = build("icosahedron", 642)
    assert 0 < ti.meta["rounding_before_scaling"] < ti.meta["rounding"]


def test_geodesic_sphere_counts_and_validity():
    from relax.mesh import Mesh
    from shapes.polyhedra import geodesic_sphere

    for nu in (1, 2, 3, 6):
        v, f = geodesic_sphere(nu)
        assert len(v) == 10 * nu**2 + 2 and len(f) == 20 * nu**2
        m = Mesh(v, f)                      # closed, manifold, consistently oriented, one component
        assert not m.flipped
        assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    with pytest.raises(ValueError, match="positive integer"):
        geodesic_sphere(0)


def test_a_template_in_place_of_its_name_gets_a_short_clear_error():
    from shapes.templates import TemplateError, make_template

    t = make_template("sphere", n_vertices=642)
    with pytest.raises(TemplateError) as info:
        make_template(t, n_vertices=642)
    msg = str(info.value)
    assert "must be a string" in msg and "'sphere' template: pass its name" in msg and len(msg) < 200
    with pytest.raises(TemplateError, match="unknown template 'cube'"):
        make_template("cube")
