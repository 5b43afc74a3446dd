"""Fixed-template algebra: phase diagram, boundaries and critical sizes.

Each template's energy (in units of κ) is a polynomial in the dimensionless
size r = H0 R (SPEC.md section 1, paper Eq. 3):

    ℰ(r) = ℰ_W − ℰ_H r + (Γ ℰ_C + Υ ℰ_S) r² + Π ℰ_G r⁴

with Γ = γ/(κH0²), Υ = Y/(κH0²), Π = gΔρ/(κH0⁴).  For two shapes a, b write
Δ = b − a term by term, so Δℰ(r) = ℰ_b(r) − ℰ_a(r) has the same form.

- Boundary in Γ at fixed r (Δℰ is linear in Γ):
  Γ_ab(r) = −(ΔW − ΔH r + Υ ΔS r² + Π ΔG r⁴) / (ΔC r²).
  For Γ > Γ_ab(r) the shape of smaller area wins (a, when ΔC > 0).
- Critical radii at fixed Γ: the positive real roots of the quartic Δℰ(r).
- Faceting window (paper Eq. 5, Π = 0, Δ = ico − sphere): sphere and
  icosahedron coexist (two positive roots) iff
  0 < Γ + Υ ΔS/ΔC < ΔH²/(4 ΔW ΔC);
  the peak of Γ_ab(r) sits at r = 2ΔW/ΔH.
- With gravity the stationary points of Γ_ab(r) solve
  2 Π ΔG r⁴ + ΔH r − 2 ΔW = 0 (independent of Γ and Υ).

All boundaries are *pairwise* (ℰ_a = ℰ_b whatever the third shape does);
:func:`boundary_is_stable` says where a pairwise boundary is a true phase
boundary (the third shape is not lower there).

Inputs: ``r`` > 0 and ``gamma`` are float arrays (broadcast together);
``upsilon`` and ``pi`` are scalars >= 0.  Nothing here prints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.polynomial import polynomial as P

from relax.tables.energy_tables import SHAPES, EnergyTable
from relax.phase.units import _finite

__all__ = [
    "PAIRS",
    "check_material",
    "energy_coefficients",
    "difference_coefficients",
    "energy",
    "energies",
    "lowest_shape",
    "boundary_gamma",
    "boundary_is_stable",
    "critical_radii",
    "FacetingBounds",
    "faceting_bounds",
    "r_peak",
    "boundary_stationary_points",
    "all_icosahedral_gamma",
    "upsilon_all_icosahedral",
    "BoundaryCurve",
    "PhaseDiagram",
    "phase_diagram",
    "CriticalCurve",
    "CriticalSizes",
    "critical_sizes",
    "json_safe",
]

#: The three pairwise boundaries, ``"a-b"`` -> (a, b).
PAIRS: dict[str, tuple[str, str]] = {
    "sphere-icosahedron": ("sphere", "icosahedron"),
    "icosahedron-platelet": ("icosahedron", "platelet"),
    "sphere-platelet": ("sphere", "platelet"),
}


# ----------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------

def check_material(upsilon: Any, pi: Any) -> tuple[float, float]:
    """Validate the material numbers Υ and Π.

    Parameters
    ----------
    upsilon : float
        Υ = Y/(κH0²), dimensionless, finite and >= 0.
    pi : float
        Π = gΔρ/(κH0⁴), dimensionless, finite and >= 0 (the droplet floats up).

    Returns
    -------
    (float, float)

    Raises
    ------
    ValueError
        Naming the offending number.
    """
    u = _finite("upsilon (Υ)", upsilon)
    p = _finite("pi (Π)", pi)
    if u < 0:
        raise ValueError(f"upsilon (Υ) must be >= 0, got {u!r}")
    if p < 0:
        raise ValueError(f"pi (Π) must be >= 0, got {p!r}")
    return u, p


def _check_gamma_scalar(gamma: Any) -> float:
    return _finite("gamma (Γ)", gamma)


def _as_r(r: Any) -> np.ndarray:
    try:
        ra = np.asarray(r, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"r must be an array of real numbers, got {r!r}") from None
    if not np.all(np.isfinite(ra)):
        raise ValueError("r must be finite")
    if np.any(ra <= 0):
        raise ValueError(f"r must be > 0 (r = H0 R), got min {ra.min()!r}")
    return ra


def _as_gamma(gamma: Any) -> np.ndarray:
    try:
        ga = np.asarray(gamma, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"gamma (Γ) must be an array of real numbers, got {gamma!r}") from None
    if not np.all(np.isfinite(ga)):
        raise ValueError("gamma (Γ) must be finite")
    return ga


def _check_table(table: Any) -> EnergyTable:
    if not isinstance(table, EnergyTable):
        raise ValueError(f"table must be an EnergyTable (see relax.tables.load_table), got {type(table).__name__}")
    return table


def _check_pair(a: str, b: str) -> None:
    for s in (a, b):
        if s not in SHAPES:
            raise ValueError(f"unknown shape {s!r}; expected one of {SHAPES}")
    if a == b:
        raise ValueError(f"a boundary needs two different shapes, got {a!r} twice")


# ----------------------------------------------------------------------------
# energies
# ----------------------------------------------------------------------------

def energy_coefficients(table: EnergyTable, shape: str, gamma: float, upsilon: float,
                        pi: float) -> np.ndarray:
    """Coefficients of ℰ(r) of one shape, ascending powers of r.

    Returns
    -------
    ndarray, shape (5,), float64
        ``[ℰ_W, −ℰ_H, Γℰ_C + Υℰ_S, 0, Πℰ_G]``.
    """
    _check_table(table)
    u, p = check_material(upsilon, pi)
    g = _check_gamma_scalar(gamma)
    t = table.row(shape)
    return np.array([t["E_W"], -t["E_H"], g * t["E_C"] + u * t["E_S"], 0.0, p * t["E_G"]])


def difference_coefficients(table: EnergyTable, a: str, b: str, gamma: float, upsilon: float,
                            pi: float) -> np.ndarray:
    """Coefficients of Δℰ(r) = ℰ_b(r) − ℰ_a(r), ascending powers of r.

    Returns
    -------
    ndarray, shape (5,), float64
        ``[ΔW, −ΔH, ΓΔC + ΥΔS, 0, ΠΔG]`` with Δ = b − a.
    """
    _check_pair(a, b)
    return (energy_coefficients(table, b, gamma, upsilon, pi)
            - energy_coefficients(table, a, gamma, upsilon, pi))


def energy(table: EnergyTable, shape: str, r: Any, gamma: Any, upsilon: float,
           pi: float) -> np.ndarray:
    """ℰ(r, Γ) of one template (units of κ).

    Parameters
    ----------
    table : EnergyTable
    shape : {"sphere", "icosahedron", "platelet"}
    r : array_like of float, > 0
        Dimensionless size H0 R.
    gamma : array_like of float
        Γ; broadcast against ``r``.
    upsilon, pi : float
        Υ >= 0, Π >= 0.

    Returns
    -------
    ndarray, float64, shape ``broadcast(r, gamma)``
    """
    _check_table(table)
    u, p = check_material(upsilon, pi)
    ra, ga = _as_r(r), _as_gamma(gamma)
    t = table.row(shape)
    return t["E_W"] - t["E_H"] * ra + (ga * t["E_C"] + u * t["E_S"]) * ra**2 + p * t["E_G"] * ra**4


def energies(table: EnergyTable, r: Any, gamma: Any, upsilon: float, pi: float) -> np.ndarray:
    """ℰ of all three templates.

    Returns
    -------
    ndarray, float64, shape ``(3,) + broadcast(r, gamma)``
        Indexed by :data:`relax.tables.SHAPES`.
    """
    return np.stack([energy(table, s, r, gamma, upsilon, pi) for s in SHAPES])


def lowest_shape(table: EnergyTable, r: Any, gamma: Any, upsilon: float, pi: float) -> np.ndarray:
    """Index (into :data:`SHAPES`) of the lowest-energy template at each (r, Γ).

    Returns
    -------
    ndarray, int64, shape ``broadcast(r, gamma)``
        0 sphere, 1 icosahedron, 2 platelet.  Exact ties go to the lower index.
    """
    return np.argmin(energies(table, r, gamma, upsilon, pi), axis=0).astype(np.int64)


# ----------------------------------------------------------------------------
# boundaries and critical radii
# ----------------------------------------------------------------------------

def boundary_gamma(table: EnergyTable, a: str, b: str, r: Any, upsilon: float,
                   pi: float) -> np.ndarray:
    """Γ at which ℰ_a(r) = ℰ_b(r), at each r.

    Γ_ab(r) = −(ΔW − ΔH r + Υ ΔS r² + Π ΔG r⁴) / (ΔC r²),  Δ = b − a.

    Parameters
    ----------
    table : EnergyTable
    a, b : str
        Two different shapes.
    r : array_like of float, > 0
    upsilon, pi : float

    Returns
    -------
    ndarray, float64, shape of ``r``

    Raises
    ------
    ValueError
        If ΔC = 0 (Γ does not separate the two shapes).
    """
    _check_table(table)
    _check_pair(a, b)
    u, p = check_material(upsilon, pi)
    ra = _as_r(r)
    d = table.delta(a, b)
    if d["E_C"] == 0:
        raise ValueError(f"table {table.name!r}: {a} and {b} have equal E_C, so Γ does not separate them")
    return -(d["E_W"] - d["E_H"] * ra + u * d["E_S"] * ra**2 + p * d["E_G"] * ra**4) / (d["E_C"] * ra**2)


def boundary_is_stable(table: EnergyTable, a: str, b: str, r: Any, upsilon: float, pi: float,
                       rtol: float = 1e-12) -> np.ndarray:
    """Where the pairwise boundary Γ_ab(r) is a true phase boundary.

    Returns
    -------
    ndarray, bool, shape of ``r``
        True where, at (r, Γ_ab(r)), the third template's energy is not below
        ℰ_a = ℰ_b (to ``rtol`` relative to the energy scale).
    """
    ra = _as_r(r)
    g = boundary_gamma(table, a, b, ra, upsilon, pi)
    c = next(s for s in SHAPES if s not in (a, b))
    ea = energy(table, a, ra, g, upsilon, pi)
    ec = energy(table, c, ra, g, upsilon, pi)
    scale = np.maximum(np.abs(ea), np.abs(ec)) + 1.0
    return ec >= ea - rtol * scale


def _horner(c: list, x: float) -> float:
    """``numpy.polynomial.polynomial.polyval(x, c)`` for a float ``x``, the same operations in the same
    order (so the same bits), without numpy's per-call overhead (the Newton polishing of
    :func:`_positive_real_roots` calls it twice per step)."""
    v = c[-1] + x * 0.0
    for a in c[-2::-1]:
        v = a + v * x
    return v


def _positive_real_roots(coeffs: np.ndarray, what: str) -> np.ndarray:
    """Positive real roots of a real polynomial (ascending coefficients), polished."""
    c = np.asarray(coeffs, dtype=np.float64)
    nz = np.flatnonzero(c)
    if nz.size == 0:
        raise ValueError(f"{what}: the energy difference vanishes identically; the two shapes are degenerate")
    c = c[: nz[-1] + 1]
    deg = c.size - 1
    if deg == 0:
        return np.empty(0)
    # Balance the companion matrix: substitute r = s t with |c0| = |c_deg| s^deg.
    s = (abs(c[0]) / abs(c[-1])) ** (1.0 / deg) if c[0] != 0 else 1.0
    scaled = c * s ** np.arange(deg + 1)
    t = P.polyroots(scaled / np.max(np.abs(scaled)))
    cand = np.real(t[(np.abs(np.imag(t)) <= 1e-7 * np.maximum(np.abs(t), 1e-300)) & (np.real(t) > 0)]) * s
    dc = P.polyder(c)
    cl, dcl = c.tolist(), dc.tolist()
    out = []
    for x in cand.tolist():
        for _ in range(50):
            fx, dfx = _horner(cl, x), _horner(dcl, x)
            if dfx == 0:
                break
            step = fx / dfx
            xn = x - step
            if not np.isfinite(xn) or xn <= 0:
                break
            x = xn
            if abs(step) <= 4e-16 * abs(x):
                break
        mag = np.sum(np.abs(c) * x ** np.arange(deg + 1))
        if abs(_horner(cl, x)) <= 1e-8 * mag:
            out.append(x)
    out.sort()
    uniq: list[float] = []
    for x in out:
        if not uniq or abs(x - uniq[-1]) > 1e-9 * x:
            uniq.append(float(x))
    return np.array(uniq)


def critical_radii(table: EnergyTable, a: str, b: str, gamma: float, upsilon: float,
                   pi: float) -> np.ndarray:
    """All positive real r with ℰ_a(r) = ℰ_b(r) at fixed Γ (gravity included).

    Parameters
    ----------
    table : EnergyTable
    a, b : str
        Two different shapes.
    gamma : float
        Γ (any finite real).
    upsilon, pi : float
        Υ >= 0, Π >= 0.

    Returns
    -------
    ndarray, float64, shape (k,), k <= 4, ascending
        Roots of the quartic Δℰ(r) (quadratic when Π = 0), Newton-polished,
        double roots reported once.
    """
    coeffs = difference_coefficients(table, a, b, gamma, upsilon, pi)
    return _positive_real_roots(coeffs, f"table {table.name!r}, {a}-{b}")


@dataclass(frozen=True)
class FacetingBounds:
    """The coexistence window of paper Eq. (5) (no gravity).

    Attributes
    ----------
    lower, upper : float
        lower = −Υ ΔS/ΔC, upper = ΔH²/(4 ΔW ΔC) − Υ ΔS/ΔC; shapes a and b
        coexist at sizes r1 < r < r2 iff lower < Γ < upper.
    upsilon : float
    a, b : str
    """

    lower: float
    upper: float
    upsilon: float
    a: str = "sphere"
    b: str = "icosahedron"

    def to_dict(self) -> dict[str, float]:
        return {"lower": self.lower, "upper": self.upper}


def _require_faceting_signs(table: EnergyTable, a: str, b: str) -> dict[str, float]:
    d = table.delta(a, b)
    for term, word in (("E_C", "area"), ("E_W", "Willmore energy"), ("E_H", "E_H")):
        if not d[term] > 0:
            raise ValueError(
                f"table {table.name!r}: Eq. (5) assumes {b} has larger {word} than {a} "
                f"(Δ{term} > 0), got Δ{term} = {d[term]!r}"
            )
    return d


def faceting_bounds(table: EnergyTable, upsilon: float, a: str = "sphere",
                    b: str = "icosahedron") -> FacetingBounds:
    """Eq. (5): the Γ window where spheres and icosahedra coexist (Π = 0).

    Parameters
    ----------
    table : EnergyTable
    upsilon : float
        Υ >= 0.
    a, b : str
        The pair, Δ = b − a (default sphere → icosahedron).

    Returns
    -------
    FacetingBounds

    Raises
    ------
    ValueError
        If ΔC, ΔW or ΔH is not positive (the derivation needs all three > 0).
    """
    _check_table(table)
    _check_pair(a, b)
    u, _ = check_material(upsilon, 0.0)
    d = _require_faceting_signs(table, a, b)
    shift = -u * d["E_S"] / d["E_C"]
    return FacetingBounds(lower=shift, upper=d["E_H"] ** 2 / (4 * d["E_W"] * d["E_C"]) + shift,
                          upsilon=u, a=a, b=b)


def r_peak(table: EnergyTable, a: str = "sphere", b: str = "icosahedron") -> float:
    """Abscissa of the peak of Γ_ab(r) without gravity, r = 2ΔW/ΔH.

    The paper's estimate of the smallest faceted droplet r_min.
    """
    _check_table(table)
    _check_pair(a, b)
    d = table.delta(a, b)
    if d["E_H"] == 0:
        raise ValueError(f"table {table.name!r}: Δ E_H = 0 for {a}-{b}; the boundary has no peak")
    return 2 * d["E_W"] / d["E_H"]


def boundary_stationary_points(table: EnergyTable, a: str, b: str, pi: float) -> np.ndarray:
    """Positive r where dΓ_ab/dr = 0: roots of 2ΠΔG r⁴ + ΔH r − 2ΔW.

    Independent of Γ and Υ.  With Π = 0 this is [2ΔW/ΔH] (if positive).

    Returns
    -------
    ndarray, float64, shape (k,), ascending
    """
    _check_table(table)
    _check_pair(a, b)
    _, p = check_material(0.0, pi)
    d = table.delta(a, b)
    return _positive_real_roots(np.array([-2 * d["E_W"], d["E_H"], 0.0, 0.0, 2 * p * d["E_G"]]),
                                f"table {table.name!r}, {a}-{b} stationary points")


def all_icosahedral_gamma(table: EnergyTable, upsilon: float, pi: float) -> float:
    """Γ at and below which every droplet larger than r_min is icosahedral.

    Sphere versus icosahedron only (the platelet is ignored).  It is the
    infimum of Γ_sph-ico(r) over r beyond the peak: with Π = 0 it is the lower
    bound of Eq. (5), −Υ ΔS/ΔC; with Π > 0 and ΔG < 0 it is the local minimum
    of the boundary at the large-r stationary point (gravity lifts the boundary
    again at large r).

    Returns
    -------
    float
        ``-inf`` if no Γ makes all large droplets icosahedral (ΔG > 0 with
        Π > 0: gravity then favours the sphere at large r); ``+inf`` if every
        Γ does (the boundary has no maximum).
    """
    _check_table(table)
    u, p = check_material(upsilon, pi)
    d = _require_faceting_signs(table, "sphere", "icosahedron")
    shift = -u * d["E_S"] / d["E_C"]
    if p == 0 or d["E_G"] == 0:
        return shift
    if d["E_G"] > 0:
        return -math.inf
    rs = boundary_stationary_points(table, "sphere", "icosahedron", p)
    if rs.size < 2:
        return math.inf
    rt = rs[-1]
    return float(boundary_gamma(table, "sphere", "icosahedron", rt, u, p))


def upsilon_all_icosahedral(table: EnergyTable, gamma: float, pi: float) -> float:
    """Υ beyond which every droplet larger than r_min is icosahedral, at fixed Γ.

    The dashed vertical line of paper Fig. 3a (Π = 0: Υ* = −Γ ΔC/ΔS); with
    gravity the smaller Υ at which the sphere window closes, where the two
    largest roots of Δℰ(r) merge.  Sphere versus icosahedron only.

    Parameters
    ----------
    table : EnergyTable
    gamma : float
    pi : float
        Π >= 0.

    Returns
    -------
    float
        >= 0; ``0.0`` if already true at Υ = 0; ``inf`` if no Υ achieves it.

    Raises
    ------
    ValueError
        If ΔS >= 0 (stretching does not favour the icosahedron, so raising Υ
        cannot make droplets icosahedral), or Eq. (5)'s sign assumptions fail.
    """
    _check_table(table)
    g = _check_gamma_scalar(gamma)
    _, p = check_material(0.0, pi)
    d = _require_faceting_signs(table, "sphere", "icosahedron")
    if not d["E_S"] < 0:
        raise ValueError(
            f"table {table.name!r}: ΔE_S (ico − sphere) = {d['E_S']!r} >= 0, so no Υ makes all droplets icosahedral"
        )
    m0 = all_icosahedral_gamma(table, 0.0, p)   # value at Υ = 0; shifts by −Υ ΔS/ΔC
    if m0 == -math.inf:
        return math.inf
    if m0 == math.inf:
        return 0.0
    return max(0.0, (g - m0) * d["E_C"] / (-d["E_S"]))


# ----------------------------------------------------------------------------
# assembled results
# ----------------------------------------------------------------------------

def json_safe(obj: Any) -> Any:
    """Convert numpy containers/scalars to JSON-ready Python; non-finite → None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _pi_key(pi: float) -> str:
    return f"pi={pi:g}"


