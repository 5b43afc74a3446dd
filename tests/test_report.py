"""The sweep report is written from results.csv through its analysis: the analysis is plain data that
round-trips through analysis.json, the answer paragraph follows the data, the prose and the figures are
functions of the saved analysis alone (synthetic sweeps)."""
import json
import logging
import math
import re
import shutil
import warnings
from dataclasses import asdict

import pytest

from relax.phase.relaxed import (CLASS_FAMILY, RelaxedAnalysis, analyse, load_analysis, mean_edge_at,
                                 resolution_limit)
from relax.workflows.prose import answer_paragraph, sweep_markdown
from relax.workflows.report import summarise, write_report
from relax.workflows.sweep import COLUMNS, SweepConfig, csv_line

CFG = dict(r="1,10,20", gamma="0.1,0.5", upsilon=4.0, pi=0.0, vertices=642, max_vertices=10242)
CLASS = {"sphere": "sphere-like", "icosahedron": "icosahedral", "platelet": "platelet"}


def _row(point, r, g, template, status, cls=None, E=math.nan, err=math.nan, E_fixed=0.0, H_edge=0.1):
    row = {c: math.nan for c in COLUMNS}
    row.update(point=point, r=r, gamma=g, template=template, status=status, E_fixed=E_fixed, H_edge=H_edge,
               flags="", message="synthetic", vertices=642, vertices_fine=2562 if status == "minimum" else 0,
               iterations=1, iterations_fine=1, saddles=0, mode_l=2, left_family=status in ("left_family", "unbounded"),
               E_extrapolated=E, E_error=err, E_relaxed=E + 0.1 if status == "minimum" else E_fixed - 1.0,
               lambda_min=1.0 if status == "minimum" else math.nan)
    row["class"] = cls or CLASS[template]
    return row


def _write(folder, rows):
    folder.mkdir()
    cfg = SweepConfig(out=str(folder), **CFG)
    (folder / "sweep.json").write_text(json.dumps(cfg.physics()))
    (folder / "results.csv").write_text(csv_line({c: c for c in COLUMNS}) + "".join(csv_line(r) for r in rows))
    return folder


def _escapes(p, r, g):
    return [_row(p, r, g, "sphere", "left_family", "other", E_fixed=-1.0, H_edge=1.2),
            _row(p, r, g, "icosahedron", "unbounded", "other", E_fixed=-2.0, H_edge=2.0),
            _row(p, r, g, "platelet", "under_resolved", "platelet", E_fixed=-3.0, H_edge=0.8)]


def sweep_a(tmp_path):
    """(1, 0.1): sphere wins fixed and relaxed; (1, 0.5): fixed icosahedron, the lowest minimum a platelet;
    (10, *) and (20, *): no minimum anywhere."""
    rows = [_row(0, 1.0, 0.1, "sphere", "minimum", E=-10.0, err=0.01, E_fixed=-9.0),
            _row(0, 1.0, 0.1, "icosahedron", "minimum", "sphere-like", E=-9.9, err=0.01, E_fixed=-5.0),
            _row(0, 1.0, 0.1, "platelet", "saddle", "platelet", E_fixed=20.0),
            _row(1, 1.0, 0.5, "sphere", "minimum", E=-40.0, err=0.1, E_fixed=-30.0),
            _row(1, 1.0, 0.5, "icosahedron", "left_family", "other", E_fixed=-35.0, H_edge=1.5),
            _row(1, 1.0, 0.5, "platelet", "minimum", E=-50.0, err=0.2, E_fixed=-20.0)]
    p = 2
    for r in (10.0, 20.0):
        for g in (0.1, 0.5):
            rows += _escapes(p, r, g)
            p += 1
    return _write(tmp_path / "a", rows)


