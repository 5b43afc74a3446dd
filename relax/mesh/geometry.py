"""Discrete differential geometry of closed triangle meshes.

Compiled kernels (leading underscore) take raw arrays only:
``vertices (n, 3) float64`` and ``faces (m, 3) int64``, contiguous.  The public
functions coerce their inputs and dispatch; they never validate topology (that
is :class:`relax.mesh.Mesh`'s job).

Conventions
-----------
- Corner ``k`` of face ``(i0, i1, i2)`` is vertex ``i_k``; the edge opposite
  corner ``k`` joins ``i_{k+1}`` and ``i_{k+2}``.
- ``cot[f, k]`` is the cotangent of the interior angle at corner ``k``.
- Mean curvature ``H = (k1 + k2) / 2``, positive on a sphere with outward
  normals.  The discrete mean-curvature vector of Meyer et al. (2003) is
  ``Y_i = sum_j (cot a_ij + cot b_ij) (x_i - x_j) = 4 A_i H_i n_i``, so
  ``|Y_i| / (4 A_i)`` is the magnitude of the curvature with ``A_i`` the mixed
  Voronoi area.  The signed ``H_i`` is the projection on the unit
  area-weighted vertex normal ``u_i = N_i / |N_i|`` (``N_i`` the sum of the
  face cross products ``(x1 - x0) x (x2 - x0)`` around ``i``):
  ``H_i = Y_i . u_i / (4 A_i)``.  It equals ``sign(Y_i . N_i) |Y_i| / (4 A_i)``
  where ``Y_i`` is parallel to ``N_i`` and, unlike that, is continuous where
  ``Y_i`` is tangential (flat regions, where its sign is noise); ``H_i = 0``
  where ``N_i = 0``.
- Gaussian curvature is the angle deficit ``2 pi - sum(angles)`` per vertex
  (an integrated quantity; divide by ``A_i`` for a density).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from .measures import as_arrays, equivalent_radius
from .topology import Topology

__all__ = [
    "face_areas",
    "face_normals",
    "cotangents",
    "mixed_voronoi_areas",
    "cotan_laplacian",
    "mean_curvature_vectors",
    "vertex_normals",
    "mean_curvature",
    "integrated_mean_curvature_vertex",
    "integrated_mean_curvature_edges",
    "angle_deficit",
    "surface_area",
    "enclosed_volume",
    "equivalent_radius",
    "normalise_to_unit_radius",
    "buoyancy_integral",
    "as_arrays",
]


# ----------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------
@njit(cache=True)
def _face_cross(v, f):
    m = f.shape[0]
    out = np.empty((m, 3))
    for t in range(m):
        a = v[f[t, 0]]
        b = v[f[t, 1]]
        c = v[f[t, 2]]
        ux = b[0] - a[0]; uy = b[1] - a[1]; uz = b[2] - a[2]
        wx = c[0] - a[0]; wy = c[1] - a[1]; wz = c[2] - a[2]
        out[t, 0] = uy * wz - uz * wy
        out[t, 1] = uz * wx - ux * wz
        out[t, 2] = ux * wy - uy * wx
    return out


@njit(cache=True)
def _cotangents(v, f):
    m = f.shape[0]
    cot = np.empty((m, 3))
    for t in range(m):
        for k in range(3):
            p = v[f[t, k]]
            q = v[f[t, (k + 1) % 3]]
            r = v[f[t, (k + 2) % 3]]
            ux = q[0] - p[0]; uy = q[1] - p[1]; uz = q[2] - p[2]
            wx = r[0] - p[0]; wy = r[1] - p[1]; wz = r[2] - p[2]
            dot = ux * wx + uy * wy + uz * wz
            cx = uy * wz - uz * wy
            cy = uz * wx - ux * wz
            cz = ux * wy - uy * wx
            cot[t, k] = dot / np.sqrt(cx * cx + cy * cy + cz * cz)
    return cot


@njit(cache=True)
def _cotangents_and_areas(v, f):
    """Cotangents (m, 3) and mixed Voronoi areas (n,) in one pass over the faces.

    The one kernel for these per-mesh quantities (:func:`_face_geometry` adds the angle
    deficits; the mean curvature and the areas alone need no arctangent).
    """
    return _cotangents_and_areas_on(v, f, np.empty(0, dtype=np.int64))


@njit(cache=True)
def _mixed_area_branches(v, f):
    """Per face, the branch of its mixed areas: the obtuse corner (0, 1, 2), or -1 (none obtuse)."""
    cot = _cotangents(v, f)
    out = np.full(f.shape[0], -1, dtype=np.int64)
    for t in range(f.shape[0]):
        for k in range(3):
            if cot[t, k] < 0.0:      # the test of _cotangents_and_areas_on, on the same cotangents
                out[t] = k
    return out


@njit(cache=True)
def _cotangents_and_areas_on(v, f, branch):
    """:func:`_cotangents_and_areas` with the mixed areas' branch of every face given (``branch`` (m,)
    int64, as :func:`_mixed_area_branches`), or decided here from the angles (``branch`` empty).

    Meyer's mixed areas switch formula where a triangle turns right-angled: continuous, but not
    differentiable there.  Held on one branch, they are smooth, so a difference quotient about a
    shape differentiates the piece the shape is on even where its step crosses the switch.
    """
    n = v.shape[0]
    m = f.shape[0]
    cot = np.empty((m, 3))
    A = np.zeros(n)
    for t in range(m):
        c0x = 0.0; c0y = 0.0; c0z = 0.0
        obtuse = -1
        for k in range(3):
            p = f[t, k]
            q = f[t, (k + 1) % 3]
            r = f[t, (k + 2) % 3]
            ux = v[q, 0] - v[p, 0]; uy = v[q, 1] - v[p, 1]; uz = v[q, 2] - v[p, 2]
            wx = v[r, 0] - v[p, 0]; wy = v[r, 1] - v[p, 1]; wz = v[r, 2] - v[p, 2]
            dot = ux * wx + uy * wy + uz * wz
            cx = uy * wz - uz * wy
            cy = uz * wx - ux * wz
            cz = ux * wy - uy * wx
            if k == 0:
                c0x = cx; c0y = cy; c0z = cz
            ck = dot / np.sqrt(cx * cx + cy * cy + cz * cz)
            cot[t, k] = ck
            if ck < 0.0:
                obtuse = k
        if branch.shape[0] > 0:
            obtuse = branch[t]
        if obtuse < 0:
            for k in range(3):
                i = f[t, k]
                j = f[t, (k + 1) % 3]
                l = f[t, (k + 2) % 3]
                dij = 0.0
                dil = 0.0
                for d in range(3):
                    dij += (v[j, d] - v[i, d]) ** 2
                    dil += (v[l, d] - v[i, d]) ** 2
                A[i] += 0.125 * (dij * cot[t, (k + 2) % 3] + dil * cot[t, (k + 1) % 3])
        else:
            fa = 0.5 * np.sqrt(c0x ** 2 + c0y ** 2 + c0z ** 2)
            for k in range(3):
                if k == obtuse:
                    A[f[t, k]] += 0.5 * fa
                else:
                    A[f[t, k]] += 0.25 * fa
    return cot, A


@njit(cache=True)
def _face_geometry(v, f):
    """Cotangents (m, 3), mixed Voronoi areas (n,) and angle deficits (n,).

    The stress solver calls it at every evaluation; the public wrappers below use it too.
    """
    return _face_geometry_on(v, f, np.empty(0, dtype=np.int64))


@njit(cache=True)
def _face_geometry_on(v, f, branch):
    """:func:`_face_geometry` with the mixed areas' branches given (:func:`_cotangents_and_areas_on`)."""
    cot, A = _cotangents_and_areas_on(v, f, branch)
    s = np.zeros(v.shape[0])
    for t in range(f.shape[0]):
        for k in range(3):
            s[f[t, k]] += np.arctan2(1.0, cot[t, k])
    K = 2.0 * np.pi - s
    return cot, A, K


