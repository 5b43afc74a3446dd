"""Branches of certified minima: the locator, the sphere's critical point, resume, the jumps."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from relax.energy.total import Parameters
from relax.optimize import STATUSES, RelaxOptions
from relax.options.continuation import ContinuationOptions
from relax.workflows.branches import locate_critical, multiplicity
from relax.workflows.continuation import COLUMNS, read_branch, run_continuation


# ---------------------------------------------------------------------------
# the locator on small energies with known critical points
# ---------------------------------------------------------------------------
def test_locator_finds_a_known_fold_to_1e4_relative():
    """E(x; μ) = x³/3 − (μ − μc) x: minimum x = √(μ − μc) with E'' = 2x for μ > μc, none below (a fold)."""
    mu_c = 0.3

    def lam(mu):
        return 2.0 * math.sqrt(mu - mu_c) if mu > mu_c else None

    a, b = 0.5, 0.25
    loc = locate_critical(lam, a, lam(a), b, None, 1e-4, 16, a_prev=0.6, la_prev=lam(0.6))
    assert loc.kind == "fold" and loc.converged
    assert abs(loc.value / mu_c - 1) <= 1e-4
    assert loc.solves <= 16


def test_locator_finds_a_symmetry_breaking_point_in_few_solves():
    """λ(μ) linear through zero (a pitchfork: the branch continues as a saddle): regula falsi is exact."""
    mu_c = 0.34

    def lam(mu):
        return 400.0 * (mu - mu_c)

    loc = locate_critical(lam, 0.44, lam(0.44), 0.31, lam(0.31), 1e-4, 16)
    assert loc.kind == "symmetry-breaking" and abs(loc.value / mu_c - 1) <= 1e-12 and loc.solves <= 2


def test_locator_on_a_curved_eigenvalue():
    """λ(μ) = (μ − μc)(1 + 5 (μ − μc)²): Illinois keeps both ends moving; 1e-4 relative within 16 solves."""
    mu_c = 0.185

    def lam(mu):
        d = mu - mu_c
        return d * (1 + 5 * d * d) * 100

    loc = locate_critical(lam, 0.5, lam(0.5), 0.1, lam(0.1), 1e-4, 16)
    assert abs(loc.value / mu_c - 1) <= 1e-4 and loc.solves <= 16


def test_the_located_value_lies_in_its_bracket_when_the_lost_end_is_only_marginal():
    """A branch lost to a `marginal` state (λ_min inside its margin, here +0.5, not certified negative)
    and a stable side whose λ does not fall linearly (the lowest mode changes along the bracket): the
    secant through the two ends' λ would extrapolate far outside; the value must stay in the bracket
    (r 10, Υ 4 cooling: bracket [0.0484375, 0.0484381] reported a critical Γ of -0.034)."""
    def lam(mu):
        return 156.0 if mu > 0.0484376 else 0.4

    a, b = 0.05, 0.046875
    loc = locate_critical(lam, a, 40.9, b, 0.5, 1e-4, 16)
    lo, hi = sorted(loc.bracket)
    assert lo <= loc.value <= hi and lo >= b and hi <= a
    assert loc.kind == "symmetry-breaking"


def test_multiplicity_counts_the_cluster():
    assert multiplicity([-2.0, -1.99, -1.995, -2.01, -1.98, 7.0, 7.1], 0.05, 0.5) == 5
    assert multiplicity([0.001, 0.002, 0.0015, 10.0], 0.05, 0.5) == 3
    assert multiplicity([], 0.05, 0.5) == 0


# ---------------------------------------------------------------------------
# the sphere without stretching: Γ_c = (4r − 6)/r² (SPEC sections 6, 7)
# ---------------------------------------------------------------------------
def _critical(tmp_path, r, n):
    gc = (4 * r - 6) / r ** 2
    o = ContinuationOptions(start=gc + 0.1, stop=gc - 0.05, step=0.05, max_step=0.1, vertices=n, jumps=False)
    info = run_continuation(tmp_path / f"b{n}", o, Parameters(r, gc, 0.0, 0.0), RelaxOptions(), shape="sphere")
    assert len(info["critical"]) == 1
    return info["critical"][0], gc


def test_sphere_critical_point_without_stretching_converges_as_h_squared(tmp_path):
    """r = 10: the critical Γ at 642 and 2,562 vertices; its error falls as h² (the mean edge halves:
    the error quarters, to within a quarter of itself), the Richardson value is within 0.2 % of 0.34, and
    the point is the l = 2 mode, five-fold, symmetry-breaking, found in at most 16 solves."""
    c642, gc = _critical(tmp_path, 10.0, 642)
    c2562, _ = _critical(tmp_path, 10.0, 2562)
    for c in (c642, c2562):
        assert c["mode_l"] == 2 and c["multiplicity"] == 5 and c["kind"] == "symmetry-breaking"
        assert c["solves"] <= 16 and c["converged"]
    e642, e2562 = gc - c642["value"], gc - c2562["value"]
    assert e642 > 0 and abs(e2562 - e642 / 4) <= 0.25 * e642 / 4
    extrapolated = c2562["value"] + (c2562["value"] - c642["value"]) / 3
    assert abs(extrapolated / gc - 1) <= 2e-3


# ---------------------------------------------------------------------------
# resume and jumps
# ---------------------------------------------------------------------------
class _Stop(Exception):
    pass


def stop_after(k):
    """A progress callback that interrupts a branch when row ``k`` is written."""
    def progress(row):
        if row["row"] >= k:
            raise _Stop()
    return progress


def test_an_interrupted_branch_resumes_to_the_same_branch_csv(tmp_path):
    o = ContinuationOptions(start=0.6, stop=0.36, step=0.06, max_step=0.06, vertices=642, heat=True)
    p = Parameters(10.0, 0.6, 0.0, 0.0)
    full = run_continuation(tmp_path / "full", o, p, shape="sphere")
    assert not full["critical"]                # Γ_c(642) = 0.325 is below the range: a stable branch
    assert [r["direction"] for r in full["rows"]].count("heat") >= 1

    with pytest.raises(_Stop):
        run_continuation(tmp_path / "part", o, p, shape="sphere", progress=stop_after(3))
    run_continuation(tmp_path / "part", o, p, shape="sphere", resume=True)
    assert (tmp_path / "part" / "branch.csv").read_bytes() == (tmp_path / "full" / "branch.csv").read_bytes()


def test_a_resumed_branch_with_stretching_repeats_the_warm_started_arithmetic(tmp_path):
    """With stretching the corrector carries the stress solver, the orders and the certificate's modes
    from step to step; the branch's state holds them, so a resumed branch writes the same bytes."""
    o = ContinuationOptions(start=0.6, stop=0.48, step=0.06, max_step=0.06, vertices=642, jumps=False)
    p = Parameters(10.0, 0.6, 4.0, 0.0)
    full = run_continuation(tmp_path / "full", o, p, shape="sphere")
    steps = [r for r in full["rows"] if r["kind"] == "step"]
    assert len(steps) == 2 and all(r["status"] == "minimum" for r in steps)

    with pytest.raises(_Stop):
        run_continuation(tmp_path / "part", o, p, shape="sphere", progress=stop_after(2))
    run_continuation(tmp_path / "part", o, p, shape="sphere", resume=True)
    assert (tmp_path / "part" / "branch.csv").read_bytes() == (tmp_path / "full" / "branch.csv").read_bytes()


