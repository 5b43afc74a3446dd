"""Capillary energy: the total surface area ``E_C = sum_t area_t`` and its gradient.

``d area_t / d x_k = 1/2 n_t x (x_{k+2} - x_{k+1})`` for corner ``k`` of face
``t`` with unit normal ``n_t`` (so ``2 dE_C/dx_i`` is the mean-curvature vector
``Y_i`` of :mod:`relax.mesh.geometry`).  Raw value, not scaled to ``R = 1``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.geometry import as_arrays

__all__ = ["capillary_energy", "capillary_energy_and_gradient"]


@njit(cache=True)
def _area_value_grad(v, f, want_grad):
    n = v.shape[0]
    g = np.zeros((n, 3)) if want_grad else np.zeros((0, 3))
    total = 0.0
    for t in range(f.shape[0]):
        i0 = f[t, 0]; i1 = f[t, 1]; i2 = f[t, 2]
        ux = v[i1, 0] - v[i0, 0]; uy = v[i1, 1] - v[i0, 1]; uz = v[i1, 2] - v[i0, 2]
        wx = v[i2, 0] - v[i0, 0]; wy = v[i2, 1] - v[i0, 1]; wz = v[i2, 2] - v[i0, 2]
        cx = uy * wz - uz * wy
        cy = uz * wx - ux * wz
        cz = ux * wy - uy * wx
        C = np.sqrt(cx * cx + cy * cy + cz * cz)
        total += 0.5 * C
        if want_grad:
            h = 0.5 / C
            nx = h * cx; ny = h * cy; nz = h * cz     # n / 2
            for k in range(3):
                a = f[t, (k + 1) % 3]
                b = f[t, (k + 2) % 3]
                ex = v[b, 0] - v[a, 0]; ey = v[b, 1] - v[a, 1]; ez = v[b, 2] - v[a, 2]
                i = f[t, k]
                g[i, 0] += ny * ez - nz * ey
                g[i, 1] += nz * ex - nx * ez
                g[i, 2] += nx * ey - ny * ex
    return total, g


def capillary_energy(vertices, faces):
    """Total surface area.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    float
    """
    v, f = as_arrays(vertices, faces)
    return float(_area_value_grad(v, f, False)[0])


def capillary_energy_and_gradient(vertices, faces):
    """Total area and its gradient.

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
    """
    v, f = as_arrays(vertices, faces)
    e, g = _area_value_grad(v, f, True)
    return float(e), g
