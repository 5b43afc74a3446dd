"""Δγ(R): prediction and the fit of Y and H0 (paper Fig. 1f).

Definition
----------
At fixed droplet radius R, the surface tension at the sphere–icosahedron
boundary minus that at the icosahedron–platelet boundary:

    Δγ(R) = γ_sph-ico(R) − γ_ico-pla(R) = κH0² [Γ_sph-ico(r) − Γ_ico-pla(r)],  r = H0 R,

each Γ_ab from ℰ_a = ℰ_b (linear in Γ, :func:`relax.phase.boundary_gamma`).
In physical units, with Δ = b − a for each pair,

    γ_ab(R) = −(κ ΔW / R² − κ H0 ΔH / R + Y ΔS + gΔρ ΔG R²) / ΔC,

so at fixed κ and Δρ, Δγ is *linear* in Y and in H0: the constant term fixes Y,
the 1/R term fixes H0; the 1/R² (bending) and R² (gravity) terms carry no free
parameter.  The fit below is therefore well posed as soon as the data span
two or more distinct radii, and its covariance is exact up to the (linear)
reparametrisation H0 → 1/H0.

CSV format
----------
Comma-separated, ``#`` comments and blank lines ignored.  Either a header row
naming the columns (any order; case-insensitive)::

    R_um, delta_gamma_mN_per_m[, sigma_mN_per_m]

(aliases: ``R``/``radius_um``; ``delta_gamma``/``dgamma``; ``sigma``/``err``), or
no header and two or three numeric columns in that order.  R in µm (> 0),
Δγ and its standard error σ in mN/m (σ > 0).  Without σ the points are
weighted equally and the uncertainties are scaled by the residual scatter
(reduced χ² = 1); with σ they are absolute.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from relax.phase import diagram as phase
from relax.tables.energy_tables import EnergyTable
from relax.phase.units import (G_DEFAULT, T_DEFAULT, PhysicalParams, kappa_joule, tension_scale_mN_per_m,
                         to_dimensionless)

__all__ = [
    "delta_gamma_dimensionless",
    "transition_tensions",
    "predict_delta_gamma",
    "DeltaGammaData",
    "read_delta_gamma_csv",
    "FitResult",
    "fit_delta_gamma",
]

_COLUMNS = {
    "R_um": ("r_um", "r", "radius_um"),
    "delta_gamma_mN_per_m": ("delta_gamma_mn_per_m", "delta_gamma", "dgamma"),
    "sigma_mN_per_m": ("sigma_mn_per_m", "sigma", "err"),
}


def delta_gamma_dimensionless(table: EnergyTable, r: Any, upsilon: float, pi: float) -> np.ndarray:
    """Γ_sph-ico(r) − Γ_ico-pla(r).

    Parameters
    ----------
    table : EnergyTable
    r : array_like of float, > 0
    upsilon, pi : float

    Returns
    -------
    ndarray, float64, shape of ``r``
    """
    return (phase.boundary_gamma(table, "sphere", "icosahedron", r, upsilon, pi)
            - phase.boundary_gamma(table, "icosahedron", "platelet", r, upsilon, pi))


def transition_tensions(table: EnergyTable, R_um: Any, *, Y_mN_per_m: float, H0_inv_nm: float,
                        kappa_kT: float, drho_g_per_cm3: float, temperature_K: float = T_DEFAULT,
                        g: float = G_DEFAULT) -> dict[str, np.ndarray]:
    """γ at the sphere–icosahedron and icosahedron–platelet boundaries, mN/m.

    Parameters
    ----------
    table : EnergyTable
    R_um : array_like of float, > 0
        Droplet radius, µm.
    Y_mN_per_m, H0_inv_nm, kappa_kT, drho_g_per_cm3, temperature_K, g
        See :mod:`relax.phase.units`.

    Returns
    -------
    dict
        ``"sph-ico"``, ``"ico-pla"``, ``"delta"``: ndarray float64 of the
        shape of ``R_um``, mN/m; ``"upsilon"``, ``"pi"``, ``"tension_scale"``
        (κH0², mN/m): float.
    """
    p = PhysicalParams(kappa_kT=kappa_kT, H0_inv_nm=H0_inv_nm, Y_mN_per_m=Y_mN_per_m,
                       drho_g_per_cm3=drho_g_per_cm3, R_um=R_um,
                       temperature_K=temperature_K, g=g)
    if p.R_um is None:
        raise ValueError("R_um is required")
    d = to_dimensionless(p)
    scale = p.tension_scale_mN_per_m
    si = scale * phase.boundary_gamma(table, "sphere", "icosahedron", d.r, d.upsilon, d.pi)
    ip = scale * phase.boundary_gamma(table, "icosahedron", "platelet", d.r, d.upsilon, d.pi)
    return {"sph-ico": si, "ico-pla": ip, "delta": si - ip, "upsilon": d.upsilon, "pi": d.pi,
            "tension_scale": scale}


def predict_delta_gamma(table: EnergyTable, R_um: Any, *, Y_mN_per_m: float, H0_inv_nm: float,
                        kappa_kT: float, drho_g_per_cm3: float, temperature_K: float = T_DEFAULT,
                        g: float = G_DEFAULT) -> np.ndarray:
    """Δγ(R) = γ_sph-ico − γ_ico-pla in mN/m (paper Fig. 1f).

    Parameters as :func:`transition_tensions`.

    Returns
    -------
    ndarray, float64, shape of ``R_um``, mN/m
    """
    return transition_tensions(table, R_um, Y_mN_per_m=Y_mN_per_m, H0_inv_nm=H0_inv_nm,
                               kappa_kT=kappa_kT, drho_g_per_cm3=drho_g_per_cm3,
                               temperature_K=temperature_K, g=g)["delta"]


# ----------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class DeltaGammaData:
    """Measured Δγ(R).

    Attributes
    ----------
    R_um : ndarray (n,), float64, µm
    delta_gamma : ndarray (n,), float64, mN/m
    sigma : ndarray (n,), float64, mN/m, or None
    source : str
    """

    R_um: np.ndarray
    delta_gamma: np.ndarray
    sigma: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        R = np.asarray(self.R_um, dtype=np.float64).ravel()
        dg = np.asarray(self.delta_gamma, dtype=np.float64).ravel()
        if R.size != dg.size:
            raise ValueError(f"R_um has {R.size} values but delta_gamma has {dg.size}")
        if R.size == 0:
            raise ValueError("no data points")
        if not np.all(np.isfinite(R)) or not np.all(np.isfinite(dg)):
            raise ValueError("R_um and delta_gamma must be finite")
        if np.any(R <= 0):
            raise ValueError(f"R_um must be > 0, got min {R.min()!r}")
        sg = None
        if self.sigma is not None:
            sg = np.asarray(self.sigma, dtype=np.float64).ravel()
            if sg.size != R.size:
                raise ValueError(f"sigma has {sg.size} values but R_um has {R.size}")
            if not np.all(np.isfinite(sg)) or np.any(sg <= 0):
                raise ValueError("sigma must be finite and > 0")
        object.__setattr__(self, "R_um", R)
        object.__setattr__(self, "delta_gamma", dg)
        object.__setattr__(self, "sigma", sg)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_delta_gamma_csv(path: str | Path) -> DeltaGammaData:
    """Read measured (R, Δγ[, σ]) from a CSV file (format in the module docstring).

    Raises
    ------
    ValueError
        Missing or empty file, unknown header names, ragged rows, a cell that
        is not a number (with its line and column), non-finite values, R <= 0,
        σ <= 0.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"data file {str(path)!r} does not exist (or is not a file)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"data file {str(path)!r} is not UTF-8 text: {exc}") from None
    rows = []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        rows.append((lineno, cells))
    if not rows:
        raise ValueError(f"data file {str(path)!r} contains no data")
    lineno0, first = rows[0]
    if not all(_is_number(c) for c in first):
        names = []
        for c in first:
            key = c.lower()
            match = next((canon for canon, aliases in _COLUMNS.items() if key == canon.lower() or key in aliases), None)
            if match is None:
                raise ValueError(
                    f"{path}: line {lineno0}: unknown column {c!r}; expected R_um, delta_gamma_mN_per_m "
                    "and optionally sigma_mN_per_m"
                )
            if match in names:
                raise ValueError(f"{path}: line {lineno0}: column {match} given twice")
            names.append(match)
        for need in ("R_um", "delta_gamma_mN_per_m"):
            if need not in names:
                raise ValueError(f"{path}: line {lineno0}: header lacks the {need} column")
        rows = rows[1:]
        if not rows:
            raise ValueError(f"data file {str(path)!r} has a header but no data rows")
    else:
        if len(first) not in (2, 3):
            raise ValueError(
                f"{path}: line {lineno0}: expected 2 or 3 columns (R_um, delta_gamma_mN_per_m[, sigma_mN_per_m]), "
                f"got {len(first)}"
            )
        names = list(_COLUMNS)[: len(first)]
    cols: dict[str, list[float]] = {n: [] for n in names}
    for lineno, cells in rows:
        if len(cells) != len(names):
            raise ValueError(f"{path}: line {lineno}: expected {len(names)} columns, got {len(cells)}")
        for name, c in zip(names, cells):
            try:
                x = float(c)
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: {name} = {c!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{path}: line {lineno}: {name} = {c!r} is not finite")
            if name == "R_um" and x <= 0:
                raise ValueError(f"{path}: line {lineno}: R_um must be > 0, got {x!r}")
            if name == "sigma_mN_per_m" and x <= 0:
                raise ValueError(f"{path}: line {lineno}: sigma_mN_per_m must be > 0, got {x!r}")
            cols[name].append(x)
    return DeltaGammaData(R_um=np.array(cols["R_um"]), delta_gamma=np.array(cols["delta_gamma_mN_per_m"]),
                          sigma=np.array(cols["sigma_mN_per_m"]) if "sigma_mN_per_m" in cols else None,
                          source=str(path))


# ----------------------------------------------------------------------------
# fit
# ----------------------------------------------------------------------------

@dataclass(frozen=True)
class FitResult:
    """Weighted least-squares fit of Y and 1/H0 to Δγ(R).

    Attributes
    ----------
    Y_mN_per_m, Y_err : float
        Fitted 2D Young modulus and its 1σ uncertainty, mN/m.
    H0_inv_nm, H0_inv_err : float
        Fitted 1/H0 and its 1σ uncertainty, nm.
    covariance : ndarray (2, 2)
        Of (Y [mN/m], 1/H0 [nm]).
    correlation : float
    chi2 : float
        Σ (residual/σ)² (σ = 1 mN/m when not given).
    dof : int
    absolute_sigma : bool
        True when per-point σ were given (uncertainties not rescaled).
    residuals : ndarray (n,), mN/m
        data − model.
    data : DeltaGammaData
    kappa_kT, drho_g_per_cm3, temperature_K, g : float
        The fixed parameters.
    upsilon, pi, tension_scale : float
        Υ, Π and κH0² (mN/m) at the fitted values.
    table_name, convention : str
    status : str
        The optimiser's message.
    """

    Y_mN_per_m: float
    Y_err: float
    H0_inv_nm: float
    H0_inv_err: float
    covariance: np.ndarray
    correlation: float
    chi2: float
    dof: int
    absolute_sigma: bool
    residuals: np.ndarray
    data: DeltaGammaData
    kappa_kT: float
    drho_g_per_cm3: float
    temperature_K: float
    g: float
    upsilon: float
    pi: float
    tension_scale: float
    table_name: str
    convention: str
    status: str

    @property
    def reduced_chi2(self) -> float:
        return self.chi2 / self.dof

    def to_dict(self) -> dict[str, Any]:
        return phase.json_safe({
            "table": self.table_name, "convention": self.convention,
            "fixed": {"kappa_kT": self.kappa_kT, "drho_g_per_cm3": self.drho_g_per_cm3,
                      "temperature_K": self.temperature_K, "g": self.g},
            "Y_mN_per_m": {"value": self.Y_mN_per_m, "error": self.Y_err},
            "H0_inv_nm": {"value": self.H0_inv_nm, "error": self.H0_inv_err},
            "correlation": self.correlation,
            "chi2": self.chi2, "dof": self.dof, "reduced_chi2": self.reduced_chi2,
            "absolute_sigma": self.absolute_sigma,
            "upsilon": self.upsilon, "pi": self.pi, "tension_scale_mN_per_m": self.tension_scale,
            "points": {"R_um": self.data.R_um, "delta_gamma_mN_per_m": self.data.delta_gamma,
                       "sigma_mN_per_m": self.data.sigma, "residual_mN_per_m": self.residuals},
            "status": self.status,
        })


def _linear_design(table: EnergyTable, R_um: np.ndarray, kappa_kT: float, drho: float,
                   T: float, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Δγ = b0 + Y bY + H0 bH in mN/m, with Y in mN/m and H0 in 1/nm."""
    kappa = kappa_joule(kappa_kT, T)               # J
    R = R_um * 1e-6                                # m
    si, ip = table.delta("sphere", "icosahedron"), table.delta("icosahedron", "platelet")
    for nm, d in (("sphere-icosahedron", si), ("icosahedron-platelet", ip)):
        if d["E_C"] == 0:
            raise ValueError(f"table {table.name!r}: ΔE_C = 0 for {nm}; Δγ is undefined")

    def k(term):
        return si[term] / si["E_C"] - ip[term] / ip["E_C"]

    # γ_si − γ_ip = −(κ kW/R² − κ H0 kH/R + Y kS + gΔρ kG R²), SI (N/m) -> mN/m
    b0 = -(kappa * k("E_W") / R**2 + g * drho * 1e3 * k("E_G") * R**2) * 1e3
    bY = np.full_like(R, -k("E_S"))                # Y already in mN/m
    bH = kappa * k("E_H") / R * 1e9 * 1e3          # H0 in 1/nm
    return b0, bY, bH


def fit_delta_gamma(table: EnergyTable, data: DeltaGammaData, *, kappa_kT: float = 1e3,
                    drho_g_per_cm3: float = 0.25, temperature_K: float = T_DEFAULT,
                    g: float = G_DEFAULT) -> FitResult:
    """Fit Y and 1/H0 to measured Δγ(R) with κ and Δρ fixed.

    Parameters
    ----------
    table : EnergyTable
    data : DeltaGammaData
        At least 3 points at 2 or more distinct radii.
    kappa_kT : float
        κ in k_BT (fixed).
    drho_g_per_cm3 : float
        Δρ in g/cm³ (fixed, >= 0).
    temperature_K, g : float

    Returns
    -------
    FitResult

    Raises
    ------
    ValueError
        Too few points, a single radius, or data implying H0 <= 0 (the model
        needs a positive spontaneous curvature).
    """
    if not isinstance(table, EnergyTable):
        raise ValueError(f"table must be an EnergyTable, got {type(table).__name__}")
    if not isinstance(data, DeltaGammaData):
        raise ValueError(f"data must be DeltaGammaData (see read_delta_gamma_csv), got {type(data).__name__}")
    # validate the fixed parameters through the one place that knows them
    PhysicalParams(kappa_kT=kappa_kT, H0_inv_nm=1.0, Y_mN_per_m=0.0, drho_g_per_cm3=drho_g_per_cm3,
                   temperature_K=temperature_K, g=g)
    n = data.R_um.size
    if n < 3:
        raise ValueError(f"need at least 3 data points to fit 2 parameters with an uncertainty, got {n}")
    if np.unique(data.R_um).size < 2:
        raise ValueError("all points have the same R: Y and H0 cannot be separated; need at least two radii")
    sigma = data.sigma if data.sigma is not None else np.ones(n)
    b0, bY, bH = _linear_design(table, data.R_um, kappa_kT, drho_g_per_cm3, temperature_K, g)
    A = np.column_stack([bY, bH]) / sigma[:, None]
    y = (data.delta_gamma - b0) / sigma
    lin, *_ = np.linalg.lstsq(A, y, rcond=None)
    Y0, H00 = lin
    if not H00 > 0:
        raise ValueError(
            f"the data imply a non-positive spontaneous curvature (H0 = {H00:.3g} 1/nm); "
            "the model assumes H0 > 0, so it cannot fit these data"
        )

    def model(params):
        Yv, hinv = params
        return b0 + Yv * bY + bH / hinv

    def resid(params):
        return (data.delta_gamma - model(params)) / sigma

    sol = least_squares(resid, x0=[Y0, 1.0 / H00], bounds=([-np.inf, 1e-12], [np.inf, np.inf]),
                        x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, method="trf")
    J = sol.jac
    JTJ = J.T @ J
    if np.linalg.cond(JTJ) > 1e14:
        raise ValueError("the data do not constrain Y and H0 independently (singular normal matrix)")
    cov = np.linalg.inv(JTJ)
    chi2 = float(np.sum(sol.fun**2))
    dof = n - 2
    absolute = data.sigma is not None
    if not absolute:
        cov = cov * chi2 / dof
    Yf, hf = (float(v) for v in sol.x)
    res = data.delta_gamma - model(sol.x)
    err = np.sqrt(np.diag(cov))
    scale = tension_scale_mN_per_m(kappa_kT, hf, temperature_K)
    dims = to_dimensionless(PhysicalParams(kappa_kT=kappa_kT, H0_inv_nm=hf, Y_mN_per_m=0.0,
                                           drho_g_per_cm3=drho_g_per_cm3, temperature_K=temperature_K, g=g))
    return FitResult(
        Y_mN_per_m=Yf, Y_err=float(err[0]), H0_inv_nm=hf, H0_inv_err=float(err[1]),
        covariance=cov, correlation=float(cov[0, 1] / (err[0] * err[1])),
        chi2=chi2, dof=dof, absolute_sigma=absolute, residuals=res, data=data,
        kappa_kT=float(kappa_kT), drho_g_per_cm3=float(drho_g_per_cm3), temperature_K=float(temperature_K),
        g=float(g), upsilon=Yf / scale, pi=dims.pi, tension_scale=scale,
        table_name=table.name, convention=table.convention, status=str(sol.message),
    )

