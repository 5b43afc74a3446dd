"""Shape descriptors of a droplet surface, and the family of a shape.

All descriptors are dimensionless for a mesh at R = 1 (lengths in R).

- ``area_ratio``: A / (4 pi R^2), 1 for the sphere (isoperimetric excess);
  the rounded icosahedron of Table 1 has about 1.02, the platelet about 2.75.
- ``asphericity``: relative shape anisotropy of the area-weighted gyration
  tensor, ``1 - 3 (l1 l2 + l2 l3 + l3 l1) / (l1 + l2 + l3)^2``: 0 for any shape
  with isotropic gyration (sphere *and* regular icosahedron), 1/4 for a flat
  disc, 1 for a rod.
- ``height_width``: z extent over the largest horizontal extent.
- ``max_abs_H``: max |H| over vertices (units of 1/R); spikes and cones show here.
- ``flat_fraction``: fraction of the area with |H| < 0.25 / R, the facets.
- ``H_edge``: max |H| times the mean edge length: the smallest curvature radius in edge
  lengths, inverted.  Above about 0.5 a feature (a cone tip, a rim wrinkle) is narrower than two
  edges and the discrete energy of it is not to be trusted: refine the mesh.

:func:`classify_shape` turns them into a family name with the thresholds in
:data:`FAMILY_THRESHOLDS` (documented there), and :func:`left_family` tells
whether a relaxed shape is no longer of its template's family.
"""
from __future__ import annotations

import numpy as np

from . import geometry as geo

__all__ = ["shape_descriptors", "classify_shape", "left_family", "FAMILY_THRESHOLDS", "FAMILIES"]

FAMILIES = ("sphere-like", "icosahedral", "platelet", "other")

#: Thresholds of :func:`classify_shape` (R = 1):
#: - platelet: height_width < ``platelet_max_hw`` and asphericity > ``platelet_min_asph``;
#: - sphere-like: area_ratio < ``sphere_max_area`` and height_width > ``round_min_hw``
#:   and asphericity < ``round_max_asph`` and flat_fraction < ``sphere_max_flat``;
#: - icosahedral: area_ratio < ``ico_max_area``, height_width > ``round_min_hw``,
#:   asphericity < ``round_max_asph`` (and not sphere-like);
#: - other: anything else (tubes, protrusions, tails, runaways).
FAMILY_THRESHOLDS = {
    "platelet_max_hw": 0.5,
    "platelet_min_asph": 0.1,
    "sphere_max_area": 1.008,
    "sphere_max_flat": 0.2,
    "round_min_hw": 0.7,
    "round_max_asph": 0.02,
    "ico_max_area": 1.10,
}


def shape_descriptors(vertices, faces, H=None, areas=None):
    """Descriptors of a closed surface (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    H, areas : (n,) float64, optional
        Signed mean curvature and mixed areas, if already computed.

    Returns
    -------
    dict of str -> float
        ``area, volume, R, area_ratio, asphericity, height_width, max_abs_H,
        flat_fraction, H_edge`` (lengths in the mesh's own units except the ratios;
        ``max_abs_H`` is multiplied by R so it is dimensionless).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if areas is None:
        areas = geo.mixed_voronoi_areas(v, faces)
    if H is None:
        H = geo.mean_curvature(v, faces, areas=areas)
    A = float(areas.sum())
    V = geo.enclosed_volume(v, faces)
    R = geo.equivalent_radius(V) if V > 0 else float("nan")
    c = (areas[:, None] * v).sum(0) / A
    d = v - c
    G = (areas[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / A
    lam = np.linalg.eigvalsh(G)
    tr = lam.sum()
    asph = float(1 - 3 * (lam[0] * lam[1] + lam[1] * lam[2] + lam[2] * lam[0]) / tr**2)
    height = float(v[:, 2].max() - v[:, 2].min())
    xy = v[:, :2] - v[:, :2].mean(0)
    # largest horizontal extent: max over 36 directions of the projected width
    ang = np.linspace(0, np.pi, 36, endpoint=False)
    proj = xy @ np.stack([np.cos(ang), np.sin(ang)])
    width = float((proj.max(0) - proj.min(0)).max())
    return {
        "area": A,
        "volume": float(V),
        "R": R,
        "area_ratio": A / (4 * np.pi * R**2),
        "asphericity": max(asph, 0.0),
        "height_width": height / width,
        "max_abs_H": float(np.abs(H).max() * R),
        "flat_fraction": float(areas[np.abs(H) * R < 0.25].sum() / A),
        "H_edge": float(np.abs(H).max() * np.mean(np.linalg.norm(
            v[np.asarray(faces)[:, 0]] - v[np.asarray(faces)[:, 1]], axis=1))),
    }


def classify_shape(desc, thresholds=None):
    """Family of a shape from its descriptors: one of :data:`FAMILIES`."""
    t = dict(FAMILY_THRESHOLDS, **(thresholds or {}))
    if desc["height_width"] < t["platelet_max_hw"] and desc["asphericity"] > t["platelet_min_asph"]:
        return "platelet"
    round_ = desc["height_width"] > t["round_min_hw"] and desc["asphericity"] < t["round_max_asph"]
    if round_ and desc["area_ratio"] < t["sphere_max_area"] and desc["flat_fraction"] < t["sphere_max_flat"]:
        return "sphere-like"
    if round_ and desc["area_ratio"] < t["ico_max_area"]:
        return "icosahedral"
    return "other"


#: A relaxed template has *left its family* when one of these holds:
#: - its area ratio grew by more than ``AREA_GROWTH_LIMIT`` over the template's
#:   (tubes, protrusions and runaways all add area at fixed volume);
#: - its asphericity exceeds ``ROD_ASPHERICITY`` (elongated: a tube or tail);
#: - its largest |H| R exceeds ``SPIKE_FACTOR`` times the template's and
#:   ``SPIKE_MIN_H`` (a spike or a thin tail).
#: Gravity flattening, faceting and unfaceting change the *class*
#: (:func:`classify_shape`, reported) but are not "leaving the family".
AREA_GROWTH_LIMIT = 1.25
ROD_ASPHERICITY = 0.3
SPIKE_FACTOR = 3.0
SPIKE_MIN_H = 5.0


def left_family(initial, final):
    """True when ``final`` is no longer a shape of its template's family.

    Parameters
    ----------
    initial, final : dict
        Descriptors (:func:`shape_descriptors`) of the template and of the relaxed shape.
    """
    if final["area_ratio"] > AREA_GROWTH_LIMIT * initial["area_ratio"]:
        return True
    if final["asphericity"] > ROD_ASPHERICITY:
        return True
    return final["max_abs_H"] > max(SPIKE_FACTOR * initial["max_abs_H"], SPIKE_MIN_H)
