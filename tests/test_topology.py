"""Connectivity (relax.mesh.topology) against loops over the faces."""
import numpy as np
import pytest
import trimesh

from relax.mesh import Mesh
from relax.mesh.topology import Topology


@pytest.fixture(params=[1, 3])
def mesh(request):
    s = trimesh.creation.icosphere(request.param)
    rng = np.random.default_rng(request.param)
    v = np.array(s.vertices)
    f = np.array(s.faces, dtype=np.int64)
    perm = rng.permutation(len(v))              # scrambled numbering and face order
    f = np.argsort(perm)[f][rng.permutation(len(f))]
    return v[perm], np.ascontiguousarray(f)


def test_edges_face_edges_and_wings(mesh):
    v, f = mesh
    t = Topology(f, len(v))
    half = {}                                   # (tail, head) -> (face, apex)
    for k, (a, b, c) in enumerate(f):
        for i, j, apex in ((a, b, c), (b, c, a), (c, a, b)):
            half[int(i), int(j)] = (k, int(apex))
    ref = sorted({(min(i, j), max(i, j)) for i, j in half})
    assert t.edges.tolist() == [list(e) for e in ref] and t.edges.dtype == np.int64
    assert np.all(t.counts == 2) and np.all(t.forward == 1) and t.is_closed_oriented
    for k, face in enumerate(f):
        for c in range(3):
            i, j = face[c], face[(c + 1) % 3]
            assert tuple(t.edges[t.face_edge[k, c]]) == (min(i, j), max(i, j))
            assert t.corner_edge[k, (c + 2) % 3] == t.face_edge[k, c]
            assert t.face_adjacency[k, c] == half[int(j), int(i)][0]
    for e, (i, j) in enumerate(t.edges):
        assert tuple(t.edge_faces[e]) == (half[i, j][0], half[j, i][0])
        assert tuple(t.wings[e]) == (half[i, j][1], half[j, i][1])


def test_vertex_rings_and_faces(mesh):
    v, f = mesh
    t = Topology(f)
    ip, nb = t.vertex_ring
    fp, fs = t.vertex_faces
    for i in range(len(v)):
        around = np.flatnonzero((f == i).any(axis=1))
        assert fs[fp[i]:fp[i + 1]].tolist() == around.tolist()
        assert nb[ip[i]:ip[i + 1]].tolist() == sorted(set(f[around].ravel()) - {i})
    assert np.array_equal(t.valence, np.diff(ip))


def test_open_or_inconsistent_meshes_have_no_wings(mesh):
    v, f = mesh
    for bad in (f[1:], np.vstack([f[:1, ::-1], f[1:]])):
        t = Topology(bad, len(v))
        assert not t.is_closed_oriented
        with pytest.raises(ValueError, match="consistently oriented"):
            t.wings
        with pytest.raises(ValueError, match="consistently oriented"):
            t.face_adjacency


def test_mesh_keeps_the_topology_of_its_validation(mesh):
    v, f = mesh
    m = Mesh(v, f)
    assert m.topology is m.topology
    assert np.array_equal(m.topology.edges, Topology(m.faces).edges)
    flipped = Mesh(v, f[:, ::-1])
    assert flipped.flipped and np.array_equal(flipped.topology.face_edge, Topology(flipped.faces).face_edge)
