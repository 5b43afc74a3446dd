"""The main job's settings (one place for grids and budget) and, slow, the quick job end to end."""
import subprocess
import sys
from pathlib import Path

import pytest

from relax.workflows.reproduce import FULL_BUDGET, QUICK_BUDGET, RELAX_POINT, JobSettings, settings, sweep_config
from relax.workflows.sweep import parse_grid

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"


def _configs(s: JobSettings):
    yield sweep_config(s, "x", 0.0, s.r, s.gamma)
    if s.gravity_pi > 0:
        yield sweep_config(s, "x", s.gravity_pi, s.gravity_r, s.gravity_gamma)


def test_default_job_is_the_documented_grid_and_budget():
    s = settings(False)
    assert parse_grid(s.r, "r") == pytest.approx([1.0, 2.0913, 4.3734, 9.1461, 19.127, 40.0], rel=1e-4)
    g = parse_grid(s.gamma, "gamma")
    assert len(g) == 6 and g[0] == pytest.approx(0.02) and g[-1] == pytest.approx(2.0) and min(g) > 0
    assert (s.vertices, s.max_vertices, s.target, s.upsilon, s.workers) == (642, FULL_BUDGET, 0.5, 4.0, 2)
    assert s.table_vertices == 40962
    # gravity where it matters at resolvable r: Pi r^4 of order 1-10
    pr4 = [s.gravity_pi * r ** 4 for r in parse_grid(s.gravity_r, "r")]
    assert min(pr4) >= 1.0 and max(pr4) <= 10.0 + 1e-9
    configs = list(_configs(s))
    assert len(configs) == 2          # both sweeps are valid configurations
    assert all(c.relax.max_iter == 1000 and c.resolve == s.resolve for c in configs)


def test_quick_job_is_2x3_with_the_paper_point_on_its_grid():
    s = settings(True)
    assert len(parse_grid(s.r, "r")) == 2 and len(parse_grid(s.gamma, "gamma")) == 3
    assert s.warmup
    assert RELAX_POINT["r"] in parse_grid(s.r, "r") and RELAX_POINT["gamma"] in parse_grid(s.gamma, "gamma")
    # the budget holds the sphere with stretching resolved at both levels: its defect cores take
    # the 642-vertex template to about 5,500 vertices at the coarse level (a quarter of the budget)
    assert s.max_vertices == QUICK_BUDGET and s.max_vertices // 4 >= 6000 and s.gravity_pi == 0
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


def test_job_report_is_the_prose_of_its_saved_analysis(tmp_path):
    """The main job's analysis round-trips through analysis.json and its report.md is written from it alone."""
    from dataclasses import asdict

    from test_report import sweep_b

    from relax.tables import paper_table
    from relax.workflows.job_analysis import JobAnalysis, PaperPoint, SweepRun, load_job_analysis, table1_data
    from relax.workflows.job_prose import job_markdown
    from relax.workflows.report import summarise
    from shapes.names import TEMPLATE_NAMES

    paper = paper_table()
    ours = {n: dict(paper.row(n), E_H_signed=0.9 * paper.get(n, "E_H"), E_H_paper=paper.get(n, "E_H"))
            for n in TEMPLATE_NAMES}
    t1 = table1_data({"vertices": 2562, "ours": ours, "authors": {}}, paper)
    assert [r["diff_percent"] for r in t1["rows"] if r["term"] == "E_H (signed)"] == pytest.approx([-10.0] * 3)
    assert t1["eh_gap"] == pytest.approx(0.1 * paper.get("platelet", "E_H"))
    fixed = {"paper": {"window": [0.02, 1.12], "r_peak": 8.5},
             "ours_signed": {"window": None, "r_peak": None, "note": "no window"},
             "ours_paper": {"window": [0.03, 0.1], "r_peak": 24.0},
             "delta_gamma": {"R_um": [1.0, 10.0], "mN_per_m": [0.87, 0.13], "upsilon": 3.6, "pi": 6.7e-9}}
    a = summarise(sweep_b(tmp_path))
    j = JobAnalysis(out="out/quick", quick=True, settings=settings(True).record(), seconds=120.0,
                    stages={"Table 1": 40.0, "relaxed diagram sweep": 60.0}, reused=["Table 1"], table1=t1,
                    fixed=fixed, sweeps={"main": SweepRun(folder="sweep", wall=60.0, computed=18, analysis=a)},
                    paper_point=PaperPoint(parameters=dict(RELAX_POINT), sweep="main", point=2, renders=["sphere"]))
    j.save(tmp_path / "analysis.json")
    k = load_job_analysis(tmp_path / "analysis.json")
    assert k.to_dict() == j.to_dict()
    text = job_markdown(k)
    assert text == job_markdown(j) and "earlier report" not in text
    assert "| E_H (signed) | platelet | 112 | 100.800 | -10.0 % | — |" in text
    assert "**2.0 min** wall time" in text and "| Table 1 | 40 (earlier run) |" in text
    assert "![relaxed phase diagram](sweep/relaxed_phase.png)" in text
    assert "| sphere | minimum | -90 | -99.9 → nan | -100 ± 2 | sphere-like | 1 | 0.1 | 642/2562 |" in text


