"""The triangle-mesh model: plain arrays plus a thin frozen dataclass.

A mesh is ``(vertices (n, 3) float64, faces (m, 3) int64)``.  Kernels in
:mod:`relax.mesh.geometry` only ever see those two arrays; :class:`Mesh` coerces
dtypes, optionally validates, and caches nothing but its connectivity
(:attr:`Mesh.topology`, a :class:`relax.mesh.topology.Topology`).

Validation (:func:`validate_closed_surface`) checks, in this order, that the
surface is a usable closed droplet: finite coordinates, well-formed faces, no
unused or repeated vertices, no zero-area faces, every edge shared by exactly
two faces (closed and edge-manifold), consistently oriented faces, one fan of
faces around every vertex (vertex-manifold: no two sheets touching at a point),
a single connected component, and the topology of a sphere (Euler characteristic 2).  Each failure raises :class:`MeshError` naming the problem
and the offending element.  The only repair ever made is the global orientation
flip (:func:`orient_outward`), which is reported to the caller.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .measures import as_arrays, as_mesh_arrays, enclosed_volume, equivalent_radius
from .topology import Topology

__all__ = [
    "Mesh",
    "MeshError",
    "validate_closed_surface",
    "orient_outward",
    "unique_edges",
    "signed_volume",
]


#: Faces with area below this times the mean face area count as degenerate.
AREA_TOL = 1e-14


class MeshError(ValueError):
    """A mesh that is not a valid closed, oriented, manifold droplet surface."""


def _as_arrays(vertices, faces):
    f = np.asarray(faces)
    if f.size and not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.isfinite(f)) or not np.all(f == np.round(f)):
            raise MeshError("faces must hold integer vertex indices")
    return as_arrays(vertices, f)


#: Volume enclosed by the triangles (positive for outward orientation), ``sum a . (b x c) / 6``:
#: :func:`relax.mesh.measures.enclosed_volume` under this module's name for it.
signed_volume = enclosed_volume


def unique_edges(faces):
    """Undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : (m, 3) int64

    Returns
    -------
    edges : (e, 2) int64
        Sorted vertex pairs ``(i < j)``, each once.
    face_edge : (m, 3) int64
        Index into ``edges`` of edge ``k`` of each face, where edge ``k`` joins
        corners ``k`` and ``k + 1 (mod 3)``.
    counts : (e,) int64
        Number of faces using each edge.

    The arrays of :class:`relax.mesh.topology.Topology` (``edges``, ``face_edge``, ``counts``).
    """
    t = Topology(faces)
    return t.edges, t.face_edge, t.counts


def _components(n, edges):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)


def validate_closed_surface(vertices, faces, *, area_tol=AREA_TOL):
    """Raise :class:`MeshError` unless ``(vertices, faces)`` is a valid droplet.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    area_tol : float
        Faces with area below ``area_tol * mean_area`` count as degenerate.

    Notes
    -----
    Orientation is checked for *consistency* only; whether the consistent
    orientation points outward is settled by :func:`orient_outward`.
    """
    v, f, _ = _validate(vertices, faces, area_tol)
    return v, f


def _validate(vertices, faces, area_tol=AREA_TOL):
    """:func:`validate_closed_surface`, also returning the :class:`Topology` it built."""
    v, f = _as_arrays(vertices, faces)
    v, f = as_mesh_arrays(v, f, MeshError)
    if len(v) < 4 or len(f) < 4:
        raise MeshError(f"too few elements for a closed surface: {len(v)} vertices, {len(f)} faces")
    bad = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad.size:
        raise MeshError(f"non-finite coordinates at vertex {bad[0]} ({bad.size} vertices in all)")
    if f.min() < 0 or f.max() >= len(v):
        k = int(np.flatnonzero((f < 0).any(1) | (f >= len(v)).any(1))[0])
        raise MeshError(f"face {k} refers to a vertex index out of range: {f[k].tolist()}")
    rep = np.flatnonzero((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]))
    if rep.size:
        raise MeshError(f"degenerate face {rep[0]} repeats a vertex: {f[rep[0]].tolist()}")
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    if not used.all():
        k = int(np.flatnonzero(~used)[0])
        raise MeshError(f"unused vertex {k} ({int((~used).sum())} vertices belong to no face)")
    _, first, cnt = np.unique(v, axis=0, return_index=True, return_counts=True)
    if (cnt > 1).any():
        dup = np.flatnonzero(np.all(v == v[first[np.flatnonzero(cnt > 1)[0]]], axis=1))
        raise MeshError(f"repeated vertex: vertices {dup.tolist()} have the same coordinates")
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    tiny = np.flatnonzero(area <= area_tol * max(area.mean(), np.finfo(float).tiny))
    if tiny.size:
        raise MeshError(f"zero-area face {tiny[0]} (vertices {f[tiny[0]].tolist()}; {tiny.size} in all)")
    topo = Topology(f, len(v))
    edges, face_edge, counts = topo.edges, topo.face_edge, topo.counts
    if (counts == 1).any():
        e = edges[np.flatnonzero(counts == 1)[0]]
        raise MeshError(
            f"open mesh: boundary edge ({e[0]}, {e[1]}) belongs to one face "
            f"({int((counts == 1).sum())} boundary edges)"
        )
    if (counts > 2).any():
        e = edges[np.flatnonzero(counts > 2)[0]]
        raise MeshError(
            f"non-manifold edge ({e[0]}, {e[1]}) is shared by {counts[counts > 2][0]} faces"
        )
    # consistent orientation: each undirected edge must appear once as (i, j) and once as (j, i)
    wrong = np.flatnonzero(topo.forward != 1)
    if wrong.size:
        e = edges[wrong[0]]
        fa = np.flatnonzero((face_edge == wrong[0]).any(1))
        raise MeshError(
            f"inconsistent orientation: faces {fa.tolist()} traverse edge ({e[0]}, {e[1]}) "
            f"in the same direction ({wrong.size} such edges)"
        )
    pinched = _pinched_vertex(f, topo)
    if pinched is not None:
        raise MeshError(f"non-manifold vertex {pinched[0]}: its faces form {pinched[1]} separate fans "
                        "(surfaces touching at a point)")
    ncomp, labels = _components(len(v), edges)
    if ncomp != 1:
        sizes = np.bincount(labels)
        raise MeshError(
            f"mesh has {ncomp} connected components (sizes {sorted(sizes.tolist(), reverse=True)[:5]}); "
            "a droplet is one closed surface"
        )
    chi = len(v) - len(edges) + len(f)
    if chi != 2:
        raise MeshError(f"surface of genus {(2 - chi) // 2} (Euler characteristic {chi}, not 2): "
                        "a droplet is a topological sphere")
    return v, f, topo


def _pinched_vertex(f, topo):
    """``(vertex, fans)`` of the first vertex whose faces form more than one fan, or None.

    Corners (face, corner) of one vertex are joined across each edge they share; on a manifold
    surface the corners of every vertex form one component.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h = np.arange(f.size)
    eid = topo.face_edge.ravel()
    fwd = f.ravel() < np.roll(f, -1, axis=1).ravel()
    hf = np.empty(len(topo.edges), dtype=np.int64)
    hb = np.empty(len(topo.edges), dtype=np.int64)
    hf[eid[fwd]] = h[fwd]
    hb[eid[~fwd]] = h[~fwd]

    def nxt(x):
        return x - x % 3 + (x % 3 + 1) % 3

    a = np.concatenate([hf, nxt(hf)])           # half-edge h starts at corner h; its twin ends there
    b = np.concatenate([nxt(hb), hb])
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(f.size, f.size))
    n_comp, label = connected_components(g, directed=False)
    if n_comp == topo.n_vertices:
        return None
    vert = f.ravel()
    pairs = np.unique(np.column_stack([vert, label]), axis=0)
    fans = np.bincount(pairs[:, 0], minlength=topo.n_vertices)
    k = int(np.flatnonzero(fans > 1)[0])
    return k, int(fans[k])


