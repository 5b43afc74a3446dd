"""Sharp polyhedra the templates are built from, at the volume of the unit sphere.

Orientation (SPEC.md section 3):

- icosahedron: one face normal to +z (the face pressed against the wall), the
  top face's corner pointing along +y — the orientation of the authors'
  defect file ``def_faces.tmp``;
- hexagonal prism: hexagonal faces normal to z, centred at the origin, a rim
  corner along +x.

Each function returns plain arrays ``vertices (n, 3) float64``,
``faces (m, 3) int64`` (outward, counter-clockwise) and, where useful, the
face centroids.  Volumes are exactly ``4 pi / 3`` (R = 1) unless a scale is given.
"""
from __future__ import annotations

import numpy as np

from relax.mesh.topology import Topology

__all__ = ["icosahedron", "hexagonal_prism", "steiner_quantities", "prism_side_for_unit_volume"]

UNIT_VOLUME = 4.0 * np.pi / 3.0


def _hull(points):
    from scipy.spatial import ConvexHull    # here, not at import: scipy.spatial is slow to import

    hull = ConvexHull(points)
    faces = hull.simplices.astype(np.int64)
    v = hull.points
    # orient outward
    c = v.mean(axis=0)
    for t, fc in enumerate(faces):
        a, b, cc = v[fc]
        if np.dot(np.cross(b - a, cc - a), a - c) < 0:
            faces[t] = fc[::-1]
    return v, faces


