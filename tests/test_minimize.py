"""Free-shape relaxation: gradients of the constrained objective, constraints, Must-show runs."""
import numpy as np
import pytest

from relax.mesh import geometry as geo
from relax.energy.total import Parameters, combine
from relax.optimize import DropletObjective, RelaxOptions, relax_droplet
from shapes.templates import make_template

V0 = 4 * np.pi / 3


@pytest.fixture(scope="module")
def templates():
    return {name: make_template(name, n_vertices=642) for name in ("sphere", "icosahedron", "platelet")}


def _fd_check(obj, u, rng, h=1e-6, ndir=3):
    E, g = obj(u)
    errs = []
    for _ in range(ndir):
        d = rng.standard_normal(u.shape)
        d /= np.linalg.norm(d)
        ep, _ = obj(u + h * d)
        em, _ = obj(u - h * d)
        fd = (ep - em) / (2 * h)
        errs.append(abs(fd - g @ d) / max(abs(fd), 1e-300))
    return max(errs)


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
@pytest.mark.parametrize("motion", ["normal", "full"])
@pytest.mark.parametrize("upsilon, pi", [(0.0, 0.0), (4.0, 0.5)], ids=["bending", "full-energy-wall"])
def test_objective_gradient_matches_finite_differences(templates, name, motion, upsilon, pi):
    t = templates[name]
    rng = np.random.default_rng(11)
    v = t.mesh.vertices + 0.003 * rng.standard_normal(t.mesh.vertices.shape)
    params = Parameters(r=1.3, gamma=0.7, upsilon=upsilon, pi=pi)
    obj = DropletObjective(v, t.mesh.faces, t.defects, t.defect_vertices, params, V0, v[:, 2].max() + 0.01,
                           motion=motion)
    u = obj.initial_u() + (0.002 * rng.standard_normal(obj.initial_u().shape))
    # the full-coordinate gradient has the rigid modes projected out: compare along directions without them
    if motion == "full":
        B = obj.rigid_basis(obj.positions(u))
        Q, _ = np.linalg.qr(B)
        E, g = obj(u)
        errs = []
        for _ in range(3):
            d = rng.standard_normal(u.shape)
            d -= Q @ (Q.T @ d)
            d /= np.linalg.norm(d)
            fd = (obj(u + 1e-6 * d)[0] - obj(u - 1e-6 * d)[0]) / 2e-6
            errs.append(abs(fd - g @ d) / abs(fd))
        assert max(errs) < 1e-6
    else:
        assert _fd_check(obj, u, rng) < 1e-6


def test_objective_results_are_the_callers_own(templates):
    """The objective computes in one reused kernel workspace; what it returns is not overwritten by its next
    evaluation: the first point's E, gradient, dV/dP and values equal a fresh objective's there."""
    t = templates["icosahedron"]
    rng = np.random.default_rng(5)
    params = Parameters(r=1.3, gamma=0.7, upsilon=0.0, pi=0.5)
    make = lambda: DropletObjective(t.mesh.vertices, t.mesh.faces, None, None, params, V0,
                                    t.mesh.vertices[:, 2].max() + 0.01)
    obj = make()
    P1 = obj.physical(0.01 * rng.standard_normal(len(t.mesh.vertices)))
    P2 = obj.physical(0.01 * rng.standard_normal(len(t.mesh.vertices)))
    first = obj.energy_and_gradient_physical(P1)
    obj.energy_and_gradient_physical(P2)
    fresh = make().energy_and_gradient_physical(P1)
    assert first[0] == fresh[0]
    for a, b in zip(first[1:], fresh[1:]):
        assert np.array_equal(a, b)
    assert not np.array_equal(first[1], obj.energy_and_gradient_physical(P2)[1])


def test_volume_is_exact_for_any_free_positions(templates):
    t = templates["icosahedron"]
    rng = np.random.default_rng(2)
    obj = DropletObjective(t.mesh.vertices, t.mesh.faces, None, None, Parameters(1.0, 1.0, 0.0, 1.0), V0,
                           t.mesh.vertices[:, 2].max())
    for _ in range(3):
        u = 0.05 * rng.standard_normal(len(t.mesh.vertices))
        P = obj.physical(obj.project(u))
        assert abs(geo.enclosed_volume(P, t.mesh.faces) / V0 - 1) < 1e-13
        assert P[:, 2].max() <= obj.z_wall + 1e-12


