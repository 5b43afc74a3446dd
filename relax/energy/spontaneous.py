"""Spontaneous-curvature energy ``E_H = 4 sum_i H_i A_i`` and its gradient.

With the mean-curvature vector ``Y_i = 4 A_i H_i n_i`` of :mod:`relax.mesh.geometry`
and the unit area-weighted vertex normal ``u_i = N_i / |N_i|``, the signed
mean curvature is the projection ``H_i = Y_i . u_i / (4 A_i)``, so

    E_H = sum_i Y_i . u_i          ("signed", the default, 16 pi on a sphere)
    E_H = sum_i |Y_i|              ("paper": the unsigned sum that reproduces
                                    the biased E_H row of Table 1, SPEC section 3)

The mixed areas cancel, so the energy depends on the positions only through
the cotangent formula for ``Y`` and the face cross products that make up
``N``.  The value is raw (it scales like a length).  The two agree where
``Y_i`` is parallel to ``N_i`` and ``Y_i . N_i > 0``.

The signed energy is smooth wherever every ``N_i != 0``, including flat regions,
where ``Y_i`` is small, tangential and of either side of the surface: it does
not jump when ``Y_i . N_i`` changes sign, unlike ``sum_i sign(Y_i . N_i) |Y_i|``
(which jumps by ``2 |Y_i|`` there).

Gradient (signed convention only), by reverse mode in
:mod:`relax.energy.fused`: ``dE/dY_i = u_i`` and
``dE/dN_i = (Y_i - (Y_i . u_i) u_i) / |N_i|``, back-propagated through the
cotangents and edge vectors of ``Y`` and through ``N_i = sum_{t ∋ i} c_t``,
``c_t = (x1 - x0) x (x2 - x0)``.
"""
from __future__ import annotations

from ..mesh.geometry import as_arrays
from .fused import _curvature_value_grad, _curvature_values
from .terms import CONVENTIONS

__all__ = [
    "CONVENTIONS",
    "spontaneous_curvature_energy",
    "spontaneous_curvature_energy_and_gradient",
]


def spontaneous_curvature_energy(vertices, faces, convention="signed"):
    """Discrete ``4 int H dA``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    convention : {"signed", "paper"}
        ``"signed"``: ``sum_i Y_i . N_i / |N_i|`` (consistent with the
        gradient; default).  ``"paper"``: ``sum_i |Y_i|``, the unsigned sum that
        reproduces Table 1's E_H row.

    Returns
    -------
    float
        Raw value; ``16 pi R`` for a fine sphere of radius R.
    """
    if convention not in CONVENTIONS:
        raise ValueError(
            f"unknown convention {convention!r} for the spontaneous-curvature energy; "
            f"expected one of {CONVENTIONS}"
        )
    v, f = as_arrays(vertices, faces)
    _, signed, unsigned = _curvature_values(v, f)
    return float(signed if convention == "signed" else unsigned)


def spontaneous_curvature_energy_and_gradient(vertices, faces):
    """Signed ``E_H = sum_i Y_i . N_i / |N_i|`` and its exact gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
        ``dE/dx_i``, exact wherever every ``N_i != 0`` (the energy is smooth
        there; the mixed areas do not enter).
    """
    v, f = as_arrays(vertices, faces)
    _, e, _, g = _curvature_value_grad(v, f, 0.0, 1.0, 0.0)
    return float(e), g
