"""Publication figures for the fixed-template analysis (paper Figs. 1f, 2d, 3).

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, so
nothing here touches pyplot's global state or needs a display.  They are sized
for one journal column (3.4 in wide) with 8 pt text.  :func:`save_figure`
picks the format from the file extension: ``.png`` (300 dpi), ``.pdf`` or
``.svg``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import LogLocator, NullFormatter, StrMethodFormatter

from relax.phase.diagram import PAIRS, CriticalSizes, PhaseDiagram
from relax.tables.energy_tables import SHAPES

__all__ = [
    "COLUMN_WIDTH_IN",
    "STYLE",
    "save_figure",
    "plot_phase_diagram",
    "plot_critical_sizes",
    "plot_delta_gamma",
]

#: Single-column width of a two-column journal page, inches.
COLUMN_WIDTH_IN = 3.4
_FORMATS = {".png", ".pdf", ".svg"}
#: Computer Modern math (it has the calligraphic E of the energy terms; DejaVu Sans, the default,
#: does not, and matplotlib then logs "Substituting symbol E from STIXNonUnicode" at INFO level)
MATHTEXT = {"mathtext.fontset": "cm"}
_STYLE = {
    "font.size": 8,
    "axes.labelsize": 8,
    "axes.titlesize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.2,
    "axes.linewidth": 0.6,
    "legend.frameon": False,
    **MATHTEXT,
}
#: The figures' rcParams (8 pt text, Computer Modern mathtext: no font substitution), for
#: ``matplotlib.rc_context(STYLE)`` around figures built elsewhere (relax.workflows.report).
STYLE = _STYLE
#: Region colours: sphere, icosahedron (yellow, as in the paper), platelet.
SHAPE_COLOURS = ("#cfe3f5", "#fbe38e", "#f4b6a6")
_GAMMA_COLOURS = ("#1f5fa8", "#c0392b", "#2e8b57", "#7d3c98", "#d68910")


def _new_figure(height_in: float) -> Figure:
    fig = Figure(figsize=(COLUMN_WIDTH_IN, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` to ``path``; the format follows the extension.

    Raises
    ------
    ValueError
        Unsupported extension, or a missing parent directory.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in _FORMATS:
        raise ValueError(f"figure file {str(path)!r}: unsupported extension {path.suffix!r}; use .png, .pdf or .svg")
    if not path.parent.exists():
        raise ValueError(f"figure file {str(path)!r}: directory {str(path.parent)!r} does not exist")
    with matplotlib.rc_context(_STYLE):
        fig.savefig(path, dpi=300 if ext == ".png" else None)
    return path


def _pi_label(pi: float) -> str:
    if pi == 0:
        return r"$\Pi = 0$"
    exp = int(np.floor(np.log10(pi)))
    mant = pi / 10**exp
    if np.isclose(mant, 1.0):
        return rf"$\Pi = 10^{{{exp}}}$"
    return rf"$\Pi = {mant:.2g}\times10^{{{exp}}}$"


def _pi_style(pi: float) -> str:
    return "--" if pi == 0 else "-"


def plot_phase_diagram(pd: PhaseDiagram, path: str | Path | None = None) -> Figure:
    """Paper Fig. 2d: lowest-energy template in the (r, Γ) plane.

    Regions are coloured for the largest Π in ``pd.pis``; phase boundaries
    (where the pairwise boundary is a true phase boundary) are dashed for
    Π = 0 and solid for Π > 0; the Eq. (5) bounds are dotted; the peak
    r = 2ΔW/ΔH is marked.

    Parameters
    ----------
    pd : PhaseDiagram
    path : str or Path, optional
        If given, the figure is saved there (see :func:`save_figure`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(3.2)
        ax = fig.add_subplot()
        pi_col = max(pd.pis)
        cmap = ListedColormap(SHAPE_COLOURS)
        norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
        ax.pcolormesh(pd.r, pd.gamma, pd.lowest[pi_col], cmap=cmap, norm=norm, shading="nearest",
                      rasterized=True)
        for p in pd.pis:
            for name in PAIRS:
                c = pd.boundaries[p][name]
                ax.plot(c.r, np.where(c.stable, c.gamma, np.nan), _pi_style(p), color="k", lw=1.0)
        b = pd.bounds
        for val in (b.lower, b.upper):
            ax.axhline(val, ls=":", color="0.25", lw=0.9)
        ax.plot([pd.r_peak], [b.upper], marker="v", ms=4, color="0.25", ls="none")
        ax.set_xscale("log")
        ax.set_xlim(pd.r[0], pd.r[-1])
        ax.set_ylim(pd.gamma[0], pd.gamma[-1])
        ax.set_xlabel(r"droplet size $r = H_0 R$")
        ax.set_ylabel(r"surface tension $\Gamma = \gamma/(\kappa H_0^2)$")
        ax.set_title(rf"table '{pd.table.name}' ($\mathcal{{E}}_H$: {pd.table.convention}), $\Upsilon = {pd.upsilon:g}$")
        handles = [Patch(facecolor=SHAPE_COLOURS[i], edgecolor="0.5", lw=0.4, label=s) for i, s in enumerate(SHAPES)]
        handles += [Line2D([], [], color="k", ls=_pi_style(p), label=_pi_label(p)) for p in pd.pis]
        handles.append(Line2D([], [], color="0.25", ls=":", label="Eq. (5) bounds"))
        handles.append(Line2D([], [], color="0.25", ls="none", marker="v", ms=4,
                              label=r"$r = 2\Delta\mathcal{E}_W/\Delta\mathcal{E}_H$"))
        fig.legend(handles=handles, loc="outside lower center", ncol=3, handlelength=1.8, columnspacing=0.8)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_critical_sizes(cs: CriticalSizes, path: str | Path | None = None) -> Figure:
    """Paper Fig. 3: critical r for (a) faceting and (b) flattening versus Υ.

    Every positive root of ℰ_a = ℰ_b is drawn; colours are Γ values, dashed
    Π = 0 and solid Π > 0.  Thin vertical lines mark the Υ beyond which every
    droplet larger than r_min is icosahedral; the dotted line is r_min.
    """
    with matplotlib.rc_context(_STYLE):
        fig = _new_figure(5.0)
        axes = fig.subplots(2, 1, sharex=True)
        panels = (("(a) faceting, sphere–icosahedron", cs.faceting),
                  ("(b) flattening, icosahedron–platelet", cs.flattening))
        for ax, (title, curves) in zip(axes, panels):
            for curve in curves:
                colour = _GAMMA_COLOURS[cs.gammas.index(curve.gamma) % len(_GAMMA_COLOURS)]
                for k in range(curve.roots.shape[1]):
                    col = curve.roots[:, k]
                    if np.any(np.isfinite(col)):
                        ax.plot(cs.upsilon, col, _pi_style(curve.pi), color=colour)
            ax.set_yscale("log")
            lo, hi = ax.get_ylim()
            ax.set_ylim(lo, min(hi, 1e5))
            ax.set_ylabel(r"critical size $r = H_0 R$")
            ax.set_title(title, loc="left")
        for (g, p), v in cs.upsilon_all_ico.items():
            if np.isfinite(v) and cs.upsilon[0] <= v <= cs.upsilon[-1]:
                colour = _GAMMA_COLOURS[cs.gammas.index(g) % len(_GAMMA_COLOURS)]
                axes[0].axvline(v, color=colour, ls=_pi_style(p), lw=0.6, alpha=0.7)
        axes[0].axhline(cs.r_min, color="0.3", ls=":", lw=0.8)
        axes[1].set_xlabel(r"$\Upsilon = Y/(\kappa H_0^2)$")
        axes[1].set_xlim(cs.upsilon[0], cs.upsilon[-1])
        handles = [Line2D([], [], color=_GAMMA_COLOURS[i % len(_GAMMA_COLOURS)], label=rf"$\Gamma = {g:g}$")
                   for i, g in enumerate(cs.gammas)]
        handles += [Line2D([], [], color="k", ls=_pi_style(p), label=_pi_label(p)) for p in cs.pis]
        handles.append(Line2D([], [], color="0.3", ls=":", label=r"$r_{\min} = 2\Delta\mathcal{E}_W/\Delta\mathcal{E}_H$"))
        handles.append(Line2D([], [], color="0.3", lw=0.6, label=r"all $r > r_{\min}$ icosahedral beyond"))
        fig.legend(handles=handles, loc="outside lower center", ncol=2, handlelength=1.8, columnspacing=0.8)
        fig.suptitle(f"table '{cs.table.name}' ($\\mathcal{{E}}_H$: {cs.table.convention})", fontsize=8)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_delta_gamma(R_um: Any, delta_gamma: Any, *, fit: Any = None, label: str = "model",
                     path: str | Path | None = None) -> Figure:
    """Paper Fig. 1f: Δγ = γ_sph-ico − γ_ico-pla (mN/m) versus R (µm).

    Parameters
    ----------
    R_um, delta_gamma : array_like, shape (n,)
        The model curve (µm, mN/m).
    fit : relax.phase.fit.FitResult, optional
        If given, its data (with error bars when σ is known) and a residual
        panel are drawn, and the legend gives the fitted Y and 1/H0.
    label : str
        Legend label of the curve when ``fit`` is None.
    path : str or Path, optional
    """
    R = np.asarray(R_um, dtype=float)
    dg = np.asarray(delta_gamma, dtype=float)
    with matplotlib.rc_context(_STYLE):
        if fit is None:
            fig = _new_figure(2.5)
            ax = fig.add_subplot()
            ax.plot(R, dg, color=_GAMMA_COLOURS[1], label=label)
            ax.set_xlabel(r"droplet radius $R$ (µm)")
        else:
            fig = _new_figure(3.2)
            ax, axr = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
            d = fit.data
            ax.errorbar(d.R_um, d.delta_gamma, yerr=d.sigma, fmt="o", ms=3, color="0.2", ecolor="0.5",
                        elinewidth=0.6, capsize=1.5, label="data")
            ax.plot(R, dg, color=_GAMMA_COLOURS[1],
                    label=(rf"fit: $Y = {fit.Y_mN_per_m:.2f} \pm {fit.Y_err:.2f}$ mN/m," "\n"
                           rf"$H_0^{{-1}} = {fit.H0_inv_nm:.1f} \pm {fit.H0_inv_err:.1f}$ nm"))
            axr.axhline(0, color="0.5", lw=0.6)
            axr.errorbar(d.R_um, fit.residuals, yerr=d.sigma, fmt="o", ms=2.5, color="0.2", ecolor="0.5",
                         elinewidth=0.6, capsize=1.5)
            axr.set_ylabel("resid.\n(mN/m)")
            axr.set_xlabel(r"droplet radius $R$ (µm)")
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(StrMethodFormatter("{x:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(r"$\Delta\gamma = \gamma_{\rm sph-ico} - \gamma_{\rm ico-pla}$ (mN/m)")
        ax.legend(loc="upper right")
    if path is not None:
        save_figure(fig, path)
    return fig
