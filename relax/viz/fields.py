"""Per-vertex fields of a mesh for output (VTU point data, pictures)."""
from __future__ import annotations

import numpy as np

from ..mesh import geometry as geo

__all__ = ["surface_fields"]


def surface_fields(vertices, faces, stress=None, defect_vertices=None, defects=None):
    """Point data describing a surface.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    stress : relax.stress.StressResult, optional
        Adds ``sigma``, ``sigma2`` and ``eta`` (integrated charge per vertex,
        the smeared defect charge used in the Poisson problem).
    defect_vertices : (k,) int64, optional
    defects : relax.mesh.defects.Defects, optional
        With both, adds ``defect_charge``: each defect's charge at the
        flux used, on its snapped vertex (0 elsewhere).

    Returns
    -------
    dict of str -> (n,) float64
        ``H`` (signed mean curvature), ``K`` (Gaussian curvature density,
        angle deficit / area), ``area`` (mixed Voronoi area), and the above.
    """
    A = geo.mixed_voronoi_areas(vertices, faces)
    out = {
        "H": geo.mean_curvature(vertices, faces, areas=A),
        "K": geo.angle_deficit(vertices, faces) / A,
        "area": A,
    }
    if stress is not None:
        out["sigma"] = np.asarray(stress.sigma, float)
        out["sigma2"] = out["sigma"] ** 2
        out["eta"] = np.asarray(stress.eta, float)
    if defects is not None and defect_vertices is not None:
        phi = 0.0 if stress is None else float(stress.phi)
        ch = np.zeros(len(A))
        np.add.at(ch, np.asarray(defect_vertices, np.int64), defects.charges(phi))
        out["defect_charge"] = ch
    return out
