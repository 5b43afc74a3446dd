"""Resolved minima: Richardson extrapolation against the known answer (3 pi), the measured order, options."""
import numpy as np
import pytest

from relax.energy.total import Parameters
from relax.workflows.resolved import ORDERS, ResolveOptions, extrapolate, resolved_minimum

THREE_PI = 3.0 * np.pi
SPHERE_POINT = Parameters(0.5, 3.0, 0.0, 0.0)     # the sphere is the minimum, E = 3 pi (SPEC section 6)


def test_extrapolate_is_richardson():
    """E(h) = E0 + c h^2 exactly: two levels give E0 back, and the error bar is the fine level's error."""
    E0, c = 2.5, 0.7
    Ec, Ef = E0 + c * 0.2 ** 2, E0 + c * 0.1 ** 2
    ext, err = extrapolate(Ec, Ef, 0.2, 0.1, 2.0)
    assert ext == pytest.approx(E0, rel=1e-14)
    assert err == pytest.approx(c * 0.1 ** 2, rel=1e-12)
    ext1, _ = extrapolate(Ec, Ef, 0.2, 0.1, 1.0)      # the wrong order gives a different limit
    assert abs(ext1 - E0) > 1e-3


@pytest.fixture(scope="module", params=["sphere", "icosahedron"])
def sphere_row(request):
    row = resolved_minimum(request.param, SPHERE_POINT, ResolveOptions(vertices=642, max_vertices=2562))
    return request.param, row


def test_relaxed_sphere_extrapolates_to_three_pi(sphere_row):
    """Issue 9: from 642 and 2,562 vertices the extrapolated energy is 3 pi within 0.05 %, and the
    error bar covers the true error of the fine level and of the extrapolated value."""
    name, row = sphere_row
    assert row["status"] == "minimum", row["message"]
    assert row["lambda_min"] > 0
    assert row["vertices_fine"] >= 2562
    assert abs(row["E_extrapolated"] / THREE_PI - 1.0) < 5e-4
    assert abs(row["E_relaxed_fine"] - THREE_PI) <= 1.5 * row["E_error"]
    assert abs(row["E_extrapolated"] - THREE_PI) <= row["E_error"]
    assert row["class"] == "sphere-like"
    assert row["flags"] == ""


def test_sphere_like_order_is_the_measured_one(sphere_row):
    """The order ORDERS uses for the sphere-like family is what the errors against 3 pi show:
    log(e_642 / e_2562) / log(h_642 / h_2562) within 0.25 of it (measured 2.0; 40,962 vertices: 2.0)."""
    name, row = sphere_row
    e_c = abs(row["E_relaxed"] - THREE_PI)
    e_f = abs(row["E_relaxed_fine"] - THREE_PI)
    # the levels are one uniform subdivision apart: h halves
    p = np.log(e_c / e_f) / np.log(2.0)
    assert p == pytest.approx(ORDERS["sphere-like"], abs=0.25), (name, e_c, e_f)


@pytest.mark.parametrize("name", ["sphere", "icosahedron"])
def test_the_fine_level_eigensolver_starts_from_the_coarse_modes(name):
    """The coarse level's block carried onto its subdivision (subdivided_modes) starts the fine level's
    eigensolver: the same lowest eigenvalue (within the two residual bounds, both near the sphere's 19 of
    SPEC section 6), in fewer iterations and Hessian products than a random start; the shape and energy are
    the same to the last digit (the start only changes the certificate)."""
    from relax.optimize import relax_droplet, subdivide_result, subdivided_modes
    from shapes.templates import make_template

    v, f, d, dv = make_template(name, n_vertices=642).arrays()
    rc = relax_droplet(v, f, d, dv, SPHERE_POINT)
    modes = subdivided_modes(rc)
    assert modes.shape == (2562, rc.warm.modes.shape[1])
    V, F, dvf = subdivide_result(rc, d)
    cold = relax_droplet(V, F, d, dvf, SPHERE_POINT)
    warm = relax_droplet(V, F, d, dvf, SPHERE_POINT, modes=modes)
    assert cold.status == warm.status == "minimum"
    a, b = cold.stability, warm.stability
    assert abs(a["lambda_min"] - b["lambda_min"]) <= a["residuals"][0] + b["residuals"][0]
    assert a["lambda_min"] == pytest.approx(19.0, rel=0.02)
    assert b["iterations"] < a["iterations"]
    assert warm.work["hessian_vector_products"]["eigen"] < cold.work["hessian_vector_products"]["eigen"]
    np.testing.assert_array_equal(warm.x, cold.x)
    assert warm.fun == cold.fun
    assert subdivided_modes(cold) is not None and subdivided_modes(warm).shape[0] == 4 * 2562 - 6
    # the resolution study's switch: the same row, its fine certificate in fewer iterations
    o = dict(vertices=642, max_vertices=2562)
    rows = [resolved_minimum(name, SPHERE_POINT, ResolveOptions(**o, fine_modes=m)) for m in (False, True)]
    assert rows[0]["status"] == rows[1]["status"] == "minimum"
    assert rows[0]["E_extrapolated"] == rows[1]["E_extrapolated"]
    assert rows[1]["stability"]["iterations"] < rows[0]["stability"]["iterations"]


@pytest.mark.parametrize("kw, match", [
    (dict(vertices=0), "vertices"),
    (dict(max_vertices=True), "max_vertices"),
    (dict(core=-0.1), "core"),
    (dict(vertices=642, max_vertices=1000), "cannot hold the fine level"),
])
def test_bad_options(kw, match):
    with pytest.raises(ValueError, match=match):
        ResolveOptions(**kw)


def test_a_coarse_level_the_budget_cannot_resolve_is_under_resolved():
    """The sphere with stretching at 642 vertices: its defect cores need about 3,900 vertices, the coarse
    level of a 2,562 budget gets 640; the row is `under_resolved` with no fine level and no certificate
    (nothing is decided on a mesh that does not resolve the shape), never `minimum`."""
    row = resolved_minimum("sphere", Parameters(1.0, 2.0, 4.0, 0.0), ResolveOptions(vertices=642, max_vertices=2562))
    assert row["status"] == "under_resolved"
    assert row["vertices_fine"] == 0 and np.isnan(row["E_extrapolated"]) and np.isnan(row["lambda_min"])
    assert "cannot be resolved within 642 vertices" in row["message"]
