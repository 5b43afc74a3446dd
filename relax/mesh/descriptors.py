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
from numba import njit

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


@njit(cache=True, nogil=True)
def _spread(v, areas, H, f, cos, sin, R):
    """The vertex sums of :func:`shape_descriptors` in one compiled pass: total area ``A``, the area-weighted
    gyration tensor about the area centroid ``G`` (3, 3), the height, the largest of the horizontal widths
    along the directions ``(cos, sin)`` (about the vertices' mean), the area where ``|H| R < 0.25``, ``max |H|``
    and the mean length of the faces' first edges."""
    n = v.shape[0]
    A = 0.0
    c = np.zeros(3)
    mx = 0.0
    my = 0.0
    zlo = zhi = v[0, 2]
    flat = 0.0
    hmax = 0.0
    for i in range(n):
        a = areas[i]
        A += a
        for k in range(3):
            c[k] += a * v[i, k]
        mx += v[i, 0]
        my += v[i, 1]
        zlo = min(zlo, v[i, 2])
        zhi = max(zhi, v[i, 2])
        h = abs(H[i])
        hmax = max(hmax, h)
        if h * R < 0.25:
            flat += a
    c /= A
    mx /= n
    my /= n
    G = np.zeros((3, 3))
    nd = len(cos)
    lo = np.full(nd, np.inf)
    hi = np.full(nd, -np.inf)
    for i in range(n):
        a = areas[i]
        d0, d1, d2 = v[i, 0] - c[0], v[i, 1] - c[1], v[i, 2] - c[2]
        G[0, 0] += a * d0 * d0; G[0, 1] += a * d0 * d1; G[0, 2] += a * d0 * d2
        G[1, 1] += a * d1 * d1; G[1, 2] += a * d1 * d2; G[2, 2] += a * d2 * d2
        x, y = v[i, 0] - mx, v[i, 1] - my
        for k in range(nd):
            p = x * cos[k] + y * sin[k]
            lo[k] = min(lo[k], p)
            hi[k] = max(hi[k], p)
    G[1, 0] = G[0, 1]; G[2, 0] = G[0, 2]; G[2, 1] = G[1, 2]
    G /= A
    width = 0.0
    for k in range(nd):
        width = max(width, hi[k] - lo[k])
    edge = 0.0
    for t in range(f.shape[0]):
        i0, i1 = f[t, 0], f[t, 1]
        dx, dy, dz = v[i0, 0] - v[i1, 0], v[i0, 1] - v[i1, 1], v[i0, 2] - v[i1, 2]
        edge += np.sqrt(dx * dx + dy * dy + dz * dz)
    return A, G, zhi - zlo, width, flat, hmax, edge / f.shape[0]