def sweep_b(tmp_path):
    """(1, 0.1): no minimum; (1, 0.5): the icosahedron keeps the lowest minimum and wins fixed;
    (10, 0.1): fixed sphere, lowest minimum a platelet within the error bars of the sphere's."""
    rows = [_row(0, 1.0, 0.1, "sphere", "saddle", E_fixed=-9.0),
            _row(0, 1.0, 0.1, "icosahedron", "stalled", E_fixed=-5.0),
            _row(0, 1.0, 0.1, "platelet", "mesh_failure", E_fixed=20.0),
            _row(1, 1.0, 0.5, "sphere", "minimum", E=-40.0, err=0.1, E_fixed=-30.0),
            _row(1, 1.0, 0.5, "icosahedron", "minimum", E=-60.0, err=0.1, E_fixed=-35.0),
            _row(1, 1.0, 0.5, "platelet", "minimum", "platelet", E=-50.0, err=0.2, E_fixed=-20.0),
            _row(2, 10.0, 0.1, "sphere", "minimum", E=-100.0, err=2.0, E_fixed=-90.0),
            _row(2, 10.0, 0.1, "icosahedron", "unbounded", "other", E_fixed=-80.0, H_edge=3.0),
            _row(2, 10.0, 0.1, "platelet", "minimum", E=-101.0, err=2.0, E_fixed=-70.0)]
    p = 3
    for r, g in ((10.0, 0.5), (20.0, 0.1), (20.0, 0.5)):
        rows += _escapes(p, r, g)
        p += 1
    return _write(tmp_path / "b", rows)


def _section(text, start, stops=("**It is not**", "**No template family", "The sphere family")):
    i = text.index(start)
    ends = [text.index(s, i + 1) for s in stops if s in text[i + 1:]]
    return text[i: min(ends) if ends else len(text)]


def test_answer_paragraph_follows_the_data(tmp_path):
    a = answer_paragraph(summarise(sweep_a(tmp_path)))
    b = answer_paragraph(summarise(sweep_b(tmp_path)))
    assert a != b
    # sweep a
    assert a.startswith("Of the 6 grid points, 2 keep at least one certified")
    agree = _section(a, "**The fixed-template winner is also")
    assert "(r, Γ) = (1, 0.1), sphere" in agree and "(1, 0.5)" not in agree
    differ = _section(a, "**It is not**")
    assert "(r, Γ) = (1, 0.5), fixed winner icosahedron, lowest certified minimum platelet" in differ
    assert "the icosahedron family keeps no certified minimum there" in differ
    none = _section(a, "**No template family")
    assert "at 4 points" in none
    for pt in ("(10, 0.1)", "(10, 0.5)", "(20, 0.1)", "(20, 0.5)"):
        assert f"(r, Γ) = {pt}" in none
    assert "sphere: left_family" in none and "platelet: under_resolved" in none
    assert "The icosahedron family keeps a certified minimum at 0 of 6 points." in a
    # sweep b: the same points, other data, other answer
    assert b.startswith("Of the 6 grid points, 2 keep at least one certified")
    agree = _section(b, "**The fixed-template winner is also")
    assert "(r, Γ) = (1, 0.5), icosahedron" in agree
    differ = _section(b, "**It is not**")
    assert "(r, Γ) = (10, 0.1), fixed winner sphere, lowest certified minimum platelet" in differ
    assert "not decided within the error bars" in differ
    none = _section(b, "**No template family")
    assert "(r, Γ) = (1, 0.1)" in none and "sphere: saddle" in none and "icosahedron: stalled" in none
    assert "The icosahedron family keeps a certified minimum at 1 of 6 points: (1, 0.5)." in b


def test_agreement_counts_certified_minima_only(tmp_path):
    s = summarise(sweep_a(tmp_path))
    assert asdict(s.agreement) == {"agree": 1, "differ": 1, "none": 4, "with_minimum": 2, "points": 6,
                                   "fraction": 0.5, "fraction_all": pytest.approx(1 / 6)}
    p = s.points[1]
    assert p.fixed_winner == "icosahedron" and p.lowest == "platelet" and p.decided
    s = summarise(sweep_b(tmp_path))
    assert [p.verdict for p in s.points] == ["none", "agree", "differ", "none", "none", "none"]
    assert not s.points[2].decided


