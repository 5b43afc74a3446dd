"""The one place where physical units meet the dimensionless model.

Dimensionless numbers (SPEC.md section 1, paper Eq. 3):

    r = H0 R,   Γ = γ/(κH0²),   Υ = Y/(κH0²),   Π = gΔρ/(κH0⁴)

Physical inputs, in laboratory-friendly units:

=================  =========================  ==================
quantity           argument                   unit
=================  =========================  ==================
bending rigidity   ``kappa_kT``               k_B T (at ``temperature_K``)
temperature        ``temperature_K``          K
spontaneous curv.  ``H0_inv_nm`` = 1/H0       nm
Young modulus (2D) ``Y_mN_per_m``             mN/m
surface tension    ``gamma_mN_per_m``         mN/m
density difference ``drho_g_per_cm3``         g/cm³ (ρ_water − ρ_oil)
droplet radius     ``R_um``                   µm (R = (3V/4π)^(1/3))
gravity            ``g``                      m/s² (default 9.81)
=================  =========================  ==================

Constants: :data:`K_B` = 1.380649e-23 J/K (exact, SI 2019);
:data:`G_DEFAULT` = 9.81 m/s²; :data:`T_DEFAULT` = 298 K.

The paper's values (κ = 10³ k_BT, 1/H0 = 58 nm, Y = 4.4 mN/m, Δρ = 0.25 g/cm³,
T = 298 K) give κH0² ≈ 1.22 mN/m, Υ ≈ 3.6 and Π ≈ 6.7e-9.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "K_B",
    "G_DEFAULT",
    "T_DEFAULT",
    "PhysicalParams",
    "Dimensionless",
    "kappa_joule",
    "tension_scale_mN_per_m",
    "to_dimensionless",
    "to_physical",
]

#: Boltzmann constant, J/K (exact in the 2019 SI).
K_B = 1.380649e-23
#: Default gravitational acceleration, m/s².
G_DEFAULT = 9.81
#: Default temperature, K.
T_DEFAULT = 298.0

_NM = 1e-9       # m
_UM = 1e-6       # m
_MN_PER_M = 1e-3  # N/m
_G_PER_CM3 = 1e3  # kg/m³


def _positive(name: str, x: Any) -> float:
    xf = _finite(name, x)
    if xf <= 0:
        raise ValueError(f"{name} must be > 0, got {xf!r}")
    return xf


def _finite(name: str, x: Any) -> float:
    if isinstance(x, (bool, np.bool_)) or x is None or isinstance(x, (str, bytes)):
        raise ValueError(f"{name} must be a real number, got {x!r}")
    try:
        xf = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {x!r}") from None
    if not math.isfinite(xf):
        raise ValueError(f"{name} must be finite, got {xf!r}")
    return xf


def _finite_array(name: str, x: Any, *, positive: bool = False, nonneg: bool = False) -> np.ndarray | float:
    if x is None:
        return None
    if np.ndim(x) == 0:
        v = _finite(name, x)
        if positive and v <= 0:
            raise ValueError(f"{name} must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise ValueError(f"{name} must be >= 0, got {v!r}")
        return v
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be real numbers") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    if positive and np.any(a <= 0):
        raise ValueError(f"{name} must be > 0, got min {a.min()!r}")
    if nonneg and np.any(a < 0):
        raise ValueError(f"{name} must be >= 0, got min {a.min()!r}")
    return a


def kappa_joule(kappa_kT: float, temperature_K: float = T_DEFAULT) -> float:
    """Bending rigidity in J from κ in units of k_B T."""
    return _positive("kappa_kT", kappa_kT) * K_B * _positive("temperature_K", temperature_K)


def tension_scale_mN_per_m(kappa_kT: float, H0_inv_nm: float, temperature_K: float = T_DEFAULT) -> float:
    """κH0² in mN/m: the unit of Γ and Υ (γ = Γ κH0², Y = Υ κH0²)."""
    H0 = 1.0 / (_positive("H0_inv_nm", H0_inv_nm) * _NM)
    return kappa_joule(kappa_kT, temperature_K) * H0**2 / _MN_PER_M


@dataclass(frozen=True)
class PhysicalParams:
    """A parameter set in laboratory units (see the module table).

    ``gamma_mN_per_m`` and ``R_um`` may be scalars or float arrays (or None
    when not needed); the rest are scalars.  Validated on construction:
    κ, T, 1/H0, g > 0; Y, Δρ >= 0; R > 0; γ finite.
    """

    kappa_kT: float
    H0_inv_nm: float
    Y_mN_per_m: float
    drho_g_per_cm3: float
    gamma_mN_per_m: Any = None
    R_um: Any = None
    temperature_K: float = T_DEFAULT
    g: float = G_DEFAULT

    def __post_init__(self):
        object.__setattr__(self, "kappa_kT", _positive("kappa_kT", self.kappa_kT))
        object.__setattr__(self, "H0_inv_nm", _positive("H0_inv_nm", self.H0_inv_nm))
        object.__setattr__(self, "temperature_K", _positive("temperature_K", self.temperature_K))
        object.__setattr__(self, "g", _positive("g", self.g))
        y = _finite("Y_mN_per_m", self.Y_mN_per_m)
        if y < 0:
            raise ValueError(f"Y_mN_per_m must be >= 0, got {y!r}")
        object.__setattr__(self, "Y_mN_per_m", y)
        d = _finite("drho_g_per_cm3", self.drho_g_per_cm3)
        if d < 0:
            raise ValueError(
                f"drho_g_per_cm3 must be >= 0 (ρ_water − ρ_oil; the model has the droplet float up), got {d!r}"
            )
        object.__setattr__(self, "drho_g_per_cm3", d)
        object.__setattr__(self, "gamma_mN_per_m", _finite_array("gamma_mN_per_m", self.gamma_mN_per_m))
        object.__setattr__(self, "R_um", _finite_array("R_um", self.R_um, positive=True))

    @property
    def tension_scale_mN_per_m(self) -> float:
        """κH0² in mN/m."""
        return tension_scale_mN_per_m(self.kappa_kT, self.H0_inv_nm, self.temperature_K)


@dataclass(frozen=True)
class Dimensionless:
    """The model's numbers (r, Γ, Υ, Π); r and Γ may be arrays or None."""

    upsilon: float
    pi: float
    gamma: Any = None
    r: Any = None


