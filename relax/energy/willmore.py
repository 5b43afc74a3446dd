"""Willmore (bending) energy ``E_W = 2 sum_i H_i^2 A_i`` and its exact gradient.

With the mean-curvature vector of Meyer et al. (2003),
``Y_i = sum_j (cot a_ij + cot b_ij)(x_i - x_j) = 4 A_i H_i n_i`` and the mixed
Voronoi area ``A_i`` (conventions of :mod:`relax.mesh.geometry`),

    E_W = sum_i |Y_i|^2 / (8 A_i),

the discrete ``2 int H^2 dA`` (``8 pi`` on a sphere of any size).  The value is
raw: on the mesh as given, not scaled to ``R = 1`` (it is scale invariant).

Gradient
--------
Reverse mode.  The per-vertex adjoints are ``dE/dY_i = Y_i / (4 A_i)`` and
``dE/dA_i = -|Y_i|^2 / (8 A_i^2)``; one loop over faces then pushes them back
through the face's three cotangents, the edge vectors in ``Y`` and the face's
mixed-area contributions.  The mixed area is piecewise: the Voronoi formula
``|E_k|^2 cot_k / 8`` to both ends of each edge on non-obtuse faces; ``area/2``
at the obtuse corner and ``area/4`` at the other two on obtuse faces.  The
branch in force is the one differentiated.  (The branches agree on right
triangles, so ``A_i`` is continuous there but its derivative jumps.)

The compiled passes are shared with the other curvature terms and live in
:mod:`relax.energy.fused` (``_forward``, ``_vertex_pass``, ``_backward``), where
the derivative of the cotangents is written out.
"""
from __future__ import annotations

from ..mesh.geometry import as_arrays
from .fused import _curvature_value_grad, _curvature_values

__all__ = ["willmore_energy", "willmore_energy_and_gradient"]


def willmore_energy(vertices, faces):
    """Discrete Willmore energy ``2 sum_i H_i^2 A_i = sum_i |Y_i|^2 / (8 A_i)``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, consistently oriented surface.

    Returns
    -------
    float
        Raw value (it is scale invariant); ``8 pi`` for a fine sphere.
    """
    v, f = as_arrays(vertices, faces)
    return float(_curvature_values(v, f)[0])


def willmore_energy_and_gradient(vertices, faces):
    """Willmore energy and its exact gradient w.r.t. every vertex position.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
        ``dE/dx_i``; on obtuse faces it is the derivative of the mixed-area
        branch in force (the energy is only piecewise smooth).
    """
    v, f = as_arrays(vertices, faces)
    e, _, _, g = _curvature_value_grad(v, f, 1.0, 0.0, 0.0)
    return float(e), g
