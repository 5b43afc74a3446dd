"""Figures of the relaxed phase diagram, drawn from a :class:`relax.phase.relaxed.RelaxedAnalysis` alone.

- :func:`plot_relaxed_phase` (``relaxed_phase.png``): the (r, Γ) grid, each cell coloured by the
  family of its lowest certified minimum wherever it came from, one marker per template saying how
  its run ended (a change of family drawn as the template's outline around the new family's
  marker), and the fixed-template boundaries;
- :func:`plot_relaxed_gain` (``relaxed_gain.png``): E_extrapolated − E_fixed of every certified
  minimum with its error bar, per template, against r.

Both take the analysis (or a saved ``analysis.json`` loaded with
:func:`relax.phase.relaxed.load_analysis`) and an optional path; they are sized for one journal
column (two side by side when the E_H conventions differ) with the style of :mod:`.plots`.
"""
from __future__ import annotations

import textwrap

import matplotlib
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

from relax.phase import diagram as phase
from relax.phase.relaxed import RUNAWAY
from shapes.names import TEMPLATE_NAMES

from .plots import COLUMN_WIDTH_IN, SHAPE_COLOURS, STYLE, _new_figure, save_figure

__all__ = ["plot_relaxed_phase", "plot_relaxed_gain", "MARKERS", "FILL", "INK"]

#: Marker of each family (the template of that name, and minima of that family).
MARKERS = {"sphere": "o", "icosahedron": "^", "platelet": "h", "other": "D"}
#: Cell fill by the family of the lowest certified minimum ("none": no certified minimum).
FILL = {**dict(zip(TEMPLATE_NAMES, SHAPE_COLOURS)), "other": "#d9d9d9", "none": "#ffffff"}
#: Marker colour of each family.
INK = {"sphere": "#1f5fa8", "icosahedron": "#b07d00", "platelet": "#b8401e", "other": "#555555"}
#: Name of each family's shape class in the legends.
CLASS_NAME = {"sphere": "sphere-like", "icosahedron": "icosahedral", "platelet": "platelet", "other": "other"}
DIFFER = "#d62728"
_ORDER = TEMPLATE_NAMES + ("other", "none")
_MS = 3.8


class _Nested(tuple):
    """Legend handles drawn on top of each other (a change of family: outline around the new marker)."""


def _edges(values, log):
    """Cell edges around sorted grid values (geometric midpoints on a log axis; Γ ≥ 0)."""
    v = np.asarray(sorted(set(values)), dtype=float)
    if len(v) == 1:
        return np.array([v[0] / 1.6, v[0] * 1.6]) if log else np.array([max(0.0, v[0] - 0.5), v[0] + 0.5])
    if log:
        mid = np.sqrt(v[1:] * v[:-1])
        return np.concatenate([[v[0] ** 2 / mid[0]], mid, [v[-1] ** 2 / mid[-1]]])
    mid = 0.5 * (v[1:] + v[:-1])
    e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    e[0] = max(e[0], 0.0)
    return e


def _gamma_log(gammas):
    g = np.asarray(sorted(set(gammas)), dtype=float)
    return bool(len(g) > 2 and g[0] > 0 and g[-1] / g[0] >= 10)


def _grid_ticks(axis, values):
    """Major ticks at the grid's values, labelled plainly (no 6×10⁰ on short log axes)."""
    v = sorted(set(float(x) for x in values))
    axis.set_major_locator(FixedLocator(v))
    axis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:.3g}"))
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def _boundaries(ax, table, config, r_lim, g_lim, **style):
    """The fixed-template phase boundaries of ``table`` where they are true boundaries, inside the limits."""
    r = np.geomspace(r_lim[0], r_lim[1], 400)
    for a, b in phase.PAIRS.values():
        g = phase.boundary_gamma(table, a, b, r, config["upsilon"], config["pi"])
        ok = (phase.boundary_is_stable(table, a, b, r, config["upsilon"], config["pi"])
              & (g >= max(g_lim[0], 0.0)) & (g <= g_lim[1]))
        ax.plot(r, np.where(ok, g, np.nan), **style)


