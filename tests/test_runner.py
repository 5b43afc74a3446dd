"""Relaxation runs in a folder: outputs, checkpoints, exact resume, and every bad input."""
import json
import os
import stat

import numpy as np
import pytest
import trimesh

from relax.mesh.defects import DefectError
from relax.mesh import MeshError
from relax.optimize import RelaxOptions
from relax.workflows.runner import ConfigError, RunConfig, prepare_run, run_relaxation

BASE = dict(shape="icosahedron", vertices=642, r=0.5, gamma=3.0, relax=RelaxOptions(max_iter=120),
            checkpoint_every=2, snapshot_every=4, render=False)


def test_run_writes_every_output(tmp_path):
    cfg = RunConfig(out=str(tmp_path / "run"), **BASE)
    res, summary = run_relaxation(cfg, handle_signals=False)
    out = tmp_path / "run"
    for name in ("config.json", "summary.json", "final.vtu", "trajectory.pvd"):
        assert (out / name).exists(), name
    assert summary["status"] == "minimum", summary["message"]
    st = summary["stability"]
    assert st["certified"] and st["metric"] == "area" and st["lambda_min"] > 0 and st["mode"]["l"] == 2
    assert len(st["eigenvalues"]) == 8 and summary["gradient_norm"] <= 1e-6
    assert summary["saddles"] == [] and summary["upkeep"]["count"] == 0
    assert summary["work"]["newton_steps"] >= 1 and summary["work"]["hessian_vector_products"]["eigen"] > 0
    assert summary["volume_error"] < 1e-10
    assert summary["final"]["E"] < summary["initial"]["E"]
    for key in ("E_W", "E_H", "E_C", "E_S", "E_G", "E"):
        assert key in summary["initial"] and key in summary["final"]
    assert {"area", "asphericity", "height_width", "max_abs_H"} <= set(summary["descriptors"]["final"])
    import meshio

    m = meshio.read(out / "final.vtu")
    assert {"H", "K", "sigma", "sigma2", "area", "defect_charge"} <= set(m.point_data)
    assert len(list((out / "snapshots").glob("*.vtu"))) >= 3


