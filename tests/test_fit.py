"""Δγ(R): prediction, CSV reading and the fit of Y and 1/H0."""
from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
import pytest

from relax.phase import fit
from relax.tables import load_table

ROOT = Path(__file__).resolve().parents[1]
TRUE = dict(Y_mN_per_m=4.4, H0_inv_nm=58.0)
FIXED = dict(kappa_kT=1e3, drho_g_per_cm3=0.25)


@pytest.fixture(scope="module")
def paper():
    return load_table("paper")


def _by_hand(R_um, Y=4.4, hinv=58.0, kappa_kT=1e3, drho=0.25, T=298.0, g=9.81):
    """γ_ab = −(κΔW/R² − κH0ΔH/R + YΔS + gΔρΔG R²)/ΔC from Table 1, in SI, then mN/m."""
    kappa = kappa_kT * 1.380649e-23 * T
    H0 = 1 / (hinv * 1e-9)
    R = np.asarray(R_um) * 1e-6
    si = dict(W=23.8, H=5.6, C=0.3, S=-0.0015, G=-0.19)
    ip = dict(W=160.4, H=56.1, C=21.7, S=0.0003, G=-3.445)

    def gam(d):
        return -(kappa * d["W"] / R**2 - kappa * H0 * d["H"] / R + Y * 1e-3 * d["S"] + g * drho * 1e3 * d["G"] * R**2) / d["C"]

    return (gam(si) - gam(ip)) * 1e3


def test_prediction_matches_closed_form(paper):
    R = np.geomspace(0.5, 50, 17)
    got = fit.predict_delta_gamma(paper, R, **TRUE, **FIXED)
    np.testing.assert_allclose(got, _by_hand(R), rtol=1e-10)
    # positive and decreasing with R, as in Fig. 1f: ≈ 0.14 mN/m at 10 µm
    assert np.all(got > 0) and np.all(np.diff(got) < 0)
    assert fit.predict_delta_gamma(paper, 10.0, **TRUE, **FIXED) == pytest.approx(0.134, abs=0.005)


def _synthetic(paper, seed, n=25, sigma=0.01):
    rng = np.random.default_rng(seed)
    R = np.geomspace(1.5, 30, n)
    y = fit.predict_delta_gamma(paper, R, **TRUE, **FIXED) + rng.normal(0, sigma, n)
    return fit.DeltaGammaData(R, y, np.full(n, sigma))


def test_fit_recovers_parameters(paper):
    res = fit.fit_delta_gamma(paper, _synthetic(paper, 7), **FIXED)
    assert abs(res.Y_mN_per_m - 4.4) < 2 * res.Y_err
    assert abs(res.H0_inv_nm - 58.0) < 2 * res.H0_inv_err
    assert res.Y_err < 1.0 and res.H0_inv_err < 1.5           # the fit actually constrains both
    model = fit.predict_delta_gamma(paper, res.data.R_um, Y_mN_per_m=res.Y_mN_per_m,
                                    H0_inv_nm=res.H0_inv_nm, **FIXED)
    np.testing.assert_allclose(res.residuals, res.data.delta_gamma - model, atol=1e-14)
    assert res.dof == 23 and res.absolute_sigma
    assert res.upsilon == pytest.approx(res.Y_mN_per_m / res.tension_scale)
    json.dumps(res.to_dict(), allow_nan=False)


def test_fit_uncertainties_are_calibrated(paper):
    zY, zH = [], []
    for seed in range(150):
        res = fit.fit_delta_gamma(paper, _synthetic(paper, 1000 + seed, n=12, sigma=0.02), **FIXED)
        zY.append((res.Y_mN_per_m - 4.4) / res.Y_err)
        zH.append((res.H0_inv_nm - 58.0) / res.H0_inv_err)
    for z in (np.array(zY), np.array(zH)):
        assert 0.8 < z.std() < 1.2
        assert 0.58 < np.mean(np.abs(z) < 1) < 0.78


def test_fit_noise_free_is_exact(paper):
    R = np.geomspace(1, 30, 8)
    data = fit.DeltaGammaData(R, fit.predict_delta_gamma(paper, R, **TRUE, **FIXED))
    res = fit.fit_delta_gamma(paper, data, **FIXED)
    assert res.Y_mN_per_m == pytest.approx(4.4, rel=1e-7)
    assert res.H0_inv_nm == pytest.approx(58.0, rel=1e-9)
    assert not res.absolute_sigma and np.max(np.abs(res.residuals)) < 1e-12


def test_fit_without_sigma_scales_errors(paper):
    d = _synthetic(paper, 3)
    with_s = fit.fit_delta_gamma(paper, d, **FIXED)
    without = fit.fit_delta_gamma(paper, fit.DeltaGammaData(d.R_um, d.delta_gamma), **FIXED)
    assert without.Y_mN_per_m == pytest.approx(with_s.Y_mN_per_m, rel=1e-8)
    assert without.Y_err == pytest.approx(with_s.Y_err * np.sqrt(with_s.reduced_chi2), rel=1e-6)


