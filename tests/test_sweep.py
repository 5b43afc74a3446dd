"""The validation sweep: identical results serial / process pool / Dask, resume after a kill, bad input."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from relax.workflows.sweep import SweepConfig, SweepError, parse_grid, read_results, run_sweep

GRID = dict(r="1,6,20", gamma="0.1,0.5,2", upsilon=4.0, pi=0.0, vertices=642, max_iter=25)
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "validate_phase_diagram.py"


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    info = run_sweep(SweepConfig(out=str(out), workers=1, **GRID))
    assert info["computed"] == 27 and info["total"] == 27
    return out


def test_grid_parsing():
    assert parse_grid("1,2,3", "r") == [1.0, 2.0, 3.0]
    assert parse_grid("1:100:3:log", "r") == pytest.approx([1.0, 10.0, 100.0])
    assert parse_grid("0:1:3", "gamma") == pytest.approx([0.0, 0.5, 1.0])
    for bad, msg in [("", "empty grid"), ("1:2", "start:stop:count"), ("a,b", "not a comma-separated"),
                     ("1,nan", "non-finite"), ("0:1:3:log", "positive ends"), ("1:2:0", "count must be")]:
        with pytest.raises(SweepError, match=msg):
            parse_grid(bad, "r")


def test_serial_rows_complete_and_sane(serial):
    rows = read_results(serial / "results.csv")
    assert len(rows) == 27
    assert len({(r["point"], r["template"]) for r in rows}) == 27
    for r in rows:
        assert float(r["volume_error"]) < 1e-10
        assert float(r["E_relaxed"]) <= float(r["E_fixed"]) + 1e-9 * abs(float(r["E_fixed"]))
    assert len(list((serial / "meshes").glob("*.vtu"))) == 27
    lines = (serial / "timings.csv").read_text().splitlines()
    assert len(lines) == 28


def test_process_pool_gives_identical_csv(serial, tmp_path):
    run_sweep(SweepConfig(out=str(tmp_path / "pool"), workers=2, **GRID))
    assert (tmp_path / "pool" / "results.csv").read_bytes() == (serial / "results.csv").read_bytes()


def test_dask_local_cluster_gives_identical_csv(serial, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        run_sweep(SweepConfig(out=str(tmp_path / "dask"), scheduler=c.scheduler_address, **GRID))
    assert (tmp_path / "dask" / "results.csv").read_bytes() == (serial / "results.csv").read_bytes()


def test_killed_sweep_resumes_without_duplicates(serial, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, str(SCRIPT), "--r", GRID["r"], "--gamma", GRID["gamma"], "--upsilon", "4", "--pi", "0",
           "--vertices", "642", "--max-iter", "25", "--workers", "1", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    csv_path = out / "results.csv"
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 6:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(read_results(csv_path))
    assert 0 < n_before < 27
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{27 - n_before} relaxations computed, {n_before} already done" in done.stdout
    assert csv_path.read_bytes() == (serial / "results.csv").read_bytes()
    assert (out / "report.md").exists() and (out / "phase_relaxed.png").exists()


def test_bad_input_and_foreign_results_untouched(serial, tmp_path):
    with pytest.raises(SweepError, match="empty grid"):
        SweepConfig(out=str(tmp_path / "a"), r="", gamma="1")
    with pytest.raises(SweepError, match="unknown template"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="1", templates="sphere,cube")
    with pytest.raises(SweepError, match="non-finite"):
        SweepConfig(out=str(tmp_path / "a"), r="1,inf", gamma="1")
    with pytest.raises(SweepError, match="non-finite"):
        SweepConfig(out=str(tmp_path / "a"), r="1", gamma="nan")
    before = (serial / "results.csv").read_bytes()
    other = dict(GRID, upsilon=2.0)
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


def test_config_file_drives_the_sweep(tmp_path):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text('r = "2"\ngamma = "1.0"\nupsilon = 0.0\nvertices = 642\nmax_iter = 10\nworkers = 1\n'
                   'templates = "sphere"\n' + f'out = "{tmp_path / "c"}"\n')
    r = subprocess.run([sys.executable, str(SCRIPT), "--config", str(cfg), "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rows = read_results(tmp_path / "c" / "results.csv")
    assert len(rows) == 1 and rows[0]["template"] == "sphere" and float(rows[0]["r"]) == 2.0


def test_report_figures_log_no_font_substitution(serial, caplog):
    """The figures' mathtext (calligraphic E) needs no fallback font: no 'Substituting symbol' lines."""
    from relax.workflows.report import write_report

    with caplog.at_level("DEBUG", logger="matplotlib"):
        s = write_report(serial)
    assert s["complete"]
    assert not [r.getMessage() for r in caplog.records if "Substitut" in r.getMessage()]
