"""Fixed-template phase diagram: tables, Eq. (5), boundaries, critical radii, scripts."""
from __future__ import annotations

import json
import math
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from relax import phase
from relax.tables import SHAPES, TERMS, EnergyTable, TableUnavailableError, load_table, table_from_mapping

ROOT = Path(__file__).resolve().parents[1]

# Table 1 of the paper, typed here independently of relax/tables/data/table1_paper.json.
T1 = {
    "sphere": dict(E_W=25.4, E_H=50.3, E_C=12.6, E_S=0.0028, E_G=4.19),
    "icosahedron": dict(E_W=49.2, E_H=55.9, E_C=12.9, E_S=0.0013, E_G=4.00),
    "platelet": dict(E_W=209.6, E_H=112.0, E_C=34.6, E_S=0.0016, E_G=0.555),
}


@pytest.fixture(scope="module")
def paper():
    return load_table("paper")


def _script(name):
    return runpy.run_path(str(ROOT / "scripts" / f"{name}.py"), run_name="not_main")["main"]


def _dE(a, b, r, gamma, ups, pi):
    """ℰ_b − ℰ_a straight from the typed Table 1."""
    d = {t: T1[b][t] - T1[a][t] for t in TERMS}
    return d["E_W"] - d["E_H"] * r + (gamma * d["E_C"] + ups * d["E_S"]) * r**2 + pi * d["E_G"] * r**4


# --------------------------------------------------------------------------- tables

def test_paper_table_is_table1(paper):
    assert paper.name == "paper" and paper.convention == "paper"
    for s in SHAPES:
        for t in TERMS:
            assert paper.get(s, t) == T1[s][t], (s, t)
    assert paper.values.shape == (3, 5) and not paper.values.flags.writeable


def test_table1_json_output_is_accepted(tmp_path):
    data = {s: dict(v, Phi=0.1, vertices=1234) for s, v in T1.items()}
    data["meta"] = {"anything": 1}
    p = tmp_path / "t1.json"
    p.write_text(json.dumps(data))
    t = load_table(p)
    assert t.name == "t1" and t.get("platelet", "E_G") == 0.555


def test_toml_table(tmp_path):
    lines = ['name = "mine"', 'convention = "signed"']
    for s, v in T1.items():
        lines.append(f"[{s}]")
        lines += [f"{k} = {x}" for k, x in v.items()]
    p = tmp_path / "mine.toml"
    p.write_text("\n".join(lines))
    t = load_table(str(p))
    assert (t.name, t.convention) == ("mine", "signed")
    np.testing.assert_array_equal(t.values, load_table("paper").values)


def _bad(shape, term, value):
    d = {s: dict(v) for s, v in T1.items()}
    d[shape][term] = value
    return d


@pytest.mark.parametrize("data, match", [
    ({k: v for k, v in T1.items() if k != "platelet"}, r"missing shape.*platelet"),
    ({**T1, "sphere": {k: v for k, v in T1["sphere"].items() if k != "E_S"}}, r"sphere is missing term.*E_S"),
    (_bad("icosahedron", "E_H", -1.0), r"icosahedron\.E_H = -1\.0 is negative"),
    (_bad("platelet", "E_W", float("nan")), r"platelet\.E_W must be finite"),
    (_bad("sphere", "E_G", float("inf")), r"sphere\.E_G must be finite"),
    (_bad("sphere", "E_C", 0.0), r"sphere\.E_C must be > 0"),
    (_bad("sphere", "E_C", "12.6"), r"sphere\.E_C must be a real number"),
    (_bad("sphere", "E_S", True), r"sphere\.E_S must be a real number"),
    (_bad("sphere", "E_S", None), r"sphere\.E_S must be a real number"),
    ({**T1, "sphere": [1, 2, 3]}, r"sphere must map term names"),
    ([1, 2], r"expected a mapping"),
])
def test_bad_tables(data, match):
    with pytest.raises(ValueError, match=match):
        table_from_mapping(data)


