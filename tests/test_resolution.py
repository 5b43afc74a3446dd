"""The relaxer keeps its mesh resolved: graded starts, refinement during a run, changes of class as events."""
from __future__ import annotations

import numpy as np
import pytest

from relax.energy.total import Parameters
from relax.mesh import geometry as geo
from relax.mesh.base import Mesh
from relax.mesh.refine import refine_adaptive, resolution_metric
from relax.optimize import RelaxOptions, relax_droplet
from relax.optimize.relaxation import Relaxation
from shapes.names import TEMPLATE_NAMES
from shapes.templates import make_template


@pytest.mark.parametrize("name", TEMPLATE_NAMES)
def test_the_start_mesh_resolves_the_template_at_iteration_0(name):
    """Each template at 642 vertices with stretching: refined before the first iteration until the per-edge
    |H| x edge is within the target and the defect cores meet core_edge; volume and defects kept."""
    t = make_template(name, n_vertices=642)
    v, f, d, dv = t.arrays()
    o = RelaxOptions()
    run = Relaxation(d, Parameters(10.0, 0.33, 4.0, 0.0), o)
    run.start(v, f, dv)
    h, cores = run.resolution()
    assert h <= o.target and cores
    assert run.refinements and run.refinements[0]["reason"] == "start"
    assert len(run.faces) > len(f)
    assert abs(geo.enclosed_volume(run.physical(), run.faces) / geo.enclosed_volume(v, f) - 1) < 1e-12
    P = run.physical()
    # the disclinations are the template's own vertices, unmoved (the refinement appends vertices)
    q = np.asarray(d.q) != 0
    assert np.array_equal(run.dv[q], dv[q])
    Mesh(P, run.faces)                                     # closed, manifold, consistently oriented
    assert resolution_metric(P, run.faces).H_edge_local == pytest.approx(h)


def test_refinement_during_a_run_keeps_volume_defects_and_a_valid_mesh():
    """The sphere at r 5, Γ 0.33 without stretching is a saddle (l = 2, SPEC section 6): it escapes, changes
    class and runs away; its features sharpen, the mesh is refined several times during the run, and the run
    ends on a resolved mesh as a runaway (or under the budget), with every transition listed."""
    v, f, d, dv = make_template("sphere", n_vertices=2562).arrays()
    res = relax_droplet(v, f, d, dv, Parameters(5.0, 0.33, 0.0, 0.0), RelaxOptions(max_iter=400, max_vertices=30000))
    assert res.saddles and res.saddles[0]["l"] == 2 and res.saddles[0]["escaped"]
    assert res.status in ("unbounded", "under_resolved"), res.message
    assert res.transitions and res.transitions[0]["from"] == "sphere-like"
    assert {"iteration", "from", "to", "energy", "H_edge"} <= set(res.transitions[0])
    assert res.final["family"] == res.transitions[-1]["to"]
    assert len(res.refinements) >= 1 and all(r["vertices_after"] >= r["vertices_before"] for r in res.refinements)
    assert res.volume_error < 1e-10
    Mesh(res.x, res.faces)
    assert len(np.unique(res.defect_vertices)) == len(res.defect_vertices)
    if res.status == "unbounded":
        assert res.resolution["H_edge"] <= 0.5 and res.final["descriptors"]["area_ratio"] > 1.5


