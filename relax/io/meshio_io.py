"""Reading and writing meshes and results.

- :func:`read_mesh` reads a closed triangle surface: STL, OBJ, PLY, OFF, GLB/glTF through
  trimesh (:data:`TRIMESH_FORMATS`; coincident vertices, as STL repeats every corner, are
  merged and counted), everything else meshio reads (.vtu, .vtk, .msh, ...) through meshio; the
  surface is validated (:class:`relax.mesh.Mesh`).  The authors' Gmsh 2.2 files read as they are.
- :func:`write_vtu` writes a mesh with point data for ParaView / pyvista through meshio (which
  writes no field data); :func:`read_vtu` reads one back as arrays, field data included.
- :func:`write_pvd` writes a ParaView collection of snapshots (a time series; meshio has no
  collection format), :func:`read_pvd` lists one.
- :func:`atomic_write_text` / :func:`write_json` write through a temporary
  file and ``os.replace``, so a failing run never leaves a truncated file, and
  they refuse to overwrite unless asked.
"""
from __future__ import annotations

import json
import logging
import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..mesh.base import Mesh, MeshError
from ..mesh.measures import as_mesh_arrays

__all__ = ["read_mesh", "write_vtu", "read_vtu", "write_pvd", "read_pvd", "atomic_write_text", "write_json",
           "MeshError", "TRIMESH_FORMATS"]

log = logging.getLogger(__name__)

#: file suffixes read through trimesh (the rest through meshio)
TRIMESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")

#: coincident vertices of a trimesh-read file are merged within this fraction of the mesh's extent
MERGE_TOL = 1e-9


def _read_trimesh(path):
    """``(points (n, 3), faces (m, 3), merged)`` of a file trimesh reads, coincident vertices merged."""
    import trimesh

    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types
        raise MeshError(f"cannot read mesh {path}: {' '.join(str(exc).split()) or type(exc).__name__}") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise MeshError(f"{path}: no triangles in the file")
    n0 = len(m.vertices)
    extent = float(np.ptp(m.vertices, axis=0).max()) if n0 else 0.0
    if not np.isfinite(extent):
        raise MeshError(f"{path}: non-finite coordinates")
    digits = int(np.floor(-np.log10(MERGE_TOL * extent))) if extent > 0 else None
    m.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=digits)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), n0 - len(m.vertices)