def _marker(ax, x, y, o):
    """How one template's run ended: filled (a minimum of its own family), the template's outline
    around the new family's marker (a minimum of another family), × (left its family, ran away),
    hollow (anything else)."""
    t = o.template
    if o.changed_family:
        ax.plot(x, y, MARKERS[t], ms=_MS + 1.4, mfc="white", mec=INK[t], mew=1.0, zorder=4)
        ax.plot(x, y, MARKERS[o.family], ms=_MS - 1.2, mfc=INK[o.family], mec="k", mew=0.3, zorder=5)
    elif o.certified:
        ax.plot(x, y, MARKERS[t], ms=_MS, mfc=INK[t], mec="k", mew=0.4, zorder=4)
    elif o.status in RUNAWAY:
        ax.plot(x, y, "x", ms=_MS - 0.4, color=INK[t], mew=0.9, zorder=4)
    else:
        ax.plot(x, y, MARKERS[t], ms=_MS, mfc="none", mec=INK[t], mew=0.8, zorder=4)


def _cells(ax, analysis, re, ge, rv, gv):
    """Cell fills (family of the lowest certified minimum), hatching (undecided), red outlines (differs)."""
    grid = np.full((len(gv), len(rv)), _ORDER.index("none"), dtype=float)
    for p in analysis.points:
        low = p.lowest_outcome()
        grid[gv.index(p.gamma), rv.index(p.r)] = _ORDER.index(low.family if low else "none")
    ax.pcolormesh(re, ge, grid, cmap=ListedColormap([FILL[k] for k in _ORDER]), vmin=-0.5,
                  vmax=len(_ORDER) - 0.5, edgecolors="0.8", linewidth=0.3)
    for p in analysis.points:
        i, j = gv.index(p.gamma), rv.index(p.r)
        box = ((re[j], ge[i]), re[j + 1] - re[j], ge[i + 1] - ge[i])
        if p.lowest is not None and not p.decided:
            ax.add_patch(Rectangle(*box, fill=False, hatch="////", edgecolor="0.55", lw=0))
        if p.verdict == "differ":
            ax.add_patch(Rectangle(*box, fill=False, edgecolor=DIFFER, lw=1.6, zorder=3))


def _phase_legend(analysis, templates, with_ours):
    """Legend (handle, label) pairs of :func:`plot_relaxed_phase`: fills, markers, the changes of family
    present in the data, lines."""
    pts = analysis.points
    lows = [p.lowest_outcome().family for p in pts if p.lowest is not None]
    fams = [f for f in TEMPLATE_NAMES + ("other",) if f != "other" or "other" in lows]
    h = [(Patch(facecolor=FILL[f], edgecolor="0.5", lw=0.4), f"lowest: {CLASS_NAME[f]}") for f in fams]
    h += [(Patch(facecolor=FILL["none"], edgecolor="0.5", lw=0.4), "no certified minimum"),
          (Patch(facecolor="white", edgecolor="0.55", hatch="////", lw=0.4), "lowest two within error bars"),
          (Patch(facecolor="none", edgecolor=DIFFER, lw=1.6), "lowest ≠ fixed winner's family")]
    mk = lambda t, **kw: Line2D([], [], marker=MARKERS[t], ls="", ms=_MS, **kw)  # noqa: E731
    h.append((tuple(mk(t, mfc=INK[t], mec="k", mew=0.4) for t in templates), "minimum of its own family"))
    h.append((tuple(mk(t, mfc="none", mec=INK[t], mew=0.8) for t in templates), "saddle, under-resolved, ..."))
    h.append((tuple(Line2D([], [], marker="x", ls="", ms=_MS - 0.4, color=INK[t], mew=0.9) for t in templates),
              "left its family / ran away"))
    seen = sorted({(o.template, o.family) for p in pts for o in p.transitions()},
                  key=lambda tf: (TEMPLATE_NAMES.index(tf[0]), _ORDER.index(tf[1])))
    for t, f in seen:
        h.append((_Nested((Line2D([], [], marker=MARKERS[t], ls="", ms=_MS + 1.4, mfc="white", mec=INK[t], mew=1.0),
                           Line2D([], [], marker=MARKERS[f], ls="", ms=_MS - 1.2, mfc=INK[f], mec="k", mew=0.3))),
                  f"{t} → {CLASS_NAME[f]} minimum"))
    h.append((Line2D([], [], color="k", lw=1.0), "fixed: paper's Table 1"))
    if with_ours:
        h.append((Line2D([], [], color="0.25", lw=1.0, ls=(0, (4, 2))), f"fixed: {analysis.boundary_label}"))
    return [(handle, textwrap.fill(label, 30)) for handle, label in h]


