"""Reading and writing meshes and results.

- :func:`read_mesh` reads any surface meshio understands (.msh, .vtu, .vtk,
  .ply, .obj, .stl, ...), keeps its triangles and validates the surface
  (:class:`relax.mesh.Mesh`).  The authors' Gmsh 2.2 files read as they are.
- :func:`write_vtu` writes a mesh with point data for ParaView / pyvista (VTK XML written
  here, zlib-compressed binary as meshio writes it: importing meshio costs 0.1-0.4 s, more than
  the files of a run).
- :func:`write_pvd` writes a ParaView collection of snapshots.
- :func:`atomic_write_text` / :func:`write_json` write through a temporary
  file and ``os.replace``, so a failing run never leaves a truncated file, and
  they refuse to overwrite unless asked.
"""
from __future__ import annotations

import json
import logging
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..mesh.base import Mesh, MeshError
from ..mesh.measures import as_mesh_arrays

__all__ = ["read_mesh", "write_vtu", "write_pvd", "atomic_write_text", "write_json", "MeshError"]

log = logging.getLogger(__name__)


def read_mesh(path, validate=True) -> Mesh:
    """Read a closed triangle surface.

    Parameters
    ----------
    path : str or path-like
    validate : bool
        Check the surface (default); a globally inverted orientation is
        flipped and logged, anything else wrong raises :class:`MeshError`.

    Returns
    -------
    Mesh
        ``meta`` holds ``source`` and ``flipped``.
    """
    import meshio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"mesh file not found: {path}")
    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises many types
        raise MeshError(f"cannot read mesh {path}: {exc}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    others = sorted({c.type for c in m.cells if c.type not in ("triangle", "vertex", "line")})
    if others:
        raise MeshError(f"{path}: only triangle surfaces are supported, found cells of type {others}")
    if not tris:
        raise MeshError(f"{path}: no triangles in the file")
    faces = np.concatenate(tris).astype(np.int64)
    pts = np.asarray(m.points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise MeshError(f"{path}: points must be 3-D, got shape {pts.shape}")
    if pts.shape[1] == 2:
        raise MeshError(f"{path}: points are 2-D; a droplet surface needs 3-D coordinates")
    mesh = Mesh(pts, faces, validate=validate, meta={"source": path})
    if mesh.flipped:
        log.warning("%s: faces were inward-oriented; flipped all faces (signed volume now positive)", path)
    mesh.meta["flipped"] = mesh.flipped
    return mesh


def _check_new(path, overwrite):
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"refusing to overwrite existing file {p}")
    if not p.parent.exists():
        raise FileNotFoundError(f"output folder does not exist: {p.parent}")
    return p


@contextmanager
def _replacing(p, suffix):
    """A temporary file beside ``p`` to write; it replaces ``p`` if the block ends without error.

    On any error (or interruption) the temporary file is removed and ``p`` is left as it was.
    """
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text, overwrite=False):
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    p = _check_new(path, overwrite)
    with _replacing(p, ".tmp") as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return p


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None if np.isnan(x) else (1e308 if x > 0 else -1e308)
    return x


def to_json(obj, indent=2) -> str:
    """JSON text of nested dicts/lists with numpy scalars and arrays converted."""
    return json.dumps(_jsonable(obj), indent=indent)


def write_json(path, obj, overwrite=False):
    """Atomically write ``obj`` as JSON (numpy types converted)."""
    return atomic_write_text(path, to_json(obj) + "\n", overwrite=overwrite)


_VTK_TYPES = {"f4": "Float32", "f8": "Float64", "i1": "Int8", "i2": "Int16", "i4": "Int32", "i8": "Int64",
              "u1": "UInt8", "u2": "UInt16", "u4": "UInt32", "u8": "UInt64"}


def _vtk_data_array(name, a, attrs=""):
    """One ``<DataArray>`` in VTK's compressed binary format: a UInt64 header (number of blocks,
    block size, last block size, compressed sizes) and the zlib blocks, each part base64-encoded."""
    import base64
    import zlib

    a = np.ascontiguousarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    kind = f"{a.dtype.kind}{a.dtype.itemsize}"
    if kind not in _VTK_TYPES:
        raise ValueError(f"point data {name!r}: dtype {a.dtype} has no VTK type")
    raw = a.tobytes()
    block = 32768
    chunks = [raw[i:i + block] for i in range(0, len(raw), block)] or [b""]
    packed = [zlib.compress(c, 1) for c in chunks]     # level 1: 3x faster than the default, files ~2 % larger
    header = np.array([len(chunks), block, len(chunks[-1])] + [len(c) for c in packed], dtype="<u8")
    comps = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""
    text = base64.b64encode(header.tobytes()).decode() + base64.b64encode(b"".join(packed)).decode()
    return f'<DataArray type="{_VTK_TYPES[kind]}" Name="{name}"{comps}{attrs} format="binary">{text}</DataArray>'


def write_vtu(path, vertices, faces, point_data=None, overwrite=False):
    """Write a triangle mesh as VTK XML unstructured grid (.vtu).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    point_data : dict of str -> (n,) or (n, k) array
        Floating-point and boolean arrays are written as Float64, integers as they are.
    """
    from html import escape          # (xml.sax.saxutils pulls in urllib.request)

    p = _check_new(path, overwrite)
    v, f = as_mesh_arrays(vertices, faces)
    arrays = []
    for k, a in (point_data or {}).items():
        a = np.asarray(a)
        if a.shape[0] != len(v):
            raise ValueError(f"point data {k!r} has {a.shape[0]} rows, mesh has {len(v)} vertices")
        if a.ndim not in (1, 2):
            raise ValueError(f"point data {k!r} must be (n,) or (n, k), got shape {a.shape}")
        a = a.astype(np.float64) if a.dtype.kind == "f" or a.dtype == bool else a
        arrays.append(_vtk_data_array(escape(str(k), quote=True), a))
    parts = [
        '<?xml version="1.0"?>',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64" '
        'compressor="vtkZLibDataCompressor">',
        "<UnstructuredGrid>",
        f'<Piece NumberOfPoints="{len(v)}" NumberOfCells="{len(f)}">',
        "<Points>", _vtk_data_array("Points", v), "</Points>",
        "<Cells>",
        _vtk_data_array("connectivity", f.ravel()),
        _vtk_data_array("offsets", np.arange(3, 3 * len(f) + 1, 3, dtype=np.int64)),
        _vtk_data_array("types", np.full(len(f), 5, dtype=np.uint8)),        # VTK_TRIANGLE
        "</Cells>",
        "<PointData>", *arrays, "</PointData>",
        "</Piece>", "</UnstructuredGrid>", "</VTKFile>", "",
    ]
    with _replacing(p, ".vtu") as tmp:
        with open(tmp, "w", encoding="ascii") as fh:
            fh.write("\n".join(parts))
    return p


def write_pvd(path, entries, overwrite=True):
    """Write a ParaView collection file.

    Parameters
    ----------
    entries : list of (time, relative_file_name)
    """
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{float(t):.12g}" group="" part="0" file="{name}"/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return atomic_write_text(path, "\n".join(lines), overwrite=overwrite)
