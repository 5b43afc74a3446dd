"""Shape analysis (relax.mesh.descriptors): facets, convex-hull deficit, principal moments, shape classes."""
import numpy as np
import pytest
import trimesh

from relax.mesh import geometry as geo
from relax.mesh.descriptors import (ANALYSIS_KEYS, classify_shape, facet_groups, hull_deficit, principal_inertia,
                                    shape_descriptors)


def _template(name, n):
    from shapes.templates import make_template

    t = make_template(name, n_vertices=n)
    return np.array(t.mesh.vertices), np.array(t.mesh.faces)


@pytest.mark.parametrize("n", [2562, 10242])
@pytest.mark.parametrize("name, facets, family", [("icosahedron", 20, "icosahedral"), ("platelet", 2, "platelet"),
                                                  ("sphere", 0, "sphere-like")])
def test_template_facets_and_classes(name, n, facets, family):
    v, f = _template(name, n)
    d = shape_descriptors(v, f)
    assert d["facet_count"] == facets
    assert classify_shape(d) == family
    assert set(ANALYSIS_KEYS) <= set(d)
    if name == "icosahedron":     # the 20 faces are exactly what trimesh calls the coplanar groups
        groups, frac = facet_groups(v, f)
        m = trimesh.Trimesh(v, f, process=False)
        area = m.area_faces
        theirs = sorted(tuple(np.sort(g)) for g in m.facets if area[g].sum() > 0.005 * area.sum())
        assert sorted(map(tuple, groups)) == theirs
        assert d["facet_fraction"] == pytest.approx(sum(area[g].sum() for g in groups) / area.sum(), rel=1e-12)
        assert 0.3 < d["facet_fraction"] < 0.45 and len(set(np.round(frac, 6))) == 1   # 20 equal faces
    if name == "platelet":        # the two hexagons, one up, one down, most of the area
        groups, frac = facet_groups(v, f)
        normals = trimesh.Trimesh(v, f, process=False).face_normals
        assert sorted(normals[g].mean(axis=0)[2] for g in groups) == pytest.approx([-1.0, 1.0], abs=1e-4)
        assert frac.sum() > 0.8


def test_principal_moments_of_a_box_and_of_the_templates():
    a, b, c = 1.0, 2.0, 3.0
    box = trimesh.creation.box((a, b, c))
    V = a * b * c
    want = sorted([V * (b * b + c * c) / 12, V * (a * a + c * c) / 12, V * (a * a + b * b) / 12])
    assert principal_inertia(box.vertices, box.faces) == pytest.approx(want, rel=1e-12)
    v, f = _template("platelet", 2562)       # against trimesh's mass properties
    assert principal_inertia(v, f) == pytest.approx(trimesh.Trimesh(v, f, process=False).principal_inertia_components,
                                                    rel=1e-10)
    d = shape_descriptors(*_template("sphere", 10242))
    assert [d[f"inertia_{k}"] for k in (1, 2, 3)] == pytest.approx([0.4] * 3, rel=2e-3)     # the ball: 2/5 V R^2


def test_hull_deficit_of_convex_and_dented_shapes():
    from scipy.spatial import ConvexHull

    v, f = _template("sphere", 2562)
    assert hull_deficit(v, f) == 0.0
    dented = v.copy()
    k = int(np.argmax(v[:, 2]))
    dented[k] *= 0.7                          # one vertex pushed in: the hull of the others is the shape's hull
    want = 1.0 - geo.enclosed_volume(dented, f) / ConvexHull(np.delete(v, k, axis=0)).volume
    assert hull_deficit(dented, f) == pytest.approx(want, rel=1e-9)
    assert 0 < want < 1e-3


def test_a_round_shape_with_facets_is_not_sphere_like():
    d = {"height_width": 1.0, "asphericity": 0.0, "area_ratio": 1.005, "flat_fraction": 0.05, "facet_fraction": 0.0}
    assert classify_shape(d) == "sphere-like"
    assert classify_shape(dict(d, facet_fraction=0.3)) == "icosahedral"


