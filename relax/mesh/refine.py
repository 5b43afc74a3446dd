"""Resolution of a droplet mesh: the H_edge metric, adaptive and uniform refinement.

A feature of the surface is resolved when it spans several edges.  The measure
used throughout the project is ``|H| x edge length``: H the signed mean
curvature per vertex (:func:`relax.mesh.geometry.mean_curvature`, units 1/R)
and edge lengths in R, so the product is dimensionless and independent of the
scale of the mesh.  It is the edge length in units of ``1 / |H|``: on a sphere
of radius ``rho`` the edge over the radius, on a cylinder (a rim) of radius
``rho`` half of it (``H = 1 / (2 rho)``).  Above about 0.5 a feature (a rim, a
cone tip at a disclination) is narrower than two edges and its discrete energy
depends on the mesh.

Two definitions are provided by :func:`resolution_metric`:

- **per edge** (the criterion of :func:`refine_adaptive`):
  ``max(|H_i|, |H_j|) * |x_i - x_j|`` for edge ``(i, j)``; its maximum over
  the edges is ``H_edge_local``.  It is local, so it is the one that an
  adaptively refined mesh can meet;
- **global** (the project's ``H_edge`` of :func:`relax.mesh.descriptors.shape_descriptors`
  and ``summary.json``): ``max |H|`` times the *mean* edge length.  On a graded
  mesh it mixes the curvature of the rim with the edge length of the flat
  faces, and can be lowered by refining where nothing is curved; it is reported
  for comparison only.

Operations (all on plain arrays ``vertices (n, 3) float64``, ``faces (m, 3)
int64``, ``protected (k,) int64`` for the defect vertices; the input is a
closed, consistently oriented, edge-manifold surface):

- :func:`smooth_midpoints`: the surface-following point of an edge, the same
  cubic-Hermite estimate as :func:`relax.mesh.remesh.split_long_edges`
  (``smooth=True``);
- :func:`split_edges`: split a given set of edges at once (red-green: a face
  with one, two or three split edges becomes two, three or four faces);
- :func:`uniform_refine`: one 1-to-4 subdivision, ``n -> 4 n - 6`` vertices
  on a closed genus-0 surface, for coarse-to-fine continuation;
- :func:`coarsen_flat`: edge collapses where the surface is flat;
- :func:`refine_adaptive`: split where ``|H| x edge`` exceeds a target, up to
  a vertex budget, with Delaunay flips, optional coarsening and smoothing;
- :func:`restore_volume`: the similarity ``P = w + s (X - w)`` that gives back
  the input volume, as the relaxer holds it.

Defects.  Splits and flips never move an existing vertex; collapses never
remove a protected vertex nor move it; smoothing keeps protected vertices
fixed.  Old vertices keep their order and new ones are appended, so without
coarsening every input vertex keeps its index.  With ``keep_volume=True``
every vertex, protected ones included, is mapped by the same similarity
``w + s (x - w)`` (``s`` reported, ``|s - 1|`` of the order of the volume
change of the refinement).  On a wall (``z >= wall_z - wall_tol``) vertices
stay on the plane: new points on edges within the wall are plain midpoints, those
on edges leaving it follow a surface tangent to the wall there, no new point goes
above ``wall_z``, and the similarity is centred on the wall.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import signed_volume
from .measures import as_mesh_arrays
from .geometry import _edge_curvature, mean_curvature, mixed_voronoi_areas, vertex_normals
from .remesh import collapse_short_edges, flip_edges, tangential_smoothing

__all__ = [
    "Resolution",
    "collapse_crowded",
    "RefineResult",
    "resolution_metric",
    "smooth_midpoints",
    "split_edges",
    "uniform_refine",
    "prolong_uniform",
    "coarsen_flat",
    "restore_volume",
    "refine_adaptive",
]


# ----------------------------------------------------------------------------
# input checks and small helpers
# ----------------------------------------------------------------------------
_arrays = as_mesh_arrays


def _protected(protected, n):
    p = np.zeros(0, np.int64) if protected is None else np.asarray(protected, dtype=np.int64).ravel()
    if p.size and (p.min() < 0 or p.max() >= n):
        raise ValueError("protected vertex index out of range")
    return np.ascontiguousarray(p)


def _edges(F, n):
    """``unique_edges(F)[:2]`` (same edges, same order) by a 1-d integer key, several times faster.

    Edges are the sorted pairs ``i < j`` in lexicographic order, which is the
    order of the key ``i * n + j``.
    """
    directed = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2)
    lo = np.minimum(directed[:, 0], directed[:, 1])
    hi = np.maximum(directed[:, 0], directed[:, 1])
    key, inverse = np.unique(lo * np.int64(n) + hi, return_inverse=True)
    edges = np.stack([key // n, key % n], axis=1).astype(np.int64)
    return edges, inverse.reshape(-1, 3).astype(np.int64)


def _edge_lengths(V, edges):
    return np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)


def _min_face_angles(V, F):
    """Smallest interior angle of each face, radians."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    crn = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    out = np.full(len(F), np.inf)
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        np.minimum(out, np.arctan2(crn, np.einsum("ij,ij->i", q - p, r - p)), out=out)
    return out