def test_a_runaway_may_use_its_own_vertex_budget():
    """The sphere at r 5, Γ 0.33, Υ 0 (642 v) runs away from about 2,300 vertices: with a budget of 3,000 it
    ends under_resolved while running away (its first runaway refinement, to 2,983 vertices on one machine and
    3,133 on another, the rounding of the two, passes 0.9 of the budget, which counts as the budget spent; with
    3,300 the second machine's run resolves its runaway); with runaway_vertices 6,000 the same run takes that
    refinement and goes on to a resolved runaway (the coarse level of a resolution study resolves its runaways
    with the whole budget)."""
    v, f, d, dv = make_template("sphere", n_vertices=642).arrays()
    p = Parameters(5.0, 0.33, 0.0, 0.0)
    short = relax_droplet(v, f, d, dv, p, RelaxOptions(max_iter=400, max_vertices=3000))
    assert short.status == "under_resolved" and short.message.startswith("runaway") and len(short.x) <= 3000
    assert "the budget of 3000 is spent" in short.message
    room = relax_droplet(v, f, d, dv, p, RelaxOptions(max_iter=400, max_vertices=3000, runaway_vertices=6000))
    assert room.status == "unbounded", room.message
    # it refines past where the smaller budget stopped (its upkeeps may collapse crowded edges afterwards)
    peak = lambda r: max(x["vertices_after"] for x in r.refinements)
    assert peak(room) > peak(short) and len(room.x) <= 6000
    assert room.resolution["H_edge"] <= 0.5
    assert room.refinements[-1]["reason"] == "runaway"
    # the runs are the same run until the first refinement of the runaway, which the smaller budget caps
    first = next(r["iteration"] for r in room.refinements if r["reason"] == "runaway")
    assert first > 50
    same = [h["energy"] for h in short.history if h["iteration"] <= first]
    assert same == [h["energy"] for h in room.history if h["iteration"] <= first]


def test_an_over_resolved_stationary_point_is_regraded_before_its_certificate():
    """A 642-v sphere refined to 0.003 R edges in an equatorial band (what a platelet's rim leaves when the
    shape has turned into a sphere) at r 0.5, Γ 3: with regrade the stationary point is coarsened there and
    relaxed again, to a minimum on far fewer vertices, resolved, same volume and disclinations, and within 1 %
    of the continuum sphere's 3π; kept as it is, the band mesh is a minimum 2 % off."""
    v, f, d, dv = make_template("sphere", n_vertices=642).arrays()
    band = lambda V, prot: np.where(np.abs(V[:, 2]) < 0.02, 0.003, 10.0)
    rr = refine_adaptive(v, f, dv, target=10.0, max_vertices=20000, max_length=band)
    V, F, DV = np.array(rr.vertices), np.array(rr.faces), np.array(rr.protected)
    assert len(V) > 10000
    p = Parameters(0.5, 3.0, 0.0, 0.0)
    kept = relax_droplet(V, F, d, DV, p)
    assert kept.status == "minimum" and len(kept.x) == len(V) and not kept.refinements
    assert kept.fun / (3 * np.pi) - 1 > 0.02
    res = relax_droplet(V, F, d, DV, p, RelaxOptions(regrade=True))
    assert res.status == "minimum", res.message
    grades = [r for r in res.refinements if r["reason"] == "regrade"]
    assert 1 <= len(grades) <= 2 and len(res.x) < 0.6 * len(V)
    assert res.resolution["H_edge"] <= RelaxOptions().target
    assert abs(res.fun / (3 * np.pi) - 1) < 0.01
    assert res.volume_error < 1e-10
    # the disclinations are kept (coarsening never removes a protected vertex): same directions
    q = np.asarray(d.q) != 0
    a, b = res.x[res.defect_vertices[q]], V[DV[q]]
    cos = np.einsum("ij,ij->i", a, b) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert len(np.unique(res.defect_vertices)) == len(res.defect_vertices) and cos.min() > 0.999
    Mesh(res.x, res.faces)


def test_a_change_of_class_is_an_event_not_an_end():
    """The icosahedron relaxing into the sphere (r 0.5, Γ 3) changes class on the way: the run goes on to the
    sphere's certified minimum with the change listed; check_family stops it there instead."""
    v, f, d, dv = make_template("icosahedron", n_vertices=642).arrays()
    p = Parameters(0.5, 3.0, 0.0, 0.0)
    res = relax_droplet(v, f, d, dv, p)
    assert res.status == "minimum" and res.final["family"] == "sphere-like"
    assert [(t["from"], t["to"]) for t in res.transitions] == [("icosahedral", "sphere-like")]
    stop = relax_droplet(v, f, d, dv, p, RelaxOptions(check_family=True))
    assert stop.status == "left_family" and stop.nit == res.transitions[0]["iteration"]


