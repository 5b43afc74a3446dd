"""The total dimensionless energy and the five template numbers.

With lengths in R = (3V / 4 pi)^(1/3) and energies in kappa, r = H0 R
(SPEC.md section 1):

    E(r) = E_W - E_H r + (Gamma E_C + Upsilon E_S) r^2 + Pi E_G r^4

:func:`energy_terms` evaluates the five numbers of one mesh, scaled to R = 1
(so they are dimensionless whatever the input scale); :func:`combine` sums
them with the material parameters.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..mesh.geometry import normalise_to_unit_radius
from .buoyancy import buoyancy_energy
from .capillary import capillary_energy
from .spontaneous import spontaneous_curvature_energy
from .terms import CONVENTIONS, TERMS
from .willmore import willmore_energy

# TERMS, CONVENTIONS (relax.energy.terms) and normalise_to_unit_radius (relax.mesh.geometry) are
# re-exported here, so that callers of energy_terms find them in the same module.
__all__ = ["TERMS", "CONVENTIONS", "Parameters", "combine", "energy_terms", "normalise_to_unit_radius"]


@dataclass(frozen=True)
class Parameters:
    """Material numbers of the dimensionless energy.

    Parameters
    ----------
    r : float
        Droplet size H0 R (> 0).
    gamma : float
        Gamma = gamma / (kappa H0^2), any finite value (the bare tension is
        negative for Gamma < 2).
    upsilon : float
        Upsilon = Y / (kappa H0^2) >= 0.
    pi : float
        Pi = g Delta rho / (kappa H0^4) >= 0.
    """

    r: float
    gamma: float
    upsilon: float = 0.0
    pi: float = 0.0

    def __post_init__(self):
        for name in ("r", "gamma", "upsilon", "pi"):
            val = getattr(self, name)
            try:
                val = float(val)
            except (TypeError, ValueError):
                raise ValueError(f"parameter {name} must be a number, got {val!r}") from None
            if not math.isfinite(val):
                raise ValueError(f"parameter {name} must be finite, got {val}")
            object.__setattr__(self, name, val)
        if self.r <= 0:
            raise ValueError(f"parameter r = H0 R must be positive, got {self.r}")
        if self.upsilon < 0:
            raise ValueError(f"parameter upsilon (Y / kappa H0^2) must be >= 0, got {self.upsilon}")
        if self.pi < 0:
            raise ValueError(f"parameter pi (g drho / kappa H0^4) must be >= 0, got {self.pi}")

    def weights(self):
        """Coefficients of (E_W, E_H, E_C, E_S, E_G) in E."""
        r = self.r
        return {"E_W": 1.0, "E_H": -r, "E_C": self.gamma * r**2,
                "E_S": self.upsilon * r**2, "E_G": self.pi * r**4}


def combine(terms, params: Parameters) -> float:
    """E = E_W - E_H r + (Gamma E_C + Upsilon E_S) r^2 + Pi E_G r^4."""
    w = params.weights()
    missing = [k for k in TERMS if k not in terms]
    if missing:
        raise KeyError(f"energy terms missing: {missing}")
    return float(sum(w[k] * float(terms[k]) for k in TERMS))


def energy_terms(vertices, faces, defects=None, defect_vertices=None, *, convention="signed",
                 phi=None, normalise=True):
    """The five energy numbers of one closed mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    defects : relax.mesh.defects.Defects, optional
        Without defects E_S is not computed (returned as NaN).
    defect_vertices : (k,) int64, optional
        Vertex carrying each defect.
    convention : {"signed", "paper"}
        E_H as 4 sum H A (signed, the default, consistent with the gradient) or
        4 sum |H| A (the paper's Table 1).
    phi : float, optional
        Screening flux; default the optimal one.
    normalise : bool
        Scale to R = 1 first (default).

    Returns
    -------
    dict
        ``E_W, E_H, E_C, E_S, E_G`` (dimensionless at R = 1), ``Phi`` (the flux
        used, NaN without defects), ``R`` (input radius), ``convention``, and
        ``stress`` (the :class:`relax.stress.StressResult` on the R = 1 mesh, or None).
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown E_H convention {convention!r}; use one of {CONVENTIONS}")
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if normalise:
        v, R = normalise_to_unit_radius(vertices, f)
    else:
        v, R = np.ascontiguousarray(vertices, dtype=np.float64), 1.0
    out = {
        "E_W": willmore_energy(v, f),
        "E_H": spontaneous_curvature_energy(v, f, convention=convention),
        "E_C": capillary_energy(v, f),
        "E_G": buoyancy_energy(v, f),
        "E_S": float("nan"),
        "Phi": float("nan"),
        "R": R,
        "convention": convention,
        "stress": None,
    }
    if defects is not None:
        from ..stress.poisson import solve_stress

        if defect_vertices is None:
            raise ValueError("defect_vertices are needed with defects")
        res = solve_stress(v, f, defects, defect_vertices, phi=phi)
        out["E_S"] = float(res.energy)
        out["Phi"] = float(res.phi)
        out["stress"] = res
    return out
