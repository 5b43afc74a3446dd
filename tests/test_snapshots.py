"""Snapshots of a run (relax.workflows.snapshots): a geometric schedule, phase events, the final shape, the
fields a picture needs, and a series that survives an interruption."""
import math

import numpy as np
import pytest

from relax.io import read_pvd, read_vtu
from relax.io.series import read_series
from relax.workflows.runner import RunConfig, run_relaxation
from relax.workflows.snapshots import schedule_ratio

BASE = dict(shape="icosahedron", vertices=642, r=0.5, gamma=3.0, upsilon=4.0, render=False)


def test_schedule_ratio():
    q = schedule_ratio(24, 500)
    assert q ** 23 == pytest.approx(500.0)
    assert schedule_ratio(500, 10) == 1.05 and schedule_ratio(1, 100) == 100.0


def test_a_short_run_leaves_a_movie(tmp_path):
    out = tmp_path / "run"
    res, summary = run_relaxation(RunConfig(out=str(out), **BASE), handle_signals=False)
    assert summary["status"] == "minimum" and res.nit < 40
    entries = read_pvd(out / "trajectory.pvd")
    steps = [int(t) for t, _ in entries]
    assert steps[0] == 0 and steps[-1] == res.nit and steps == sorted(set(steps))
    assert len(steps) >= 8                       # was one frame (step 0) with the fixed cadence of 100
    assert steps[:4] == [0, 1, 2, 3]             # dense where the shape changes most
    frames = read_series(out / "trajectory.pvd")
    assert [fr.step for fr in frames] == steps
    assert frames[0].status == "initial" and frames[-1].status == "minimum"
    assert frames[0].E == pytest.approx(summary["initial"]["E"]) and frames[-1].E == pytest.approx(res.fun)
    assert {fr.status for fr in frames[1:-1]} <= {"lbfgs", "newton"}
    assert frames[-1].value == pytest.approx(res.gnorm) and frames[-1].parameter == "force density"
    v, f, pdata, _ = read_vtu(frames[-1].file)
    assert {"H", "sigma2"} <= set(pdata)
    assert np.array_equal(v, res.x)
    assert pdata["sigma2"] == pytest.approx(res.stress.sigma ** 2, rel=1e-12)
    # an intermediate frame's sigma2 (the snapshots' reused solver) is that shape's own solution
    from relax.stress import solve_stress
    from shapes.templates import make_template

    t = make_template("icosahedron", n_vertices=642)
    v3, f3, p3, _ = read_vtu(frames[3].file)
    # the run's mesh (refined at the start, sinks re-snapped) and defect vertices, the same to the end here
    assert np.array_equal(f3, res.faces)
    s = solve_stress(v3, f3, t.defects, np.array(res.defect_vertices))
    assert p3["sigma2"] == pytest.approx(s.sigma ** 2, rel=1e-8, abs=1e-14)


def test_at_upsilon_0_only_the_final_state_solves_the_stress(tmp_path):
    """At Υ = 0 the stress is no part of the energy: the start's record has no E_S or Φ* (null in the
    summary) and only the last frame has sigma2, which is the final shape's own solution; the final record's
    E_S is that solution's energy."""
    from relax.stress import solve_stress
    from shapes.templates import make_template

    out = tmp_path / "run"
    res, summary = run_relaxation(RunConfig(out=str(out), **{**BASE, "upsilon": 0.0}), handle_signals=False)
    assert summary["status"] == "minimum"
    assert summary["initial"]["E_S"] is None and summary["initial"]["Phi"] is None
    frames = read_series(out / "trajectory.pvd")
    assert len(frames) >= 4
    assert all("sigma2" not in read_vtu(fr.file)[2] for fr in frames[:-1])
    v, f, pdata, _ = read_vtu(frames[-1].file)
    s = solve_stress(v, f, make_template("icosahedron", n_vertices=642).defects, np.array(res.defect_vertices))
    assert pdata["sigma2"] == pytest.approx(s.sigma ** 2, rel=1e-8, abs=1e-14)
    assert summary["final"]["E_S"] == pytest.approx(s.energy, rel=1e-8)


def test_movie_frames_and_snapshot_every_bound_the_frames(tmp_path):
    few = run_relaxation(RunConfig(out=str(tmp_path / "few"), movie_frames=2, snapshot_every=5, **BASE),
                         handle_signals=False)[0]
    steps = [int(t) for t, _ in read_pvd(tmp_path / "few" / "trajectory.pvd")]
    assert steps[-1] == few.nit
    assert max(np.diff(steps)) <= 5              # snapshot_every caps the gap


def test_interrupted_run_keeps_one_series(tmp_path):
    base = dict(BASE, upsilon=0.0, gamma=1.0, r=3.0)
    part = RunConfig(out=str(tmp_path / "part"), **base)
    res_part, s_part = run_relaxation(part, stop_after=5, handle_signals=False)
    assert s_part["status"] == "interrupted"
    res, _ = run_relaxation(part, resume=True, handle_signals=False)
    frames = read_series(tmp_path / "part" / "trajectory.pvd")
    steps = [fr.step for fr in frames]
    assert steps == sorted(set(steps)) and steps[-1] == res.nit and steps[0] == 0
    assert frames[-1].status == res.status
    assert all(math.isfinite(fr.E) for fr in frames)


def test_equal_faces_keep_the_snapshot_stress_solver(tmp_path):
    """The first frame is written from the prepared mesh, the next ones from the relaxer's copy of it:
    equal triangles keep the snapshots' stress solver (its factorisation, 2.9 s at 163,842 vertices),
    and frame 1's sigma2 then comes from its reuse path; other triangles get a new one."""
    from relax.workflows.snapshots import Snapshots
    from shapes.templates import make_template

    v, f, d, dv = make_template("icosahedron", n_vertices=642).arrays()
    snaps = Snapshots(tmp_path, d, movie_frames=24, max_iter=100, snapshot_every=10)
    snaps.first(v, f, dv)
    solver = snaps._solver[2]
    rng = np.random.default_rng(3)
    moved = v * (1 + 1e-4 * rng.standard_normal((len(v), 1)))
    snaps.write(1, moved, f.copy(), dv, energy=0.0, gnorm=0.0, status="lbfgs")
    assert snaps._solver[2] is solver and not solver.last["factorized"]
    snaps.write(2, moved, f[:, [0, 2, 1]].copy(), dv, energy=0.0, gnorm=0.0, status="lbfgs")
    assert snaps._solver[2] is not solver
