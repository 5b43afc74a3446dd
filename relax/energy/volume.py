"""Enclosed volume and its gradient.

``V = sum_t x_0 . (x_1 x x_2) / 6`` over faces (signed tetrahedra from the
origin; positive for outward faces, exact for the polyhedron), and
``dV/dx_i = sum_{t ∋ i} (x_{k+1} x x_{k+2}) / 6`` with ``k`` the corner of ``i``
in ``t`` (equivalently ``sum_t area_t n_t / 3``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.geometry import as_arrays, enclosed_volume

__all__ = ["volume", "volume_and_gradient"]


@njit(cache=True)
def _volume_value_grad(v, f, want_grad):
    n = v.shape[0]
    g = np.zeros((n, 3)) if want_grad else np.zeros((0, 3))
    vol = 0.0
    for t in range(f.shape[0]):
        a = f[t, 0]; b = f[t, 1]; c = f[t, 2]
        # b x c, c x a, a x b
        bcx = v[b, 1] * v[c, 2] - v[b, 2] * v[c, 1]
        bcy = v[b, 2] * v[c, 0] - v[b, 0] * v[c, 2]
        bcz = v[b, 0] * v[c, 1] - v[b, 1] * v[c, 0]
        vol += (v[a, 0] * bcx + v[a, 1] * bcy + v[a, 2] * bcz) / 6.0
        if want_grad:
            g[a, 0] += bcx / 6.0
            g[a, 1] += bcy / 6.0
            g[a, 2] += bcz / 6.0
            g[b, 0] += (v[c, 1] * v[a, 2] - v[c, 2] * v[a, 1]) / 6.0
            g[b, 1] += (v[c, 2] * v[a, 0] - v[c, 0] * v[a, 2]) / 6.0
            g[b, 2] += (v[c, 0] * v[a, 1] - v[c, 1] * v[a, 0]) / 6.0
            g[c, 0] += (v[a, 1] * v[b, 2] - v[a, 2] * v[b, 1]) / 6.0
            g[c, 1] += (v[a, 2] * v[b, 0] - v[a, 0] * v[b, 2]) / 6.0
            g[c, 2] += (v[a, 0] * v[b, 1] - v[a, 1] * v[b, 0]) / 6.0
    return vol, g


def volume(vertices, faces):
    """Signed enclosed volume (positive for outward faces).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    float
        The same number as :func:`relax.mesh.geometry.enclosed_volume`, which computes it.
    """
    return enclosed_volume(vertices, faces)


def volume_and_gradient(vertices, faces):
    """Enclosed volume and its gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    volume : float
    gradient : (n, 3) float64
    """
    v, f = as_arrays(vertices, faces)
    vol, g = _volume_value_grad(v, f, True)
    return float(vol), g
