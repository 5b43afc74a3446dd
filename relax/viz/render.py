"""Off-screen pictures of a surface coloured by a per-vertex field.

No display is needed: VTK renders off screen (EGL or OSMesa, whichever it finds).  One render
window is made per process, on the first picture, and reused by every later one (a new window
costs a new GL context and new shaders, several times the cost of a picture).

The pictures are drawn with VTK's own modules, the ones pyvista drives, with pyvista's look
(light kit, smooth shading, horizontal colour bar, title top left, isometric camera); pyvista
itself is not imported, because ``import pyvista.plotting`` loads matplotlib's pyplot and the
full VTK wrapping, over a second, which is more than the picture.  :func:`to_polydata` still
gives a :class:`pyvista.PolyData` for interactive use.
"""
from __future__ import annotations

import atexit
import os

import numpy as np

__all__ = ["render_field", "render_sigma2", "to_polydata", "close_renderer"]


def to_polydata(vertices, faces, point_data=None):
    """A pyvista.PolyData of the triangle mesh with optional point data."""
    import pyvista as pv

    f = np.asarray(faces, dtype=np.int64)
    cells = np.column_stack([np.full(len(f), 3, dtype=np.int64), f]).ravel()
    poly = pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)
    for k, a in (point_data or {}).items():
        poly.point_data[k] = np.asarray(a)
    return poly


class _Renderer:
    """One off-screen VTK render window and renderer, reused for every picture of the process."""

    def __init__(self):
        from vtkmodules import vtkRenderingFreeType, vtkRenderingOpenGL2  # noqa: F401  (register factories)
        from vtkmodules.vtkCommonCore import vtkLogger, vtkObject
        from vtkmodules.vtkRenderingCore import vtkLightKit, vtkRenderer, vtkRenderWindow

        vtkObject.GlobalWarningDisplayOff()
        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
        self.window = vtkRenderWindow()
        self.window.SetOffScreenRendering(1)
        self.window.SetMultiSamples(0)          # no anti-aliasing: MSAA or FXAA cost 0.3 s a picture on a software GL
        self.renderer = vtkRenderer()
        self.renderer.SetBackground(1.0, 1.0, 1.0)
        self.renderer.AutomaticLightCreationOff()
        vtkLightKit().AddLightsToRenderer(self.renderer)
        self.window.AddRenderer(self.renderer)
        self.pictures = 0

    def close(self):
        self.renderer.RemoveAllViewProps()
        self.window.Finalize()

    def picture(self, path, vertices, faces, values, *, label, title, cmap, clim, view, window_size, log_scale):
        from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
        from vtkmodules.vtkCommonCore import vtkLookupTable, vtkPoints
        from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
        from vtkmodules.vtkFiltersCore import vtkPolyDataNormals
        from vtkmodules.vtkIOImage import vtkPNGWriter
        from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor
        from vtkmodules.vtkRenderingCore import vtkActor, vtkPolyDataMapper, vtkTextActor, vtkWindowToImageFilter

        from .colormaps import lookup_table

        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        vals = np.ascontiguousarray(values, dtype=np.float64)
        pts = vtkPoints()
        pts.SetData(numpy_to_vtk(v, deep=True))
        cells = vtkCellArray()
        cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(f) + 1, 3, dtype=np.int64), deep=True),
                      numpy_to_vtkIdTypeArray(f.ravel(), deep=True))
        poly = vtkPolyData()
        poly.SetPoints(pts)
        poly.SetPolys(cells)
        scal = numpy_to_vtk(vals, deep=True)
        scal.SetName(label or "value")
        poly.GetPointData().SetScalars(scal)
        normals = vtkPolyDataNormals()           # smooth shading: point normals, no feature splitting
        normals.SetInputData(poly)
        normals.ComputePointNormalsOn()
        normals.ComputeCellNormalsOff()
        normals.SplittingOff()
        normals.ConsistencyOff()
        normals.AutoOrientNormalsOff()

        finite = vals[np.isfinite(vals)]
        if clim is None:
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            if log_scale:
                pos = finite[finite > 0]
                lo = float(pos.min()) if pos.size else 1e-12
        else:
            lo, hi = float(clim[0]), float(clim[1])
        if hi <= lo:
            hi = lo + (abs(lo) * 1e-6 or 1e-12)
        lut = vtkLookupTable()
        table = lookup_table(cmap)
        lut.SetNumberOfTableValues(len(table))
        for i, (r, g, b) in enumerate(table / 255.0):
            lut.SetTableValue(i, r, g, b, 1.0)
        if log_scale:
            lut.SetScaleToLog10()
        lut.SetRange(lo, hi)
        lut.SetNanColor(0.5, 0.5, 0.5, 1.0)
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(normals.GetOutputPort())
        mapper.SetLookupTable(lut)
        mapper.UseLookupTableScalarRangeOn()
        mapper.SetScalarModeToUsePointData()
        mapper.SetInterpolateScalarsBeforeMapping(True)
        actor = vtkActor()
        actor.SetMapper(mapper)
        prop = actor.GetProperty()
        prop.SetInterpolationToPhong()
        prop.SetAmbient(0.0)
        prop.SetDiffuse(1.0)
        prop.SetSpecular(0.0)

        bar = vtkScalarBarActor()
        bar.SetLookupTable(lut)
        bar.SetTitle(label)
        bar.SetOrientationToHorizontal()
        bar.SetPosition(0.2, 0.04)
        bar.SetWidth(0.6)
        bar.SetHeight(0.08)
        bar.SetLabelFormat("%.2g")
        bar.SetNumberOfLabels(5)
        bar.SetUnconstrainedFontSize(True)
        bar.SetAnnotationTextScaling(False)
        bar.SetDrawFrame(False)
        for tp, size in ((bar.GetTitleTextProperty(), 18), (bar.GetLabelTextProperty(), 15)):
            tp.SetColor(0.0, 0.0, 0.0)
            tp.SetFontSize(size)
            tp.SetFontFamilyToArial()
            tp.ShadowOff()
            tp.BoldOff()
            tp.ItalicOff()
        bar.GetTitleTextProperty().SetJustificationToCentered()

        ren = self.renderer
        ren.RemoveAllViewProps()
        ren.AddActor(actor)
        ren.AddViewProp(bar)
        if title:
            text = vtkTextActor()
            text.SetInput(title)
            text.SetDisplayPosition(6, int(window_size[1]) - 40)
            tp = text.GetTextProperty()
            tp.SetColor(0.0, 0.0, 0.0)
            tp.SetFontSize(28)
            tp.SetFontFamilyToArial()
            ren.AddViewProp(text)
        self.window.SetSize(int(window_size[0]), int(window_size[1]))

        cam = ren.GetActiveCamera()
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        direction, up = {"top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
                         "side": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0))}.get(view, ((1.0, 1.0, 1.0), (0.0, 0.0, 1.0)))
        cam.SetFocalPoint(*c)
        cam.SetPosition(*(c + np.asarray(direction)))
        cam.SetViewUp(*up)
        ren.ResetCamera()

        self.window.Render()
        grab = vtkWindowToImageFilter()
        grab.SetInput(self.window)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.ShouldRerenderOff()
        grab.Update()
        writer = vtkPNGWriter()
        writer.SetCompressionLevel(1)
        tmp = path + ".tmp.png"
        writer.SetFileName(tmp)
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()
        ren.RemoveAllViewProps()
        if not os.path.isfile(tmp) or os.path.getsize(tmp) == 0:
            raise RuntimeError(f"VTK wrote no image to {tmp}")
        os.replace(tmp, path)
        self.pictures += 1
        return path