@njit(cache=True)
def _mean_curvature_vectors(v, f, cot):
    n = v.shape[0]
    Y = np.zeros((n, 3))
    for t in range(f.shape[0]):
        for k in range(3):
            c = cot[t, k]
            i = f[t, (k + 1) % 3]
            j = f[t, (k + 2) % 3]
            for d in range(3):
                e = v[i, d] - v[j, d]
                Y[i, d] += c * e
                Y[j, d] -= c * e
    return Y


@njit(cache=True)
def _edge_curvature(v, edges, H):
    """``max(|H_i|, |H_j|) |x_i - x_j|`` (e,) and the lengths ``|x_i - x_j|`` (e,) of edges (e, 2)."""
    e = edges.shape[0]
    per_edge = np.empty(e)
    L = np.empty(e)
    for k in range(e):
        i = edges[k, 0]
        j = edges[k, 1]
        dx = v[j, 0] - v[i, 0]; dy = v[j, 1] - v[i, 1]; dz = v[j, 2] - v[i, 2]
        lk = np.sqrt(dx * dx + dy * dy + dz * dz)
        L[k] = lk
        per_edge[k] = max(abs(H[i]), abs(H[j])) * lk
    return per_edge, L


@njit(cache=True)
def _vertex_normals(n, f, cross):
    N = np.zeros((n, 3))
    for t in range(f.shape[0]):
        for k in range(3):
            for d in range(3):
                N[f[t, k], d] += cross[t, d]
    return N


