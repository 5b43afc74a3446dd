"""Off-screen pictures and movies of a surface coloured by a per-vertex field, drawn by pyvista.

pyvista (and with it VTK and matplotlib) is imported only when a picture is made.  One
``pyvista.Plotter(off_screen=True)`` is made per process, on the first picture, and reused by
every later one (a new render window costs a new GL context and new shaders, several times the
cost of a picture).  The look: white background, light kit, smooth shading, the field through a
matplotlib colour map, a horizontal colour bar at the bottom, the title top left, an isometric
camera.

No display is needed.  On a machine without one (``DISPLAY`` unset) VTK is pointed at EGL, or
at OSMesa when only that is installed (:func:`headless_window`), before the first window is
made, so that it does not try an X server first (which prints "bad X server connection").

Movies (:func:`write_movie`) are the frames of a series drawn with one camera and one colour
range, each titled, written as GIF through imageio (or MP4 when imageio-ffmpeg is installed).
"""
from __future__ import annotations

import atexit
import ctypes.util
import os

import numpy as np

__all__ = ["render_field", "render_image", "render_sigma2", "write_movie", "to_polydata", "close_renderer",
           "headless_window", "VIEWS", "MovieFrame"]

#: camera directions (from the focal point towards the camera) and view-up vectors
VIEWS = {"iso": ((1.0, 1.0, 1.0), (0.0, 0.0, 1.0)),
         "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
         "side": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0))}


def headless_window():
    """The VTK render-window class for a machine without a display, or None when there is one.

    ``vtkEGLRenderWindow`` when libEGL is found, else ``vtkOSOpenGLRenderWindow`` when libOSMesa
    is, else None (VTK then chooses).  Exported as ``VTK_DEFAULT_OPENGL_WINDOW`` before the
    first window unless that variable is already set.
    """
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    if ctypes.util.find_library("EGL"):
        return "vtkEGLRenderWindow"
    if ctypes.util.find_library("OSMesa"):
        return "vtkOSOpenGLRenderWindow"
    return None


def to_polydata(vertices, faces, point_data=None):
    """A pyvista.PolyData of the triangle mesh with optional point data."""
    import pyvista as pv

    f = np.asarray(faces, dtype=np.int64)
    cells = np.column_stack([np.full(len(f), 3, dtype=np.int64), f]).ravel()
    poly = pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)
    for k, a in (point_data or {}).items():
        poly.point_data[k] = np.asarray(a)
    return poly


def _colour_range(vals, clim, log_scale):
    if clim is not None:
        lo, hi = float(clim[0]), float(clim[1])
    else:
        finite = vals[np.isfinite(vals)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if log_scale:
            pos = finite[finite > 0]
            lo = float(pos.min()) if pos.size else 1e-12
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-6 or 1e-12)
    return lo, hi


def _camera(view, centre, extent):
    """``[position, focal point, view up]`` for ``view`` (a name of :data:`VIEWS` or a direction)."""
    if isinstance(view, str):
        direction, up = VIEWS[view]
    else:
        direction = np.asarray(view, dtype=np.float64)
        up = (0.0, 0.0, 1.0) if abs(direction[2]) < 0.99 * np.linalg.norm(direction) else (0.0, 1.0, 0.0)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    c = np.asarray(centre, dtype=np.float64)
    return [tuple(c + 3.0 * max(extent, 1e-12) * d), tuple(c), tuple(up)]


