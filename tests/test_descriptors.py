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