def _runaway(res):
    """A run that ended running away: ``unbounded``, or ``under_resolved`` at a refinement of the runaway."""
    return res.status == "unbounded" or (res.status == "under_resolved" and res.message.startswith("runaway"))


def test_statuses_are_robust_to_rounding_of_the_input():
    """A small grid with every template vertex moved by 1e-12 R: the same status and class on every row
    whose |lambda_min| is above its margin plus its residual, energies within 1e-8 relative.  A runaway has no
    lambda_min: it must run away in both runs, with the same class.  (The sphere at r 5, Γ 0.33 escapes its
    l = 2 saddle, which amplifies the 1e-12 exponentially: the two paths differ in the third digit of an
    upkeep's angles by iteration 18, and whether the runaway then meets a resolved check first (unbounded) or a
    refinement that cannot keep up, at H_edge 0.53 against the target 0.5 (under_resolved), is a race.)"""
    rng = np.random.default_rng(12)
    grid = [("sphere", Parameters(1.0, 2.0)), ("icosahedron", Parameters(0.5, 3.0)),
            ("sphere", Parameters(5.0, 0.33)), ("icosahedron", Parameters(10.0, 0.33, 4.0))]
    for name, p in grid:
        v, f, d, dv = make_template(name, n_vertices=642).arrays()
        o = RelaxOptions(max_iter=300, max_vertices=20000)
        a = relax_droplet(v, f, d, dv, p, o)
        b = relax_droplet(v + 1e-12 * rng.standard_normal(v.shape), f, d, dv, p, o)
        st = a.stability
        if st is not None and abs(st["lambda_min"]) <= st["margin"] + st["residuals"][0]:
            continue
        if _runaway(a) or _runaway(b):
            assert _runaway(a) and _runaway(b) and a.final["family"] == b.final["family"], (a.message, b.message)
            continue
        assert (a.status, a.final["family"]) == (b.status, b.final["family"]), (name, p, a.message, b.message)
        if a.status == "minimum":
            assert b.fun == pytest.approx(a.fun, rel=1e-8)


def test_the_budget_message_says_what_is_unresolved():
    """The under_resolved message named 'H_edge 0.385 > 0.5' when only the defect cores were unresolved."""
    from relax.optimize.relaxation import _unresolved

    assert _unresolved(0.385, 0.5, False) == "defect cores unresolved (H_edge 0.385 <= 0.5)"
    assert _unresolved(0.61, 0.5, True) == "H_edge 0.61 > 0.5"
    assert _unresolved(0.61, 0.5, False) == "H_edge 0.61 > 0.5, defect cores unresolved"


def test_only_mesh_events_that_bring_no_progress_count_against_the_budget():
    """``max_upkeeps`` bounds the mesh events (upkeeps, refinements during the run) after which the relaxation
    did not get below the energy at which the mesh gave way: energies at the events 10, 8, 8.5 (a refinement),
    8.5 and now 7 -> two (8 -> 8.5 and 8.5 -> 8.5); now 8.5 -> three.  The start's refinement (no energy)
    does not count."""
    v, f, d, dv = make_template("sphere", n_vertices=642).arrays()
    run = Relaxation(d, Parameters(0.5, 3.0, 0.0, 0.0), RelaxOptions())
    run.start(v, f, dv)
    assert run.unproductive_mesh_events() == 0
    up = lambda it, seg, e: {"iteration": it, "segment": seg, "energy_before": e, "energy_after": e + 1.0}
    run.upkeeps = [up(3, 1, 10.0), up(9, 2, 8.0), up(9, 4, 8.5)]
    run.refinements = [{"iteration": 0, "reason": "start", "energy_before": None}, up(9, 3, 8.5)]
    run.lstate.f = 7.0
    assert run.unproductive_mesh_events() == 2
    run.lstate.f = 8.5
    assert run.unproductive_mesh_events() == 3
    # and upkeep_budget bounds them all: 4 productive upkeeps against a budget of 4 (a mesh whose smallest
    # angle, 54 deg, is below upkeep_min_angle 59 needs one)
    run = Relaxation(d, Parameters(0.5, 3.0, 0.0, 0.0), RelaxOptions(upkeep_budget=4, upkeep_min_angle=59.0))
    run.start(v, f, dv)
    run.upkeeps = [up(3 * k, k, 10.0 - k) for k in range(4)]
    run.lstate.f = 5.0
    assert run.unproductive_mesh_events() == 0
    ev = run.mesh_event(run.physical())
    assert ev.kind == "mesh_failed" and "budget of 4 upkeeps" in ev.message