class _Renderer:
    """One off-screen pyvista plotter, reused for every picture of the process."""

    def __init__(self):
        window = headless_window()
        if window is not None:
            os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", window)
        import pyvista as pv
        from vtkmodules.vtkCommonCore import vtkLogger

        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
        theme = pv.themes.Theme()
        theme.multi_samples = 0          # no anti-aliasing: MSAA costs 0.3 s a picture on a software GL
        self.plotter = pv.Plotter(off_screen=True, window_size=(900, 800), theme=theme, lighting="light kit")
        self.plotter.set_background("white")
        self.pictures = 0

    def close(self):
        self.plotter.close()

    def draw(self, vertices, faces, values, *, label, title, cmap, clim, view, window_size, log_scale,
             scalar_bar=True, camera=None, extras=(), fit=True):
        """Draw one picture and return it as an ``(h, w, 3)`` uint8 array.

        The camera looks along ``view`` (or stands at ``camera``) and, with ``fit``, backs off
        until the scene fills the window.
        """
        p = self.plotter
        p.remove_actor(list(p.actors.values()), render=False)
        for name in list(p.scalar_bars.keys()):
            p.remove_scalar_bar(name, render=False)
        size = (int(window_size[0]), int(window_size[1]))
        if tuple(p.window_size) != size:
            p.render_window.SetSize(*size)      # (the window_size setter renders)
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        mesh = to_polydata(v, faces)
        mesh.point_data[label or "value"] = np.ascontiguousarray(values, dtype=np.float64)
        bar = dict(title=label or "value", vertical=False, position_x=0.2, position_y=0.04, width=0.6, height=0.08,
                   fmt="%.2g", n_labels=5, color="black", title_font_size=18, label_font_size=15,
                   font_family="arial", shadow=False, bold=False, italic=False, render=False)
        p.add_mesh(mesh, scalars=label or "value", cmap=cmap, clim=_colour_range(values, clim, log_scale),
                   log_scale=log_scale, smooth_shading=True, interpolate_before_map=True, ambient=0.0, diffuse=1.0,
                   specular=0.0, nan_color="grey", show_scalar_bar=scalar_bar, scalar_bar_args=bar,
                   reset_camera=False, render=False)
        for extra in extras:
            p.add_mesh(render=False, reset_camera=False, **extra)
        if title:
            p.add_text(title, position="upper_left", font_size=14, color="black", font="arial", name="title",
                       render=False)
        if camera is None:
            lo, hi = v.min(axis=0), v.max(axis=0)
            camera = _camera(view, 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)))
        p.camera_position = camera
        if fit:
            p.renderer.reset_camera(render=False)   # (Plotter.reset_camera renders)
        p.render()                  # (a screenshot renders only the first time)
        img = p.screenshot(None, return_img=True)
        self.pictures += 1
        return np.array(img[..., :3], dtype=np.uint8, copy=True)


_RENDERER: list = []


def _renderer() -> _Renderer:
    if not _RENDERER:
        _RENDERER.append(_Renderer())
    return _RENDERER[0]


@atexit.register
def close_renderer():
    """Release the process's plotter (done at exit; the next picture makes a new one)."""
    while _RENDERER:
        _RENDERER.pop().close()


def _check_field(vertices, values, view):
    vals = np.asarray(values, dtype=np.float64)
    if vals.shape != (len(vertices),):
        raise ValueError(f"values must have shape ({len(vertices)},), got {vals.shape}")
    if isinstance(view, str):
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(map(repr, VIEWS))} or a direction, got {view!r}")
    elif np.asarray(view, dtype=float).shape != (3,) or not np.linalg.norm(view) > 0:
        raise ValueError(f"a view direction must be three numbers, not all zero, got {view!r}")
    return vals