def test_the_relaxer_check_skips_the_analysis():
    v, f = _template("sphere", 642)
    d = shape_descriptors(v, f, analysis=False)
    assert not set(ANALYSIS_KEYS) & set(d)
    assert {k: d[k] for k in d} == {k: shape_descriptors(v, f)[k] for k in d}


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
@pytest.mark.parametrize("dent", [0.0, 0.05])
def test_compiled_analysis_matches_the_numpy_definitions(name, dent):
    """The compiled face and edge pass of the shape analysis gives the facets of facet_groups, the moments of
    principal_inertia and the hull deficit of hull_deficit (numpy, qhull), on the templates and on the
    templates with a dent pushed in (not convex: the hull is taken)."""
    from relax.mesh.descriptors import _analysis
    from shapes.templates import make_template

    t = make_template(name, n_vertices=2562)
    X, F = np.array(t.mesh.vertices), np.asarray(t.mesh.faces, np.int64)
    if dent:
        d = np.linalg.norm(X - X[0], axis=1)
        X = X - dent * np.exp(-(d / 0.3) ** 2)[:, None] * X / np.linalg.norm(X, axis=1)[:, None]
    V = geo.enclosed_volume(X, F)
    R = geo.equivalent_radius(V)
    got = _analysis(X, F, V, R)
    groups, frac = facet_groups(X, F)
    assert got["facet_count"] == len(groups)
    assert got["facet_fraction"] == pytest.approx(float(frac.sum()), rel=1e-12, abs=1e-15)
    ref = principal_inertia(X, F) / (V * R ** 2)
    np.testing.assert_allclose([got["inertia_1"], got["inertia_2"], got["inertia_3"]], ref, rtol=1e-10)
    assert got["hull_deficit"] == pytest.approx(hull_deficit(X, F), rel=1e-12, abs=1e-15)
    if dent:
        assert got["hull_deficit"] > 0.0           # the dent folds inward: the hull was taken


def _spread_reference(v, f, areas, H, R):
    """The vertex descriptors the numpy way (the definitions of the module docstring)."""
    A = areas.sum()
    c = (areas[:, None] * v).sum(0) / A
    d = v - c
    G = (areas[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / A
    lam = np.linalg.eigvalsh(G)
    asph = 1 - 3 * (lam[0] * lam[1] + lam[1] * lam[2] + lam[2] * lam[0]) / lam.sum() ** 2
    xy = v[:, :2] - v[:, :2].mean(0)
    ang = np.linspace(0, np.pi, 36, endpoint=False)
    proj = xy @ np.stack([np.cos(ang), np.sin(ang)])
    width = (proj.max(0) - proj.min(0)).max()
    edge = np.mean(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1))
    return {"area": A, "asphericity": max(asph, 0.0), "height_width": np.ptp(v[:, 2]) / width,
            "max_abs_H": np.abs(H).max() * R, "flat_fraction": areas[np.abs(H) * R < 0.25].sum() / A,
            "H_edge": np.abs(H).max() * edge}


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_compiled_vertex_descriptors_match_numpy(name):
    """shape_descriptors' compiled vertex pass gives the numpy definitions' values (to rounding), on the
    templates and on a randomly jittered copy."""
    from relax.mesh.descriptors import shape_descriptors
    from shapes.templates import make_template

    t = make_template(name, n_vertices=2562)
    X, F = np.array(t.mesh.vertices), np.asarray(t.mesh.faces, np.int64)
    for P in (X, X + 0.003 * np.random.default_rng(8).standard_normal(X.shape)):
        d = shape_descriptors(P, F, analysis=False)
        areas = geo.mixed_voronoi_areas(P, F)
        ref = _spread_reference(P, F, areas, geo.mean_curvature(P, F, areas=areas), d["R"])
        for k, x in ref.items():
            assert d[k] == pytest.approx(float(x), rel=1e-12, abs=1e-14), k
