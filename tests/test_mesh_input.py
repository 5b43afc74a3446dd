"""Meshes from files: STL, OBJ, PLY, OFF, GLB through trimesh (VTU, VTK, MSH through meshio), coincident
vertices merged, bad surfaces refused in one line naming the element, inverted ones flipped and reported."""
import logging

import numpy as np
import pytest
import trimesh

from relax.io import read_mesh
from relax.mesh import Mesh, MeshError


@pytest.fixture(scope="module")
def ico():
    from shapes.templates import make_template

    return make_template("icosahedron", n_vertices=642)


def _stl(path, v, f):
    """A binary STL (float32, three vertices per facet, as every STL writer stores them)."""
    trimesh.Trimesh(v, f, process=False).export(path)
    return path


def test_stl_vertices_are_merged_to_the_template(tmp_path, ico):
    v, f = np.array(ico.mesh.vertices), np.array(ico.mesh.faces)
    p = _stl(tmp_path / "ico.stl", v, f)
    raw = trimesh.load(p, process=False)
    assert len(raw.vertices) == 3 * len(f)                   # the file repeats every corner
    m = read_mesh(p)
    assert m.n_vertices == len(v) and m.n_faces == len(f) and not m.flipped
    assert m.meta["merged_vertices"] == 3 * len(f) - len(v)
    # the same surface: every vertex within float32 rounding of a template vertex, same volume
    d = np.linalg.norm(m.vertices[:, None, :] - v[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-6
    assert m.volume == pytest.approx(Mesh(v, f).volume, rel=1e-6)


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb", "vtk", "vtu"])
def test_every_format_reads_the_same_surface(tmp_path, ico, fmt):
    v, f = np.array(ico.mesh.vertices), np.array(ico.mesh.faces)
    p = tmp_path / f"ico.{fmt}"
    if fmt in ("vtk", "vtu"):
        import meshio

        meshio.write(p, meshio.Mesh(v, [("triangle", f)]))
    else:
        trimesh.Trimesh(v, f, process=False).export(p)
    m = read_mesh(p)
    assert m.n_vertices == len(v) and m.n_faces == len(f)
    assert m.volume == pytest.approx(Mesh(v, f).volume, rel=1e-6)


def test_inverted_stl_is_flipped_and_reported(tmp_path, ico, caplog):
    v, f = np.array(ico.mesh.vertices), np.array(ico.mesh.faces)
    p = _stl(tmp_path / "inside_out.stl", v, f[:, ::-1])
    with caplog.at_level(logging.WARNING, logger="relax.io.meshio_io"):
        m = read_mesh(p)
    assert m.flipped and m.meta["flipped"] and m.volume > 0
    assert "flipped all faces" in caplog.text


def _glued(v, f, a, b):
    """Two copies of ``(v, f)``, the second's vertices ``b`` identified with the first's ``a`` (arrays)."""
    n = len(v)
    f2 = f + n
    for x, y in zip(a, b):
        f2[f2 == y + n] = x
    keep = np.setdiff1d(np.arange(2 * n), np.asarray(b) + n)
    remap = -np.ones(2 * n, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    return np.vstack([v, v])[keep], remap[np.vstack([f, f2])]


def _icosahedra_on_an_edge():
    """An icosahedron and its point reflection through the midpoint of edge (a, b): they share that edge."""
    o = trimesh.creation.icosphere(0)
    v, f = np.array(o.vertices), np.array(o.faces)
    a, b = f[0, 0], f[0, 1]
    vv, ff = _glued(v, f, [a, b], [b, a])
    n = len(v)
    vv[n:] = (v[a] + v[b]) - np.delete(v, [a, b], axis=0)   # the reflected copy's own vertices
    return vv, ff


def test_non_manifold_stl_is_refused_in_one_line(tmp_path):
    v, f = _icosahedra_on_an_edge()
    p = _stl(tmp_path / "glued.stl", v, f)
    with pytest.raises(MeshError) as e:
        read_mesh(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg
    assert "non-manifold edge" in msg and "shared by 4 faces" in msg


def test_surfaces_touching_at_a_vertex_and_a_torus_are_refused():
    s = trimesh.creation.icosphere(1)
    v, f = np.array(s.vertices), np.array(s.faces)
    top, bottom = int(np.argmax(v[:, 2])), int(np.argmin(v[:, 2]))
    vv, ff = _glued(v, f, [top], [bottom])
    n = len(v)
    vv[n:] = np.delete(v, bottom, axis=0) - v[bottom] + v[top]   # the second sphere sits on the first's top
    with pytest.raises(MeshError, match=rf"non-manifold vertex {top}: its faces form 2 separate fans"):
        Mesh(vv, ff)
    t = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(MeshError, match=r"genus 1 \(Euler characteristic 0"):
        Mesh(np.array(t.vertices), np.array(t.faces))


def test_degenerate_stl_names_the_face(tmp_path, ico):
    v, f = np.array(ico.mesh.vertices), np.array(ico.mesh.faces)
    v = v.copy()
    a, b, c = f[7]
    v[c] = v[a]                                 # face 7 collapses to an edge: merged, it repeats a vertex
    with pytest.raises(MeshError, match=r"degenerate face \d+ repeats a vertex") as e:
        read_mesh(_stl(tmp_path / "flat.stl", v, f))
    assert "\n" not in str(e.value)


def test_unreadable_file_is_one_line(tmp_path):
    p = tmp_path / "junk.stl"
    p.write_bytes(b"\x00\x01 not a mesh")
    with pytest.raises(MeshError, match="cannot read mesh|no triangles") as e:
        read_mesh(p)
    assert "\n" not in str(e.value)


def test_stl_of_the_template_relaxes_to_the_templates_energy(tmp_path, ico):
    """The icosahedron template as a float32 STL with repeated corners, with its defect file (each defect at
    its template vertex), relaxes to the template's own relaxed energy within 1e-6 (r 0.5, Gamma 3, Upsilon 4,
    642 vertices)."""
    from relax.mesh.defects import Defects, write_defects
    from relax.workflows.runner import RunConfig, run_relaxation

    v, f = np.array(ico.mesh.vertices), np.array(ico.mesh.faces)
    stl = _stl(tmp_path / "ico.stl", v, f)
    d = ico.defects
    write_defects(tmp_path / "ico_defects.csv", Defects(v[ico.defect_vertices], d.q, d.q_off, d.core))
    from relax.optimize import RelaxOptions

    # the mesh as read is the one relaxed (no refinement: the relaxer would re-snap the sinks to their
    # nominal directions, which the defect file, written at the template's vertices, does not carry)
    common = dict(r=0.5, gamma=3.0, upsilon=4.0, render=False, movie_frames=4, relax=RelaxOptions(refine=False))
    res_t, s_t = run_relaxation(RunConfig(out=str(tmp_path / "template"), shape="icosahedron", vertices=642,
                                          **common), handle_signals=False)
    res_m, s_m = run_relaxation(RunConfig(out=str(tmp_path / "stl"), mesh=str(stl),
                                          defects=str(tmp_path / "ico_defects.csv"), **common), handle_signals=False)
    assert s_t["status"] == s_m["status"] == "minimum"
    assert s_m["initial"]["E"] == pytest.approx(s_t["initial"]["E"], rel=1e-6)
    assert s_m["final"]["E"] == pytest.approx(s_t["final"]["E"], rel=1e-6)
    assert s_m["source"]["flipped"] is False
