"""Spontaneous-curvature energy ``E_H = 4 sum_i H_i A_i`` and its gradient.

With the mean-curvature vector ``Y_i = 4 A_i H_i n_i`` of :mod:`relax.geometry`,
``4 H_i A_i = s_i |Y_i|`` where ``s_i = sign(Y_i . N_i)`` and ``N_i`` is the
area-weighted vertex normal, so

    E_H = sum_i s_i |Y_i|          ("signed", the default, 16 pi on a sphere)
    E_H = sum_i |Y_i|              ("paper": the unsigned sum that reproduces
                                    the biased E_H row of Table 1, SPEC section 3)

The mixed areas cancel, so the energy depends on the positions only through
the cotangent formula for ``Y``.  The value is raw (it scales like a length).

Gradient (signed convention only): ``s_i`` is held piecewise constant, so
``dE/dY_i = s_i Y_i / |Y_i|`` (zero where ``Y_i = 0``), back-propagated through
the cotangents and edge vectors by the backward pass of :mod:`relax.energy.fused`.
Note that ``s_i |Y_i|`` jumps by ``2 |Y_i|`` where ``Y_i . N_i`` changes sign:
the signed energy is discontinuous there (this only happens on badly
distorted meshes, where ``Y_i`` is nearly tangent).
"""
from __future__ import annotations

from .fused import _arrays, _curvature_value_grad, _curvature_values

__all__ = [
    "CONVENTIONS",
    "spontaneous_curvature_energy",
    "spontaneous_curvature_energy_and_gradient",
]

#: Accepted values of ``convention``.
CONVENTIONS = ("signed", "paper")


def spontaneous_curvature_energy(vertices, faces, convention="signed"):
    """Discrete ``4 int H dA``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    convention : {"signed", "paper"}
        ``"signed"``: ``sum_i sign(Y_i . N_i) |Y_i|`` (consistent with the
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
    v, f = _arrays(vertices, faces)
    _, signed, unsigned = _curvature_values(v, f)
    return float(signed if convention == "signed" else unsigned)


def spontaneous_curvature_energy_and_gradient(vertices, faces):
    """Signed ``E_H = sum_i sign(Y_i . N_i) |Y_i|`` and its gradient.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
        With the signs ``sign(Y_i . N_i)`` held fixed (exact wherever no sign
        changes, i.e. almost everywhere).
    """
    v, f = _arrays(vertices, faces)
    _, e, _, g = _curvature_value_grad(v, f, 0.0, 1.0, 0.0)
    return float(e), g