def test_bad_table_files(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_table(tmp_path / "nope.json")
    with pytest.raises(ValueError, match="unknown energy table 'papr'"):
        load_table("papr")
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_table(p)
    p = tmp_path / "broken.toml"
    p.write_text("[sphere\nE_W = ")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_table(p)
    p = tmp_path / "list.json"
    p.write_text("[1, 2]")
    with pytest.raises(ValueError, match="top level must be an object"):
        load_table(p)
    p = tmp_path / "table.yaml"
    p.write_text("x")
    with pytest.raises(ValueError, match="unknown extension"):
        load_table(p)
    with pytest.raises(ValueError, match="values must have shape"):
        EnergyTable(np.ones((2, 5)))


def test_computed_unavailable_is_clear(monkeypatch):
    monkeypatch.setitem(sys.modules, "relax.tables.table1", None)   # forces ImportError
    with pytest.raises(TableUnavailableError, match="relax.tables.table1.compute_table"):
        load_table("computed")
    with pytest.raises(ValueError, match="convention must be"):
        load_table("computed", convention="unsigned")


def test_computed_with_missing_dependency_is_clear(monkeypatch):
    import types

    def compute_table(**kwargs):
        raise ModuleNotFoundError("No module named 'shapes.templates'")

    monkeypatch.setitem(sys.modules, "relax.tables.table1", types.SimpleNamespace(compute_table=compute_table))
    with pytest.raises(TableUnavailableError, match="shapes.templates"):
        load_table("computed", vertices=642)


def test_computed_uses_compute_table(monkeypatch):
    import types
    calls = {}

    def compute_table(vertices=None, convention="signed"):
        calls.update(vertices=vertices, convention=convention)
        return {s: dict(v, Phi=0.0, vertices=vertices) for s, v in T1.items()}

    monkeypatch.setitem(sys.modules, "relax.tables.table1", types.SimpleNamespace(compute_table=compute_table))
    t = load_table("computed", vertices=2000, convention="paper")
    assert calls == {"vertices": 2000, "convention": "paper"}
    assert t.convention == "paper" and t.name == "computed-paper-N2000"


# --------------------------------------------------------------------------- Eq. (5), r_peak

def test_eq5_window_matches_paper(paper):
    b = phase.faceting_bounds(paper, 4.0)
    dW, dH, dC, dS = 49.2 - 25.4, 55.9 - 50.3, 12.9 - 12.6, 0.0013 - 0.0028
    assert b.lower == pytest.approx(-4 * dS / dC, rel=1e-12)
    assert b.upper == pytest.approx(dH**2 / (4 * dW * dC) - 4 * dS / dC, rel=1e-12)
    # the paper: "about 0.02 < Γ < 1.1"
    assert b.lower == pytest.approx(0.02, abs=1e-9)
    assert 1.08 < b.upper < 1.13


def test_eq5_window_is_the_two_root_window(paper):
    b = phase.faceting_bounds(paper, 4.0)
    eps = 1e-6
    assert phase.critical_radii(paper, "sphere", "icosahedron", b.upper + eps, 4.0, 0.0).size == 0
    assert phase.critical_radii(paper, "sphere", "icosahedron", b.upper - eps, 4.0, 0.0).size == 2
    assert phase.critical_radii(paper, "sphere", "icosahedron", b.lower + eps, 4.0, 0.0).size == 2
    assert phase.critical_radii(paper, "sphere", "icosahedron", b.lower - eps, 4.0, 0.0).size == 1


def test_r_peak_is_maximum_of_boundary(paper):
    assert phase.r_peak(paper) == pytest.approx(2 * 23.8 / 5.6, rel=1e-12)      # = 8.5
    f = lambda x: -phase.boundary_gamma(paper, "sphere", "icosahedron", x, 4.0, 0.0)
    opt = minimize_scalar(f, bounds=(2.0, 50.0), method="bounded", options={"xatol": 1e-10})
    assert opt.x == pytest.approx(8.5, rel=1e-6)
    assert -opt.fun == pytest.approx(phase.faceting_bounds(paper, 4.0).upper, rel=1e-12)
    np.testing.assert_allclose(phase.boundary_stationary_points(paper, "sphere", "icosahedron", 0.0), [8.5])


# --------------------------------------------------------------------------- boundaries and roots

@pytest.mark.parametrize("pi", [0.0, 1e-8])
def test_sampled_boundaries_agree_with_root_solve(paper, pi):
    pd = phase.phase_diagram(paper, 4.0, [pi], n_r=120, n_gamma=20)
    for name, (a, b) in phase.PAIRS.items():
        c = pd.boundaries[pi][name]
        # ℰ_a = ℰ_b on the sampled curve, with energies from the typed table
        scale = np.abs(_dE(a, b, c.r, 0.0, 0.0, 0.0)) + c.r**2
        assert np.max(np.abs(_dE(a, b, c.r, c.gamma, 4.0, pi)) / scale) < 1e-11
        # and the direct root solve at every sampled Γ finds that r again (brentq around it)
        for r, g in zip(c.r[::15], c.gamma[::15]):
            roots = phase.critical_radii(paper, a, b, g, 4.0, pi)
            assert np.min(np.abs(roots - r)) < 1e-8 * r, (name, r, g, roots)
            lo, hi = r * (1 - 1e-3), r * (1 + 1e-3)
            if np.sign(_dE(a, b, lo, g, 4.0, pi)) != np.sign(_dE(a, b, hi, g, 4.0, pi)):
                assert brentq(lambda x: _dE(a, b, x, g, 4.0, pi), lo, hi, xtol=1e-14) == pytest.approx(r, rel=1e-9)


def _brute_roots(a, b, gamma, ups, pi):
    x = np.geomspace(1e-2, 1e6, 200001)
    f = _dE(a, b, x, gamma, ups, pi)
    idx = np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))
    return np.array([brentq(lambda t: _dE(a, b, t, gamma, ups, pi), x[i], x[i + 1], xtol=1e-13) for i in idx])


