"""relax.io.write_vtu writes through meshio: meshio and VTK read back exactly what was written; PVD collections."""
import numpy as np
import pytest

from relax.io import write_vtu


def _mesh():
    from shapes.templates import make_template

    t = make_template("icosahedron", n_vertices=642)
    return np.array(t.mesh.vertices), np.array(t.mesh.faces)


def test_round_trip_through_meshio_and_vtk(tmp_path):
    meshio = pytest.importorskip("meshio")
    v, f = _mesh()
    big = np.tile(v, (40, 1))[: 40 * len(v)]              # several zlib blocks
    data = {"H": v[:, 2], "flag": v[:, 0] > 0, "index": np.arange(len(v)), "vec": 2 * v,
            "f32": v[:, 1].astype(np.float32), "a <b> & 'c'": v[:, 0]}
    p = write_vtu(tmp_path / "m.vtu", v, f, data)
    m = meshio.read(p)
    assert np.array_equal(m.points, v) and np.array_equal(m.cells_dict["triangle"], f)
    for k, a in data.items():
        want = a.astype(np.float64) if a.dtype.kind == "f" or a.dtype == bool else a
        assert m.point_data[k].dtype == want.dtype and np.array_equal(m.point_data[k], want), k
    fb = np.tile(f, (40, 1))
    q = write_vtu(tmp_path / "big.vtu", big, fb, {"x": big[:, 0]})
    mb = meshio.read(q)
    assert np.array_equal(mb.points, big) and np.array_equal(mb.point_data["x"], big[:, 0])
    vtk_xml = pytest.importorskip("vtkmodules.vtkIOXML")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    r = vtk_xml.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(p))
    r.Update()
    g = r.GetOutput()
    assert g.GetNumberOfCells() == len(f)
    assert np.array_equal(vtk_to_numpy(g.GetPoints().GetData()), v)
    assert np.array_equal(vtk_to_numpy(g.GetPointData().GetArray("vec")), 2 * v)
    assert np.array_equal(vtk_to_numpy(g.GetCells().GetConnectivityArray()), f.ravel())


def test_checks(tmp_path):
    v, f = _mesh()
    p = write_vtu(tmp_path / "a.vtu", v, f)
    with pytest.raises(FileExistsError):
        write_vtu(p, v, f)
    write_vtu(p, v, f, overwrite=True)
    with pytest.raises(ValueError, match="rows"):
        write_vtu(tmp_path / "b.vtu", v, f, {"x": v[:-1, 0]})
    with pytest.raises(FileNotFoundError):
        write_vtu(tmp_path / "no" / "c.vtu", v, f)
    assert not [q for q in tmp_path.iterdir() if q.suffix == ".vtu" and q.name.startswith(".")]


def test_uncompressed_snapshot_files_and_collections(tmp_path):
    from relax.io import read_pvd, read_vtu, write_pvd

    v, f = _mesh()
    a = write_vtu(tmp_path / "a.vtu", v, f, {"H": v[:, 2]})
    b = write_vtu(tmp_path / "b.vtu", v, f, {"H": v[:, 2]}, compress=False)
    assert b.stat().st_size > 1.5 * a.stat().st_size
    for p in (a, b):
        vv, ff, pdata, fdata = read_vtu(p)
        assert np.array_equal(vv, v) and np.array_equal(ff, f) and np.array_equal(pdata["H"], v[:, 2])
        assert fdata == {}
    write_pvd(tmp_path / "s.pvd", [(0, "a.vtu"), (12, "b.vtu")])
    assert read_pvd(tmp_path / "s.pvd") == [(0.0, tmp_path / "a.vtu"), (12.0, tmp_path / "b.vtu")]


def test_connectivity_is_written_as_int32_and_read_back_as_int64(tmp_path):
    """The frames' triangles are Int32 in the file (a third smaller than Int64 at 2,562 vertices) and come back
    as the same int64 faces."""
    from relax.io import read_vtu, write_vtu

    v, f = _mesh()
    p = write_vtu(tmp_path / "a.vtu", v, f, {"H": np.zeros(len(v))}, compress=False)
    import re

    tags = re.findall(r"<DataArray[^>]*>", p.read_bytes().decode("latin-1"))
    conn = [t for t in tags if 'Name="connectivity"' in t]
    assert len(conn) == 1 and 'type="Int32"' in conn[0], tags
    v2, f2, _, _ = read_vtu(p)
    assert f2.dtype == np.int64 and np.array_equal(f2, f) and np.array_equal(v2, v)