def test_fit_bad_data(paper):
    with pytest.raises(ValueError, match="at least 3 data points"):
        fit.fit_delta_gamma(paper, fit.DeltaGammaData([1.0, 2.0], [0.5, 0.3]), **FIXED)
    with pytest.raises(ValueError, match="same R"):
        fit.fit_delta_gamma(paper, fit.DeltaGammaData([2.0] * 4, [0.5, 0.4, 0.45, 0.5]), **FIXED)
    with pytest.raises(ValueError, match="non-positive spontaneous curvature"):
        R = np.array([1.0, 2.0, 5.0, 10.0])
        fit.fit_delta_gamma(paper, fit.DeltaGammaData(R, -1.0 / R), **FIXED)
    with pytest.raises(ValueError, match="drho_g_per_cm3 must be >= 0"):
        fit.fit_delta_gamma(paper, _synthetic(paper, 1), kappa_kT=1e3, drho_g_per_cm3=-1)
    with pytest.raises(ValueError, match="sigma must be finite and > 0"):
        fit.DeltaGammaData([1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [0.1, 0.0, 0.1])
    with pytest.raises(ValueError, match="R_um must be > 0"):
        fit.DeltaGammaData([1.0, -2.0, 3.0], [1.0, 1.0, 1.0])


# --------------------------------------------------------------------------- CSV

def _write(tmp_path, text, name="d.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_formats(tmp_path):
    d = fit.read_delta_gamma_csv(_write(tmp_path, "# measured\nR_um,delta_gamma_mN_per_m,sigma_mN_per_m\n"
                                                   "1,0.8,0.02\n\n2, 0.5 ,0.02\n4,0.3,0.03\n"))
    np.testing.assert_array_equal(d.R_um, [1, 2, 4])
    np.testing.assert_array_equal(d.sigma, [0.02, 0.02, 0.03])
    d = fit.read_delta_gamma_csv(_write(tmp_path, "dgamma,R\n0.8,1\n0.5,2\n0.3,4\n"))
    np.testing.assert_array_equal(d.R_um, [1, 2, 4])
    assert d.sigma is None
    d = fit.read_delta_gamma_csv(_write(tmp_path, "1,0.8\n2,0.5\n4,0.3\n"))
    np.testing.assert_array_equal(d.delta_gamma, [0.8, 0.5, 0.3])


@pytest.mark.parametrize("text, match", [
    ("", "contains no data"),
    ("# only a comment\n\n", "contains no data"),
    ("R_um,delta_gamma_mN_per_m\n", "header but no data rows"),
    ("R_um,delta_gamma\n1,0.8\n2,abc\n", r"line 3: delta_gamma_mN_per_m = 'abc' is not a number"),
    ("R_um,delta_gamma\n1,0.8\n2\n", "line 3: expected 2 columns, got 1"),
    ("R_um,delta_gamma\n1,0.8\n-2,0.5\n", "line 3: R_um must be > 0"),
    ("R_um,delta_gamma\n1,nan\n", "line 2: delta_gamma_mN_per_m = 'nan' is not finite"),
    ("1,0.8,0\n", "sigma_mN_per_m must be > 0"),
    ("R_um,gamma\n1,0.8\n", "unknown column 'gamma'"),
    ("R_um,sigma\n1,0.8\n", "lacks the delta_gamma_mN_per_m column"),
    ("R_um,R,dgamma\n1,1,0.8\n", "column R_um given twice"),
    ("1,2,3,4\n", "expected 2 or 3 columns"),
])
def test_csv_errors(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        fit.read_delta_gamma_csv(_write(tmp_path, text))


def test_csv_missing_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        fit.read_delta_gamma_csv(tmp_path / "none.csv")


# --------------------------------------------------------------------------- script

def _main():
    return runpy.run_path(str(ROOT / "scripts" / "delta_gamma.py"), run_name="not_main")["main"]


def test_script_fit_and_predict(paper, tmp_path, capsys):
    d = _synthetic(paper, 11)
    csv = tmp_path / "data.csv"
    np.savetxt(csv, np.c_[d.R_um, d.delta_gamma, d.sigma], delimiter=",",
               header="R_um,delta_gamma_mN_per_m,sigma_mN_per_m", comments="")
    png = tmp_path / "fit.png"
    assert _main()(["--table", "paper", "--fit", str(csv), "--json", "--png", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["Y_mN_per_m"]["value"] - 4.4) < 3 * out["Y_mN_per_m"]["error"]
    assert abs(out["H0_inv_nm"]["value"] - 58) < 3 * out["H0_inv_nm"]["error"]
    assert len(out["points"]["residual_mN_per_m"]) == 25
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert _main()(["--predict", "--Y", "4.4", "--H0-inv", "58", "--kappa-kT", "1000", "--drho", "0.25",
                    "--json", "--n", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["upsilon"] == pytest.approx(3.6, abs=0.01)
    np.testing.assert_allclose(out["delta_gamma_mN_per_m"], _by_hand(out["R_um"]), rtol=1e-10)


@pytest.mark.parametrize("argv, match", [
    (["--predict", "--Y", "4.4"], "--predict needs --H0-inv"),
    (["--predict", "--Y", "4.4", "--H0-inv", "-58"], "H0_inv_nm must be > 0"),
    (["--predict", "--Y", "4.4", "--H0-inv", "58", "--drho", "nan"], "drho_g_per_cm3 must be finite"),
    (["--fit", "EMPTY"], "contains no data"),
])
def test_script_errors(tmp_path, capsys, argv, match):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    argv = [str(empty) if a == "EMPTY" else a for a in argv]
    assert _main()(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and match in err and "Traceback" not in err
