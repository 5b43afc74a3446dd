"""Connectivity of a triangle mesh, computed once per face array.

:class:`Topology` holds the connectivity that the other modules need from
``faces (m, 3) int64``: the unique edges, the edge of each face corner, the two faces and
opposite vertices ("wings") of each edge, the face across each edge, and the vertex-face and
vertex-vertex incidences (vertex rings) in CSR form.  Each piece is computed on first use and
kept; kernels still take raw arrays (pass them ``topology.edges``, ...).

Conventions (those of :mod:`relax.mesh.geometry`):

- half-edge ``h = 3 t + k`` runs from corner ``k`` of face ``t`` to corner ``k + 1 (mod 3)``;
- ``edges (e, 2)``: each undirected edge once as ``(i, j)``, ``i < j``, sorted by ``(i, j)``;
- ``face_edge (m, 3)``: index in ``edges`` of half-edge ``3 t + k`` (the edge joining corners
  ``k`` and ``k + 1``, opposite corner ``k + 2``);
- an edge ``(i, j)`` is traversed *forward* by the face that runs ``i -> j``.  On a closed,
  consistently oriented, edge-manifold mesh every edge has one forward and one backward face.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Topology"]


@dataclass(frozen=True, eq=False)
class Topology:
    """Connectivity of ``faces``; every attribute is computed once, when first asked for.

    Parameters
    ----------
    faces : (m, 3) int64
        Vertex indices (not validated: :class:`relax.mesh.Mesh` does that).  Kept as given.
    n_vertices : int, optional
        Number of vertices (default ``faces.max() + 1``); sets the length of the per-vertex arrays.
    """

    faces: np.ndarray
    n_vertices: int = None

    def __post_init__(self):
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        object.__setattr__(self, "faces", f)
        if self.n_vertices is None:
            object.__setattr__(self, "n_vertices", int(f.max()) + 1 if f.size else 0)

    # -- edges -------------------------------------------------------------------------------
    @cached_property
    def _edge_index(self):
        f = self.faces
        n = max(self.n_vertices, int(f.max()) + 1 if f.size else 0, 1)
        a = f.ravel()
        b = np.roll(f, -1, axis=1).ravel()
        key = np.minimum(a, b) * n + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        ks = key[order]
        new = np.ones(len(ks), dtype=bool)
        np.not_equal(ks[1:], ks[:-1], out=new[1:])
        eid = np.empty(len(ks), dtype=np.int64)
        eid[order] = np.cumsum(new) - 1
        uk = ks[new]
        edges = np.ascontiguousarray(np.column_stack([uk // n, uk % n]).astype(np.int64, copy=False))
        counts = np.diff(np.append(np.flatnonzero(new), len(ks))).astype(np.int64)
        return edges, np.ascontiguousarray(eid.reshape(f.shape)), counts, a < b

    @property
    def edges(self):
        """(e, 2) int64: unique undirected edges ``(i < j)``, sorted."""
        return self._edge_index[0]

    @property
    def face_edge(self):
        """(m, 3) int64: edge of each face joining corners ``k`` and ``k + 1``."""
        return self._edge_index[1]

    @cached_property
    def corner_edge(self):
        """(m, 3) int64: edge opposite corner ``k`` of each face (joining ``k + 1``, ``k + 2``)."""
        return np.ascontiguousarray(self.face_edge[:, [1, 2, 0]])

    @property
    def counts(self):
        """(e,) int64: number of faces using each edge (2 on a closed edge-manifold mesh)."""
        return self._edge_index[2]

    @cached_property
    def forward(self):
        """(e,) int64: number of faces traversing each edge ``(i, j)`` as ``i -> j``."""
        _, eid, _, fwd = self._edge_index
        return np.bincount(eid.ravel(), weights=fwd, minlength=len(self.edges)).astype(np.int64)

    @cached_property
    def is_closed_oriented(self):
        """Every edge has exactly two faces, one traversing it each way."""
        return bool(np.all(self.counts == 2) and np.all(self.forward == 1))

    @cached_property
    def _wing_data(self):
        if not self.is_closed_oriented:
            bad = int(np.count_nonzero((self.counts != 2) | (self.forward != 1)))
            raise ValueError("edge wings and face adjacency need a closed, consistently oriented edge-manifold "
                             f"mesh: {bad} edges are not shared by two faces running opposite ways")
        _, eid, _, fwd = self._edge_index
        f = self.faces
        h = np.arange(f.size)
        face = h // 3
        apex = np.roll(f, -2, axis=1).ravel()
        e = eid.ravel()
        edge_faces = np.empty((len(self.edges), 2), dtype=np.int64)
        wings = np.empty((len(self.edges), 2), dtype=np.int64)
        side = np.where(fwd, 0, 1)
        edge_faces[e, side] = face
        wings[e, side] = apex
        return np.ascontiguousarray(edge_faces), np.ascontiguousarray(wings)

    @property
    def edge_faces(self):
        """(e, 2) int64: the face traversing ``(i, j)`` as ``i -> j`` and the one traversing ``j -> i``.

        Raises ValueError unless the mesh is closed, consistently oriented and edge-manifold.
        """
        return self._wing_data[0]

    @property
    def wings(self):
        """(e, 2) int64: the vertex opposite each edge in the faces of :attr:`edge_faces`."""
        return self._wing_data[1]

    @cached_property
    def face_adjacency(self):
        """(m, 3) int64: the face across edge ``k`` (corners ``k``, ``k + 1``) of each face."""
        ef = self.edge_faces
        fe = self.face_edge
        t = np.arange(len(self.faces))[:, None]
        return np.ascontiguousarray(ef[fe, 0] + ef[fe, 1] - t)

    # -- vertices ----------------------------------------------------------------------------
    @cached_property
    def valence(self):
        """(n,) int64: number of edges at each vertex."""
        return np.bincount(self.edges.ravel(), minlength=self.n_vertices).astype(np.int64)

    @cached_property
    def vertex_faces(self):
        """Vertex-face incidence in CSR form: ``(indptr (n + 1,), faces (3m,))``, faces ascending."""
        corner_vertex = self.faces.ravel()
        order = np.argsort(corner_vertex, kind="stable")
        indptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(corner_vertex, minlength=self.n_vertices), out=indptr[1:])
        return indptr, (order // 3).astype(np.int64)

    @cached_property
    def vertex_ring(self):
        """Vertex neighbours in CSR form: ``(indptr (n + 1,), neighbours)``, neighbours ascending."""
        e = self.edges
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        order = np.lexsort((dst, src))
        indptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.n_vertices), out=indptr[1:])
        return indptr, dst[order].astype(np.int64)
