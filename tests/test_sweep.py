"""The validation sweep on resolved minima: identical rows serial / process pool / Dask, resume after a kill,
under_resolved within a small budget, bad input, --report-only."""
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from relax.workflows.sweep import COLUMNS, SweepConfig, SweepError, grid_tasks, parse_grid, read_results, run_sweep, \
    run_task

# 2 x 2 points, the sphere without stretching, coarse 642 -> fine 2562: (1, *) and (40, 2) are certified
# minima at both levels; at (40, 0.05) the sphere is unstable and runs away into features the coarse
# budget (640 vertices) cannot resolve: under_resolved
GRID = dict(r="1,40", gamma="0.05,2", upsilon=0.0, pi=0.0, vertices=642, max_vertices=2562, templates="sphere")
N_TASKS = 4
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "validate_phase_diagram.py"


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    info = run_sweep(SweepConfig(out=str(out), workers=1, **GRID))
    assert info["computed"] == N_TASKS and info["total"] == N_TASKS
    return out


def test_grid_parsing():
    assert parse_grid("1,2,3", "r") == [1.0, 2.0, 3.0]
    assert parse_grid("1:100:3:log", "r") == pytest.approx([1.0, 10.0, 100.0])
    assert parse_grid("0:1:3", "gamma") == pytest.approx([0.0, 0.5, 1.0])
    for bad, msg in [("", "empty grid"), ("1:2", "start:stop:count"), ("a,b", "not a comma-separated"),
                     ("1,nan", "non-finite"), ("0:1:3:log", "positive ends"), ("1:2:0", "count must be")]:
        with pytest.raises(SweepError, match=msg):
            parse_grid(bad, "r")


def test_serial_rows_are_resolution_studies(serial):
    rows = read_results(serial / "results.csv")
    assert len(rows) == N_TASKS
    assert len({(r["point"], r["template"]) for r in rows}) == N_TASKS
    for c in ("status", "lambda_min", "E_relaxed", "E_relaxed_fine", "E_extrapolated", "E_error", "vertices",
              "vertices_fine", "H_edge", "class", "flags", "E_fixed", "E_S_fixed", "E_S_relaxed", "saddles",
              "gradient_norm", "iterations", "area_ratio"):
        assert c in COLUMNS
    minima = [r for r in rows if r["status"] == "minimum"]
    assert minima, "the tiny grid must hold certified minima"
    for r in minima:
        assert float(r["lambda_min"]) > 0
        assert float(r["H_edge"]) <= 0.5
        assert int(r["vertices_fine"]) > int(r["vertices"])
        assert 0 <= float(r["E_error"]) < 1e-2 * abs(float(r["E_extrapolated"])) + 0.1
        assert float(r["volume_error"]) < 1e-10
        # the relaxed coarse level lies below the template it started from (same mesh)
        assert float(r["E_relaxed"]) <= float(r["E_fixed"]) + 1e-9 * abs(float(r["E_fixed"]))
    for r in rows:
        if r["status"] != "minimum":
            assert r["E_extrapolated"] == "nan" and r["E_error"] == "nan"
    assert len(list((serial / "meshes").glob("*.vtu"))) == N_TASKS
    assert len((serial / "timings.csv").read_text().splitlines()) == N_TASKS + 1


def test_process_pool_gives_identical_csv(serial, tmp_path):
    run_sweep(SweepConfig(out=str(tmp_path / "pool"), workers=2, **GRID))
    assert (tmp_path / "pool" / "results.csv").read_bytes() == (serial / "results.csv").read_bytes()