def to_dimensionless(p: PhysicalParams) -> Dimensionless:
    """Map laboratory units to (r, Γ, Υ, Π).

    Parameters
    ----------
    p : PhysicalParams

    Returns
    -------
    Dimensionless
        ``r`` = H0 R and ``gamma`` = γ/(κH0²) are None when the corresponding
        input is None; arrays keep their shape.
    """
    if not isinstance(p, PhysicalParams):
        raise ValueError(f"expected PhysicalParams, got {type(p).__name__}")
    kappa = kappa_joule(p.kappa_kT, p.temperature_K)             # J
    H0 = 1.0 / (p.H0_inv_nm * _NM)                                # 1/m
    scale = kappa * H0**2                                         # N/m
    upsilon = p.Y_mN_per_m * _MN_PER_M / scale
    pi = p.g * p.drho_g_per_cm3 * _G_PER_CM3 / (kappa * H0**4)
    gamma = None if p.gamma_mN_per_m is None else p.gamma_mN_per_m * _MN_PER_M / scale
    r = None if p.R_um is None else p.R_um * _UM * H0
    return Dimensionless(upsilon=upsilon, pi=pi, gamma=gamma, r=r)


def to_physical(d: Dimensionless, *, kappa_kT: float, H0_inv_nm: float,
                temperature_K: float = T_DEFAULT, g: float = G_DEFAULT) -> PhysicalParams:
    """Map (r, Γ, Υ, Π) back to laboratory units, given the scales κ and 1/H0.

    Parameters
    ----------
    d : Dimensionless
        Υ >= 0, Π >= 0; r > 0 and Γ optional.
    kappa_kT : float
        κ in k_B T.
    H0_inv_nm : float
        1/H0 in nm.
    temperature_K, g : float

    Returns
    -------
    PhysicalParams
    """
    if not isinstance(d, Dimensionless):
        raise ValueError(f"expected Dimensionless, got {type(d).__name__}")
    u = _finite("upsilon", d.upsilon)
    pi = _finite("pi", d.pi)
    if u < 0:
        raise ValueError(f"upsilon must be >= 0, got {u!r}")
    if pi < 0:
        raise ValueError(f"pi must be >= 0, got {pi!r}")
    kappa = kappa_joule(kappa_kT, temperature_K)
    H0 = 1.0 / (_positive("H0_inv_nm", H0_inv_nm) * _NM)
    gg = _positive("g", g)
    scale = kappa * H0**2
    gamma = _finite_array("gamma", d.gamma)
    r = _finite_array("r", d.r, positive=True)
    return PhysicalParams(
        kappa_kT=kappa_kT,
        H0_inv_nm=H0_inv_nm,
        Y_mN_per_m=u * scale / _MN_PER_M,
        drho_g_per_cm3=pi * kappa * H0**4 / gg / _G_PER_CM3,
        gamma_mN_per_m=None if gamma is None else gamma * scale / _MN_PER_M,
        R_um=None if r is None else r / H0 / _UM,
        temperature_K=temperature_K,
        g=gg,
    )
