"""Pictures and movies of what the workflows write: a run folder, a mesh file, a sweep folder, a
series (a run's trajectory or a continuation branch).  The ``droplet-relax render PATH`` command.

- a mesh file (``.vtu`` and the rest :func:`relax.io.read_mesh` reads): ``<stem>.png``;
- a run folder (``final.vtu``, ``trajectory.pvd``): ``final.png`` and the trajectory movie;
- a branch folder (``branch.pvd``, the series format of :mod:`relax.io.series`): the branch
  movie and ``branch.png``, its last step;
- a sweep folder (``results.csv``, ``meshes/``): ``pictures/<mesh>.png`` per relaxed mesh and
  ``gallery.png`` (:func:`relax.viz.gallery.plot_gallery`);
- a ``.pvd`` collection: its movie.

Files that exist are kept unless ``overwrite``.  Every frame and picture is titled; a movie's
frames share one camera and one colour range.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["render_path", "FIELDS", "field_style", "frame_title", "PathError"]

#: how each point-data field is drawn: colour-bar label, colour map, log scale
FIELDS = {
    "H": ("H (1/R)", "coolwarm", False),
    "sigma2": ("sigma^2 (dimensionless, log scale)", "inferno", True),
    "sigma": ("sigma (dimensionless)", "coolwarm", False),
    "K": ("K (1/R^2)", "coolwarm", False),
}


class PathError(ValueError):
    """A path that is not something to draw (or lacks the field asked for)."""


def field_style(name):
    """``(label, cmap, log_scale)`` of a point-data field (:data:`FIELDS`, else viridis, linear)."""
    return FIELDS.get(name, (name, "viridis", False))


def frame_title(label, frame):
    """``"<label>: step k, <parameter> = <value>, E = <E>, <status>"`` (unknown parts left out)."""
    parts = [f"step {frame.step}"]
    if math.isfinite(frame.value):
        parts.append(f"{frame.parameter or 'value'} = {frame.value:.4g}")
    if math.isfinite(frame.E):
        parts.append(f"E = {frame.E:.6g}")
    if frame.status:
        parts.append(frame.status)
    return (f"{label}: " if label else "") + ", ".join(parts)


def _values(vertices, faces, pdata, scalars, source):
    if scalars in pdata:
        return np.asarray(pdata[scalars], dtype=np.float64)
    if scalars == "H":                      # any mesh file: H from the geometry
        from ..mesh import geometry as geo

        return geo.mean_curvature(np.ascontiguousarray(vertices), np.ascontiguousarray(faces))
    raise PathError(f"{source} has no point data {scalars!r} (it has: {', '.join(sorted(pdata)) or 'none'})")


def _clim(values, log_scale):
    if not log_scale:
        return None
    top = float(np.nanmax(values)) if np.isfinite(values).any() else 1.0
    return (top * 1e-4, top) if top > 0 else (1e-12, 1.0)


def _mesh(path):
    """``(vertices, faces, point data)`` of a mesh file."""
    p = Path(path)
    if p.suffix.lower() in (".vtu", ".vtk"):
        from ..io.meshio_io import read_vtu

        v, f, pdata, _ = read_vtu(p)
        return v, f, pdata
    from ..io.meshio_io import read_mesh

    m = read_mesh(p)
    return np.array(m.vertices), np.array(m.faces), {}


class _Job:
    """One render request: options and the list of what was written or kept."""

    def __init__(self, scalars, view, fps, window_size, overwrite):
        self.scalars, self.view, self.fps, self.window_size = scalars, view, fps, window_size
        self.overwrite = overwrite
        self.done = []

    def _skip(self, target):
        if Path(target).exists() and not self.overwrite:
            self.done.append((Path(target), False))
            return True
        return False

    def picture(self, target, vertices, faces, pdata, title, source):
        if self._skip(target):
            return
        from .render import render_field

        label, cmap, log_scale = field_style(self.scalars)
        vals = _values(vertices, faces, pdata, self.scalars, source)
        render_field(target, vertices, faces, vals, label=label, title=title, cmap=cmap, clim=_clim(vals, log_scale),
                     log_scale=log_scale, view=self.view, window_size=self.window_size, overwrite=True)
        self.done.append((Path(target), True))

    def movie(self, target, pvd, label):
        if self._skip(target):
            return
        from ..io.series import read_series
        from .render import MovieFrame, write_movie

        try:
            series = read_series(pvd)
        except (OSError, ValueError) as exc:
            raise PathError(str(exc)) from None
        frames = []
        for fr in series:
            v, f, pdata = fr.load()
            frames.append(MovieFrame(v, f, _values(v, f, pdata, self.scalars, fr.file), frame_title(label, fr)))
        name, cmap, log_scale = field_style(self.scalars)
        every = np.concatenate([fr.values for fr in frames])
        write_movie(target, frames, label=name, cmap=cmap, clim=_clim(every, log_scale), log_scale=log_scale,
                    view=self.view, fps=self.fps, window_size=self.window_size, overwrite=True)
        self.done.append((Path(target), True))


def _run_label(folder):
    """``"icosahedron, r = 0.5, Gamma = 3"`` from a run's config.json (the folder name without one)."""
    cfg = folder / "config.json"
    if not cfg.is_file():
        return folder.name
    c = json.loads(cfg.read_text())
    c = c["run"] if isinstance(c.get("run"), dict) else c     # config.json of either layout
    what = c.get("shape") or Path(str(c.get("mesh") or folder.name)).stem
    extra = "".join(f", {k.capitalize()} = {c[k]:g}" for k in ("upsilon", "pi") if c.get(k))
    return f"{what}, r = {c['r']:g}, Gamma = {c['gamma']:g}{extra}"


