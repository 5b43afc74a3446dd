"""Mesh validation: every bad-input path gives a clear MeshError."""
import numpy as np
import pytest
import trimesh

from relax.mesh import Mesh, MeshError, signed_volume
from relax.io import read_mesh, write_vtu


@pytest.fixture
def ico():
    s = trimesh.creation.icosphere(2)
    return np.array(s.vertices), np.array(s.faces, dtype=np.int64)


def test_good_mesh_passes_and_is_outward(ico):
    v, f = ico
    m = Mesh(v, f)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert not m.flipped
    assert m.volume > 0
    assert m.radius == pytest.approx(np.cbrt(3 * signed_volume(v, f) / (4 * np.pi)))


def test_inverted_orientation_is_flipped_and_reported(ico):
    v, f = ico
    m = Mesh(v, f[:, ::-1])
    assert m.flipped
    assert m.volume == pytest.approx(signed_volume(v, f))


@pytest.mark.parametrize(
    "case, message",
    [
        ("open", "open mesh"),
        ("nonmanifold", "non-manifold edge"),
        ("two_components", "2 connected components"),
        ("nan", "non-finite coordinates at vertex 5"),
        ("degenerate", "zero-area face"),
        ("repeated_corner", "repeats a vertex"),
        ("inconsistent", "inconsistent orientation"),
        ("unused", "unused vertex"),
        ("duplicate_vertex", "repeated vertex"),
        ("index_range", "out of range"),
        ("shape", r"shape \(m, 3\)"),
    ],
)
def test_bad_meshes_raise_named_errors(ico, case, message):
    v, f = ico
    v = v.copy()
    f = f.copy()
    if case == "open":
        f = f[1:]
    elif case == "nonmanifold":
        # a closed tetrahedron glued to the sphere along one of its edges (a, b)
        a, b = f[0, 0], f[0, 1]
        c, d = len(v), len(v) + 1
        v = np.vstack([v, [[3.0, 3.0, 3.0], [3.0, -3.0, 2.0]]])
        f = np.vstack([f, [[a, b, c], [b, a, d], [a, c, d], [b, d, c]]])
    elif case == "two_components":
        v = np.vstack([v, v + 5.0])
        f = np.vstack([f, f + len(ico[0])])
    elif case == "nan":
        v[5, 1] = np.nan
    elif case == "degenerate":
        a, b, c = f[0]
        v[c] = 0.5 * (v[a] + v[b])
    elif case == "repeated_corner":
        f[0, 2] = f[0, 1]
    elif case == "inconsistent":
        f[3] = f[3, ::-1]
    elif case == "unused":
        v = np.vstack([v, [[9.0, 9.0, 9.0]]])
    elif case == "duplicate_vertex":
        v = np.vstack([v, v[:1]])
        f[f == 0] = len(v) - 1
        # now vertex 0 is unused; duplicate check must come first for the message
        f[0] = [0, f[0, 1], f[0, 2]]
    elif case == "index_range":
        f[2, 1] = len(v) + 3
    elif case == "shape":
        f = f[:, :2]
    with pytest.raises(MeshError, match=message):
        Mesh(v, f)


def test_read_mesh_roundtrip_and_errors(tmp_path, ico):
    v, f = ico
    p = tmp_path / "s.vtu"
    write_vtu(p, v, f, {"x": v[:, 0]})
    m = read_mesh(p)
    assert np.allclose(m.vertices, v) and m.n_faces == len(f)
    with pytest.raises(FileExistsError):
        write_vtu(p, v, f)
    with pytest.raises(MeshError, match="not found"):
        read_mesh(tmp_path / "missing.msh")
    open_path = tmp_path / "open.stl"
    trimesh.Trimesh(v, f[1:], process=False).export(open_path)
    with pytest.raises(MeshError, match="open mesh"):
        read_mesh(open_path)