def test_icosahedron_relaxes_to_sphere():
    """Must show: r = 0.5, Gamma = 3, Upsilon = Pi = 0 at 2,562 vertices -> E within 0.2 % of 3 pi."""
    t = make_template("icosahedron", n_vertices=2562)
    res = relax_droplet(t.mesh.vertices, t.mesh.faces, None, None, Parameters(0.5, 3.0), RelaxOptions())
    assert res.status == "minimum", res.message
    assert res.gnorm <= 1e-6 and res.nit <= 60 and res.stability["lambda_min"] > 0
    assert abs(res.fun / (3 * np.pi) - 1) < 2e-3
    radii = np.linalg.norm(res.x - res.x.mean(axis=0), axis=1)
    assert np.abs(radii / radii.mean() - 1).max() < 0.01
    assert res.volume_error < 1e-10
    assert res.final["family"] == "sphere-like"
    assert res.initial["E"] > res.fun
    # the reported energy is the energy of the returned mesh (no defects: no E_S term at Upsilon = 0)
    terms = {**res.final, "E_S": 0.0}
    assert combine(terms, Parameters(0.5, 3.0)) == pytest.approx(res.fun, rel=1e-12)


def test_side_threads_solve_the_final_stress_and_colour_the_hessian_with_the_same_digits(monkeypatch):
    """At Υ = 0 the final record's stress solve (E_S is reported, no part of the energy) runs on a side
    thread while the certificate does, and the Hessian's colouring while the shape relaxes, when two
    threads are allowed; on the main thread with one.  The shape, E_S and the certificate's eigenvalues
    are the same digit for digit, and E_S is the energy of a fresh solve of the returned shape."""
    import threading

    import numba

    import relax.optimize.relaxation as relaxation
    import relax.stress.poisson as poisson

    calls = []
    solve, colouring = poisson.solve_stress, relaxation.hessian_colouring

    def spy(fn, what):
        def inner(*a, **k):
            calls.append((what, threading.current_thread().name))
            return fn(*a, **k)
        return inner

    monkeypatch.setattr(poisson, "solve_stress", spy(solve, "stress"))
    monkeypatch.setattr(relaxation, "hessian_colouring", spy(colouring, "colouring"))
    t = make_template("icosahedron", n_vertices=642)
    v, f, defects, dv = t.arrays()
    before = numba.get_num_threads()
    out = {}
    try:
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            calls.clear()
            out[threads] = res = relax_droplet(v, f, defects, dv, Parameters(0.5, 3.0), RelaxOptions())
            assert res.status == "minimum"
            assert sorted(w for w, _ in calls) == ["colouring", "stress"]
            side = threads == 2 and numba.config.NUMBA_NUM_THREADS >= 2
            main = threading.main_thread().name
            assert all(name.startswith("relax-side") if side else name == main for _, name in calls)
    finally:
        numba.set_num_threads(before)
    one, two = out[1], out[2]
    # the same shape, stress and eigenvalues (the energy's sums follow the thread count: equal to rounding)
    assert np.array_equal(one.x, two.x) and one.final["E_S"] == two.final["E_S"]
    assert one.stability["eigenvalues"] == two.stability["eigenvalues"]
    assert two.stress.energy == two.final["E_S"]
    fresh = solve(two.x, two.faces, defects, two.defect_vertices)
    assert two.final["E_S"] == pytest.approx(fresh.energy, rel=1e-12)


def test_sphere_gradient_vanishes_under_refinement():
    """At Upsilon = 0 the sphere is stationary: the discrete force shrinks with the mesh size h.

    The median normal force density (the bulk of the mesh) converges at about
    first order or better; the integrated force sum |dF/du_i| decreases too.
    At the 12 fivefold vertices of the icosphere the cotangent Willmore
    gradient has an O(1) force density that does not refine away (a known
    inconsistency of the discrete Willmore gradient at irregular vertices);
    it acts on an area ~ h^2, so the integrated force still vanishes.
    """
    hs, med, total, peak = [], [], [], []
    for n in (2562, 10242, 40962):
        t = make_template("sphere", n_vertices=n)
        v, f = t.mesh.vertices, t.mesh.faces
        obj = DropletObjective(v, f, None, None, Parameters(0.8, 2.5), V0, None)
        E, g = obj(obj.initial_u())
        a = geo.mixed_voronoi_areas(v, f)
        med.append(np.median(np.abs(g / a)))
        total.append(np.abs(g).sum())
        peak.append(np.abs(g / a).max())
        hs.append(np.mean(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)))
    rate = np.polyfit(np.log(hs), np.log(med), 1)[0]
    assert med[0] > med[1] > med[2] and total[0] > total[1] > total[2]
    assert rate > 1.0, (rate, med)
    assert max(peak) < 0.1 and max(peak) / min(peak) < 1.2   # the fivefold vertices: bounded, O(1)


