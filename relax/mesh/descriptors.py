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

The shape analysis (``analysis=True``, the default of :func:`shape_descriptors`) adds

- ``facet_count``, ``facet_fraction``: the facets (:func:`facet_groups`: groups of adjacent,
  coplanar faces, coplanar meaning that the normals of two neighbours turn by less than
  :data:`FACET_CURVATURE` / R per unit distance between their centroids, kept when a group holds
  more than :data:`FACET_MIN_AREA` of the area), their number and their share of the area: the
  coplanar face groups of trimesh's ``Trimesh.facets``, with a tolerance in 1/R that does not
  depend on the mesh (trimesh's compares the bend radius with the faces' own span, which shrinks
  as the mesh is refined);
- ``hull_deficit``: 1 - V / V_hull, the volume missing from the convex hull (0 for a convex shape);
- ``inertia_1 <= inertia_2 <= inertia_3``: the principal moments of inertia of the enclosed
  volume at uniform density, in units of V R^2 (2/5 each for the ball).

The rounded icosahedron template has 20 facets, the platelet 2 (its hexagons; its flat side
strips are narrower than an edge), the sphere none (``tests/test_descriptors.py``).

:func:`classify_shape` turns them into a family name with the thresholds in
:data:`FAMILY_THRESHOLDS` (documented there), and :func:`left_family` tells
whether a relaxed shape is no longer of its template's family.
"""
from __future__ import annotations

import numpy as np

from . import geometry as geo
from .topology import Topology

__all__ = ["shape_descriptors", "classify_shape", "left_family", "facet_groups", "principal_inertia",
           "hull_deficit", "FAMILY_THRESHOLDS", "FAMILIES", "FACET_CURVATURE", "FACET_MIN_AREA", "ANALYSIS_KEYS"]

FAMILIES = ("sphere-like", "icosahedral", "platelet", "other")

#: Thresholds of :func:`classify_shape` (R = 1):
#: - platelet: height_width < ``platelet_max_hw`` and asphericity > ``platelet_min_asph``;
#: - sphere-like: area_ratio < ``sphere_max_area`` and height_width > ``round_min_hw``
#:   and asphericity < ``round_max_asph`` and flat_fraction < ``sphere_max_flat``
#:   and facet_fraction < ``sphere_max_facets`` (a round shape with facets is icosahedral);
#: - icosahedral: area_ratio < ``ico_max_area``, height_width > ``round_min_hw``,
#:   asphericity < ``round_max_asph`` (and not sphere-like);
#: - other: anything else (tubes, protrusions, tails, runaways).
FAMILY_THRESHOLDS = {
    "platelet_max_hw": 0.5,
    "platelet_min_asph": 0.1,
    "sphere_max_area": 1.008,
    "sphere_max_flat": 0.2,
    "sphere_max_facets": 0.1,
    "round_min_hw": 0.7,
    "round_max_asph": 0.02,
    "ico_max_area": 1.10,
}


#: Two adjacent faces are coplanar when their normals turn by less than this (1/R) times the
#: distance between their centroids (the bend per unit length: a curvature, the flat_fraction's 0.25).
FACET_CURVATURE = 0.25

#: A coplanar face group is a facet when it holds more than this fraction of the area.
FACET_MIN_AREA = 0.005

#: The keys the shape analysis adds to :func:`shape_descriptors`.
ANALYSIS_KEYS = ("facet_count", "facet_fraction", "hull_deficit", "inertia_1", "inertia_2", "inertia_3")


def _face_frames(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(b - a, c - a)
    twice = np.linalg.norm(cr, axis=1)
    return cr / np.maximum(twice, np.finfo(float).tiny)[:, None], 0.5 * twice, (a + b + c) / 3.0


def facet_groups(vertices, faces, *, curvature=FACET_CURVATURE, min_fraction=FACET_MIN_AREA, topology=None):
    """The facets of a closed surface: groups of adjacent coplanar faces (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64
        At R = 1 (``curvature`` is in 1/R).
    faces : (m, 3) int64
        Closed, consistently oriented, edge-manifold.
    curvature : float
        Two neighbours are coplanar when the angle between their normals (radians) is below
        ``curvature`` times the distance between their centroids.
    min_fraction : float
        A group is kept when it holds more than this fraction of the total area.
    topology : relax.mesh.topology.Topology, optional
        Of ``faces``, if already built.

    Returns
    -------
    groups : list of (k,) int64
        Face indices of each facet, largest area first.
    fractions : (g,) float64
        Area fraction of each facet.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    topo = Topology(f, len(v)) if topology is None else topology
    return _facet_groups(topo, _face_frames(v, f), curvature, min_fraction)


def _facet_groups(topo, frames, curvature, min_fraction):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    normal, area, centre = frames
    f1, f2 = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    cos = np.einsum("ij,ij->i", normal[f1], normal[f2])
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    flat = angle < curvature * np.linalg.norm(centre[f1] - centre[f2], axis=1)
    m = len(area)
    graph = coo_matrix((np.ones(int(flat.sum())), (f1[flat], f2[flat])), shape=(m, m))
    _, label = connected_components(graph, directed=False)
    frac = np.bincount(label, weights=area) / area.sum()
    size = np.bincount(label)
    keep = np.flatnonzero((frac > min_fraction) & (size > 1))
    keep = keep[np.argsort(-frac[keep], kind="stable")]
    order = np.argsort(label, kind="stable")
    starts = np.concatenate([[0], np.cumsum(size)])
    return [np.sort(order[starts[k]:starts[k + 1]]) for k in keep], frac[keep]


def principal_inertia(vertices, faces):
    """Principal moments of inertia of the enclosed volume at unit density, ascending, (3,) float64.

    Each face and the centroid of the vertices span a signed tetrahedron; their second moments
    sum to the solid's (divergence theorem), shifted to its centre of mass.  Units: length^5
    (divide by V R^2 for the dimensionless moments of :func:`shape_descriptors`).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    o = v.mean(axis=0)
    a, b, c = v[f[:, 0]] - o, v[f[:, 1]] - o, v[f[:, 2]] - o
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    s = a + b + c
    w = vol[:, None]
    V = vol.sum()
    cm = (w * s).sum(axis=0) / (4.0 * V)
    second = ((w * a).T @ a + (w * b).T @ b + (w * c).T @ c + (w * s).T @ s) / 20.0
    C = second - V * np.outer(cm, cm)
    return np.linalg.eigvalsh(np.trace(C) * np.eye(3) - C)


def _locally_convex(v, topo, normal):
    """True when no edge folds inward: the far vertex of each edge's second face lies on or under
    the first face's plane (within 1e-9 of the edge length)."""
    e, (f1, _), w2 = topo.edges, topo.edge_faces.T, topo.wings[:, 1]
    d = v[e[:, 1]] - v[e[:, 0]]
    lift = np.einsum("ij,ij->i", normal[f1], v[w2] - v[e[:, 0]])
    return bool(np.all(lift <= 1e-9 * np.sqrt(np.einsum("ij,ij->i", d, d))))


def hull_deficit(vertices, faces):
    """``1 - V / V_hull``: the share of the convex hull's volume the shape leaves empty (>= 0).

    A closed surface with no inward-folding edge is convex (its own hull): 0 without a hull
    computation; otherwise the hull of the vertices (qhull, through scipy).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    return _hull_deficit(v, Topology(f, len(v)), _face_frames(v, f)[0], geo.enclosed_volume(v, f))


def _hull_deficit(v, topo, normal, V):
    from scipy.spatial import ConvexHull

    if _locally_convex(v, topo, normal):
        return 0.0
    return max(0.0, 1.0 - V / float(ConvexHull(v).volume))


def _analysis(v, f, V, R, topo=None):
    topo = Topology(f, len(v)) if topo is None else topo
    frames = _face_frames(v, f)
    groups, frac = _facet_groups(topo, frames, FACET_CURVATURE, FACET_MIN_AREA)
    inertia = principal_inertia(v, f) / (V * R**2)
    return {"facet_count": len(groups), "facet_fraction": float(frac.sum()),
            "hull_deficit": _hull_deficit(v, topo, frames[0], V),
            "inertia_1": float(inertia[0]), "inertia_2": float(inertia[1]), "inertia_3": float(inertia[2])}


def shape_descriptors(vertices, faces, H=None, areas=None, analysis=True, topology=None):
    """Descriptors of a closed surface (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    H, areas : (n,) float64, optional
        Signed mean curvature and mixed areas, if already computed.
    analysis : bool
        Add the shape analysis (:data:`ANALYSIS_KEYS`: facets, convex-hull deficit, principal
        moments), which :func:`classify_shape` needs; off for the relaxer's periodic checks.
    topology : relax.mesh.topology.Topology, optional
        Of ``faces``, if already built (the relaxer keeps one per mesh).

    Returns
    -------
    dict of str -> float
        ``area, volume, R, area_ratio, asphericity, height_width, max_abs_H,
        flat_fraction, H_edge`` (lengths in the mesh's own units except the ratios;
        ``max_abs_H`` is multiplied by R so it is dimensionless), and :data:`ANALYSIS_KEYS`
        (``facet_count`` an int) with ``analysis``; the facet tolerance is in 1/R, so facets are
        found on a mesh at R = 1.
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
    proj = (xy @ np.stack([np.cos(ang), np.sin(ang)])).T.copy()   # (36, n): each direction's reductions contiguous
    width = float((proj.max(1) - proj.min(1)).max())                # (2.5 x faster than along the columns, exact)
    out = {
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
    if analysis:
        out.update(_analysis(v, np.asarray(faces, dtype=np.int64), float(V), R, topology))
    return out


def classify_shape(desc, thresholds=None):
    """Family of a shape from its descriptors (with the shape analysis): one of :data:`FAMILIES`."""
    t = dict(FAMILY_THRESHOLDS, **(thresholds or {}))
    if desc["height_width"] < t["platelet_max_hw"] and desc["asphericity"] > t["platelet_min_asph"]:
        return "platelet"
    round_ = desc["height_width"] > t["round_min_hw"] and desc["asphericity"] < t["round_max_asph"]
    if (round_ and desc["area_ratio"] < t["sphere_max_area"] and desc["flat_fraction"] < t["sphere_max_flat"]
            and desc["facet_fraction"] < t["sphere_max_facets"]):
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