@pytest.mark.parametrize("pair", [("sphere", "icosahedron"), ("icosahedron", "platelet"), ("sphere", "platelet")])
@pytest.mark.parametrize("gamma, pi", [(0.33, 0.0), (0.33, 1e-8), (0.056, 0.0), (0.056, 1e-8), (-0.05, 1e-8)])
def test_critical_radii_against_brute_force(paper, pair, gamma, pi):
    got = phase.critical_radii(paper, *pair, gamma, 4.0, pi)
    ref = _brute_roots(*pair, gamma, 4.0, pi)
    assert got.size == ref.size, (got, ref)
    np.testing.assert_allclose(got, ref, rtol=1e-9)


def test_critical_radii_quadratic_closed_form(paper):
    dW, dH, dC, dS = 23.8, 5.6, 0.3, -0.0015
    A = 0.33 * dC + 4 * dS
    disc = math.sqrt(dH**2 - 4 * dW * A)
    np.testing.assert_allclose(phase.critical_radii(paper, "sphere", "icosahedron", 0.33, 4.0, 0.0),
                               [(dH - disc) / (2 * A), (dH + disc) / (2 * A)], rtol=1e-12)


def test_lowest_shape_grid(paper):
    r = np.geomspace(1, 1e4, 50)
    g = np.linspace(0, 1.3, 40)
    idx = phase.lowest_shape(paper, r[None, :], g[:, None], 4.0, 1e-8)
    assert idx.shape == (40, 50) and idx.dtype == np.int64
    E = np.stack([T1[s]["E_W"] - T1[s]["E_H"] * r[None, :] + (g[:, None] * T1[s]["E_C"] + 4 * T1[s]["E_S"]) * r[None, :] ** 2
                  + 1e-8 * T1[s]["E_G"] * r[None, :] ** 4 for s in SHAPES])
    np.testing.assert_array_equal(idx, np.argmin(E, axis=0))
    assert set(np.unique(idx)) == {0, 1, 2}
    # a point read off the figure: r = 20, Γ = 0.3 is icosahedral; Γ = 1.2 spherical; r = 6, Γ = 0.1 platelet
    assert [int(phase.lowest_shape(paper, rr, gg, 4.0, 0.0)) for rr, gg in ((20, 0.3), (20, 1.2), (6, 0.1))] == [1, 0, 2]


def test_boundary_stability(paper):
    r = np.array([3.5, 20.0])
    st = phase.boundary_is_stable(paper, "sphere", "platelet", r, 4.0, 0.0)
    g = phase.boundary_gamma(paper, "sphere", "platelet", r, 4.0, 0.0)
    e_ico = phase.energy(paper, "icosahedron", r, g, 4.0, 0.0)
    e_sph = phase.energy(paper, "sphere", r, g, 4.0, 0.0)
    assert list(st) == list(e_ico >= e_sph) == [True, False]


def test_upsilon_all_icosahedral(paper):
    # Π = 0: Υ* = −Γ ΔC/ΔS
    assert phase.upsilon_all_icosahedral(paper, 0.33, 0.0) == pytest.approx(0.33 * 0.3 / 0.0015, rel=1e-9)
    assert phase.all_icosahedral_gamma(paper, 4.0, 0.0) == pytest.approx(phase.faceting_bounds(paper, 4.0).lower)
    for g in (0.33, 0.056):
        y0 = phase.upsilon_all_icosahedral(paper, g, 0.0)
        y8 = phase.upsilon_all_icosahedral(paper, g, 1e-8)
        assert 0 < y8 < y0          # gravity lowers it (paper, Fig. 3a)
        for y, pi in ((y0, 0.0), (y8, 1e-8)):
            below = phase.critical_radii(paper, "sphere", "icosahedron", g, y * (1 - 1e-4), pi)
            above = phase.critical_radii(paper, "sphere", "icosahedron", g, y * (1 + 1e-4), pi)
            assert below.size >= 2 and above.size == 1 and above[0] < 10
    assert phase.upsilon_all_icosahedral(paper, -0.1, 0.0) == 0.0