@pytest.mark.parametrize("gamma", [2.0, 3.5])
def test_sphere_stays_sphere_for_gamma_at_least_two(gamma):
    t = make_template("sphere", n_vertices=642)
    params = Parameters(r=2.0, gamma=gamma)
    res = relax_droplet(t.mesh.vertices, t.mesh.faces, None, None, params, RelaxOptions(max_iter=600))
    assert res.status == "minimum", res.message
    radii = np.linalg.norm(res.x - res.x.mean(axis=0), axis=1)
    assert np.abs(radii / radii.mean() - 1).max() < 0.01
    assert res.fun <= res.initial["E"] + 1e-12


def test_buoyancy_flattens_against_the_wall():
    t = make_template("sphere", n_vertices=642)
    params = Parameters(r=1.0, gamma=3.0, pi=4.0)
    res = relax_droplet(t.mesh.vertices, t.mesh.faces, None, None, params, RelaxOptions(max_iter=1500))
    assert res.status == "minimum", res.message
    z_top = res.x[:, 2].max()
    assert z_top <= t.mesh.vertices[:, 2].max() + 1e-12         # nothing above the wall
    contact = np.sum(res.x[:, 2] > z_top - 1e-9)
    assert contact >= 10                                         # a contact patch, not a spike
    assert res.final["E_G"] < 0.97 * 4 * np.pi / 3               # flatter than the sphere
    assert res.final["descriptors"]["height_width"] < 0.97
    energies = np.array([h["energy"] for h in res.history])
    assert energies[-1] < energies[0]
    assert res.fun < res.initial["E"]
    assert res.volume_error < 1e-10


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_each_term_gradient_on_perturbed_templates(templates, name):
    """FD of every term on its own, on a perturbed template of each shape (relative error <= 1e-6)."""
    from relax.energy.buoyancy import buoyancy_energy_and_gradient
    from relax.energy.capillary import capillary_energy_and_gradient
    from relax.energy.spontaneous import spontaneous_curvature_energy_and_gradient
    from relax.energy.stretching import stretching_energy_and_gradient
    from relax.energy.volume import volume_and_gradient
    from relax.energy.willmore import willmore_energy_and_gradient

    t = templates[name]
    rng = np.random.default_rng(5)
    v0 = t.mesh.vertices + 0.003 * rng.standard_normal(t.mesh.vertices.shape)
    f = t.mesh.faces
    zw = v0[:, 2].max() + 0.02
    terms = {
        "willmore": lambda v: willmore_energy_and_gradient(v, f),
        "spontaneous": lambda v: spontaneous_curvature_energy_and_gradient(v, f),
        "capillary": lambda v: capillary_energy_and_gradient(v, f),
        "buoyancy": lambda v: buoyancy_energy_and_gradient(v, f, z_wall=zw),
        "volume": lambda v: volume_and_gradient(v, f),
        "stretching": lambda v: stretching_energy_and_gradient(v, f, t.defects, t.defect_vertices, cache=False),
    }
    for term, fn in terms.items():
        E, g = fn(v0)
        worst = 0.0
        for _ in range(2):
            # random direction with a share of the gradient, so the derivative is not accidentally ~0
            d = rng.standard_normal(v0.shape)
            d = d / np.linalg.norm(d) + 0.5 * g / np.linalg.norm(g)
            d /= np.linalg.norm(d)
            fd = (fn(v0 + 1e-6 * d)[0] - fn(v0 - 1e-6 * d)[0]) / 2e-6
            worst = max(worst, abs(fd - np.sum(g * d)) / abs(fd))
        assert worst < 1e-6, (term, worst)


@pytest.mark.parametrize("name", ["sphere", "icosahedron"])
def test_paper_working_point_runs_to_a_documented_status(templates, name):
    """r = 10, Gamma = 0.33, Upsilon = 4, Pi = 0: the regime with negative bare tension (SPEC section 5).  (The
    platelet there: tests/test_resolution.py, test_the_paper_point_platelet_follows_its_contraction_to_a_minimum.)"""
    from relax.optimize import STATUSES

    t = templates[name]
    res = relax_droplet(t.mesh.vertices, t.mesh.faces, t.defects, t.defect_vertices,
                        Parameters(10.0, 0.33, 4.0, 0.0), RelaxOptions(max_iter=250))
    assert res.status in STATUSES and res.status not in ("iteration_cap", "stalled") and res.message
    assert res.final["family"] in ("sphere-like", "icosahedral", "platelet", "other")
    assert res.fun < res.initial["E"]
    assert res.volume_error < 1e-10