def test_the_job_report_links_the_cooling_studies_found_in_its_folder(tmp_path):
    """A cooling diagram and a relaxed Fig. 3 written into the job folder (droplet-relax cooling
    --out <job>/<name>) are read back into the job's analysis and quoted with their figures."""
    from relax.io.meshio_io import write_json
    from relax.workflows.job_analysis import cooling_studies
    from relax.workflows.job_prose import _cooling_section, figure_index

    (tmp_path / "cooling").mkdir()
    (tmp_path / "fig3").mkdir()
    gc = (4 * 10 - 6) / 10 ** 2  # SPEC section 6: the sphere's l = 2 mode at r = 10, Upsilon 0
    write_json(tmp_path / "cooling" / "cooling_diagram.json",
               {"upsilon": 0.0, "pi": 0.0, "start": 1.5, "stop": 0.1, "vertices": 2562, "seconds": 90.0,
                "points": [{"r": 10.0, "gamma_c": gc, "mode_l": 2, "multiplicity": 5, "kind": "symmetry-breaking",
                            "jumped_to": {"class": "prolate", "E": 1.0, "status": "minimum"}, "seconds": 90.0,
                            "folder": "r_10"},
                           {"r": 2.0, "gamma_c": None, "mode_l": None, "multiplicity": None, "kind": None,
                            "jumped_to": None, "seconds": 5.0, "folder": "r_2"}]})
    write_json(tmp_path / "fig3" / "faceting_sizes.json",
               {"gammas": [0.33], "rs": [8, 16], "upsilon_max": 20.0, "pi": 0.0, "vertices": 642, "seconds": 60.0,
                "curves": [{"gamma": 0.33, "upsilon": [20.0, 10.0], "r_faceted": [16.0, None], "r_lower": [None, None],
                            "any_faceted": True, "branches": []}]})
    (tmp_path / "sweep").mkdir()
    found = cooling_studies(tmp_path)
    assert [c["folder"] for c in found] == ["cooling", "fig3"]
    assert found[0]["points"][0]["gamma_c"] == pytest.approx(0.34, rel=1e-12)

    class J:
        cooling, out, sweeps, paper_point = found, str(tmp_path), {}, None

    text = "\n".join(_cooling_section(J))
    assert "| 10 | 0.34 | 2 | 5 | symmetry-breaking | prolate (minimum) |" in text
    assert "| 2 | stable | — | — | — | — |" in text
    assert "Γ = 0.33: a certified faceted minimum at Υ 20: r ≥ 16." in text
    assert "![cooling_diagram.png](cooling/cooling_diagram.png)" in text
    idx = "\n".join(figure_index(J))
    assert "[cooling/cooling_diagram.png](cooling/cooling_diagram.png)" in idx
    assert "[fig3/faceting_sizes.png](fig3/faceting_sizes.png)" in idx
