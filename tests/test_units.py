"""SI ↔ dimensionless map."""
from __future__ import annotations

import numpy as np
import pytest

from relax.phase import units
from relax.phase.units import Dimensionless, PhysicalParams, to_dimensionless, to_physical

PAPER = dict(kappa_kT=1e3, H0_inv_nm=58.0, Y_mN_per_m=4.4, drho_g_per_cm3=0.25)


def test_paper_values_map_to_upsilon_and_pi():
    d = to_dimensionless(PhysicalParams(**PAPER, temperature_K=298.0))
    # independent arithmetic in SI
    kappa = 1e3 * 1.380649e-23 * 298.0
    H0 = 1 / 58e-9
    assert d.upsilon == pytest.approx(4.4e-3 / (kappa * H0**2), rel=1e-13)
    assert d.pi == pytest.approx(9.81 * 250.0 / (kappa * H0**4), rel=1e-13)
    assert d.upsilon == pytest.approx(3.6, abs=0.01)          # SPEC / paper: Υ ≈ 3.6
    assert 6.5e-9 < d.pi < 7.0e-9                              # Π ≈ 7e-9
    assert units.tension_scale_mN_per_m(1e3, 58.0) == pytest.approx(1.22, abs=0.005)


def test_r_and_gamma():
    d = to_dimensionless(PhysicalParams(**PAPER, R_um=[5.8, 58.0], gamma_mN_per_m=1.2230481629))
    np.testing.assert_allclose(d.r, [100.0, 1000.0], rtol=1e-14)
    assert d.gamma == pytest.approx(1.0, rel=1e-9)


def test_roundtrip_si_dimensionless_si():
    rng = np.random.default_rng(20210118)
    for _ in range(50):
        p = PhysicalParams(kappa_kT=10 ** rng.uniform(1, 4), H0_inv_nm=10 ** rng.uniform(0.5, 3),
                           Y_mN_per_m=rng.uniform(0, 50), drho_g_per_cm3=rng.uniform(0, 1),
                           gamma_mN_per_m=rng.normal(0, 5, 7), R_um=10 ** rng.uniform(-1, 2, 7),
                           temperature_K=rng.uniform(250, 350), g=rng.uniform(1, 20))
        back = to_physical(to_dimensionless(p), kappa_kT=p.kappa_kT, H0_inv_nm=p.H0_inv_nm,
                           temperature_K=p.temperature_K, g=p.g)
        for name in ("Y_mN_per_m", "drho_g_per_cm3"):
            assert getattr(back, name) == pytest.approx(getattr(p, name), rel=1e-12, abs=1e-300)
        np.testing.assert_allclose(back.R_um, p.R_um, rtol=1e-12)
        np.testing.assert_allclose(back.gamma_mN_per_m, p.gamma_mN_per_m, rtol=1e-12)


def test_roundtrip_dimensionless_si_dimensionless():
    d = Dimensionless(upsilon=4.0, pi=1e-8, gamma=np.array([0.33, 0.056, -0.1]), r=np.array([1.0, 8.5, 1e4]))
    p = to_physical(d, kappa_kT=1e3, H0_inv_nm=58.0)
    d2 = to_dimensionless(p)
    assert d2.upsilon == pytest.approx(4.0, rel=1e-12)
    assert d2.pi == pytest.approx(1e-8, rel=1e-12)
    np.testing.assert_allclose(d2.gamma, d.gamma, rtol=1e-12)
    np.testing.assert_allclose(d2.r, d.r, rtol=1e-12)


@pytest.mark.parametrize("change, match", [
    (dict(kappa_kT=-1.0), "kappa_kT must be > 0"),
    (dict(H0_inv_nm=0.0), "H0_inv_nm must be > 0"),
    (dict(Y_mN_per_m=float("nan")), "Y_mN_per_m must be finite"),
    (dict(Y_mN_per_m=-1.0), "Y_mN_per_m must be >= 0"),
    (dict(drho_g_per_cm3=-0.1), "drho_g_per_cm3 must be >= 0"),
    (dict(R_um=[1.0, -2.0]), "R_um must be > 0"),
    (dict(R_um=0.0), "R_um must be > 0"),
    (dict(gamma_mN_per_m=[1.0, np.inf]), "gamma_mN_per_m must be finite"),
    (dict(temperature_K=0.0), "temperature_K must be > 0"),
    (dict(g=float("inf")), "g must be finite"),
    (dict(kappa_kT="1000"), "kappa_kT must be a real number"),
])
def test_bad_physical_input(change, match):
    with pytest.raises(ValueError, match=match):
        PhysicalParams(**{**PAPER, **change})


def test_bad_dimensionless_input():
    with pytest.raises(ValueError, match="upsilon must be >= 0"):
        to_physical(Dimensionless(upsilon=-1, pi=0), kappa_kT=1e3, H0_inv_nm=58)
    with pytest.raises(ValueError, match="r must be > 0"):
        to_physical(Dimensionless(upsilon=1, pi=0, r=[-1.0]), kappa_kT=1e3, H0_inv_nm=58)
    with pytest.raises(ValueError, match="H0_inv_nm must be > 0"):
        to_physical(Dimensionless(upsilon=1, pi=0), kappa_kT=1e3, H0_inv_nm=-58)
    with pytest.raises(ValueError, match="expected PhysicalParams"):
        to_dimensionless({"kappa_kT": 1e3})