def test_right_angle_deviation_finds_the_mixed_area_kink():
    """The stall check's kink detector: a 3-4-5 triangle has a right angle; an equilateral one is 30 deg off."""
    from relax.optimize.relaxation import _right_angle_deviation_deg

    f = np.array([[0, 1, 2]], dtype=np.int64)
    right = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    assert _right_angle_deviation_deg(right, f) == pytest.approx(0.0, abs=1e-12)
    tilted = right.copy()
    tilted[2, 0] = 3.0 * np.tan(np.radians(2.0))      # the corner at the origin closes to 88 deg
    assert _right_angle_deviation_deg(tilted, f) == pytest.approx(2.0, rel=1e-9)
    equi = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3) / 2, 0.0]])
    assert _right_angle_deviation_deg(equi, f) == pytest.approx(30.0, rel=1e-12)


def test_stall_upkeeps_option_is_validated():
    with pytest.raises(ValueError, match="stall_upkeeps"):
        RelaxOptions(stall_upkeeps=-1)


def test_a_stall_at_the_measured_rounding_floor_is_certified():
    """A gtol below the force density's rounding floor (which grows like N²: it is what stalled the
    655,362-vertex sphere at gtol 1e-6) ends certified at the floor measured by a rigid translation,
    not stalled: at 642 vertices that floor is about 8e-12, so gtol 1e-13 cannot be met."""
    from relax.optimize.relaxation import FLOOR_FACTOR, Relaxation

    t = make_template("icosahedron", n_vertices=642)
    opts = RelaxOptions(gtol=1e-13)
    res = relax_droplet(*t.arrays(), Parameters(0.5, 3.0, 0.0, 0.0), opts)
    assert res.status == "minimum", res.message
    assert "rounding floor" in res.message and res.gnorm > opts.gtol_floor * opts.gtol
    assert abs(res.stability["lambda_min"] - 19.0) < 0.06 * 19.0      # SPEC §6: λ_2 = 19 (h² low)
    # the floor itself: the change of the forces under a translation, growing like N² (16x per 4x N)
    floors = []
    for n in (642, 2562):
        v, f, d, dv = make_template("sphere", n_vertices=n).arrays()
        run = Relaxation(d, Parameters(0.5, 3.0, 0.0, 0.0), opts)
        run.start(v, f, dv)
        floors.append(run.force_floor())
    assert 4.0 < floors[1] / floors[0] < 64.0, floors
    assert res.gnorm <= FLOOR_FACTOR * 1.5 * floors[0]


def test_a_stall_at_the_floor_is_certified_before_any_upkeep():
    """Newton's stall at the rounding floor is a stationary point: it is certified there, not sent to a
    stall upkeep first (which moves the point off it and costs a reconvergence: the 655,362-vertex
    sphere ran 27 iterations, 2 upkeeps, that way, 19 without).  In small: at 2,562 vertices with gtol
    1e-11 (floor about 1.8e-10) the run ends at iteration 15 with no upkeep (27 and 2 upkeeps when
    the upkeep came first)."""
    t = make_template("icosahedron", n_vertices=2562)
    res = relax_droplet(*t.arrays(), Parameters(0.5, 3.0, 0.0, 0.0), RelaxOptions(gtol=1e-11))
    assert res.status == "minimum" and "rounding floor" in res.message, res.message
    assert res.upkeep["count"] == 0 and res.nit <= 20, (res.upkeep["count"], res.nit)


def test_a_basin_rebase_keeps_the_factorisation_and_a_resumed_run_rebuilds_it_bit_for_bit():
    """The fine level of 642 -> 2562 (r 0.5, Γ 3) starts near its minimum: its re-base in the quadratic
    basin keeps the metric's factorisation (the checkpoints after it carry the base it was made on), and
    a run resumed from any of those checkpoints ends bit for bit where the uninterrupted one does; the
    minimum is the one a refactorised preconditioner reaches (E to 1e-12, λ_min to 1e-6)."""
    from relax.optimize import coarse_to_fine
    import relax.optimize.relaxation as relaxation

    p = Parameters(0.5, 3.0)
    v, f, d, dv = make_template("icosahedron", n_vertices=642).arrays()
    cs = coarse_to_fine(v, f, d, dv, p, levels=1)
    states = []

    def keep(info):
        st = info["checkpoint"]()
        if "metric_base" in st["arrays"]:
            states.append(st)
        return False

    res = relax_droplet(cs.vertices, cs.faces, d, cs.defect_vertices, p, callback=keep)
    assert res.status == "minimum" and res.work["rebases"] >= 1 and states
    assert not np.array_equal(states[0]["arrays"]["metric_base"], states[0]["arrays"]["base"])
    for st in (states[0], states[-1]):
        again = relax_droplet(cs.vertices, cs.faces, d, cs.defect_vertices, p, state=st)
        assert np.array_equal(again.x, res.x) and again.nit == res.nit
        assert again.stability["lambda_min"] == res.stability["lambda_min"]
    old = relaxation.FACTOR_KEEP
    try:
        relaxation.FACTOR_KEEP = 0.0                  # every re-base refactorises
        ref = relax_droplet(cs.vertices, cs.faces, d, cs.defect_vertices, p)
    finally:
        relaxation.FACTOR_KEEP = old
    assert ref.status == "minimum"
    assert abs(ref.fun - res.fun) < 1e-12 * abs(res.fun)
    assert abs(ref.stability["lambda_min"] / res.stability["lambda_min"] - 1) < 1e-6


