"""Off-screen pictures of a surface coloured by a per-vertex field (pyvista).

No display is needed: pyvista renders off screen (EGL/OSMesa as VTK finds it).
"""
from __future__ import annotations

import os

import numpy as np

from ..stress.poisson import solve_stress
from shapes.defects import DEFAULT_CORE
from shapes.templates import make_template

__all__ = ["render_field", "render_sigma2", "to_polydata"]


def _quiet_vtk():
    try:
        import vtk

        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)
        vtk.vtkObject.GlobalWarningDisplayOff()
    except Exception:  # pragma: no cover - logging only
        pass


def to_polydata(vertices, faces, point_data=None):
    """A pyvista.PolyData of the triangle mesh with optional point data."""
    import pyvista as pv

    f = np.asarray(faces, dtype=np.int64)
    cells = np.column_stack([np.full(len(f), 3, dtype=np.int64), f]).ravel()
    poly = pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)
    for k, a in (point_data or {}).items():
        poly.point_data[k] = np.asarray(a)
    return poly


def render_field(path, vertices, faces, values, *, label="", title=None, cmap="viridis", clim=None,
                 view="iso", window_size=(900, 800), overwrite=False, log_scale=False):
    """Write a PNG of the surface coloured by ``values``.

    Parameters
    ----------
    path : path-like
        Output PNG (refuses to overwrite unless ``overwrite``).
    vertices : (n, 3) float64
    faces : (m, 3) int64
    values : (n,) float64
        Per-vertex field.
    label : str
        Colour-bar title (include units).  VTK's default font has no Greek
        letters: write ``sigma^2``, not the symbol.
    view : {"iso", "top", "side"}
    """
    import pyvista as pv

    _quiet_vtk()
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"refusing to overwrite existing file {path}")
    vals = np.asarray(values, dtype=np.float64)
    if vals.shape != (len(vertices),):
        raise ValueError(f"values must have shape ({len(vertices)},), got {vals.shape}")
    poly = to_polydata(vertices, faces, {label or "value": vals})
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    pl.set_background("white")
    pl.add_mesh(poly, scalars=label or "value", cmap=cmap, clim=clim, smooth_shading=True, log_scale=log_scale,
                scalar_bar_args={"title": label, "color": "black", "vertical": False,
                                 "position_x": 0.2, "position_y": 0.04, "width": 0.6, "height": 0.08,
                                 "title_font_size": 18, "label_font_size": 15, "fmt": "%.2g"})
    if title:
        pl.add_text(title, font_size=14, color="black")
    if view == "top":
        pl.view_xy()
    elif view == "side":
        pl.view_xz()
    else:
        pl.camera_position = "iso"
    tmp = path + ".tmp.png"
    pl.screenshot(tmp)
    pl.close()
    os.replace(tmp, path)
    return path


def render_sigma2(path, name, n_vertices, *, core=DEFAULT_CORE, overwrite=False):
    """Write a PNG of sigma^2 on a template at the optimal screening flux (the paper's Fig. 2a-c).

    Parameters
    ----------
    path : path-like
        Output PNG (refuses to overwrite unless ``overwrite``).
    name : {"sphere", "icosahedron", "platelet"}
    n_vertices : int
        Template resolution.
    core : float
        Defect core size in units of R.

    Returns
    -------
    relax.stress.StressResult
        The stress that was drawn.
    """
    t = make_template(name, n_vertices=n_vertices, core=core)
    v, f = t.mesh.vertices, t.mesh.faces
    res = solve_stress(v, f, t.defects, t.defect_vertices)
    s2 = res.sigma**2
    render_field(path, v, f, s2, label="sigma^2 (dimensionless, log scale)",
                 title=f"{name}: sigma^2 at Phi* = {res.phi:.3f}, core r0 = {core} R", cmap="inferno",
                 clim=(s2.max() * 1e-4, s2.max()), log_scale=True, overwrite=overwrite)
    return res
