"""The sweep report is written from results.csv: the answer paragraph follows the data (synthetic sweeps)."""
import json
import logging
import math
import re
import warnings

import pytest

from relax.workflows.report import answer_paragraph, mean_edge_at, resolution_limit, summarise, write_report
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
    assert s["agreement"] == {"agree": 1, "differ": 1, "none": 4, "with_minimum": 2, "points": 6,
                              "fraction": 0.5, "fraction_all": pytest.approx(1 / 6)}
    p = s["points"][1]
    assert p["fixed_winner"] == "icosahedron" and p["lowest"]["template"] == "platelet" and p["decided"]
    s = summarise(sweep_b(tmp_path))
    assert [p["verdict"] for p in s["points"]] == ["none", "agree", "differ", "none", "none", "none"]
    assert not s["points"][2]["decided"]


def test_resolution_limit_from_budget_and_rows(tmp_path):
    s = summarise(sweep_a(tmp_path))
    res = s["resolution"]
    assert mean_edge_at(10242) == pytest.approx(0.0376, rel=0.01)   # the icosphere's mean edge at R = 1
    assert res["r_uniform"] == pytest.approx(0.5 / mean_edge_at(10242))
    assert res["r_first_under_resolved"] == 10.0
    assert len(res["under_resolved"]) == 4 and all(u["template"] == "platelet" for u in res["under_resolved"])
    assert {e["r"] for e in res["coarse_escapes"]} == {1.0, 10.0, 20.0}
    assert res["r_resolved_max"] == 1.0
    assert resolution_limit(s["config"], [])["r_first_under_resolved"] is None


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
    from relax.workflows.report import consistency

    assert consistency(summarise(sweep_a(tmp_path))) == []
    rows = [_row(0, 1.0, 0.1, "sphere", "minimum", E=-8.0, err=0.5, E_fixed=-9.0),    # 1.0 above, bar 0.5
            _row(0, 1.0, 0.1, "icosahedron", "minimum", "sphere-like", E=-9.9, err=0.01, E_fixed=-5.0),
            _row(0, 1.0, 0.1, "platelet", "saddle", "platelet", E_fixed=20.0)]
    for p, (r, g) in enumerate(((1.0, 0.5), (10.0, 0.1), (10.0, 0.5), (20.0, 0.1), (20.0, 0.5)), start=1):
        rows += _escapes(p, r, g)
    bad = consistency(summarise(_write(tmp_path / "c", rows)))
    assert [(b["template"], b["r"], b["gamma"]) for b in bad] == [("sphere", 1.0, 0.1)]
    assert bad[0]["excess"] == pytest.approx(1.0)