def _read_meshio(path):
    """``(points (n, 3), faces (m, 3), 0)`` of a file meshio reads."""
    import meshio

    try:
        m = meshio.read(path)
    except (Exception, SystemExit) as exc:  # meshio raises many types, and exits on some files
        raise MeshError(f"cannot read mesh {path}: {' '.join(str(exc).split()) or type(exc).__name__}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    others = sorted({c.type for c in m.cells if c.type not in ("triangle", "vertex", "line")})
    if others:
        raise MeshError(f"{path}: only triangle surfaces are supported, found cells of type {others}")
    if not tris:
        raise MeshError(f"{path}: no triangles in the file")
    pts = np.asarray(m.points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise MeshError(f"{path}: points must be 3-D, got shape {pts.shape}")
    if pts.shape[1] == 2:
        raise MeshError(f"{path}: points are 2-D; a droplet surface needs 3-D coordinates")
    return pts, np.concatenate(tris).astype(np.int64), 0


def read_mesh(path, validate=True) -> Mesh:
    """Read a closed triangle surface.

    Parameters
    ----------
    path : str or path-like
        STL, OBJ, PLY, OFF, GLB/glTF (trimesh) or any format meshio reads (.vtu, .vtk, .msh, ...).
    validate : bool
        Check the surface (default); a globally inverted orientation is
        flipped and logged, anything else wrong raises :class:`MeshError` (one line, naming
        the file and the offending element).

    Returns
    -------
    Mesh
        ``meta`` holds ``source``, ``flipped`` and ``merged_vertices`` (coincident vertices
        merged, trimesh formats).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"mesh file not found: {path}")
    reader = _read_trimesh if path.lower().endswith(TRIMESH_FORMATS) else _read_meshio
    pts, faces, merged = reader(path)
    try:
        mesh = Mesh(pts, faces, validate=validate, meta={"source": path})
    except MeshError as exc:
        raise MeshError(f"{path}: {exc}") from None
    if merged:
        log.info("%s: merged %d coincident vertices (%d left)", path, merged, mesh.n_vertices)
    if mesh.flipped:
        log.warning("%s: faces were inward-oriented; flipped all faces (signed volume now positive)", path)
    mesh.meta["flipped"] = mesh.flipped
    mesh.meta["merged_vertices"] = int(merged)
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


def _data_arrays(n, data):
    from html import escape          # (xml.sax.saxutils pulls in urllib.request)

    out = {}
    for k, a in (data or {}).items():
        a = np.asarray(a)
        if a.shape[0] != n:
            raise ValueError(f"point data {k!r} has {a.shape[0]} rows, mesh has {n} vertices")
        if a.ndim not in (1, 2):
            raise ValueError(f"point data {k!r} must be (n,) or (n, k), got shape {a.shape}")
        if a.dtype.kind not in "biuf":
            raise ValueError(f"point data {k!r}: dtype {a.dtype} has no VTK type")
        # meshio writes names into the XML unescaped
        out[escape(str(k), quote=True)] = np.ascontiguousarray(a.astype(np.float64) if a.dtype.kind in "fb" else a)
    return out


def write_vtu(path, vertices, faces, point_data=None, overwrite=False, *, compress=True):
    """Write a triangle mesh as a VTK XML unstructured grid (.vtu), through meshio.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    point_data : dict of str -> (n,) or (n, k) array
        Floating-point and boolean arrays are written as Float64, integers as they are.
    compress : bool
        zlib-compressed binary (default; about a third of the size) or raw binary, 3-10x faster
        to write (the snapshots of a run).

    The connectivity is written as Int32 (any mesh below 2³¹ vertices; VTK's own default): a 40,962-vertex
    frame is 4.4 MB instead of 6.1 and is written in half the time. :func:`read_vtu` gives int64 faces.
    """
    import meshio

    p = _check_new(path, overwrite)
    v, f = as_mesh_arrays(vertices, faces)
    if len(v) < 2 ** 31:
        f = f.astype(np.int32)
    mesh = meshio.Mesh(v, [("triangle", f)], point_data=_data_arrays(len(v), point_data))
    with _replacing(p, ".vtu") as tmp:
        meshio.write(tmp, mesh, file_format="vtu", compression="zlib" if compress else None)
    return p


def read_vtu(path):
    """A triangle mesh written by :func:`write_vtu` (or any .vtu/.vtk of triangles).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    point_data : dict of str -> ndarray
    field_data : dict of str -> ndarray
    """
    import meshio

    try:
        m = meshio.read(os.fspath(path))
    except (Exception, SystemExit) as exc:  # meshio raises many types, and exits on some files
        raise MeshError(f"cannot read {path}: {' '.join(str(exc).split()) or type(exc).__name__}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    if not tris:
        raise MeshError(f"{path}: no triangles in the file")
    return (np.asarray(m.points, dtype=np.float64), np.concatenate(tris).astype(np.int64),
            {k: np.asarray(a) for k, a in m.point_data.items()}, {k: np.asarray(a) for k, a in m.field_data.items()})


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


def read_pvd(path):
    """The data sets of a ParaView collection: list of ``(timestep, Path of the file)``, in file order
    (paths relative to the collection's folder resolved)."""
    p = Path(path)
    text = p.read_text()
    out = []
    for tag in re.findall(r"<DataSet\b[^>]*>", text):
        t = re.search(r'timestep="([^"]*)"', tag)
        f = re.search(r'file="([^"]*)"', tag)
        if f is None:
            continue
        out.append((float(t.group(1)) if t and t.group(1) else float(len(out)), p.parent / f.group(1)))
    return out