def test_a_jump_records_both_pushes_and_what_they_reach(tmp_path):
    """r = 10, Υ = 0 at 642 vertices: past Γ_c the sphere is pushed along ±Y20 (prolate, oblate); each end is
    a row with a named status, and critical.json says what the droplet fell to."""
    gc = 0.32473615965995883          # the 642-vertex critical value (test above: within h² of 0.34)
    o = ContinuationOptions(start=0.36, stop=0.3, step=0.05, max_step=0.05, vertices=642)
    info = run_continuation(tmp_path / "j", o, Parameters(10.0, 0.36, 0.0, 0.0),
                            RelaxOptions(max_iter=200, max_vertices=3000), shape="sphere")
    rows = read_branch(tmp_path / "j")
    assert list(rows[0]) == list(COLUMNS)
    c = info["critical"][0]
    assert abs(c["value"] / gc - 1) < 1e-3
    assert [j["sign"] for j in c["jumps"]] == ["+", "-"] and c["jumps"][0]["direction"].startswith("Y20")
    ends = [r for r in rows if r["kind"].startswith("jump")]
    assert len(ends) == 2 and all(r["status"] in STATUSES for r in ends)
    steps = [r for r in rows if r["kind"] in ("start", "step")]
    assert all(r["status"] == "minimum" and float(r["lambda_min"]) > 0 for r in steps)
    assert c["jumped_to"]["status"] in STATUSES
    meta = json.loads((tmp_path / "j" / "continuation.json").read_text())
    assert meta["continue"]["vertices"] == 642 and "provenance" in meta
    assert (tmp_path / "j" / "branch.pvd").exists() and len(list((tmp_path / "j" / "steps").glob("*.vtu"))) == len(rows)


def test_a_branch_without_a_certified_first_state_is_recorded_and_the_study_goes_on(tmp_path, monkeypatch):
    """The relaxed Fig. 3 stopped with an error when one template had no certified minimum at Υ 20
    (Γ 0.056, r 8: under_resolved); now the branch records why, a rerun reuses that, and the
    diagram's report says it instead of 'stable'."""
    import json

    from relax.workflows import cooling
    from relax.workflows.continuation import NoStartingMinimum

    calls = []

    def refuse(folder, *a, **k):
        calls.append(folder)
        raise NoStartingMinimum("the first state at upsilon = 20 is not a certified minimum", "under_resolved",
                                "budget spent")

    monkeypatch.setattr(cooling, "_run_branch", refuse)
    folder = tmp_path / "gamma_0.056" / "icosahedron_r_8"
    info = cooling._branch(folder, None, None, None, "icosahedron")
    assert info == {"critical": [], "no_start": {"status": "under_resolved", "message": "budget spent"}}
    assert json.loads((folder / "no_start.json").read_text())["status"] == "under_resolved"
    assert cooling._branch(folder, None, None, None, "icosahedron") == info and len(calls) == 1
    assert cooling._classes(folder) == []

    doc = {"upsilon": 4.0, "pi": 0.0, "start": 2.0, "stop": 0.01, "vertices": 642, "seconds": 1.0,
           "points": [{"r": 8.0, "no_start": info["no_start"], "gamma_c": None, "mode_l": None, "multiplicity": None,
                       "kind": None, "jumped_to": None, "solves": None, "seconds": 1.0, "folder": "r_8"}]}
    (tmp_path / "cooling_diagram.json").write_text(json.dumps(doc))
    text = cooling.write_cooling_report(tmp_path).read_text()
    assert "| 8 | no certified sphere at Γ 2 (under_resolved) |" in text and "| 8 | stable" not in text