def test_resolution_limit_from_budget_and_rows(tmp_path):
    s = summarise(sweep_a(tmp_path))
    res = s.resolution
    assert mean_edge_at(10242) == pytest.approx(0.0376, rel=0.01)   # the icosphere's mean edge at R = 1
    assert res.r_uniform == pytest.approx(0.5 / mean_edge_at(10242))
    assert res.r_first_under_resolved == 10.0
    assert len(res.under_resolved) == 4 and all(u.template == "platelet" for u in res.under_resolved)
    assert {e.r for e in res.coarse_escapes} == {1.0, 10.0, 20.0}
    assert res.r_resolved_max == 1.0
    assert resolution_limit(s.config, []).r_first_under_resolved is None


def test_report_and_figures_without_font_warnings(tmp_path, caplog):
    out = sweep_b(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level(logging.WARNING, logger="matplotlib"):
            write_report(out)
    assert not [r for r in caplog.records if r.name.startswith("matplotlib")], caplog.text
    text = (out / "report.md").read_text()
    assert answer_paragraph(summarise(out)) in text
    assert re.search(r"ended `under_resolved`.*from r = 10", text)
    assert "| `under_resolved` | 3 |" in text
    for f in ("relaxed_phase.png", "relaxed_gain.png", "gallery.png"):
        assert (out / f).stat().st_size > 10_000
    assert "](gallery.png)" in text


def test_error_bar_check_names_minima_above_their_template(tmp_path):
    assert summarise(sweep_a(tmp_path)).error_bars.above == []
    rows = [_row(0, 1.0, 0.1, "sphere", "minimum", E=-8.0, err=0.5, E_fixed=-9.0),    # 1.0 above, bar 0.5
            _row(0, 1.0, 0.1, "icosahedron", "minimum", "sphere-like", E=-9.9, err=0.01, E_fixed=-5.0),
            _row(0, 1.0, 0.1, "platelet", "saddle", "platelet", E_fixed=20.0)]
    for p, (r, g) in enumerate(((1.0, 0.5), (10.0, 0.1), (10.0, 0.5), (20.0, 0.1), (20.0, 0.5)), start=1):
        rows += _escapes(p, r, g)
    eb = summarise(_write(tmp_path / "c", rows)).error_bars
    assert [(b.template, b.r, b.gamma) for b in eb.above] == [("sphere", 1.0, 0.1)]
    assert eb.above[0].excess == pytest.approx(1.0) and eb.minima == 2 and not eb.fixed_resolved


def sweep_c(tmp_path):
    """(1, 0.1): the sphere template relaxed into an icosahedral minimum, the lowest at that point (the fixed
    winner by the rows' E_fixed is the sphere); the icosahedron template stayed icosahedral but higher."""
    rows = [_row(0, 1.0, 0.1, "sphere", "minimum", "icosahedral", E=-12.0, err=0.05, E_fixed=-9.0),
            _row(0, 1.0, 0.1, "icosahedron", "minimum", E=-11.0, err=0.05, E_fixed=-5.0),
            _row(0, 1.0, 0.1, "platelet", "saddle", E_fixed=20.0)]
    for p, (r, g) in enumerate(((1.0, 0.5), (10.0, 0.1), (10.0, 0.5), (20.0, 0.1), (20.0, 0.5)), start=1):
        rows += _escapes(p, r, g)
    return _write(tmp_path / "c", rows)


def test_class_family_covers_every_shape_class():
    from relax.mesh.descriptors import FAMILIES
    from shapes.names import TEMPLATE_NAMES

    assert set(CLASS_FAMILY) == set(FAMILIES)
    assert set(CLASS_FAMILY.values()) == set(TEMPLATE_NAMES) | {"other"}


def test_lowest_minimum_is_coloured_by_its_class_not_its_template(tmp_path):
    a = summarise(sweep_c(tmp_path))
    p = a.points[0]
    low = p.lowest_outcome()
    assert (low.template, low.family, low.shape_class) == ("sphere", "icosahedron", "icosahedral")
    assert p.fixed_winner == "sphere" and p.verdict == "differ"       # E_fixed: sphere -9 < icosahedron -5
    assert p.minima == {"icosahedron": "sphere"}                       # the icosahedron template's -11 is higher
    assert [o.template for o in p.transitions()] == ["sphere"]
    assert low.changed_family and not p.outcomes["icosahedron"].changed_family
    assert "1 template relaxed into a certified minimum of another family: sphere → icosahedral at (1, 0.1)" \
        in answer_paragraph(a)


def test_analysis_round_trips_through_json(tmp_path):
    rows = [_row(0, 1.0, 0.1, "sphere", "minimum", E=-10.0, err=math.inf, E_fixed=-9.0)]
    from relax.workflows.report import sweep_settings

    a = analyse(sweep_settings(sweep_a(tmp_path)), rows, timings={(0, "sphere"): 2.5})
    text = a.to_json()
    strict = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    b = RelaxedAnalysis.from_dict(strict)
    assert b.to_json() == text
    o = b.points[0].outcomes["sphere"]
    assert o.E == -10.0 and math.isinf(o.E_error) and o.lambda_min == 1.0
    assert math.isnan(b.points[0].outcomes["sphere"].E_relaxed_fine)
    assert b.timings.cells[0].median == 2.5 and b.agreement.fraction == 1.0
    with pytest.raises(ValueError, match="schema 99"):
        RelaxedAnalysis.from_dict(dict(strict, schema=99))
    with pytest.raises(ValueError, match="lacks the column"):
        analyse(a.config, [{"point": 0}])
    with pytest.raises(ValueError, match="lacks max_vertices"):
        analyse({k: v for k, v in a.config.items() if k != "max_vertices"}, rows)


def test_prose_and_figures_come_from_the_saved_analysis_alone(tmp_path):
    """report.md is the prose of analysis.json; with the sweep's files gone, the analysis still gives the
    same text and draws both figures."""
    from matplotlib.colors import to_rgba

    from relax.viz.diagrams import FILL, plot_relaxed_gain, plot_relaxed_phase

    out = sweep_c(tmp_path)
    write_report(out, title="T")
    saved = tmp_path / "only" / "analysis.json"
    saved.parent.mkdir()
    shutil.copy(out / "analysis.json", saved)
    shutil.rmtree(out)
    a = load_analysis(saved)
    text = sweep_markdown(a, title="T")
    assert text.startswith("# T\n") and "earlier report" not in text
    assert "## Figures" in text and "![relaxed phase diagram](relaxed_phase.png)" in text
    fig = plot_relaxed_phase(a, saved.parent / "relaxed_phase.png")
    plot_relaxed_gain(a, saved.parent / "relaxed_gain.png")
    for f in ("relaxed_phase.png", "relaxed_gain.png"):
        assert (saved.parent / f).stat().st_size > 10_000
    labels = [t.get_text().replace("\n", " ") for t in fig.legends[0].texts]
    assert "sphere → icosahedral minimum" in labels and not any("icosahedron →" in x for x in labels)
    mesh = fig.axes[0].collections[0]
    colours = mesh.cmap(mesh.norm(mesh.get_array()))                  # (Γ, r) cells, Γ = 0.1 first
    assert tuple(colours.reshape(2, 3, 4)[0, 0]) == pytest.approx(to_rgba(FILL["icosahedron"]))
    assert tuple(colours.reshape(2, 3, 4)[1, 0]) == pytest.approx(to_rgba(FILL["none"]))


def test_report_md_is_the_prose_of_its_analysis(tmp_path):
    out = sweep_b(tmp_path)
    write_report(out, wall_seconds=90.0, title="Title")
    assert (out / "report.md").read_text() == sweep_markdown(load_analysis(out / "analysis.json"), title="Title")
    assert "Wall time of the sweep: 1.5 min." in (out / "report.md").read_text()
