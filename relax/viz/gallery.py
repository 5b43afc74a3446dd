"""The relaxed phase diagram drawn with its shapes: a gallery of the (r, Gamma) grid of a sweep.

Each cell shows the lowest certified minimum of its grid point (by ``E_extrapolated``, the rows
of status ``minimum``), its last relaxed mesh (``meshes/<template>_<point>.vtu``) coloured by H
on one colour scale shared by every cell (symmetric, to the 99th percentile of |H| over all
the vertices drawn); with ``every_template`` a cell shows each template's
end state instead, whatever its status.  Where the sweep has gravity (Pi > 0) the wall, the
plane the droplet presses against (its highest point), is drawn as a grey slab and the camera
looks from the side, slightly below it.
"""
from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path

import numpy as np

from ..io.series import csv_float

__all__ = ["plot_gallery", "gallery_cells", "write_gallery"]

log = logging.getLogger(__name__)


def gallery_cells(folder, every_template=False):
    """The cells of the gallery of sweep ``folder``.

    Returns
    -------
    cells : dict of (r, gamma) -> list of dict
        Per grid point the rows drawn (``template``, ``status``, ``class``, ``E``, ``mesh``: the
        mesh file or None); the lowest certified minimum only, unless ``every_template``.
    rs, gammas : list of float
        The grid, in the order of ``sweep.json`` (or of the rows).
    pi : float
    """
    folder = Path(folder)
    with open(folder / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    meta = json.loads((folder / "sweep.json").read_text()) if (folder / "sweep.json").is_file() else {}
    rs = [float(x) for x in meta.get("r", sorted({csv_float(r["r"]) for r in rows}))]
    gammas = [float(x) for x in meta.get("gamma", sorted({csv_float(r["gamma"]) for r in rows}))]
    cells = {}
    for r in rows:
        mesh = folder / "meshes" / f"{r['template']}_{int(r['point']):04d}.vtu"
        item = {"template": r["template"], "status": r["status"], "class": r["class"],
                "E": csv_float(r["E_extrapolated"]), "mesh": mesh if mesh.is_file() else None}
        cells.setdefault((csv_float(r["r"]), csv_float(r["gamma"])), []).append(item)
    if not every_template:
        for key, items in cells.items():
            best = [i for i in items if i["status"] == "minimum" and math.isfinite(i["E"])]
            cells[key] = [min(best, key=lambda i: i["E"])] if best else []
    return cells, rs, gammas, float(meta.get("pi", 0.0))


def _cell_at(cells, r, g):
    for (rr, gg), items in cells.items():
        if math.isclose(rr, r, rel_tol=1e-9) and math.isclose(gg, g, rel_tol=1e-9):
            return items
    return []


def _wall(v):
    """Keyword arguments of ``Plotter.add_mesh`` for a thin grey slab on the droplet's top."""
    import pyvista as pv

    lo, hi = v.min(axis=0), v.max(axis=0)
    span = 0.7 * float(np.max(hi[:2] - lo[:2]))
    c = 0.5 * (lo + hi)
    thick = 0.02 * span
    slab = pv.Box(bounds=(c[0] - span, c[0] + span, c[1] - span, c[1] + span, hi[2], hi[2] + thick))
    return {"mesh": slab, "color": "grey", "opacity": 0.35, "smooth_shading": False}


def plot_gallery(folder, path, *, every_template=False, thumb=220, view=None):
    """Write the gallery figure of sweep ``folder`` to ``path`` (``.png``, ``.pdf`` or ``.svg``).

    Parameters
    ----------
    folder : path
        A sweep folder (``results.csv``, ``sweep.json``, ``meshes/``).
    path : path
        The figure.
    every_template : bool
        Every template's end state per cell (labelled with its status), not only the lowest
        certified minimum.
    thumb : int
        Thumbnail size in pixels.
    view : {"iso", "top", "side"} or (3,) float, optional
        Camera direction (default: iso, or from the side, slightly below the wall, with gravity).

    Returns
    -------
    Path
        ``path``.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from ..io.meshio_io import read_vtu
    from .plots import STYLE, _new_figure, save_figure
    from .render import render_image

    cells, rs, gammas, pi = gallery_cells(folder, every_template)
    meshes = {}
    for items in cells.values():
        for it in items:
            if it["mesh"] is not None:
                v, f, pdata, _ = read_vtu(it["mesh"])
                meshes[it["mesh"]] = (v, f, np.asarray(pdata["H"], dtype=np.float64))
    pooled = np.concatenate([np.abs(h) for _, _, h in meshes.values()]) if meshes else np.ones(1)
    lim = float(np.percentile(pooled, 99)) or 1.0       # one colour scale; a runaway's spikes saturate
    view = view or ((1.0, -1.0, -0.3) if pi > 0 else "iso")
    per = max((len(_cell_at(cells, r, g)) for r in rs for g in gammas), default=1) or 1
    import matplotlib

    with matplotlib.rc_context(STYLE):
        fig = _new_figure(1.0)
        w_in = 0.75 * per
        width = 0.9 + w_in * len(rs)
        fig.set_size_inches(max(width, 3.4), 0.8 + 0.85 * len(gammas))
        axes = fig.subplots(len(gammas), len(rs), squeeze=False)
        for i, g in enumerate(reversed(gammas)):
            for j, r in enumerate(rs):
                ax = axes[i, j]
                ax.set_xticks([])
                ax.set_yticks([])
                items = _cell_at(cells, r, g)
                images, labels = [], []
                for it in items:
                    if it["mesh"] is None:
                        continue
                    v, f, h = meshes[it["mesh"]]
                    images.append(render_image(v, f, h, label="H (1/R)", cmap="coolwarm", clim=(-lim, lim),
                                               view=view, window_size=(thumb, thumb), scalar_bar=False,
                                               extras=[_wall(v)] if pi > 0 else ()))
                    labels.append(f"{it['class']} ({it['template']})" if not every_template
                                  else f"{it['template'][:3]}: {it['status']}")
                blank = np.full((thumb, thumb * per, 3), 255, dtype=np.uint8)
                if images:
                    row = np.concatenate(images, axis=1)
                    blank[:, :row.shape[1]] = row
                    ax.set_title("\n".join(labels) if every_template else labels[0], fontsize=5, pad=1)
                else:
                    ax.text(0.5, 0.5, "no certified\nminimum", ha="center", va="center", fontsize=5,
                            transform=ax.transAxes, color="0.4")
                ax.imshow(blank)
                if i == len(gammas) - 1:
                    ax.set_xlabel(f"r = {r:.3g}")
                if j == 0:
                    ax.set_ylabel(f"Γ = {g:.3g}")
        fig.colorbar(ScalarMappable(Normalize(-lim, lim), cmap="coolwarm"), ax=axes, shrink=0.6, label="H (1/R)")
        what = "every template's end state" if every_template else "lowest certified minimum"
        title = f"Relaxed shapes: {what} at each (r, Γ)" + (f", Π = {pi:g} (grey: the wall)" if pi > 0 else "")
        fig.suptitle(title if width > 5.5 else title.replace(": ", ":\n", 1))
        return save_figure(fig, path)


def write_gallery(folder, name="gallery.png"):
    """:func:`plot_gallery` into ``folder/name``; ``name`` when written, None when it could not be
    drawn (logged: a picture must not lose a report)."""
    try:
        plot_gallery(folder, Path(folder) / name)
    except Exception as exc:  # no off-screen GL, a broken mesh, ...
        log.warning("could not draw %s: %s", Path(folder) / name, exc)
        return None
    return name