def test_an_upkeep_collapses_a_crowd_of_vertices_and_keeps_defects_and_volume():
    """The 642-v sphere template with its vertices pulled towards a disclination (edges of 0.003 R where
    0.16 R resolves the sphere, the crowd normal motion leaves at a contracting rim): an upkeep collapses the
    crowd first (every defect vertex kept in place), to no edge below 1/16 of the allowance; the volume is exact,
    and the relaxation goes on to the sphere's minimum within 1 % of 3 pi."""
    from test_refine import crowd_towards

    v, f, d, dv = make_template("sphere", n_vertices=642).arrays()
    w = crowd_towards(v, v[dv[0]])
    p = Parameters(0.5, 3.0, 0.0, 0.0)
    run = Relaxation(d, p, RelaxOptions())
    run.start(w, f, dv)
    P = run.physical()
    a0 = run.allowance(P, run.faces, run.dv)
    V, F, DV, nc = run._uncrowd(P, run.faces, run.dv)
    assert nc > 20 and np.array_equal(V[DV], P[run.dv])      # the collapse keeps every defect vertex in place
    ev = run.mesh_upkeep(P, 5.0, 0)
    assert ev.kind == "upkeep" and run.upkeeps[-1]["crowded"] > 20
    Q = run.physical()
    E = np.array(sorted({tuple(sorted(e)) for tri in run.faces for e in ((tri[0], tri[1]), (tri[1], tri[2]),
                                                                            (tri[2], tri[0]))}))
    L = np.linalg.norm(Q[E[:, 0]] - Q[E[:, 1]], axis=1)
    a = run.allowance(Q, run.faces, run.dv)
    assert np.min(L / np.minimum(a[E[:, 0]], a[E[:, 1]])) >= 0.125 / 2
    assert len(Q) == len(P) - nc and run.upkeeps[-1]["crowded"] == nc
    assert len(np.unique(run.dv)) == len(dv)
    assert abs(geo.enclosed_volume(Q, run.faces) / geo.enclosed_volume(w, f) - 1) < 1e-12
    Mesh(Q, run.faces)
    assert a0.min() == pytest.approx(min(0.5, run.edge_start))
    res = relax_droplet(Q, run.faces, d, run.dv, p)
    assert res.status == "minimum" and abs(res.fun / (3 * np.pi) - 1) < 0.01


def test_the_paper_point_platelet_follows_its_contraction_to_a_minimum():
    """The platelet at the paper's point (r 10, Γ 0.33, Υ 4) contracts in-plane into a six-armed star: its rim
    moves inward by about 1 R, far more than its radius of curvature, and normal motion crowds the corners'
    vertices (1e-4 R edges).  With the crowds collapsed at each upkeep and only unproductive ones counted,
    the run reaches a certified minimum of class other on a resolved mesh, after more than 20 upkeeps
    (it ended under_resolved after 20 before), within the default 500 iterations (about 430, 50 s); its energy
    lies below the relaxed sphere's (-61.8)."""
    v, f, d, dv = make_template("platelet", n_vertices=642).arrays()
    res = relax_droplet(v, f, d, dv, Parameters(10.0, 0.33, 4.0, 0.0), RelaxOptions())
    assert res.status == "minimum", res.message
    assert res.final["family"] == "other" and res.resolution["H_edge"] <= 0.5
    assert res.upkeep["count"] > 20 and res.upkeep["unproductive"] < 20 and res.upkeep["crowded"] > 100
    assert res.fun < -61.8 and res.stability["lambda_min"] > 0