@njit(cache=True)
def _edge_dihedral_sum(v, edges, wings):
    """0.5 * sum_e  l_e * theta_e, theta the signed exterior dihedral angle.

    ``wings[e] = (a, b)`` are the vertices opposite edge ``e = (i, j)`` in the
    face that traverses it as ``i -> j`` (apex a) and the one that traverses
    it as ``j -> i`` (apex b).  theta > 0 where the surface is convex.
    """
    total = 0.0
    for e in range(edges.shape[0]):
        i = edges[e, 0]
        j = edges[e, 1]
        a = wings[e, 0]
        b = wings[e, 1]
        ex = v[j, 0] - v[i, 0]; ey = v[j, 1] - v[i, 1]; ez = v[j, 2] - v[i, 2]
        l = np.sqrt(ex * ex + ey * ey + ez * ez)
        # face (i, j, a): normal n1 = (j - i) x (a - i); face (j, i, b): n2 = (b - i) x (j - i)
        ax = v[a, 0] - v[i, 0]; ay = v[a, 1] - v[i, 1]; az = v[a, 2] - v[i, 2]
        bx = v[b, 0] - v[i, 0]; by = v[b, 1] - v[i, 1]; bz = v[b, 2] - v[i, 2]
        n1x = ey * az - ez * ay; n1y = ez * ax - ex * az; n1z = ex * ay - ey * ax
        n2x = by * ez - bz * ey; n2y = bz * ex - bx * ez; n2z = bx * ey - by * ex
        cx = n1y * n2z - n1z * n2y; cy = n1z * n2x - n1x * n2z; cz = n1x * n2y - n1y * n2x
        sin_t = (cx * ex + cy * ey + cz * ez) / l
        cos_t = n1x * n2x + n1y * n2y + n1z * n2z
        theta = np.arctan2(sin_t, cos_t)
        total += 0.5 * l * theta
    return total


@njit(cache=True)
def _wall_moments(v, f, z_wall):
    """(volume, integral of (z_wall - z) dV) by signed tetrahedra from the origin."""
    vol = 0.0
    mz = 0.0
    for t in range(f.shape[0]):
        a = v[f[t, 0]]
        b = v[f[t, 1]]
        c = v[f[t, 2]]
        det = (a[0] * (b[1] * c[2] - b[2] * c[1])
               - a[1] * (b[0] * c[2] - b[2] * c[0])
               + a[2] * (b[0] * c[1] - b[1] * c[0]))
        tv = det / 6.0
        vol += tv
        mz += tv * (a[2] + b[2] + c[2]) / 4.0
    return vol, z_wall * vol - mz


# ----------------------------------------------------------------------------
# public wrappers
# ----------------------------------------------------------------------------
def face_areas(vertices, faces):
    """Triangle areas.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    (m,) float64
    """
    v, f = as_arrays(vertices, faces)
    return 0.5 * np.linalg.norm(_face_cross(v, f), axis=1)


def face_normals(vertices, faces):
    """Unit outward face normals, (m, 3) float64."""
    v, f = as_arrays(vertices, faces)
    c = _face_cross(v, f)
    return c / np.linalg.norm(c, axis=1)[:, None]


def cotangents(vertices, faces):
    """Cotangent of the interior angle at each corner, (m, 3) float64."""
    v, f = as_arrays(vertices, faces)
    return _cotangents(v, f)


def mixed_voronoi_areas(vertices, faces):
    """Mixed Voronoi vertex areas (Meyer et al. 2003), (n,) float64; they sum to the area."""
    v, f = as_arrays(vertices, faces)
    return _cotangents_and_areas(v, f)[1]


def cotan_laplacian(vertices, faces):
    """Cotangent stiffness matrix ``L`` (symmetric, positive semi-definite).

    ``(L u)_i = 1/2 sum_j (cot a_ij + cot b_ij) (u_i - u_j)``, so that
    ``-M^{-1} L`` approximates the Laplace–Beltrami operator with ``M`` the
    diagonal of mixed areas, and ``u^T L u`` approximates ``int |grad u|^2 dA``.

    Returns
    -------
    scipy.sparse.csr_matrix, (n, n) float64
    """
    v, f = as_arrays(vertices, faces)
    n = len(v)
    cot = _cotangents(v, f)
    rows = np.concatenate([f[:, 1], f[:, 2], f[:, 2], f[:, 0], f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 2], f[:, 1], f[:, 0], f[:, 2], f[:, 1], f[:, 0]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 0], cot[:, 1], cot[:, 1], cot[:, 2], cot[:, 2]])
    W = sp.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    d = np.asarray(W.sum(axis=1)).ravel()
    return (sp.diags(d) - W).tocsr()