def test_critical_sizes_result(paper):
    cs = phase.critical_sizes(paper, (0.33,), (0.0,), upsilon=[0.0, 4.0, 70.0])
    roots = cs.faceting[0].roots
    np.testing.assert_allclose(roots[1, :2], phase.critical_radii(paper, "sphere", "icosahedron", 0.33, 4.0, 0.0))
    assert np.isnan(roots[2, 1]) and np.isfinite(roots[2, 0])     # beyond Υ* = 66 only the small root is left
    d = cs.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["upsilon_all_icosahedral"][0]["upsilon"] == pytest.approx(66.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(upsilon=-1.0, pi=0.0), r"upsilon \(Υ\) must be >= 0"),
    (dict(upsilon=float("nan"), pi=0.0), r"upsilon \(Υ\) must be finite"),
    (dict(upsilon=4.0, pi=-1e-9), r"pi \(Π\) must be >= 0"),
    (dict(upsilon=4.0, pi=float("inf")), r"pi \(Π\) must be finite"),
    (dict(upsilon="4", pi=0.0), r"upsilon \(Υ\) must be a real number"),
])
def test_bad_material(paper, kwargs, match):
    with pytest.raises(ValueError, match=match):
        phase.critical_radii(paper, "sphere", "icosahedron", 0.3, **kwargs)
    with pytest.raises(ValueError, match=match):
        phase.lowest_shape(paper, 10.0, 0.3, **kwargs)


def test_bad_arguments(paper):
    with pytest.raises(ValueError, match="r must be > 0"):
        phase.boundary_gamma(paper, "sphere", "icosahedron", [1.0, 0.0], 4, 0)
    with pytest.raises(ValueError, match="gamma .* must be finite"):
        phase.energy(paper, "sphere", 1.0, np.nan, 4, 0)
    with pytest.raises(ValueError, match="unknown shape 'cube'"):
        phase.critical_radii(paper, "sphere", "cube", 0.3, 4, 0)
    with pytest.raises(ValueError, match="two different shapes"):
        phase.boundary_gamma(paper, "sphere", "sphere", 1.0, 4, 0)
    with pytest.raises(ValueError, match="must be an EnergyTable"):
        phase.faceting_bounds(T1, 4.0)
    flat = paper.replace("icosahedron", "E_C", 12.6)
    with pytest.raises(ValueError, match="equal E_C"):
        phase.boundary_gamma(flat, "sphere", "icosahedron", 1.0, 4, 0)
    with pytest.raises(ValueError, match=r"ΔE_C > 0"):
        phase.faceting_bounds(flat, 4.0)
    with pytest.raises(ValueError, match="r_range"):
        phase.phase_diagram(paper, 4.0, r_range=(10, 1))


# --------------------------------------------------------------------------- scripts

def test_phase_diagram_script_json(capsys, tmp_path):
    main = _script("phase_diagram")
    png = tmp_path / "pd.png"
    assert main(["--table", "paper", "--upsilon", "4", "--pi", "0", "--pi", "1e-8", "--n-r", "60",
                 "--n-gamma", "30", "--json", "--png", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["upsilon"] == 4.0
    assert out["faceting_bounds"]["lower"] == pytest.approx(0.02)
    assert out["faceting_bounds"]["upper"] == pytest.approx(1.1180392156862745)
    assert out["r_peak"] == pytest.approx(8.5)
    assert set(out["boundaries"]) == {"pi=0", "pi=1e-08"}
    assert set(out["boundaries"]["pi=0"]) == set(phase.PAIRS)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, match", [
    (["--upsilon", "-1"], "upsilon"),
    (["--pi", "nan"], "pi"),
    (["--table", "missing.json"], "does not exist"),
    (["--png", "out.jpg"], "must end in .png"),
])
def test_phase_diagram_script_errors(capsys, argv, match):
    assert _script("phase_diagram")(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and match in err and "Traceback" not in err


def test_critical_sizes_script(capsys, tmp_path):
    main = _script("critical_sizes")
    svg = tmp_path / "cs.svg"
    assert main(["--gamma", "0.33", "--pi", "0", "--n-upsilon", "20", "--json", "--svg", str(svg)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["upsilon_all_icosahedral"][0]["upsilon"] == pytest.approx(66.0)
    assert len(out["faceting"][0]["roots"]) == 20
    assert svg.read_text().lstrip().startswith("<?xml")
    assert main(["--gamma", "inf"]) == 2
    assert "gamma" in capsys.readouterr().err
