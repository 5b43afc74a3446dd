"""The main job's settings (one place for grids and budget) and, slow, the quick job end to end."""
import subprocess
import sys
from pathlib import Path

import pytest

from relax.workflows.reproduce import RELAX_POINT, JobSettings, settings
from relax.workflows.sweep import SweepConfig, parse_grid

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"


def _configs(s: JobSettings):
    yield SweepConfig(out="x", r=s.r, gamma=s.gamma, upsilon=s.upsilon, pi=0.0, templates=s.templates,
                      vertices=s.vertices, max_vertices=s.max_vertices, target=s.target, max_iter=s.max_iter)
    if s.gravity_pi > 0:
        yield SweepConfig(out="x", r=s.gravity_r, gamma=s.gravity_gamma, upsilon=s.upsilon, pi=s.gravity_pi,
                          templates=s.templates, vertices=s.vertices, max_vertices=s.max_vertices, target=s.target,
                          max_iter=s.max_iter)


def test_default_job_is_the_documented_grid_and_budget():
    s = settings(False)
    assert parse_grid(s.r, "r") == pytest.approx([1.0, 2.0913, 4.3734, 9.1461, 19.127, 40.0], rel=1e-4)
    g = parse_grid(s.gamma, "gamma")
    assert len(g) == 6 and g[0] == pytest.approx(0.02) and g[-1] == pytest.approx(2.0) and min(g) > 0
    assert (s.vertices, s.max_vertices, s.target, s.upsilon, s.workers) == (642, 10242, 0.5, 4.0, 2)
    assert s.table_vertices == 40962
    # gravity where it matters at resolvable r: Pi r^4 of order 1-10
    pr4 = [s.gravity_pi * r ** 4 for r in parse_grid(s.gravity_r, "r")]
    assert min(pr4) >= 1.0 and max(pr4) <= 10.0 + 1e-9
    assert len(list(_configs(s))) == 2          # both sweeps are valid configurations


def test_quick_job_is_2x3_with_the_paper_point_on_its_grid():
    s = settings(True)
    assert len(parse_grid(s.r, "r")) == 2 and len(parse_grid(s.gamma, "gamma")) == 3
    assert s.warmup
    assert RELAX_POINT["r"] in parse_grid(s.r, "r") and RELAX_POINT["gamma"] in parse_grid(s.gamma, "gamma")
    assert s.max_vertices == 4 * s.vertices - 6 and s.gravity_pi == 0
    list(_configs(s))
    assert settings(True, workers=1).workers == 1


@pytest.mark.slow
def test_quick_job_end_to_end(tmp_path):
    out = tmp_path / "quick"
    r = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out), "--quiet"], capture_output=True,
                       text=True, timeout=1800)
    assert r.returncode == 0, r.stderr
    text = (out / "report.md").read_text()
    for needle in ("## 4. The relaxed phase diagram", "Where resolution stops it", "Agreement on certified minima",
                   "Closing note", "vertex budget"):
        assert needle in text
    for f in ("sweep/relaxed_phase.png", "sweep/relaxed_gain.png", "sweep/gallery.png", "sweep/report.md",
              "table1.md", "job.json"):
        assert (out / f).exists(), f
    assert "](sweep/gallery.png)" in text and "](gallery.png)" in (out / "sweep" / "report.md").read_text()
    assert "Substituting" not in r.stderr
    assert "bad X server" not in r.stderr and "WARN" not in r.stderr, r.stderr