def _volume_and_centroid(V, F):
    """Enclosed volume (as :func:`relax.mesh.base.signed_volume`) and volume centroid."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    tv = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    vol = float(tv.sum())
    return vol, (tv @ (a + b + c)) / (4.0 * vol)


# ----------------------------------------------------------------------------
# the metric
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Resolution:
    """How well a mesh resolves its curvature (see :func:`resolution_metric`).

    Attributes
    ----------
    edges : (e, 2) int64
        Unique edges ``i < j`` (:func:`relax.mesh.base.unique_edges`).
    face_edge : (m, 3) int64
        Index in ``edges`` of edge ``k`` (corners ``k``, ``k + 1``) of each face.
    per_edge : (e,) float64
        ``max(|H_i|, |H_j|) * |x_i - x_j|`` (dimensionless).
    H : (n,) float64
        Signed mean curvature per vertex, 1/R.
    lengths : (e,) float64
        Edge lengths, R.
    H_edge_local : float
        ``per_edge.max()``: the criterion of :func:`refine_adaptive`.
    H_edge_global : float
        ``max |H|`` times the mean edge length, the project's ``H_edge``
        (:func:`relax.mesh.descriptors.shape_descriptors`).
    """

    edges: np.ndarray
    face_edge: np.ndarray
    per_edge: np.ndarray
    H: np.ndarray
    lengths: np.ndarray
    H_edge_local: float
    H_edge_global: float


def edge_curvature(vertices, faces, edges, H=None):
    """``max(|H_i|, |H_j|) |x_i - x_j|`` of each edge ``(i, j)`` in ``edges`` (the per-edge H_edge).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    edges : (e, 2) int64
        Unique edges (a caller that checks the same mesh often keeps them).
    H : (n,) float64, optional
        The signed mean curvature per vertex (computed when not given).

    Returns
    -------
    per_edge : (e,) float64
    lengths : (e,) float64
    """
    if H is None:
        H = mean_curvature(vertices, faces)
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    return _edge_curvature(V, np.ascontiguousarray(edges, dtype=np.int64), np.ascontiguousarray(H, dtype=np.float64))


def resolution_metric(vertices, faces):
    """Per-edge and global ``|H| x edge length`` of a closed mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
        Positions, in units of R (any unit: the metric is scale-free).
    faces : (m, 3) int64
        Closed, consistently oriented.

    Returns
    -------
    Resolution
        ``per_edge[e] = max(|H_i|, |H_j|) |x_i - x_j|`` for each unique edge
        ``(i, j)``, with ``H`` the signed mean curvature per vertex in 1/R
        (:func:`relax.mesh.geometry.mean_curvature`) and lengths in R; its
        maximum ``H_edge_local``; and ``H_edge_global = max|H| x mean edge
        length`` as in :func:`relax.mesh.descriptors.shape_descriptors`.

    Notes
    -----
    A sphere meshed with mean edge ``h`` has ``H_edge_local ~ h / R``
    (0.165 for the 642-vertex template); above about 0.5 a feature is
    narrower than two edges.
    """
    V, F = _arrays(vertices, faces)
    areas = mixed_voronoi_areas(V, F)
    H = mean_curvature(V, F, areas=areas)
    edges, face_edge = _edges(F, len(V))
    per_edge, L = edge_curvature(V, F, edges, H)
    aH = np.abs(H)
    # the definition of relax.mesh.descriptors.shape_descriptors()["H_edge"] (the mean is
    # over the first edge of every face), without the descriptors' other, costlier work
    glob = aH.max() * np.mean(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1))
    return Resolution(edges=edges, face_edge=face_edge, per_edge=per_edge, H=H, lengths=L,
                      H_edge_local=float(per_edge.max()), H_edge_global=float(glob))


# ----------------------------------------------------------------------------
# splitting
# ----------------------------------------------------------------------------
def smooth_midpoints(vertices, faces, edges, *, normals=None, wall_z=None, wall_tol=1e-9):
    """Surface-following points of edges: the midpoint moved onto a smooth-surface estimate.

    For edge ``(a, b)`` with ``e = x_b - x_a`` and unit area-weighted vertex
    normals ``n_a, n_b``, the point is the midpoint of the cubic Hermite curve
    whose end tangents are ``e`` projected on the two tangent planes::

        (x_a + x_b) / 2 + ((e . n_b) n_b - (e . n_a) n_a) / 8,

    the offset capped at ``|e| / 4``: the formula of
    :func:`relax.mesh.remesh.split_long_edges` (``smooth=True``).  On a sphere
    of radius R the offset is the chord's sagitta ``|e|^2 / 8 R`` to leading
    order, so with exact normals the point is off the sphere by
    ``3 |e|^4 / 128 R^3`` instead of ``|e|^2 / 8 R`` for the midpoint.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Used for the normals only.
    edges : (k, 2) int64
        Vertex pairs.
    normals : (n, 3) float64, optional
        Unit vertex normals; default :func:`relax.mesh.geometry.vertex_normals`.
    wall_z, wall_tol : float, optional
        A vertex on the wall (``z >= wall_z - wall_tol``) takes the wall's normal
        ``+z``: the free surface leaves the wall tangentially (the droplet is
        pressed on it, no adhesion), so an edge from the contact line down the
        side follows that curve; an edge with both endpoints on the wall gets its
        plain midpoint (it stays on the plane); no point is placed above ``wall_z``.

    Returns
    -------
    (k, 3) float64
    """
    V, F = _arrays(vertices, faces)
    E = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    N = vertex_normals(V, F) if normals is None else np.asarray(normals, dtype=np.float64)
    if wall_z is not None:
        on_wall = V[:, 2] >= float(wall_z) - wall_tol
        N = N.copy()
        N[on_wall] = (0.0, 0.0, 1.0)
    a, b = E[:, 0], E[:, 1]
    e = V[b] - V[a]
    mid = 0.5 * (V[a] + V[b])
    dna = np.einsum("ij,ij->i", e, N[a])
    dnb = np.einsum("ij,ij->i", e, N[b])
    off = (dnb[:, None] * N[b] - dna[:, None] * N[a]) / 8.0
    on2 = np.einsum("ij,ij->i", off, off)
    cap2 = np.einsum("ij,ij->i", e, e) / 16.0
    big = on2 > cap2
    off[big] *= np.sqrt(cap2[big] / on2[big])[:, None]
    P = mid + off
    if wall_z is not None:
        plain = on_wall[a] & on_wall[b]
        P[plain] = mid[plain]
        np.minimum(P[:, 2], float(wall_z), out=P[:, 2])
    return P


def _split_marked(V, F, face_edge, mark, points):
    """Split the marked edges; ``points`` are the new vertices in ``flatnonzero(mark)`` order.

    Face with c split edges -> c + 1 faces (c = 3: the 1-to-4 pattern; c = 2:
    the corner triangle plus the remaining quad cut along its shorter
    diagonal; c = 1: bisection).  Orientation is kept.
    """
    n = len(V)
    k = int(mark.sum())
    mid = np.full(len(mark), -1, np.int64)
    mid[mark] = n + np.arange(k, dtype=np.int64)
    Vn = np.vstack([V, points])
    fm = mid[face_edge]                     # midpoint on edge (corner j -> j+1), or -1
    has = fm >= 0
    cnt = has.sum(axis=1)
    out = [F[cnt == 0]]
    # one split edge: roll it to position 0
    s1 = np.flatnonzero(cnt == 1)
    if s1.size:
        r = np.argmax(has[s1], axis=1)
        idx = (r[:, None] + np.arange(3)) % 3
        f = np.take_along_axis(F[s1], idx, 1)
        m = np.take_along_axis(fm[s1], idx, 1)[:, 0]
        out += [np.stack([f[:, 0], m, f[:, 2]], 1), np.stack([m, f[:, 1], f[:, 2]], 1)]
    # two split edges: roll the unsplit one to position 0 (a -> b unsplit)
    s2 = np.flatnonzero(cnt == 2)
    if s2.size:
        r = np.argmin(has[s2], axis=1)
        idx = (r[:, None] + np.arange(3)) % 3
        f = np.take_along_axis(F[s2], idx, 1)
        m = np.take_along_axis(fm[s2], idx, 1)
        a, b, c, mbc, mca = f[:, 0], f[:, 1], f[:, 2], m[:, 1], m[:, 2]
        out.append(np.stack([c, mca, mbc], 1))
        d1 = np.einsum("ij,ij->i", Vn[a] - Vn[mbc], Vn[a] - Vn[mbc])
        d2 = np.einsum("ij,ij->i", Vn[b] - Vn[mca], Vn[b] - Vn[mca])
        use1 = d1 <= d2
        q1 = np.stack([a, b, mbc], 1)
        q2 = np.stack([a, mbc, mca], 1)
        q3 = np.stack([a, b, mca], 1)
        q4 = np.stack([b, mbc, mca], 1)
        out += [np.where(use1[:, None], q1, q3), np.where(use1[:, None], q2, q4)]
    s3 = np.flatnonzero(cnt == 3)
    if s3.size:
        f = F[s3]
        m0, m1, m2 = fm[s3, 0], fm[s3, 1], fm[s3, 2]
        out += [np.stack([f[:, 0], m0, m2], 1), np.stack([f[:, 1], m1, m0], 1),
                np.stack([f[:, 2], m2, m1], 1), np.stack([m0, m1, m2], 1)]
    return Vn, np.ascontiguousarray(np.concatenate(out), dtype=np.int64)


def _edge_index(edges, pairs, n):
    """Index in ``edges`` (sorted unique, as from unique_edges) of each vertex pair; error if absent."""
    p = np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)
    key = edges[:, 0] * n + edges[:, 1]
    q = p[:, 0] * n + p[:, 1]
    i = np.searchsorted(key, q)
    i = np.minimum(i, len(key) - 1)
    if np.any(key[i] != q):
        raise ValueError("split_edges: a pair is not an edge of the mesh")
    return i


def split_edges(vertices, faces, edges, *, smooth=True, wall_z=None, wall_tol=1e-9):
    """Split the given edges at once, new vertices on the smooth-surface estimate.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, consistently oriented, edge-manifold.
    edges : (k, 2) int64
        Vertex pairs, each an edge of the mesh (order and repeats do not matter).
    smooth : bool
        New points from :func:`smooth_midpoints` (else plain midpoints, which
        leave the polyhedron and its volume unchanged).
    wall_z, wall_tol : float, optional
        See :func:`smooth_midpoints`.

    Returns
    -------
    vertices : (n + k', 3) float64
        Old vertices unchanged and in place, one new vertex per distinct
        edge appended in the order of the sorted edge list.
    faces : (m + k'', 3) int64
        A face with one, two or three split edges becomes two, three (corner
        triangle plus the shorter diagonal of the remaining quad) or four faces.
    """
    V, F = _arrays(vertices, faces)
    uniq, face_edge = _edges(F, len(V))
    mark = np.zeros(len(uniq), bool)
    if len(np.asarray(edges).ravel()):
        mark[_edge_index(uniq, edges, len(V))] = True
    return _split_with(V, F, uniq, face_edge, mark, smooth, wall_z, wall_tol)


def _split_with(V, F, uniq, face_edge, mark, smooth, wall_z, wall_tol):
    E = uniq[mark]
    if smooth:
        P = smooth_midpoints(V, F, E, wall_z=wall_z, wall_tol=wall_tol)
    else:
        P = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    return _split_marked(V, F, face_edge, mark, P)


# ----------------------------------------------------------------------------
# volume
# ----------------------------------------------------------------------------
def restore_volume(vertices, faces, volume, *, wall_z=None):
    """Scale a mesh about its centre to a given enclosed volume.

    ``P = w + s (X - w)`` with ``s = (volume / V(X))^(1/3)``, ``w`` the volume
    centroid, or with ``wall_z`` the point of the wall above it
    (``w_z = wall_z``, so vertices on the wall stay on it and none goes above).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    volume : float
        Target volume (> 0).
    wall_z : float, optional

    Returns
    -------
    vertices : (n, 3) float64
    scale : float
        ``s``.
    center : (3,) float64
        ``w``.
    """
    V, F = _arrays(vertices, faces)
    vol, w = _volume_and_centroid(V, F)
    if not (vol > 0 and volume > 0):
        raise ValueError("restore_volume needs positive volumes")
    if wall_z is not None:
        w[2] = float(wall_z)
    s = float(np.cbrt(volume / vol))
    return w + s * (V - w), s, w


# ----------------------------------------------------------------------------
# uniform refinement
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RefineResult:
    """Outcome of :func:`refine_adaptive` and :func:`uniform_refine`.

    Attributes
    ----------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    protected : (k,) int64
        New index of each protected (defect) vertex, in the input order: the
        same physical vertex, at the same position (up to the similarity of
        ``volume_scale`` when the volume was restored).
    old_to_new : (n,) int64
        New index of each input vertex, -1 if a collapse removed it.
    n_split, n_collapsed, n_flipped : int
    passes : int
        Split passes made.
    target : float
    H_edge_before, H_edge_after : float
        Largest per-edge ``max(|H_i|, |H_j|) |x_i - x_j|``, input and output.
    H_edge_global_before, H_edge_global_after : float
        ``max |H| x mean edge length`` (the project's ``H_edge``), input and output.
    reached : bool
        ``H_edge_after <= target``.
    volume_scale : float
        ``s`` of the volume-restoring similarity (1.0 without ``keep_volume``).
    volume_center : (3,) float64
        Its centre ``w``; every output vertex that existed before the
        similarity, protected ones included, was mapped by ``x -> w + s (x - w)``.
    relative_volume_change : float
        ``V_out / V_in - 1`` (rounding level with ``keep_volume``; without it,
        the change made by the surface-following points and collapses).
    message : str
    """

    vertices: np.ndarray
    faces: np.ndarray
    protected: np.ndarray
    old_to_new: np.ndarray
    n_split: int
    n_collapsed: int
    n_flipped: int
    passes: int
    target: float
    H_edge_before: float
    H_edge_after: float
    H_edge_global_before: float
    H_edge_global_after: float
    reached: bool
    volume_scale: float
    volume_center: np.ndarray
    relative_volume_change: float
    message: str

    @property
    def n_vertices(self):
        return len(self.vertices)


def _finish(V0, F0, V, F, prot, o2n, counts, passes, target, before, keep_volume, wall_z, message,
            after=None):
    vol0 = signed_volume(V0, F0)
    s, w = 1.0, np.zeros(3)
    if after is None:
        after = resolution_metric(V, F)     # scale-free: the same before or after the similarity
    if keep_volume and any(counts):          # nothing done: nothing to restore
        V, s, w = restore_volume(V, F, vol0, wall_z=wall_z)
    reached = bool(after.H_edge_local <= target)
    return RefineResult(
        vertices=V, faces=F, protected=prot, old_to_new=o2n,
        n_split=int(counts[0]), n_collapsed=int(counts[1]), n_flipped=int(counts[2]),
        passes=int(passes), target=float(target),
        H_edge_before=before.H_edge_local, H_edge_after=after.H_edge_local,
        H_edge_global_before=before.H_edge_global, H_edge_global_after=after.H_edge_global,
        reached=reached, volume_scale=s, volume_center=w,
        relative_volume_change=float(signed_volume(V, F) / vol0 - 1.0),
        message=message.format(after=after.H_edge_local, n=len(V)),
    )


def uniform_refine(vertices, faces, protected=None, *, smooth=True, keep_volume=True, flip=False,
                   wall_z=None, wall_tol=1e-9, target=0.5):
    """One 1-to-4 subdivision with surface-following new vertices.

    Every edge is split at :func:`smooth_midpoints` and every face becomes
    four: ``n -> n + e`` vertices (``4 n - 6`` on a closed genus-0 surface),
    ``m -> 4 m`` faces.  Old vertices keep their indices, so protected
    vertices keep theirs; new vertices are appended in the order of
    :func:`relax.mesh.base.unique_edges`.  For coarse-to-fine continuation:
    relax, refine, relax again.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, consistently oriented, edge-manifold.
    protected : (k,) int64, optional
        Defect vertices (returned unchanged; checked for range).
    smooth : bool
        Surface-following points (default) or plain midpoints.
    keep_volume : bool
        Restore the input volume exactly (:func:`restore_volume`).
    flip : bool
        Delaunay flips afterwards (:func:`relax.mesh.remesh.flip_edges`);
        off by default so the result is the regular 1-to-4 mesh.
    wall_z, wall_tol : float, optional
        Wall plane, see :func:`smooth_midpoints`.
    target : float
        Only for ``reached`` in the result.

    Returns
    -------
    RefineResult
    """
    V0, F0 = _arrays(vertices, faces)
    prot = _protected(protected, len(V0))
    before = resolution_metric(V0, F0)
    uniq, face_edge = _edges(F0, len(V0))
    mark = np.ones(len(uniq), bool)
    V, F = _split_with(V0, F0, uniq, face_edge, mark, smooth, wall_z, wall_tol)
    nf = 0
    if flip:
        F, nf = flip_edges(V, F)
    return _finish(V0, F0, V, F, prot.copy(), np.arange(len(V0), dtype=np.int64),
                   (len(uniq), 0, nf), 1, target, before, keep_volume, wall_z,
                   "uniform 1-to-4 refinement: {n} vertices, H_edge {after:.3g}")


def prolong_uniform(values, faces):
    """Vertex values carried onto :func:`uniform_refine`'s mesh: linear interpolation on the input.

    Old vertices keep their values; each new vertex (one per edge, in the same order as
    :func:`uniform_refine` appends them) takes the mean of its edge's two.

    Parameters
    ----------
    values : (n,) or (n, k) float64
        One value (or row of ``k``) per input vertex.
    faces : (m, 3) int64
        The input mesh's faces (the mesh :func:`uniform_refine` was given).

    Returns
    -------
    (n + e,) or (n + e, k) float64
        ``e`` the number of edges: ``4 n - 6`` rows on a closed genus-0 surface.
    """
    X = np.asarray(values, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= len(X))):
        raise ValueError(f"faces must be (m, 3) indices into the {len(X)} values, got shape {F.shape}")
    E, _ = _edges(F, len(X))
    return np.concatenate([X, 0.5 * (X[E[:, 0]] + X[E[:, 1]])])


# ----------------------------------------------------------------------------
# coarsening
# ----------------------------------------------------------------------------
def coarsen_flat(vertices, faces, protected=None, *, below, max_edge=None, min_angle_deg=20.0,
                 wall_z=None, wall_tol=1e-9, max_retries=16):
    """Collapse short edges where the surface is flat.

    A vertex may be removed only when it is *flat*, ``|H_i| * max_edge <
    below``, all its neighbours are flat too, and it is not protected.  Edges
    shorter than ``max_edge / 2`` with a removable endpoint are collapsed by
    :func:`relax.mesh.remesh.collapse_short_edges` (every other vertex is passed
    to it as protected: kept, and in place), never creating an edge longer than
    ``max_edge``; so every new edge joins flat vertices and has ``|H| x edge <
    below``.  Delaunay flips follow.  If a triangle then has an angle below
    ``min(min_angle_deg, the input's smallest angle)``, the old one-rings of
    its vertices are kept too and the step is redone (up to ``max_retries``
    times; after that nothing is collapsed).  Each retry can leave one new bad
    triangle elsewhere (the collapse order changes): a sphere-like droplet's
    over-resolved 10,089-vertex mesh needed 9-16 retries to go to 1,844 vertices,
    and with 4 nothing was coarsened at all.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    protected : (k,) int64, optional
        Never removed and never moved.
    below : float
        Flatness threshold for ``|H| x edge`` (dimensionless), e.g. a tenth of
        the refinement target.
    max_edge : float, optional
        Longest edge coarsening may create (R); default the input's longest edge.
    min_angle_deg : float
        Smallest angle coarsening may leave (see above).
    wall_z, wall_tol : float, optional
        Wall vertices are kept in place when collapsed with an off-wall vertex.
    max_retries : int

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    old_to_new : (n,) int64
        -1 for removed vertices; survivors keep their relative order.
    n_collapsed : int
    n_flipped : int
    """
    V, F = _arrays(vertices, faces)
    n = len(V)
    prot = _protected(protected, n)
    identity = (V, F, np.arange(n, dtype=np.int64), 0, 0)
    edges = _edges(F, n)[0]
    L = _edge_lengths(V, edges)
    lmax = float(L.max()) if max_edge is None else float(max_edge)
    if not (below > 0 and lmax > 0):
        raise ValueError("coarsen_flat needs below > 0 and max_edge > 0")
    H = mean_curvature(V, F)
    flat = np.abs(H) * lmax < below
    removable = flat.copy()
    i, j = edges[:, 0], edges[:, 1]
    removable[i[~flat[j]]] = False
    removable[j[~flat[i]]] = False
    removable[prot] = False
    floor = np.radians(min_angle_deg)
    floor = min(floor, float(_min_face_angles(V, F).min()))
    for _ in range(max_retries + 1):
        if not removable.any():
            return identity
        keep = np.flatnonzero(~removable)
        V1, F1, o2n, nc = collapse_short_edges(V, F, 0.5 * lmax, protected=keep, max_length=lmax,
                                               smooth=True, wall_z=wall_z, wall_tol=wall_tol)
        if nc == 0:
            return identity
        F1, nf = flip_edges(V1, F1)
        bad = _min_face_angles(V1, F1) < floor
        if not bad.any():
            return V1, F1, o2n, int(nc), int(nf)
        new_to_old = np.flatnonzero(o2n >= 0)        # survivors keep their order
        around = np.zeros(n, bool)
        around[new_to_old[np.unique(F1[bad])]] = True
        ring = around.copy()
        ring[i[around[j]]] = True
        ring[j[around[i]]] = True
        removable &= ~ring
    return identity


def collapse_crowded(vertices, faces, protected=None, *, allowance, factor=0.125, wall_z=None, wall_tol=1e-9):
    """Collapse edges far shorter than the resolution needs: vertices crowded together.

    Normal-only motion focuses the vertices of a strongly curved region that moves inward (a rim that
    contracts by more than its radius of curvature): they crowd together, hundreds within a fraction of
    the edge the shape needs there.  An edge is *crowded* when it is shorter than ``factor`` times the
    shorter of its ends' ``allowance`` (the longest edge the resolution allows there).  The crowded
    edges are collapsed in groups of similar allowance (factors of 2, finest first): in a group with
    smallest allowance ``a``, the ends of its crowded edges may be removed, and edges shorter than
    ``factor * a`` touching one are collapsed (:func:`relax.mesh.remesh.collapse_short_edges`; every
    other vertex is kept, in place), never creating an edge longer than ``a / 2``.  Delaunay flips
    follow.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    protected : (k,) int64, optional
        Never removed and never moved.
    allowance : (n,) float64
        Longest edge allowed at each vertex (R; ``inf`` where nothing limits it).
    factor : float
        An edge below ``factor x allowance`` is crowded (0 < factor < 0.5).
    wall_z, wall_tol : float, optional
        Wall vertices are kept in place when collapsed with an off-wall vertex.

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    old_to_new : (n,) int64
        -1 for removed vertices; survivors keep their relative order.
    n_collapsed : int
    n_flipped : int
    """
    V, F = _arrays(vertices, faces)
    n = len(V)
    a = np.asarray(allowance, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"allowance must have one value per vertex ({n}), got shape {a.shape}")
    if not 0.0 < factor < 0.5:
        raise ValueError(f"factor must lie in (0, 0.5), got {factor}")
    prot = _protected(protected, n)
    o2n = np.arange(n, dtype=np.int64)
    total = flips = 0
    for _ in range(8):      # groups of allowance, finest first; a few rounds as collapses uncover more
        edges = _edges(F, len(V))[0]
        L = _edge_lengths(V, edges)
        ae = np.minimum(a[edges[:, 0]], a[edges[:, 1]])
        crowded = np.isfinite(ae) & (L < factor * ae)
        if not crowded.any():
            break
        lo = float(ae[crowded].min())
        group = crowded & (ae < 2.0 * lo)
        removable = np.zeros(len(V), bool)
        removable[edges[group].ravel()] = True
        removable[prot] = False
        keep = np.flatnonzero(~removable)
        V1, F1, m, nc = collapse_short_edges(V, F, factor * lo, protected=keep, max_length=0.5 * lo,
                                             smooth=True, wall_z=wall_z, wall_tol=wall_tol)
        if nc == 0:
            a = a.copy()
            a[removable] = np.inf     # nothing collapses in this group: leave it
            continue
        alive = m >= 0
        a2 = np.empty(int(alive.sum()))
        a2[m[alive]] = a[alive]
        a = a2
        prot = m[prot]
        o2n = np.where(o2n >= 0, m[np.maximum(o2n, 0)], -1)
        V, F = V1, F1
        total += int(nc)
    if total:
        F, flips = flip_edges(V, F)
    return V, F, o2n, int(total), int(flips)


# ----------------------------------------------------------------------------
# adaptive refinement
# ----------------------------------------------------------------------------
def _closure(face_edge, mark):
    """Red closure: mark the third edge of every face with two marked edges, until none has two.

    Faces then have 0, 1 (bisected) or 3 (1-to-4) split edges; the two-edge
    pattern, whose triangles are the worst, does not occur.
    """
    mark = mark.copy()
    while True:
        two = mark[face_edge].sum(axis=1) == 2
        if not two.any():
            return mark
        mark[face_edge[two]] = True


def _budgeted_marks(face_edge, per_edge, over, room):
    """Closed marks for the edges ``over``; if they need more than ``room`` new vertices, the
    closure of the largest set of worst edges that fits (the closure only grows with the set)."""
    mark = _closure(face_edge, over)
    if mark.sum() <= room:
        return mark
    sel = np.flatnonzero(over)
    sel = sel[np.argsort(-per_edge[sel], kind="stable")]
    lo, hi = 1, min(len(sel), room)          # closure(top-1) is one edge: always fits
    best = None
    while lo <= hi:
        k = (lo + hi) // 2
        m = np.zeros_like(over)
        m[sel[:k]] = True
        m = _closure(face_edge, m)
        if m.sum() <= room:
            best, lo = m, k + 1
        else:
            hi = k - 1
    return best


def _over_target(res, target, max_length, V, prot):
    """``(over, badness)`` per edge: the edges to split (``|H| x edge > target`` or longer than the
    size field allows) and how far over they are (``max(per_edge / target, length / allowed)``)."""
    bad = res.per_edge / target
    if max_length is not None:
        allowed = np.asarray(max_length(V, prot), dtype=np.float64)
        la = np.minimum(allowed[res.edges[:, 0]], allowed[res.edges[:, 1]])
        bad = np.maximum(bad, res.lengths / la)
    return bad > 1.0, bad


def refine_adaptive(vertices, faces, protected=None, *, target=0.5, max_vertices, coarsen_below=None,
                    coarsen_max_edge=None, min_angle_deg=20.0, wall_z=None, wall_tol=1e-9,
                    keep_volume=True, flip=True, smoothing_iterations=0, max_passes=20, max_length=None,
                    stall_passes=2):
    """Split edges until ``max(|H_i|, |H_j|) |x_i - x_j| <= target`` everywhere, within a vertex budget.

    1. optionally coarsen where flat (:func:`coarsen_flat` with ``below =
       coarsen_below``), which frees budget and never touches a protected vertex;
    2. repeat: compute the per-edge metric (:func:`resolution_metric`) and, with
       ``max_length``, the size field; stop if every edge meets both; split every
       edge above them at once (:func:`split_edges`, surface-following points)
       together with the third edge of any face that would have two split edges
       (red closure: faces are bisected or cut 1-to-4, never the worse two-edge
       pattern), the worst edges first if the budget allows only some; Delaunay
       flips (:func:`relax.mesh.remesh.flip_edges`); optionally a little tangential
       smoothing (:func:`relax.mesh.remesh.tangential_smoothing`, protected
       vertices fixed, wall vertices on the wall);
    3. with ``keep_volume``, restore the input volume by the similarity of
       :func:`restore_volume`.

    The run stops when the target is met (``reached=True``), when the budget
    is spent, after ``max_passes`` passes, or when the worst edge has not gone
    below its best for ``stall_passes`` passes (refinement is not converging); the vertex
    count never exceeds ``max_vertices``.  A crease that splits keep sharp has |H|
    growing like 1/edge and never meets the target: the no-progress rule or the
    budget ends it.  The surface-following points round creases of the input
    off (at a wall, to a surface tangent to it): the refinement interpolates a smooth surface through the input
    vertices, it does not keep sharp features, and it cannot add detail the
    input lacks (relax again after refining).

    Parameters
    ----------
    vertices : (n, 3) float64
        Lengths in R.
    faces : (m, 3) int64
        Closed, consistently oriented, edge-manifold.
    protected : (k,) int64, optional
        Defect vertices: never removed, never moved (except by the volume
        similarity); their new indices are returned.
    target : float
        Largest allowed per-edge ``|H| x edge`` (dimensionless).
    max_vertices : int
        Vertex budget (at least the input's count).
    coarsen_below : float, optional
        Coarsen first where ``|H| x max_edge < coarsen_below`` (e.g. ``target /
        10``); off by default.
    coarsen_max_edge : float, optional
        Longest edge coarsening may create; default the input's longest edge.
    min_angle_deg : float
        Smallest angle coarsening may leave (:func:`coarsen_flat`).
    wall_z, wall_tol : float, optional
        Flat wall: vertices with ``z >= wall_z - wall_tol`` stay on it.
    keep_volume : bool
        Restore the input volume exactly (``|V/V0 - 1| ~ 1e-16``).
    flip : bool
        Delaunay flips after each pass.
    smoothing_iterations : int
        Tangential smoothing iterations after each pass (0: none); off by default
        (smoothing evens out vertex areas, against the grading).
    max_passes : int
    stall_passes : int
        Passes without a new best worst edge after which refinement is not converging (a crease).
    max_length : callable, optional
        A size field: ``max_length(V, protected) -> (n,) float64``, the longest
        edge allowed at each vertex (R; ``inf`` where free), evaluated on the
        current mesh at every pass (``protected``: the current indices of the
        protected vertices).  An edge is also split when it is longer than the
        smaller value of its two ends (e.g. :func:`relax.mesh.defects.core_size_field`).

    Returns
    -------
    RefineResult
        ``reached``: both the target and the size field are met.
    """
    V0, F0 = _arrays(vertices, faces)
    n0 = len(V0)
    prot = _protected(protected, n0)
    budget = int(max_vertices)
    if budget < n0:
        raise ValueError(f"max_vertices ({budget}) is below the input's {n0} vertices")
    if not target > 0:
        raise ValueError("target must be positive")
    before = resolution_metric(V0, F0)
    V, F = V0, F0
    o2n = np.arange(n0, dtype=np.int64)
    n_col = n_flip = 0
    if coarsen_below is not None:
        V, F, o2n, n_col, n_flip = coarsen_flat(V, F, prot, below=coarsen_below, max_edge=coarsen_max_edge,
                                                min_angle_deg=min_angle_deg, wall_z=wall_z, wall_tol=wall_tol)
    p = o2n[prot]
    V, F, res, counts, passes, why, met = _split_passes(V, F, V0, F0, before, p, target, budget, max_passes,
                                                        max_length, flip, smoothing_iterations, wall_z, wall_tol,
                                                        stall_passes)
    if V is V0:
        V = V0.copy()
    out = _finish(V0, F0, V, F, p, o2n, (counts[0], n_col, n_flip + counts[1]), passes, target, before,
                  keep_volume, wall_z, why, after=res)
    if max_length is not None and not met:
        from dataclasses import replace

        out = replace(out, reached=False)
    return out


def _split_passes(V, F, V0, F0, before, p, target, budget, max_passes, max_length, flip, smoothing, wall_z,
                  wall_tol, stall_passes):
    """The split passes of :func:`refine_adaptive`: ``(V, F, metric, (splits, flips), passes, why, met)``."""
    n_split = n_flip = passes = 0
    best, worse = np.inf, 0
    while True:
        res = before if (V is V0 and F is F0) else resolution_metric(V, F)
        over, bad = _over_target(res, target, max_length, V, p)
        worst = float(bad.max()) if len(bad) else 0.0
        if not over.any():
            return V, F, res, (n_split, n_flip), passes, \
                "reached H_edge {after:.3g} <= %.3g with {n} vertices" % target, True
        if passes >= max_passes:
            why = "stopped after %d passes: H_edge {after:.3g} > %.3g with {n} vertices" % (passes, target)
            return V, F, res, (n_split, n_flip), passes, why, False
        room = budget - len(V)
        if room <= 0:
            why = "vertex budget %d spent: H_edge {after:.3g} > %.3g" % (budget, target)
            return V, F, res, (n_split, n_flip), passes, why, False
        if worst < best:
            best, worse = worst, 0
        else:
            worse += 1
            if worse >= stall_passes:
                why = ("not converging: H_edge {after:.3g} > %.3g and not below its best for %d "
                       "passes, with {n} vertices (a crease or a kink of the input?)" % (target, stall_passes))
                return V, F, res, (n_split, n_flip), passes, why, False
        mark = _budgeted_marks(res.face_edge, bad, over, room)
        V, F = _split_with(V, F, res.edges, res.face_edge, mark, True, wall_z, wall_tol)
        n_split += int(mark.sum())
        passes += 1
        if flip:
            F, nf = flip_edges(V, F)
            n_flip += int(nf)
        if smoothing > 0:
            fixed = np.zeros(len(V), bool)
            fixed[p] = True
            V = tangential_smoothing(V, F, smoothing, fixed_mask=fixed, wall_z=wall_z, wall_tol=wall_tol)