def test_dask_local_cluster_gives_identical_csv(serial, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        run_sweep(SweepConfig(out=str(tmp_path / "dask"), scheduler=c.scheduler_address, **GRID))
    assert (tmp_path / "dask" / "results.csv").read_bytes() == (serial / "results.csv").read_bytes()


def _cmd(out):
    return [sys.executable, str(SCRIPT), "--r", GRID["r"], "--gamma", GRID["gamma"], "--upsilon", "0", "--pi", "0",
            "--vertices", "642", "--max-vertices", "2562", "--templates", GRID["templates"], "--workers", "1",
            "--out", str(out), "--quiet"]


def test_killed_sweep_resumes_to_the_identical_file(serial, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    csv_path = out / "results.csv"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(read_results(csv_path))
    assert 0 < n_before < N_TASKS
    done = subprocess.run(_cmd(out), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"{N_TASKS - n_before} relaxations computed, {n_before} already done" in done.stdout
    assert csv_path.read_bytes() == (serial / "results.csv").read_bytes()
    assert (out / "report.md").exists() and (out / "relaxed_phase.png").exists()


def test_report_only_from_results_csv_alone(serial, tmp_path):
    out = tmp_path / "copy"
    out.mkdir()
    for f in ("sweep.json", "results.csv"):
        shutil.copy(serial / f, out / f)
    r = subprocess.run([sys.executable, str(SCRIPT), "--report-only", "--out", str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    text = (out / "report.md").read_text()
    for f in ("relaxed_phase.png", "relaxed_gain.png"):
        assert (out / f).stat().st_size > 10_000
        assert f"]({f})" in text
    assert "## The answer" in text and "Agreement on certified minima only" in text
    assert "Where resolution stops it" in text and "(no timings.csv)" in text
    assert "Substituting" not in r.stderr and "findfont" not in r.stderr


def test_under_resolved_within_the_budget():
    """A minimum whose features stay above the target within the budget is never reported as a minimum.

    Sphere at (1, 2): a certified minimum at 642 vertices with per-edge |H| x edge 0.083; asked for 0.05
    with a budget of 2562 (the coarse level gets 640 < 642 vertices: no room to refine): the start mesh
    does not resolve the shape, so no status is decided on it, not even the certificate.
    """
    cfg = SweepConfig(out="unused", r="1", gamma="2", vertices=642, max_vertices=2562, target=0.05,
                      templates="sphere", workers=1)
    res = run_task(grid_tasks(cfg)[0])
    row = res["row"]
    assert row["status"] == "under_resolved"
    assert row["H_edge"] > 0.05 and row["vertices_fine"] == 0
    assert row["lambda_min"] != row["lambda_min"]     # nan: nothing is certified on an unresolved mesh
    assert row["E_extrapolated"] != row["E_extrapolated"]    # nan: no error bar for what is not resolved
    assert "H_edge" in row["message"] and "budget" in row["message"]


def test_bad_input_and_foreign_results_untouched(serial, tmp_path):
    with pytest.raises(SweepError, match="empty grid"):
        SweepConfig(out=str(tmp_path / "a"), r="", gamma="1")
    with pytest.raises(SweepError, match="unknown template"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="1", templates="sphere,cube")
    with pytest.raises(SweepError, match="non-finite"):
        SweepConfig(out=str(tmp_path / "a"), r="1,inf", gamma="1")
    with pytest.raises(SweepError, match="non-finite"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="nan")
    with pytest.raises(SweepError, match="cannot hold the fine level"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="1", vertices=642, max_vertices=2000)
    with pytest.raises(SweepError, match="vertices must be >= 642"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="1", vertices=162)
    with pytest.raises(SweepError, match="target"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="1", target=0.0)
    before = (serial / "results.csv").read_bytes()
    for other in (dict(GRID, upsilon=2.0), dict(GRID, max_vertices=10242)):
        with pytest.raises(SweepError, match="different parameters"):
            run_sweep(SweepConfig(out=str(serial), workers=1, **other))
    assert (serial / "results.csv").read_bytes() == before
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "results.csv").write_text("something else\n")
    with pytest.raises(SweepError, match="without sweep.json"):
        run_sweep(SweepConfig(out=str(stray), workers=1, **GRID))
    assert (stray / "results.csv").read_text() == "something else\n"


def test_script_reports_errors(tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPT), "--r", "", "--gamma", "1", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "empty grid" in r.stderr
    r = subprocess.run([sys.executable, str(SCRIPT), "--r", "1", "--gamma", "1", "--max-vertices", "100",
                        "--out", str(tmp_path / "y")], capture_output=True, text=True)
    assert r.returncode == 2 and "cannot hold the fine level" in r.stderr


def test_config_file_drives_the_sweep(tmp_path):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text('r = "40"\ngamma = "0.05"\nupsilon = 4.0\nvertices = 642\nmax_vertices = 2562\nworkers = 1\n'
                   'templates = "sphere"\n' + f'out = "{tmp_path / "c"}"\n')
    r = subprocess.run([sys.executable, str(SCRIPT), "--config", str(cfg), "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rows = read_results(tmp_path / "c" / "results.csv")
    assert len(rows) == 1 and rows[0]["template"] == "sphere" and float(rows[0]["r"]) == 40.0



def test_report_figures_log_no_font_substitution(serial, caplog):
    """The figures' mathtext (calligraphic E) needs no fallback font: no 'Substituting symbol' lines."""
    from relax.workflows.report import write_report

    with caplog.at_level("DEBUG", logger="matplotlib"):
        s = write_report(serial)
    assert s.complete
    assert not [r.getMessage() for r in caplog.records if "Substitut" in r.getMessage()]