def _write_png(path, img):
    """``img`` (h, w, 3) uint8 as a PNG at ``path``, through a temporary file."""
    from PIL import Image

    tmp = f"{path}.tmp.png"
    try:
        Image.fromarray(np.ascontiguousarray(img)).save(tmp, compress_level=1)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def render_image(vertices, faces, values, *, label="", title=None, cmap="viridis", clim=None, view="iso",
                 window_size=(900, 800), log_scale=False, scalar_bar=True, camera=None, extras=()):
    """A picture of the surface coloured by ``values``, as an ``(h, w, 3)`` uint8 array.

    Parameters as :func:`render_field`, and ``scalar_bar`` (draw the colour bar), ``camera``
    (``[position, focal point, view up]``, overriding ``view``) and ``extras`` (keyword
    dictionaries of further ``Plotter.add_mesh`` calls, e.g. a wall).
    """
    vals = _check_field(vertices, values, view)
    return _renderer().draw(vertices, faces, vals, label=label, title=title, cmap=cmap, clim=clim, view=view,
                            window_size=window_size, log_scale=log_scale, scalar_bar=scalar_bar, camera=camera,
                            extras=extras)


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
        Colour-bar title (include units).  The default font has no Greek letters: write
        ``sigma^2``, not the symbol.
    title : str, optional
        Text at the top left.
    cmap : str
        A matplotlib colour map name.
    clim : (float, float), optional
        Colour range (default: the data's).
    view : {"iso", "top", "side"} or (3,) float
        Camera direction (from the shape towards the camera).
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
    if log_scale and clim is not None and not (0 < clim[0] < clim[1]):
        raise ValueError(f"log_scale needs 0 < clim[0] < clim[1], got {clim}")
    img = render_image(vertices, faces, values, label=label, title=title, cmap=cmap, clim=clim, view=view,
                       window_size=window_size, log_scale=log_scale)
    return _write_png(path, img)


class MovieFrame:
    """One frame of a movie: a surface, its field and its title.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    values : (n,) float64
    title : str
    """

    __slots__ = ("vertices", "faces", "values", "title")

    def __init__(self, vertices, faces, values, title=""):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.values = np.asarray(values, dtype=np.float64)
        self.title = str(title)


def write_movie(path, frames, *, label="", cmap="viridis", clim=None, view="iso", window_size=(640, 560),
                fps=4.0, log_scale=False, overwrite=False):
    """Write a GIF (or, with imageio-ffmpeg installed, an MP4) of ``frames``.

    Every frame is drawn with the same camera (framing all of them) and the same colour range
    (``clim``, default: the range of all frames' values), so that shapes and colours compare.

    Parameters
    ----------
    path : path-like
        ``.gif`` or ``.mp4``; refuses to overwrite unless ``overwrite``; written through a
        temporary file.
    frames : sequence of MovieFrame
    label, cmap, clim, view, window_size, log_scale
        As :func:`render_field`.
    fps : float
        Frames per second.

    Returns
    -------
    str
        ``path``.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"a movie is a .gif or an .mp4, got {path}")
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"refusing to overwrite existing file {path}")
    if not frames:
        raise ValueError(f"no frames for {path}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    import imageio.v2 as imageio

    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("an .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); write a .gif instead") from None
    for fr in frames:
        _check_field(fr.vertices, fr.values, view)
    every = np.concatenate([fr.values for fr in frames])
    lim = _colour_range(every, clim, log_scale)
    lo = np.min([fr.vertices.min(axis=0) for fr in frames], axis=0)
    hi = np.max([fr.vertices.max(axis=0) for fr in frames], axis=0)
    camera = _camera(view, 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)))
    # the camera frames the union of the frames' boxes: drawn once to let VTK fit it
    r = _renderer()
    box = MovieFrame(np.array([lo, hi, [lo[0], hi[1], lo[2]], [hi[0], lo[1], hi[2]]]),
                     np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]), np.zeros(4))
    r.draw(box.vertices, box.faces, box.values, label=label, title=None, cmap=cmap, clim=lim, view=view,
           window_size=window_size, log_scale=log_scale, camera=camera)
    camera = r.plotter.camera_position
    images = [r.draw(fr.vertices, fr.faces, fr.values, label=label, title=fr.title, cmap=cmap, clim=lim, view=view,
                     window_size=window_size, log_scale=log_scale, camera=camera, fit=False) for fr in frames]
    tmp = f"{path}.tmp{ext}"
    try:
        if ext == ".gif":
            imageio.mimsave(tmp, images, format="GIF", duration=1000.0 / fps, loop=0)
        else:
            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=8) as w:
                for im in images:
                    w.append_data(im)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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
