"""What the stress solver returns, and the error it raises on inconsistent input."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["StressError", "StressResult"]


class StressError(ValueError):
    """Inconsistent input to the stress solver."""


@dataclass(frozen=True, eq=False)
class StressResult:
    """Solution of the stress problem on one mesh.

    Attributes
    ----------
    sigma : (n,) float64
        Trace of the stress / Y at each vertex, ``sum A sigma = 0``.
    phi : float
        Screening flux used (optimal unless it was given).
    energy : float
        ``E_S = 1/2 sum_i A_i sigma_i^2`` (raw; divide by ``R^2`` for R = 1 units).
    eta : (n,) float64
        Integrated charge per vertex used, ``eta0 + phi * eta1``; sums to 4 pi.
    coeffs : tuple of float
        ``(a, b, c)`` with ``int sigma^2 dA = a phi^2 + b phi + c``.
    areas : (n,) float64
        Mixed Voronoi areas.
    curvature : (n,) float64
        Angle deficit (integrated Gaussian curvature) per vertex.
    sigma0, sigma1 : (n,) float64
        ``sigma = sigma0 + phi * sigma1``.
    phi_optimal : bool
        Whether ``phi`` is the minimiser ``-b / 2a``.
    radius : float
        ``R = (3 V / 4 pi)^(1/3)`` of the mesh.
    """

    sigma: np.ndarray
    phi: float
    energy: float
    eta: np.ndarray
    coeffs: tuple
    areas: np.ndarray
    curvature: np.ndarray
    sigma0: np.ndarray
    sigma1: np.ndarray
    phi_optimal: bool
    radius: float

    def energy_at(self, phi):
        """``E_S`` at another flux from the quadratic, ``(a phi^2 + b phi + c) / 2``."""
        a, b, c = self.coeffs
        return 0.5 * (a * phi * phi + b * phi + c)