@pytest.mark.parametrize("upsilon", [0.0, 4.0], ids=["bending", "with-stretching"])
def test_interrupted_run_resumes_to_the_same_result(tmp_path, upsilon):
    base = dict(BASE, upsilon=upsilon, gamma=1.0, r=3.0)
    full = RunConfig(out=str(tmp_path / "full"), **base)
    res_full, _ = run_relaxation(full, handle_signals=False)
    assert res_full.status == "minimum" and res_full.nit > 4
    part = RunConfig(out=str(tmp_path / "part"), **base)
    res_part, s_part = run_relaxation(part, stop_after=res_full.nit // 2, handle_signals=False)
    assert s_part["status"] == "interrupted"
    assert (tmp_path / "part" / "checkpoint.npz").exists()
    res_resumed, s_resumed = run_relaxation(part, resume=True, handle_signals=False)
    assert res_resumed.nit == res_full.nit
    assert res_resumed.status == res_full.status
    assert np.array_equal(res_resumed.x, res_full.x)
    assert s_resumed["final"]["E"] == res_full.fun
    assert s_resumed["stability"]["eigenvalues"] == res_full.stability["eigenvalues"]
    assert s_resumed["iterations"] == res_full.nit and s_resumed["work"] == res_full.work


def test_sigterm_writes_a_checkpoint(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sig"
    script = os.path.join(os.path.dirname(__file__), "..", "scripts", "relax_shape.py")
    # the platelet at the paper's point takes tens of iterations (the icosahedron there ends in ~20,
    # ~2 s, so a signal sent after the first checkpoint could land in its closing certificate)
    proc = subprocess.Popen([sys.executable, script, "--shape", "platelet", "--vertices", "2562", "--r", "10",
                             "--gamma", "0.33", "--upsilon", "4", "--eigenvalues", "21",
                             "--checkpoint-every", "1", "--out", str(out), "--no-render", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while not (out / "checkpoint.npz").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, stderr.decode()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert (out / "checkpoint.npz").exists()


def _cfg(tmp_path, **kw):
    d = dict(BASE, out=str(tmp_path / "x"))
    d.update(kw)
    return d


@pytest.mark.parametrize("field, value, message", [
    ("r", float("nan"), "run option r must be a number, got nan"),
    ("gamma", float("inf"), "run option gamma must be a number, got inf"),
    ("upsilon", -1.0, "run option upsilon must be a number >= 0"),
    ("pi", -1e-3, "run option pi must be a number >= 0"),
    ("vertices", -642, "run option vertices must be an integer >= 12"),
    ("shape", "cube", "run option shape must be one of sphere, icosahedron, platelet"),
    ("core", -0.1, r"run option core must be a number >= 0 \(R\)"),
    ("relax", {"max_iter": 0}, "relax option max_iter must be an integer >= 1, got 0"),
    ("relax", {"maxiter": 5}, "unknown \\[relax\\] option 'maxiter'; valid: max_iter, gtol"),
])
def test_bad_parameters_fail_before_work(tmp_path, field, value, message):
    with pytest.raises(ConfigError, match=message):
        RunConfig(**_cfg(tmp_path, **{field: value}))
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("kw, message", [
    (dict(vertices=2500, start_vertices=642), "vertices 2500 is not a subdivision of start_vertices 642: 1 -> 4 "
                                               "subdivisions give 2562, 10242, 40962"),
    (dict(vertices=642, start_vertices=642), "vertices 642 is not a subdivision of start_vertices 642"),
    (dict(shape=None, mesh="drop.vtu", start_vertices=642), "start_vertices .* goes with shape"),
])
def test_bad_coarse_to_fine_fails_before_work(tmp_path, kw, message):
    with pytest.raises(ConfigError, match=message):
        RunConfig(**_cfg(tmp_path, **kw))
    assert not (tmp_path / "x").exists()


def test_coarse_to_fine_run_is_the_direct_runs_minimum_in_fewer_fine_iterations(tmp_path):
    """642 -> 2562 vertices against the 2562 template relaxed directly (r 0.5, Γ 3): the same certified
    sphere (the continuum minimum on two meshes of the same count: measured 5.6e-6 apart in E, 3e-5 in
    λ_2), the fine level in 4 iterations (13 direct), its certificate started from the first level's modes; the
    levels are in the summary; an interrupted fine level resumes bit for bit."""
    direct, _ = run_relaxation(RunConfig(**_cfg(tmp_path, out=str(tmp_path / "d"), vertices=2562)),
                               handle_signals=False)
    c2f = RunConfig(**_cfg(tmp_path, out=str(tmp_path / "c"), vertices=2562, start_vertices=642))
    res, summ = run_relaxation(c2f, handle_signals=False)
    assert res.status == direct.status == "minimum", res.message
    assert len(res.x) == 2562 and summ["vertices"]["initial"] == 2562
    assert abs(res.fun / direct.fun - 1) < 1e-4 and abs(res.fun / (3 * np.pi) - 1) < 0.01
    assert abs(res.stability["lambda_min"] / direct.stability["lambda_min"] - 1) < 1e-3
    assert res.nit <= direct.nit // 2, (res.nit, direct.nit)
    levels = summ["source"]["coarse_to_fine"]["levels"]
    # the first level is certified, and its block, carried onto the fine mesh, starts the fine certificate:
    # it is decided in fewer iterations than from the direct run's random block (checked from the fifth)
    assert [lv["vertices"] for lv in levels] == [642] and levels[0]["status"] == "minimum"
    assert res.stability["iterations"] < direct.stability["iterations"], \
        (res.stability["iterations"], direct.stability["iterations"])
    part = RunConfig(**_cfg(tmp_path, out=str(tmp_path / "p"), vertices=2562, start_vertices=642))
    _, s_part = run_relaxation(part, stop_after=max(res.nit // 2, 1), handle_signals=False)
    assert s_part["status"] == "interrupted"
    resumed, s_resumed = run_relaxation(part, resume=True, handle_signals=False)
    assert np.array_equal(resumed.x, res.x) and resumed.nit == res.nit
    # the resumed summary still knows its coarse levels and its fine start
    assert s_resumed["vertices"] == summ["vertices"]
    assert s_resumed["source"]["coarse_to_fine"] == s_part["source"]["coarse_to_fine"]
    assert [lv["iterations"] for lv in s_resumed["source"]["coarse_to_fine"]["levels"]] == \
        [lv["iterations"] for lv in levels]


def test_bad_meshes_and_defects(tmp_path):
    s = trimesh.creation.icosphere(2)
    open_mesh = tmp_path / "open.stl"
    trimesh.Trimesh(s.vertices, s.faces[1:], process=False).export(open_mesh)
    cfg = RunConfig(**{**_cfg(tmp_path), "shape": None, "mesh": str(open_mesh)})
    with pytest.raises(MeshError, match="open mesh"):
        prepare_run(cfg)
    # non-manifold: two spheres sharing an edge's worth of faces -> a tetrahedron glued on an edge
    v = np.vstack([s.vertices, [[3, 3, 3], [3, -3, 2]]])
    a, b = s.faces[0, 0], s.faces[0, 1]
    c, d = len(s.vertices), len(s.vertices) + 1
    f = np.vstack([s.faces, [[a, b, c], [b, a, d], [a, c, d], [b, d, c]]])
    nm = tmp_path / "nm.ply"
    trimesh.Trimesh(v, f, process=False).export(nm)
    with pytest.raises(MeshError, match="non-manifold"):
        prepare_run(RunConfig(**{**_cfg(tmp_path), "shape": None, "mesh": str(nm)}))
    good = tmp_path / "good.ply"
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(good)
    bad_def = tmp_path / "bad.csv"
    bad_def.write_text("x,y,z,q,q_off,core\n" + "".join(f"{np.cos(k)},{np.sin(k)},0,1,0,0.04\n" for k in range(10)))
    with pytest.raises(DefectError, match="Gauss–Bonnet"):
        prepare_run(RunConfig(**{**_cfg(tmp_path), "shape": None, "mesh": str(good), "defects": str(bad_def)}))


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_folder_non_root(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IREAD | stat.S_IEXEC)
    with pytest.raises(ConfigError, match="not writable"):
        prepare_run(RunConfig(**_cfg(tmp_path, out=str(ro / "run"))))


def test_unwritable_output_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ConfigError, match="not a folder|not writable"):
        prepare_run(RunConfig(**_cfg(tmp_path, out=str(blocker))))
    with pytest.raises(ConfigError, match="not writable"):
        prepare_run(RunConfig(**_cfg(tmp_path, out=str(blocker / "sub"))))


def test_existing_run_is_never_overwritten_and_foreign_checkpoint_refused(tmp_path):
    cfg = RunConfig(**_cfg(tmp_path))
    run_relaxation(cfg, stop_after=12, handle_signals=False)
    before = (tmp_path / "x" / "summary.json").read_bytes()
    with pytest.raises(ConfigError, match="already holds a run"):
        run_relaxation(cfg, handle_signals=False)
    assert (tmp_path / "x" / "summary.json").read_bytes() == before
    other = RunConfig(**_cfg(tmp_path, shape="sphere"))
    with pytest.raises(ConfigError, match="different mesh"):
        run_relaxation(other, resume=True, handle_signals=False)
    assert (tmp_path / "x" / "summary.json").read_bytes() == before


def test_run_folders_of_the_old_layout_still_resume(tmp_path):
    """config.json with flat keys and a checkpoint with one counts dict (before 0.3) resume to the same result."""
    from relax.cli.relax_shape import main
    from relax.io.checkpoint import load_checkpoint, save_checkpoint

    full = RunConfig(out=str(tmp_path / "full"), **BASE)
    res_full, _ = run_relaxation(full, handle_signals=False)
    part = RunConfig(out=str(tmp_path / "old"), **BASE)
    run_relaxation(part, stop_after=res_full.nit // 2, handle_signals=False)
    out = tmp_path / "old"
    rec = json.loads((out / "config.json").read_text())
    flat = {**rec["run"], "max_iter": rec["relax"]["max_iter"], "tol": rec["relax"]["gtol"],
            "upkeep": True, "certify": True, "escape": True, "eigenvalues": 8, "fingerprint": rec["fingerprint"]}
    (out / "config.json").write_text(json.dumps(flat))
    ck = load_checkpoint(out / "checkpoint.npz", rec["fingerprint"])
    m = ck["meta"]
    w, c = m.pop("work"), m.pop("control")
    m["counts"] = {**w, "last_check": c["last_check"], "newton_failures": c["newton_failures"]}
    m.update(nit=c["nit"], phase=c["phase"], radius=c["radius"])
    ck["arrays"].pop("metric_order")
    save_checkpoint(out / "checkpoint.npz", ck, rec["fingerprint"])
    assert main(["--resume", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["iterations"] == res_full.nit and s["final"]["E"] == pytest.approx(res_full.fun, rel=1e-12)
    assert s["config"]["relax"]["max_iter"] == 120


def _relax_cmd(out, *extra):
    import sys

    script = os.path.join(os.path.dirname(__file__), "..", "scripts", "relax_shape.py")
    return [sys.executable, script, "--shape", "icosahedron", "--vertices", "2562", "--r", "10", "--gamma", "0.33",
            "--upsilon", "4", "--checkpoint-every", "1", "--out", str(out), "--no-render", "--quiet", *extra]


def _without_timings(summary_path):
    s = json.loads(summary_path.read_text())
    s.pop("seconds")
    s["config"]["run"].pop("out")
    return s


def test_kill_9_at_a_random_moment_resumes_bit_for_bit_with_the_default_threads(tmp_path):
    """Two uninterrupted runs are byte-identical; a run killed with SIGKILL and resumed matches them."""
    import signal
    import subprocess
    import time

    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")}
    runs = {}
    for name in ("a", "b"):
        t = time.perf_counter()
        subprocess.run(_relax_cmd(tmp_path / name), check=True, env=env, capture_output=True)
        runs[name] = time.perf_counter() - t
    a, b = tmp_path / "a", tmp_path / "b"
    assert (a / "final.vtu").read_bytes() == (b / "final.vtu").read_bytes()
    assert _without_timings(a / "summary.json") == _without_timings(b / "summary.json")
    rng = np.random.default_rng(20261218)
    k = tmp_path / "k"
    proc = subprocess.Popen(_relax_cmd(k), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (k / "checkpoint.npz").exists() and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.6) * min(runs.values()))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if (k / "summary.json").exists():       # it finished before the kill: nothing to test, run a shorter slice
        pytest.skip("the run finished before the kill")
    r = subprocess.run(_relax_cmd(k, "--resume", str(k))[:2] + ["--resume", str(k), "--quiet"], env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (k / "final.vtu").read_bytes() == (a / "final.vtu").read_bytes()
    assert _without_timings(k / "summary.json") == _without_timings(a / "summary.json")


def test_a_torn_checkpoint_warns_and_resumes_from_the_previous_one(tmp_path, caplog):
    import logging

    from relax.cli.relax_shape import main

    full = RunConfig(out=str(tmp_path / "full"), **BASE)
    res_full, _ = run_relaxation(full, handle_signals=False)
    part = RunConfig(out=str(tmp_path / "part"), **BASE)
    run_relaxation(part, stop_after=res_full.nit // 2, handle_signals=False)
    ck = tmp_path / "part" / "checkpoint.npz"
    assert (tmp_path / "part" / "checkpoint.prev.npz").exists()
    data = ck.read_bytes()
    ck.write_bytes(data[: len(data) // 2])           # the newest checkpoint lost its tail
    with caplog.at_level(logging.WARNING):
        assert main(["--resume", str(tmp_path / "part"), "--quiet"]) == 0
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "checkpoint.npz: cannot be read" in warnings[0] and "checkpoint.prev.npz" in warnings[0]
    s = json.loads((tmp_path / "part" / "summary.json").read_text())
    assert s["iterations"] == res_full.nit and s["final"]["E"] == res_full.fun


def test_no_readable_checkpoint_is_one_error_line_and_exit_2(tmp_path, capsys):
    from relax.cli.relax_shape import main

    part = RunConfig(out=str(tmp_path / "part"), **BASE)
    run_relaxation(part, stop_after=6, handle_signals=False)
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):
        (tmp_path / "part" / name).write_bytes(b"PK\x03\x04 not a zip archive")
    assert main(["--resume", str(tmp_path / "part"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no usable checkpoint") and "checkpoint.prev.npz" in err[0]
    assert "Traceback" not in err[0]
