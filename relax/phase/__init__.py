"""Layer 4: the fixed-template phase algebra.

- :mod:`.diagram` — energies, boundaries, critical sizes and the phase diagram (re-exported here,
  so ``from relax import phase; phase.boundary_gamma(...)`` works)
- :mod:`.units` — SI <-> dimensionless
- :mod:`.fit` — the Delta-gamma(R) prediction and fit
- :mod:`.relaxed` — a sweep's relaxed phase diagram as data (not imported here: ``relax.phase.relaxed``)
"""
from .diagram import (
    PAIRS, check_material, energy_coefficients, difference_coefficients, energy, energies,
    lowest_shape, boundary_gamma, boundary_is_stable, critical_radii, FacetingBounds,
    faceting_bounds, r_peak, boundary_stationary_points, all_icosahedral_gamma,
    upsilon_all_icosahedral, BoundaryCurve, PhaseDiagram, phase_diagram, CriticalCurve,
    CriticalSizes, critical_sizes, json_safe,
)

__all__ = [
    "PAIRS", "check_material", "energy_coefficients", "difference_coefficients", "energy",
    "energies", "lowest_shape", "boundary_gamma", "boundary_is_stable", "critical_radii",
    "FacetingBounds", "faceting_bounds", "r_peak", "boundary_stationary_points",
    "all_icosahedral_gamma", "upsilon_all_icosahedral", "BoundaryCurve", "PhaseDiagram",
    "phase_diagram", "CriticalCurve", "CriticalSizes", "critical_sizes", "json_safe",
]