def icosahedron(volume=UNIT_VOLUME):
    """Sharp regular icosahedron with a face normal to +z.

    Returns
    -------
    vertices : (12, 3) float64
    faces : (20, 3) int64
    centroids : (20, 3) float64
        Face centroids (the screening sinks).
    """
    phi = (1 + np.sqrt(5)) / 2
    base = []
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            base += [(0, s1, s2 * phi), (s1, s2 * phi, 0), (s2 * phi, 0, s1)]
    v = np.array(base, dtype=np.float64)
    _, faces = _hull(v)
    # rotate so that one face normal is +z and that face's corner points along +y
    a, b, c = v[faces[0]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    cen = (a + b + c) / 3
    ey = a - cen
    ey -= n * np.dot(ey, n)
    ey /= np.linalg.norm(ey)
    ex = np.cross(ey, n)
    Rm = np.stack([ex, ey, n])  # rows: new axes
    v = v @ Rm.T
    # choose the top-face corner with the largest y to sit along +y: already by construction
    edge = np.linalg.norm(v[faces[0][0]] - v[faces[0][1]])
    vol_unit_edge = 5 * (3 + np.sqrt(5)) / 12
    a_target = np.cbrt(volume / vol_unit_edge)
    v *= a_target / edge
    v, faces = _hull(v)
    return v, faces, v[faces].mean(axis=1)


def prism_side_for_unit_volume(aspect=0.1, volume=UNIT_VOLUME):
    """Side s of a regular hexagonal prism of height ``aspect * s`` and the given volume."""
    return float(np.cbrt(volume / (1.5 * np.sqrt(3) * aspect)))


def hexagonal_prism(side, height):
    """Regular hexagonal prism, hexagons normal to z, centred at the origin.

    Returns
    -------
    vertices : (12, 3) float64
        Six top corners then six bottom corners; corner k at angle k * 60 deg.
    faces : (20, 3) int64
        Triangulated (hexagons fanned), outward.
    """
    ang = np.arange(6) * np.pi / 3
    ring = np.column_stack([side * np.cos(ang), side * np.sin(ang)])
    top = np.column_stack([ring, np.full(6, height / 2)])
    bot = np.column_stack([ring, np.full(6, -height / 2)])
    v = np.vstack([top, bot])
    f = []
    for k in range(1, 5):
        f.append((0, k, k + 1))          # top, ccw seen from +z
        f.append((6, 6 + k + 1, 6 + k))  # bottom
    for k in range(6):
        k1 = (k + 1) % 6
        f.append((k, 6 + k, 6 + k1))
        f.append((k, 6 + k1, k1))
    return v, np.array(f, dtype=np.int64)


def steiner_quantities(vertices, faces, coplanar_tol=1e-9):
    """Area, mean width integral and volume of a convex polyhedron.

    Returns
    -------
    dict with ``area`` A_P, ``M`` = 1/2 sum_edges l * theta (theta the exterior
    dihedral angle; coplanar triangle pairs contribute 0) and ``volume`` V_P.
    With these, the Minkowski sum with a ball of radius rho has
    ``V = V_P + A_P rho + M rho^2 + 4 pi rho^3 / 3``, ``A = A_P + 2 M rho + 4 pi rho^2``,
    ``int H dA = M + 4 pi rho`` and ``int H^2 dA = M / (2 rho) + 4 pi``.
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    nrm = cr / (2 * area[:, None])
    vol = np.einsum("ij,ij->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6
    topo = Topology(f, len(v))
    # edges in the order the faces first reach them, each with its two faces in face order
    first = np.full(len(topo.edges), f.size)
    np.minimum.at(first, topo.face_edge.ravel(), np.arange(f.size))
    M = 0.0
    for e in np.argsort(first):
        i, j = topo.edges[e]
        ts = np.sort(topo.edge_faces[e])
        c = np.clip(np.dot(nrm[ts[0]], nrm[ts[1]]), -1, 1)
        th = np.arccos(c)
        if th > coplanar_tol:
            M += 0.5 * np.linalg.norm(v[i] - v[j]) * th
    return {"area": float(area.sum()), "M": float(M), "volume": float(vol)}


def geodesic_sphere(frequency):
    """Unit geodesic sphere: each face of :func:`icosahedron` cut into ``frequency**2`` triangles.

    Vertices are the barycentric grid points of every face projected onto the unit sphere, shared
    along edges and corners: ``10 frequency**2 + 2`` vertices, ``20 frequency**2`` faces.  The 12
    icosahedron vertices are mesh vertices; when ``frequency`` is divisible by 3 so are the 20 face
    centroids (the screening sinks of SPEC section 2), so both defect sets sit exactly on vertices.

    Parameters
    ----------
    frequency : int
        Subdivisions per icosahedron edge (>= 1).

    Returns
    -------
    vertices : (10 frequency^2 + 2, 3) float64
    faces : (20 frequency^2, 3) int64
        Outward, counter-clockwise.
    """
    nu = int(frequency)
    if nu < 1 or nu != frequency:
        raise ValueError(f"frequency must be a positive integer, got {frequency!r}")
    iv, ifc, _ = icosahedron()
    iv = iv / np.linalg.norm(iv, axis=1)[:, None]
    pts = []
    tris = []
    for a, b, c in ifc:
        A, B, C = iv[a], iv[b], iv[c]
        index = {}
        for i in range(nu + 1):
            for j in range(nu + 1 - i):
                k = nu - i - j
                index[i, j] = len(pts)
                pts.append((k * A + i * B + j * C) / nu)
        for i in range(nu):
            for j in range(nu - i):
                tris.append((index[i, j], index[i + 1, j], index[i, j + 1]))
                if i + j < nu - 1:
                    tris.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    P = np.array(pts)
    # merge the copies of shared points (edges and corners of the icosahedron's faces)
    key = np.round(P * (8 * nu), 0).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    V = P[first]
    F = inverse.reshape(-1)[np.array(tris, dtype=np.int64)]
    V = V / np.linalg.norm(V, axis=1)[:, None]
    # outward orientation (the icosahedron's faces are outward, the grid keeps their order)
    cr = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    if np.einsum("ij,ij->", cr, V[F[:, 0]]) < 0:
        F = F[:, ::-1]
    return np.ascontiguousarray(V), np.ascontiguousarray(F, dtype=np.int64)