@pytest.mark.parametrize("upsilon", [0.0, 4.0])
def test_coarse_to_fine_makes_the_fine_metric_ahead_and_the_fine_run_is_the_same(upsilon):
    """coarse_to_fine makes the fine start's metric as soon as it subdivides (its factorisation on the side
    threads); the fine level takes it (it fits the start's base, mesh and parameters) and ends bit for bit
    where a run that makes its own does; a metric of other parameters does not fit and is not used."""
    from relax.optimize import coarse_to_fine
    from relax.optimize.metric import BendingMetric

    p = Parameters(0.5, 3.0, upsilon, 0.0)
    v, f, d, dv = make_template("icosahedron", n_vertices=642).arrays()
    cs = coarse_to_fine(v, f, d, dv, p, levels=1)
    m = cs.metric
    if upsilon > 0:       # the start's defect cores are not resolved: it is refined first, no metric ahead
        assert m is None
        m = BendingMetric(cs.vertices, cs.faces, geo.vertex_normals(cs.vertices, cs.faces), p, stretching=True,
                          background=True)
    assert m is not None and m.factorised is not None
    N = geo.vertex_normals(cs.vertices, cs.faces)
    assert m.fits(cs.vertices, cs.faces, N, p, stretching=upsilon > 0)
    assert not m.fits(cs.vertices, cs.faces, N, Parameters(0.6, 3.0, upsilon, 0.0), stretching=upsilon > 0)
    assert not m.fits(cs.vertices * 1.0000001, cs.faces, N, p, stretching=upsilon > 0)
    used = []
    real = BendingMetric.__init__

    def made(self, *a, **k):
        used.append(len(a[0]))
        return real(self, *a, **k)

    BendingMetric.__init__ = made
    try:
        ahead = relax_droplet(cs.vertices, cs.faces, d, cs.defect_vertices, p, metric=m)
        n_ahead = len(used)
        used.clear()
        own = relax_droplet(cs.vertices, cs.faces, d, cs.defect_vertices, p)
        n_own = len(used)
    finally:
        BendingMetric.__init__ = real
    refined = any(r["iteration"] == 0 for r in own.refinements)      # then the start mesh is another one
    assert n_own == n_ahead + (0 if refined else 1)      # the start's metric was the one made ahead
    assert ahead.status == own.status == "minimum"
    assert np.array_equal(ahead.x, own.x) and ahead.nit == own.nit
    assert ahead.stability["lambda_min"] == own.stability["lambda_min"]


def test_the_iteration_cap_of_a_mesh_bound_run_is_its_budget():
    """At max_iter a run is ``iteration_cap``, unless its upkeeps and refinements came more often than one per
    L-BFGS memory: then the mesh is what kept it from converging, ``under_resolved`` with its H_edge and budget."""
    from relax.optimize.relaxation import Relaxation

    t = make_template("sphere", n_vertices=642)
    v, f, d, dv = t.arrays()
    res = relax_droplet(v, f, d, dv, Parameters(1.0, 0.5, 0.0, 0.0), RelaxOptions(max_iter=2))
    assert res.status == "iteration_cap" and "max_iter = 2" in res.message
    run = Relaxation(d, Parameters(1.0, 0.5, 0.0, 0.0), RelaxOptions(max_iter=24, memory=12))
    run.start(v, f, dv)
    run.ctl.nit = 24
    run.upkeeps = [{"iteration": 5}]
    assert run._at_iteration_cap(1.0).kind == "iteration_cap"          # one event in 24: below one per 12
    run.upkeeps.append({"iteration": 9})
    run.refinements = [{"iteration": 0}]                                 # the start's refinement does not count
    ev = run._at_iteration_cap(1.0)
    assert ev.kind == "budget_spent" and "one every 12.0 iterations" in ev.message and "H_edge" in ev.message