def _suffix(scalars):
    return "" if scalars == "H" else f"_{scalars}"


def _render_run(job, folder, out, movie):
    label = _run_label(folder)
    summary = folder / "summary.json"
    status = json.loads(summary.read_text()).get("status", "") if summary.is_file() else ""
    if (folder / "final.vtu").is_file():
        v, f, pdata = _mesh(folder / "final.vtu")
        job.picture(out / f"final{_suffix(job.scalars)}.png", v, f, pdata,
                    f"{label}: {status}" if status else label, folder / "final.vtu")
    if (folder / "trajectory.pvd").is_file():
        job.movie(movie or out / f"trajectory{_suffix(job.scalars)}.gif", folder / "trajectory.pvd", label)


def _render_branch(job, pvd, out, movie):
    from ..io.series import read_series

    label = pvd.parent.name if pvd.stem == "branch" else pvd.stem
    job.movie(movie or out / f"{pvd.stem}{_suffix(job.scalars)}.gif", pvd, label)
    last = read_series(pvd)[-1]
    v, f, pdata = last.load()
    job.picture(out / f"{pvd.stem}{_suffix(job.scalars)}.png", v, f, pdata, frame_title(label, last), last.file)


def _render_sweep(job, folder, out):
    from .gallery import plot_gallery

    pics = out / "pictures"
    pics.mkdir(parents=True, exist_ok=True)
    for mesh in sorted((folder / "meshes").glob("*.vtu")):
        v, f, pdata = _mesh(mesh)
        job.picture(pics / f"{mesh.stem}{_suffix(job.scalars)}.png", v, f, pdata, mesh.stem, mesh)
    target = out / "gallery.png"
    if not job._skip(target):
        plot_gallery(folder, target)
        job.done.append((target, True))


def render_path(path, *, out=None, scalars="H", view="iso", movie=None, fps=4.0, window_size=(900, 800),
                overwrite=False):
    """Draw what ``path`` holds (see the module docstring).

    Parameters
    ----------
    path : path-like
        A mesh file, a ``.pvd``, or a run, branch or sweep folder.
    out : path-like, optional
        Where the pictures go (default: the folder itself, or beside the file).
    scalars : str
        The point-data field to colour by (``H`` is computed from the geometry when a file lacks it).
    view : {"iso", "top", "side"} or (3,) float
        Camera direction.
    movie : path-like, optional
        The movie's file (``.gif``, or ``.mp4`` with imageio-ffmpeg); default ``trajectory.gif``
        (a run), ``<name>.gif`` (a branch or a ``.pvd``).
    fps : float
        Movie frames per second.
    window_size : (int, int)
    overwrite : bool
        Redraw files that exist (default: keep them).

    Returns
    -------
    list of (Path, bool)
        Each output and whether it was written (False: it existed and was kept).

    Raises
    ------
    PathError
        Nothing drawable at ``path``.
    """
    p = Path(path)
    movie = None if movie is None else Path(movie)
    job = _Job(scalars, view, fps, window_size, overwrite)
    if not p.exists():
        raise PathError(f"{p} does not exist")
    dest = Path(out) if out is not None else (p if p.is_dir() else p.parent)
    dest.mkdir(parents=True, exist_ok=True)
    if p.is_file() and p.suffix.lower() == ".pvd":
        _render_branch(job, p, dest, movie)
    elif p.is_file():
        v, f, pdata = _mesh(p)
        job.picture(dest / f"{p.stem}{_suffix(scalars)}.png", v, f, pdata, p.stem, p)
    elif (p / "branch.pvd").is_file():
        _render_branch(job, p / "branch.pvd", dest, movie)
    elif (p / "trajectory.pvd").is_file() or (p / "final.vtu").is_file():
        _render_run(job, p, dest, movie)
    elif (p / "results.csv").is_file() and (p / "meshes").is_dir():
        _render_sweep(job, p, dest)
    else:
        raise PathError(f"{p}: not a run folder (final.vtu, trajectory.pvd), a branch folder (branch.pvd), "
                        "a sweep folder (results.csv, meshes/), a .pvd or a mesh file")
    return job.done