def orient_outward(vertices, faces):
    """Flip all faces if the signed volume is negative.

    Returns
    -------
    faces : (m, 3) int64
    flipped : bool
    """
    if signed_volume(vertices, faces) < 0:
        return np.ascontiguousarray(faces[:, ::-1]), True
    return faces, False


@dataclass(frozen=True, eq=False)
class Mesh:
    """A closed triangulated surface.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Counter-clockwise seen from outside (positive signed volume).
    validate : bool
        Run :func:`validate_closed_surface` and orient outward.  Default True.
    meta : dict
        Free-form provenance (template parameters, source file, ...).

    Attributes
    ----------
    flipped : bool
        True when the faces were globally re-oriented on construction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    validate: bool = True
    meta: dict = field(default_factory=dict)
    flipped: bool = field(default=False, init=False)

    def __post_init__(self):
        v, f = _as_arrays(self.vertices, self.faces)
        flipped = False
        if self.validate:
            v, f, topo = _validate(v, f)
            f, flipped = orient_outward(v, f)
            if not flipped:
                self.__dict__["topology"] = topo    # the validation's connectivity, kept
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "flipped", flipped)

    @cached_property
    def topology(self) -> Topology:
        """Edges, wings and vertex rings of :attr:`faces` (computed once)."""
        return Topology(self.faces, self.n_vertices)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def volume(self) -> float:
        return signed_volume(self.vertices, self.faces)

    @property
    def radius(self) -> float:
        """Equivalent-volume radius R = (3V / 4 pi)^(1/3)."""
        return equivalent_radius(self.volume)