@njit(cache=True, nogil=True)
def _find(parent, i):
    """The root of ``i`` in the union-find forest ``parent`` (paths halved on the way)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True, nogil=True)
def _face_analysis(v, f, edges, edge_faces, wings, curvature, min_fraction):
    """The shape analysis's face and edge passes in one compiled call (:func:`_analysis`).

    The same quantities as :func:`facet_groups`, :func:`principal_inertia` and :func:`_locally_convex`:
    per face its unit normal, area and centroid; the facets as the connected components (union-find) of
    the faces joined across coplanar edges, those of more than one face holding more than ``min_fraction``
    of the area; the signed tetrahedra about the vertex centroid for the second moments; whether every
    edge's far vertex lies on or under its first face's plane.

    Returns
    -------
    facet_count : int
    facet_fraction : float
    convex : bool
    inertia : (3, 3) float64
        ``trace(C) I - C`` with ``C`` the second moments about the centre of mass (length^5).
    volume : float
    """
    n, m = v.shape[0], f.shape[0]
    tiny = np.finfo(np.float64).tiny
    o = np.zeros(3)
    for i in range(n):
        for k in range(3):
            o[k] += v[i, k]
    o /= n
    nrm = np.empty((m, 3))
    cen = np.empty((m, 3))
    area = np.empty(m)
    V = 0.0
    S = np.zeros(3)
    Q = np.zeros((3, 3))
    for t in range(m):
        i0, i1, i2 = f[t, 0], f[t, 1], f[t, 2]
        ax = v[i0, 0] - o[0]; ay = v[i0, 1] - o[1]; az = v[i0, 2] - o[2]
        bx = v[i1, 0] - o[0]; by = v[i1, 1] - o[1]; bz = v[i1, 2] - o[2]
        cx = v[i2, 0] - o[0]; cy = v[i2, 1] - o[1]; cz = v[i2, 2] - o[2]
        ux, uy, uz = bx - ax, by - ay, bz - az
        wx, wy, wz = cx - ax, cy - ay, cz - az
        crx, cry, crz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        twice = np.sqrt(crx * crx + cry * cry + crz * crz)
        q = 1.0 / max(twice, tiny)
        nrm[t, 0] = crx * q; nrm[t, 1] = cry * q; nrm[t, 2] = crz * q
        area[t] = 0.5 * twice
        cen[t, 0] = (v[i0, 0] + v[i1, 0] + v[i2, 0]) / 3.0
        cen[t, 1] = (v[i0, 1] + v[i1, 1] + v[i2, 1]) / 3.0
        cen[t, 2] = (v[i0, 2] + v[i1, 2] + v[i2, 2]) / 3.0
        vol = (ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)) / 6.0
        V += vol
        sx, sy, sz = ax + bx + cx, ay + by + cy, az + bz + cz
        S[0] += vol * sx; S[1] += vol * sy; S[2] += vol * sz
        P = ((ax, ay, az), (bx, by, bz), (cx, cy, cz), (sx, sy, sz))
        for r in range(4):
            p = P[r]
            for k in range(3):
                for l in range(3):
                    Q[k, l] += vol * p[k] * p[l]
    cm = S / (4.0 * V)
    C = Q / 20.0
    for k in range(3):
        for l in range(3):
            C[k, l] -= V * cm[k] * cm[l]
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    inertia = -C
    for k in range(3):
        inertia[k, k] += tr
    parent = np.arange(m)
    convex = True
    for e in range(edges.shape[0]):
        f1, f2 = edge_faces[e, 0], edge_faces[e, 1]
        a, b, w2 = edges[e, 0], edges[e, 1], wings[e, 1]
        dx, dy, dz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        lift = (nrm[f1, 0] * (v[w2, 0] - v[a, 0]) + nrm[f1, 1] * (v[w2, 1] - v[a, 1])
                + nrm[f1, 2] * (v[w2, 2] - v[a, 2]))
        if lift > 1e-9 * np.sqrt(dx * dx + dy * dy + dz * dz):
            convex = False
        cos = nrm[f1, 0] * nrm[f2, 0] + nrm[f1, 1] * nrm[f2, 1] + nrm[f1, 2] * nrm[f2, 2]
        gx, gy, gz = cen[f1, 0] - cen[f2, 0], cen[f1, 1] - cen[f2, 1], cen[f1, 2] - cen[f2, 2]
        if np.arccos(min(max(cos, -1.0), 1.0)) < curvature * np.sqrt(gx * gx + gy * gy + gz * gz):
            r1, r2 = _find(parent, f1), _find(parent, f2)
            if r1 != r2:
                parent[max(r1, r2)] = min(r1, r2)
    comp_area = np.zeros(m)
    comp_size = np.zeros(m, np.int64)
    total = 0.0
    for t in range(m):
        r = _find(parent, t)
        comp_area[r] += area[t]
        comp_size[r] += 1
        total += area[t]
    count = 0
    frac = 0.0
    for t in range(m):
        if comp_size[t] > 1 and comp_area[t] / total > min_fraction:
            count += 1
            frac += comp_area[t] / total
    return count, frac, convex, inertia, V


def _analysis(v, f, V, R, topo=None):
    """The shape analysis's descriptors (:data:`ANALYSIS_KEYS`): one compiled pass over the faces and edges
    (:func:`_face_analysis`; the same definitions as :func:`facet_groups`, :func:`principal_inertia` and
    :func:`hull_deficit`, 0.01 s against 0.07 s of numpy at 40,962 vertices), the convex hull (qhull)
    only for a shape with an inward fold."""
    from scipy.spatial import ConvexHull

    topo = Topology(f, len(v)) if topo is None else topo
    count, frac, convex, inertia, _ = _face_analysis(v, f, topo.edges, topo.edge_faces, topo.wings,
                                                     FACET_CURVATURE, FACET_MIN_AREA)
    moments = np.linalg.eigvalsh(inertia) / (V * R**2)
    hull = 0.0 if convex else max(0.0, 1.0 - V / float(ConvexHull(v).volume))
    return {"facet_count": int(count), "facet_fraction": float(frac), "hull_deficit": hull,
            "inertia_1": float(moments[0]), "inertia_2": float(moments[1]), "inertia_3": float(moments[2])}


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
    f = np.ascontiguousarray(faces, dtype=np.int64)
    V = geo.enclosed_volume(v, f)
    R = geo.equivalent_radius(V) if V > 0 else float("nan")
    # largest horizontal extent: max over 36 directions of the projected width
    ang = np.linspace(0, np.pi, 36, endpoint=False)
    A, G, height, width, flat, hmax, edge = _spread(v, np.ascontiguousarray(areas, dtype=np.float64),
                                                    np.ascontiguousarray(H, dtype=np.float64), f, np.cos(ang),
                                                    np.sin(ang), R)
    lam = np.linalg.eigvalsh(G)
    tr = lam.sum()
    asph = float(1 - 3 * (lam[0] * lam[1] + lam[1] * lam[2] + lam[2] * lam[0]) / tr**2)
    out = {
        "area": A,
        "volume": float(V),
        "R": R,
        "area_ratio": A / (4 * np.pi * R**2),
        "asphericity": max(asph, 0.0),
        "height_width": height / width,
        "max_abs_H": float(hmax * R),
        "flat_fraction": float(flat / A),
        "H_edge": float(hmax * edge),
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