@dataclass(frozen=True)
class BoundaryCurve:
    """One sampled pairwise boundary Γ_ab(r).

    Attributes
    ----------
    r, gamma : ndarray, shape (n,), float64
    stable : ndarray, shape (n,), bool
        Where it is a true phase boundary (see :func:`boundary_is_stable`).
    """

    r: np.ndarray
    gamma: np.ndarray
    stable: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"r": self.r, "gamma": self.gamma, "stable": self.stable}


@dataclass(frozen=True)
class PhaseDiagram:
    """Everything needed to draw and report paper Fig. 2d for one table and Υ.

    Attributes
    ----------
    table : EnergyTable
    upsilon : float
    pis : tuple of float
    r : ndarray, shape (nr,)
        Log-spaced sizes of the region grid and of the boundary samples.
    gamma : ndarray, shape (ng,)
        Γ values of the region grid.
    lowest : dict float -> ndarray (ng, nr) int64
        Lowest shape index per Π.
    boundaries : dict float -> dict str -> BoundaryCurve
        Per Π, per pair name in :data:`PAIRS`.
    bounds : FacetingBounds
    r_peak : float
    """

    table: EnergyTable
    upsilon: float
    pis: tuple[float, ...]
    r: np.ndarray
    gamma: np.ndarray
    lowest: dict
    boundaries: dict
    bounds: FacetingBounds
    r_peak: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no region grid): bounds, r_peak and the curves."""
        return json_safe({
            "table": self.table.name,
            "convention": self.table.convention,
            "upsilon": self.upsilon,
            "pi": list(self.pis),
            "faceting_bounds": self.bounds.to_dict(),
            "r_peak": self.r_peak,
            "boundaries": {
                _pi_key(p): {name: c.to_dict() for name, c in self.boundaries[p].items()}
                for p in self.pis
            },
        })


def phase_diagram(table: EnergyTable, upsilon: float, pis: Sequence[float] = (0.0, 1e-8), *,
                  r_range: tuple[float, float] = (1.0, 1e4), gamma_range: tuple[float, float] = (0.0, 1.3),
                  n_r: int = 400, n_gamma: int = 300) -> PhaseDiagram:
    """Compute the (r, Γ) phase diagram (paper Fig. 2d).

    Parameters
    ----------
    table : EnergyTable
    upsilon : float
        Υ >= 0.
    pis : sequence of float
        Π values (each >= 0), e.g. (0, 1e-8).
    r_range : (float, float)
        0 < r_min < r_max; sampled logarithmically.
    gamma_range : (float, float)
        Γ_min < Γ_max; sampled linearly.
    n_r, n_gamma : int
        Grid sizes (>= 2).

    Returns
    -------
    PhaseDiagram
    """
    _check_table(table)
    u, _ = check_material(upsilon, 0.0)
    pis = tuple(check_material(u, p)[1] for p in pis)
    if not pis:
        raise ValueError("pis: give at least one Π value")
    r0, r1 = (_finite("r_range[0]", r_range[0]), _finite("r_range[1]", r_range[1]))
    if not 0 < r0 < r1:
        raise ValueError(f"r_range must satisfy 0 < r_min < r_max, got {r_range!r}")
    g0, g1 = (_finite("gamma_range[0]", gamma_range[0]), _finite("gamma_range[1]", gamma_range[1]))
    if not g0 < g1:
        raise ValueError(f"gamma_range must satisfy Γ_min < Γ_max, got {gamma_range!r}")
    for nm, n in (("n_r", n_r), ("n_gamma", n_gamma)):
        if isinstance(n, bool) or int(n) != n or n < 2:
            raise ValueError(f"{nm} must be an integer >= 2, got {n!r}")
    r = np.geomspace(r0, r1, int(n_r))
    gamma = np.linspace(g0, g1, int(n_gamma))
    lowest, boundaries = {}, {}
    for p in pis:
        lowest[p] = lowest_shape(table, r[None, :], gamma[:, None], u, p)
        boundaries[p] = {
            name: BoundaryCurve(r=r, gamma=boundary_gamma(table, a, b, r, u, p),
                                stable=boundary_is_stable(table, a, b, r, u, p))
            for name, (a, b) in PAIRS.items()
        }
    return PhaseDiagram(table=table, upsilon=u, pis=pis, r=r, gamma=gamma, lowest=lowest,
                        boundaries=boundaries, bounds=faceting_bounds(table, u), r_peak=r_peak(table))


@dataclass(frozen=True)
class CriticalCurve:
    """Critical radii versus Υ for one pair, Γ and Π.

    Attributes
    ----------
    gamma, pi : float
    roots : ndarray, shape (nu, 4), float64
        Ascending positive roots at each Υ, NaN-padded.
    """

    gamma: float
    pi: float
    roots: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"gamma": self.gamma, "pi": self.pi,
                "roots": [[x for x in row if np.isfinite(x)] for row in self.roots]}


@dataclass(frozen=True)
class CriticalSizes:
    """Paper Fig. 3: critical r for faceting and flattening versus Υ.

    Attributes
    ----------
    table : EnergyTable
    upsilon : ndarray, shape (nu,)
    gammas, pis : tuple of float
    faceting, flattening : list of CriticalCurve
        Sphere–icosahedron and icosahedron–platelet, one per (Γ, Π).
    upsilon_all_ico : dict (Γ, Π) -> float
        :func:`upsilon_all_icosahedral`.
    r_min : float
        r_peak = 2ΔW/ΔH (sphere–icosahedron).
    """

    table: EnergyTable
    upsilon: np.ndarray
    gammas: tuple[float, ...]
    pis: tuple[float, ...]
    faceting: list
    flattening: list
    upsilon_all_ico: dict
    r_min: float

    def to_dict(self) -> dict[str, Any]:
        return json_safe({
            "table": self.table.name,
            "convention": self.table.convention,
            "gamma": list(self.gammas),
            "pi": list(self.pis),
            "r_min": self.r_min,
            "upsilon": self.upsilon,
            "upsilon_all_icosahedral": [
                {"gamma": g, "pi": p, "upsilon": v} for (g, p), v in self.upsilon_all_ico.items()
            ],
            "faceting": [c.to_dict() for c in self.faceting],
            "flattening": [c.to_dict() for c in self.flattening],
        })


def critical_sizes(table: EnergyTable, gammas: Iterable[float] = (0.33, 0.056),
                   pis: Iterable[float] = (0.0, 1e-8), upsilon: Any = None) -> CriticalSizes:
    """Critical radii for faceting and flattening versus Υ (paper Fig. 3).

    Parameters
    ----------
    table : EnergyTable
    gammas : iterable of float
        Γ values.
    pis : iterable of float
        Π values (>= 0).
    upsilon : array_like of float, optional
        Υ grid (each >= 0).  Default: 400 points from 0 to 1.25 × the largest
        Π = 0 value of :func:`upsilon_all_icosahedral` (at least 10).

    Returns
    -------
    CriticalSizes
    """
    _check_table(table)
    gammas = tuple(_check_gamma_scalar(g) for g in gammas)
    pis = tuple(check_material(0.0, p)[1] for p in pis)
    if not gammas or not pis:
        raise ValueError("give at least one Γ and one Π")
    ylim = {(g, p): upsilon_all_icosahedral(table, g, p) for g in gammas for p in pis}
    if upsilon is None:
        finite = [v for v in ylim.values() if math.isfinite(v)]
        top = max([10.0] + [1.25 * v for v in finite])
        ups = np.linspace(0.0, top, 400)
    else:
        ups = np.atleast_1d(np.asarray(upsilon, dtype=np.float64))
        for v in ups:
            check_material(v, 0.0)
    fac, fla = [], []
    for g in gammas:
        for p in pis:
            for pair, out in ((("sphere", "icosahedron"), fac), (("icosahedron", "platelet"), fla)):
                roots = np.full((ups.size, 4), np.nan)
                for i, u in enumerate(ups):
                    rr = critical_radii(table, pair[0], pair[1], g, u, p)
                    roots[i, : rr.size] = rr
                out.append(CriticalCurve(gamma=g, pi=p, roots=roots))
    return CriticalSizes(table=table, upsilon=ups, gammas=gammas, pis=pis, faceting=fac,
                         flattening=fla, upsilon_all_ico=ylim, r_min=r_peak(table))