def mean_curvature_vectors(vertices, faces):
    """``Y_i = sum_j (cot a_ij + cot b_ij)(x_i - x_j) = 4 A_i H_i n_i``, (n, 3) float64."""
    v, f = as_arrays(vertices, faces)
    return _mean_curvature_vectors(v, f, _cotangents(v, f))


def vertex_normals(vertices, faces):
    """Unit area-weighted vertex normals, (n, 3) float64."""
    v, f = as_arrays(vertices, faces)
    N = _vertex_normals(len(v), f, _face_cross(v, f))
    return N / np.linalg.norm(N, axis=1)[:, None]


def _projected_curvature(Y, N):
    """``Y_i . N_i / |N_i|`` per vertex (0 where ``N_i = 0``)."""
    nn = np.linalg.norm(N, axis=1)
    yn = np.einsum("ij,ij->i", Y, N)
    return np.divide(yn, nn, out=np.zeros_like(yn), where=nn > 0)


def mean_curvature(vertices, faces, areas=None):
    """Signed mean curvature per vertex, ``H = (k1 + k2) / 2``, (n,) float64.

    ``H_i = Y_i . u_i / (4 A_i)`` with ``u_i`` the unit area-weighted vertex
    normal (the projection of the mean-curvature vector on the normal).
    """
    v, f = as_arrays(vertices, faces)
    cross = _face_cross(v, f)
    if areas is None:
        cot, areas = _cotangents_and_areas(v, f)
    else:
        cot = _cotangents(v, f)
    Y = _mean_curvature_vectors(v, f, cot)
    N = _vertex_normals(len(v), f, cross)
    return _projected_curvature(Y, N) / (4.0 * areas)


def integrated_mean_curvature_vertex(vertices, faces, signed=True):
    """``sum_i H_i A_i = sum_i Y_i . u_i / 4`` (signed) or ``sum_i |Y_i| / 4`` (unsigned)."""
    v, f = as_arrays(vertices, faces)
    cot = _cotangents(v, f)
    Y = _mean_curvature_vectors(v, f, cot)
    if not signed:
        return float(np.linalg.norm(Y, axis=1).sum() / 4.0)
    N = _vertex_normals(len(v), f, _face_cross(v, f))
    return float(_projected_curvature(Y, N).sum() / 4.0)


def integrated_mean_curvature_edges(vertices, faces):
    """``1/2 sum_edges l theta``, exact integrated mean curvature for polyhedra.

    Over the edges ``(i < j)`` of :class:`relax.mesh.topology.Topology` with their
    :attr:`~relax.mesh.topology.Topology.wings`; raises ValueError unless the mesh is closed,
    consistently oriented and edge-manifold.
    """
    v, f = as_arrays(vertices, faces)
    t = Topology(f, len(v))
    return float(_edge_dihedral_sum(v, t.edges, t.wings))


def angle_deficit(vertices, faces):
    """Integrated Gaussian curvature per vertex, ``2 pi - sum of angles``, (n,) float64."""
    v, f = as_arrays(vertices, faces)
    return _face_geometry(v, f)[2]


def surface_area(vertices, faces):
    """Total area."""
    return float(face_areas(vertices, faces).sum())


def enclosed_volume(vertices, faces):
    """Signed enclosed volume (positive for outward faces): ``sum a . (b x c) / 6`` over faces.

    The compiled twin of :func:`relax.mesh.measures.enclosed_volume` (the plain-numpy
    definition that :class:`relax.mesh.Mesh` uses without loading numba): the same formula in
    one compiled pass over the faces (:func:`_wall_moments`), equal to rounding, for the
    relaxer's and the stress solver's per-evaluation volume.
    """
    v, f = as_arrays(vertices, faces)
    return float(_wall_moments(v, f, 0.0)[0])


def normalise_to_unit_radius(vertices, faces):
    """Centre at the vertex centroid and scale to R = 1.

    Returns
    -------
    vertices : (n, 3) float64
    R : float
        The equivalent radius of the input.
    """
    v = np.asarray(vertices, dtype=np.float64)
    vol = enclosed_volume(v, faces)
    if not vol > 0:
        raise ValueError(f"enclosed volume must be positive, got {vol}")
    R = equivalent_radius(vol)
    return (v - v.mean(axis=0)) / R, R


def buoyancy_integral(vertices, faces, z_wall=None):
    """``int (z_wall - z) dV`` over the enclosed polyhedron, exact.

    Parameters
    ----------
    z_wall : float, optional
        Height of the top wall; default the highest vertex (the droplet touches it).
    """
    v, f = as_arrays(vertices, faces)
    if z_wall is None:
        z_wall = float(v[:, 2].max())
    return float(_wall_moments(v, f, float(z_wall))[1])