_RENDERER: list = []


def _renderer() -> _Renderer:
    if not _RENDERER:
        _RENDERER.append(_Renderer())
    return _RENDERER[0]


@atexit.register
def close_renderer():
    """Release the process's render window (done at exit; the next picture makes a new one)."""
    while _RENDERER:
        _RENDERER.pop().close()


def render_field(path, vertices, faces, values, *, label="", title=None, cmap="viridis", clim=None,
                 view="iso", window_size=(900, 800), overwrite=False, log_scale=False):
    """Write a PNG of the surface coloured by ``values``.

    Parameters
    ----------
    path : path-like
        Output PNG (refuses to overwrite unless ``overwrite``); written through a temporary file.
    vertices : (n, 3) float64
    faces : (m, 3) int64
    values : (n,) float64
        Per-vertex field.
    label : str
        Colour-bar title (include units).  VTK's default font has no Greek
        letters: write ``sigma^2``, not the symbol.
    title : str, optional
        Text at the top left.
    cmap : str
        Colour map name (matplotlib's names; viridis, inferno and coolwarm need no matplotlib).
    clim : (float, float), optional
        Colour range (default: the data's).
    view : {"iso", "top", "side"}
    window_size : (int, int)
        Pixels.
    log_scale : bool
        Logarithmic colour scale (``clim`` then > 0).

    Returns
    -------
    str
        ``path``.
    """
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"refusing to overwrite existing file {path}")
    vals = np.asarray(values, dtype=np.float64)
    if vals.shape != (len(vertices),):
        raise ValueError(f"values must have shape ({len(vertices)},), got {vals.shape}")
    if view not in ("iso", "top", "side"):
        raise ValueError(f"view must be 'iso', 'top' or 'side', got {view!r}")
    if log_scale and clim is not None and not (0 < clim[0] < clim[1]):
        raise ValueError(f"log_scale needs 0 < clim[0] < clim[1], got {clim}")
    return _renderer().picture(path, vertices, faces, vals, label=label, title=title, cmap=cmap, clim=clim,
                               view=view, window_size=window_size, log_scale=log_scale)


def render_sigma2(path, name, n_vertices, *, core=None, overwrite=False):
    """Write a PNG of sigma^2 on a template at the optimal screening flux (the paper's Fig. 2a-c).

    Parameters
    ----------
    path : path-like
        Output PNG (refuses to overwrite unless ``overwrite``).
    name : {"sphere", "icosahedron", "platelet"}
    n_vertices : int
        Template resolution.
    core : float, optional
        Defect core size in units of R (default :data:`shapes.names.DEFAULT_CORE`).

    Returns
    -------
    relax.stress.StressResult
        The stress that was drawn.
    """
    from shapes.names import DEFAULT_CORE
    from shapes.templates import make_template

    from ..stress import solve_stress

    core = DEFAULT_CORE if core is None else core
    t = make_template(name, n_vertices=n_vertices, core=core)
    v, f, defects, dv = t.arrays()
    res = solve_stress(v, f, defects, dv)
    s2 = res.sigma**2
    render_field(path, v, f, s2, label="sigma^2 (dimensionless, log scale)",
                 title=f"{name}: sigma^2 at Phi* = {res.phi:.3f}, core r0 = {core} R", cmap="inferno",
                 clim=(s2.max() * 1e-4, s2.max()), log_scale=True, overwrite=overwrite)
    return res
