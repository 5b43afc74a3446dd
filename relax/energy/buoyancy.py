"""Buoyancy energy ``E_G = int (z_wall - z) dV`` and its gradient.

The integral over the enclosed polyhedron is exact: a sum over faces of signed
tetrahedra ``(o, x_0, x_1, x_2)``, each contributing ``tv (z_wall - z_c)`` with
``tv`` its signed volume and ``z_c`` the height of its centroid (the
construction of :func:`relax.mesh.geometry._wall_moments`).  The apex ``o`` is any
fixed point (the result does not depend on it); here it is vertex 0 lifted to
the wall, which keeps the sum free of cancellation when the mesh is far from
the origin.  Raw value (scales like length^4).

The wall
--------
By default ``z_wall`` is the highest vertex ``z`` (the droplet touches the
wall).  Then ``E_G`` also depends on the top vertex through ``z_wall``, and
``dE_G/dz_wall = V`` (the enclosed volume) is added to that vertex's ``z``
component.  Where several vertices tie for the top this is a one-sided
derivative: it is assigned to the first of them (lowest index), and it is the
derivative for moving that vertex *up* only.  A relaxer that treats the wall as
a constraint should instead pass a fixed ``z_wall``: the gradient is then the
one at fixed wall height, with ``sum_i dE_G/dz_i = -V``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.geometry import as_arrays

__all__ = ["buoyancy_energy", "buoyancy_energy_and_gradient"]


@njit(cache=True)
def _buoyancy_value_grad(v, f, z_wall, top, want_grad):
    """``int (z_wall - z) dV`` and its gradient.

    ``top >= 0`` adds ``dE/dz_wall = V`` to vertex ``top`` (z_wall = its z).
    """
    n = v.shape[0]
    g = np.zeros((n, 3)) if want_grad else np.zeros((0, 3))
    ox = v[0, 0]; oy = v[0, 1]; oz = z_wall
    e = 0.0
    vol = 0.0
    for t in range(f.shape[0]):
        i0 = f[t, 0]; i1 = f[t, 1]; i2 = f[t, 2]
        ax = v[i0, 0] - ox; ay = v[i0, 1] - oy; az = v[i0, 2] - oz
        bx = v[i1, 0] - ox; by = v[i1, 1] - oy; bz = v[i1, 2] - oz
        cx = v[i2, 0] - ox; cy = v[i2, 1] - oy; cz = v[i2, 2] - oz
        bcx = by * cz - bz * cy; bcy = bz * cx - bx * cz; bcz = bx * cy - by * cx
        tv = (ax * bcx + ay * bcy + az * bcz) / 6.0
        # apex at height z_wall: centroid height - z_wall = (az + bz + cz) / 4
        h = -(az + bz + cz) / 4.0
        e += tv * h
        vol += tv
        if want_grad:
            s = h / 6.0
            q = -tv / 4.0
            g[i0, 0] += s * bcx
            g[i0, 1] += s * bcy
            g[i0, 2] += s * bcz + q
            g[i1, 0] += s * (cy * az - cz * ay)
            g[i1, 1] += s * (cz * ax - cx * az)
            g[i1, 2] += s * (cx * ay - cy * ax) + q
            g[i2, 0] += s * (ay * bz - az * by)
            g[i2, 1] += s * (az * bx - ax * bz)
            g[i2, 2] += s * (ax * by - ay * bx) + q
    if want_grad and top >= 0:
        g[top, 2] += vol
    return e, g


def _wall(v, z_wall):
    if z_wall is None:
        top = int(np.argmax(v[:, 2]))
        return float(v[top, 2]), top
    return float(z_wall), -1


def buoyancy_energy(vertices, faces, z_wall=None):
    """``int (z_wall - z) dV`` over the enclosed polyhedron, exact.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    z_wall : float, optional
        Height of the top wall; default the highest vertex ``z``.

    Returns
    -------
    float
        ``4 pi R^4 / 3`` for a sphere touching the wall.
    """
    v, f = as_arrays(vertices, faces)
    zw, _ = _wall(v, z_wall)
    return float(_buoyancy_value_grad(v, f, zw, -1, False)[0])


def buoyancy_energy_and_gradient(vertices, faces, z_wall=None):
    """Buoyancy energy and its gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    z_wall : float, optional
        Fixed wall height: the gradient is then taken at that fixed height.
        Default (None): ``z_wall = max z``, and the top vertex's ``z``
        component carries ``dE/dz_wall = V`` as well.  At a tie for the top
        this is one-sided (the first top vertex, moving up); see the module
        notes.

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
    """
    v, f = as_arrays(vertices, faces)
    zw, top = _wall(v, z_wall)
    e, g = _buoyancy_value_grad(v, f, zw, top, True)
    return float(e), g