def plot_relaxed_phase(analysis, path=None):
    """The relaxed phase diagram in (r, Γ) of a sweep's analysis.

    Each cell is filled with the family of the point's lowest certified minimum, from whichever
    template it came (white: none; hatched: the two lowest of different families lie within their
    error bars; red outline: not the fixed-template winner's family).  Inside, one marker per
    template (left to right in the sweep's order): filled where it relaxed to a certified minimum of
    its own family, its outline around the new family's marker where it relaxed to a minimum of
    another family (e.g. sphere → icosahedral), × where it left its family or ran away, hollow where
    it ended otherwise.  Lines: the fixed-template boundaries of the paper's Table 1 (solid) and of
    our templates (dashed, ``analysis.tables["boundaries"]``) at the sweep's Υ and Π; one panel per
    E_H convention where the two differ on our templates.

    Parameters
    ----------
    analysis : relax.phase.relaxed.RelaxedAnalysis
    path : str or Path, optional
        Where to save it (:func:`relax.viz.plots.save_figure`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    cfg, pts = analysis.config, analysis.points
    templates = list(cfg["templates"])
    glog = _gamma_log(cfg["gamma"])
    re, ge = _edges(cfg["r"], True), _edges(cfg["gamma"], glog)
    rv, gv = sorted(set(cfg["r"])), sorted(set(cfg["gamma"]))
    ours = analysis.tables["boundaries"] is not None
    convs = ["signed"] if analysis.conventions_coincide or not ours else ["signed", "paper"]
    with matplotlib.rc_context(STYLE):
        fig = _new_figure(4.3)
        fig.set_figwidth(COLUMN_WIDTH_IN * len(convs))
        axes = fig.subplots(1, len(convs), sharey=True, squeeze=False)[0]
        for ax, conv in zip(axes, convs):
            _cells(ax, analysis, re, ge, rv, gv)
            ax.set_xscale("log")
            if glog:
                ax.set_yscale("log")
            ax.set_xlim(re[0], re[-1])
            ax.set_ylim(ge[0], ge[-1])
            _grid_ticks(ax.xaxis, cfg["r"])
            _grid_ticks(ax.yaxis, cfg["gamma"])
            lims = ((re[0], re[-1]), (ge[0], ge[-1]))
            _boundaries(ax, analysis.table("paper"), cfg, *lims, color="k", lw=1.0, ls="-", zorder=2)
            if ours:
                _boundaries(ax, analysis.table("boundaries", conv), cfg, *lims, color="0.25", lw=1.0,
                            ls=(0, (4, 2)), zorder=2)
            for p in pts:
                j = rv.index(p.r)
                w = (re[j + 1] / re[j]) ** 0.25
                for k, t in enumerate(templates):
                    if t in p.outcomes:
                        _marker(ax, p.r * w ** (k - (len(templates) - 1) / 2), p.gamma, p.outcomes[t])
            ax.set_xlabel(r"droplet size $r = H_0 R$")
            if len(convs) > 1:
                ax.set_title(rf"our templates, $\mathcal{{E}}_H$ {conv}")
        axes[0].set_ylabel(r"surface tension $\Gamma = \gamma/(\kappa H_0^2)$")
        handles, labels = zip(*_phase_legend(analysis, templates, ours))
        fig.legend(handles, labels, loc="outside lower center", ncol=2 * len(convs), handlelength=2.6,
                   columnspacing=0.8, fontsize=6,
                   handler_map={_Nested: HandlerTuple(ndivide=1), tuple: HandlerTuple(ndivide=None, pad=0.2)})
        fig.suptitle(rf"Relaxed minima, $\Upsilon = {cfg['upsilon']:g}$, $\Pi = {cfg['pi']:g}$" "\n"
                     f"{cfg['vertices']} template vertices, vertex budget {cfg['max_vertices']}", fontsize=7)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_relaxed_gain(analysis, path=None):
    """E_extrapolated − E_fixed_ref of every certified minimum versus r, per template, with error bars.

    E_fixed_ref is the unrelaxed template by the analysis's fixed table (or, without one, at the
    sweep's coarse resolution).  Colour: Γ; marker: the family of the minimum (another family's marker
    in a template's panel: the template changed family).  Grey dots: the same-mesh difference
    E_relaxed − E_fixed at the coarse level (relaxation alone, without the resolution change).
    Energies in κ.

    Parameters
    ----------
    analysis : relax.phase.relaxed.RelaxedAnalysis
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import colormaps

    cfg, pts = analysis.config, analysis.points
    tpl = list(cfg["templates"])
    gv = sorted(set(cfg["gamma"]))
    col = {g: colormaps["viridis"](0.9 * k / max(1, len(gv) - 1)) for k, g in enumerate(gv)}
    fams = set()
    with matplotlib.rc_context(STYLE):
        fig = _new_figure(1.25 * len(tpl) + 1.3)
        axes = fig.subplots(len(tpl), 1, sharex=True, squeeze=False)[:, 0]
        for ax, t in zip(axes, tpl):
            n, big = 0, 0.0
            for p in pts:
                o = p.outcomes.get(t)
                if o is None or o.status != "minimum":
                    continue
                k = gv.index(p.gamma)
                x = p.r * 1.04 ** (k - (len(gv) - 1) / 2)
                d = o.E - o.E_fixed_ref
                err = o.E_error if np.isfinite(o.E_error) else 0.0
                ax.errorbar(x, d, yerr=err, fmt=MARKERS[o.family], ms=3.4, color=col[p.gamma], mec="k", mew=0.3,
                            elinewidth=0.8, capsize=1.5, zorder=3)
                ax.plot(x, o.E_relaxed - o.E_fixed, ".", ms=2.5, color="0.55", zorder=2)
                big = max(big, abs(d) + err, abs(o.E_relaxed - o.E_fixed))
                fams.add(o.family)
                n += 1
            ax.axhline(0.0, color="0.4", lw=0.6)
            ax.set_xscale("log")
            if big > 50:
                ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylabel(r"$\Delta\mathcal{E}$ ($\kappa$)")
            ax.set_title(f"{t} template" + ("" if n else ": no certified minimum"), loc="left", fontsize=7, pad=2)
        re = _edges(cfg["r"], True)
        axes[-1].set_xlim(re[0], re[-1])
        _grid_ticks(axes[-1].xaxis, cfg["r"])
        axes[-1].set_xlabel(r"droplet size $r = H_0 R$")
        handles = [Line2D([], [], marker="s", ls="", ms=4, color=col[g], label=rf"$\Gamma$ = {g:.3g}") for g in gv]
        handles += [Line2D([], [], marker=MARKERS[f], ls="", ms=3.4, mfc="0.7", mec="k", mew=0.3,
                           label=f"{CLASS_NAME[f]} minimum") for f in TEMPLATE_NAMES + ("other",)
                    if f in fams or f != "other"]
        handles.append(Line2D([], [], marker=".", ls="", ms=3, color="0.55", label="same mesh, coarse level"))
        fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=6, handlelength=1.2,
                   columnspacing=0.8)
        fixed = analysis.fixed_source if analysis.has_fixed_table else f"templates at {cfg['vertices']} v"
        fig.suptitle(r"certified minima: $\Delta\mathcal{E} = \mathcal{E}_{\mathrm{extrapolated}} - "
                     r"\mathcal{E}_{\mathrm{fixed}}$" + f"\n(fixed: {fixed})", fontsize=6.5)
    if path is not None:
        save_figure(fig, path)
    return fig
