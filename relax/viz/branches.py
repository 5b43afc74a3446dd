"""Figures of a branch of minima (a continuation's ``branch.csv`` and ``critical.json``).

- :func:`plot_branch_energy`: E − E_sphere (the fixed sphere template at the same parameters)
  against the parameter, one colour per shape class, cooling and heating apart, the jumps drawn,
  and for Γ a second axis with the tension γ in mN/m for the paper's material values
  (κ = 10³ k_BT, 1/H0 = 58 nm: κH0² ≈ 1.22 mN/m, :mod:`relax.phase.units`);
- :func:`plot_branch_spectrum`: λ_min against the parameter with the critical points marked.

Both take plain data (rows as dicts of numbers and strings, the critical list) and a path.
"""
from __future__ import annotations

import numpy as np

from .plots import STYLE, _new_figure, save_figure

__all__ = ["plot_branch_energy", "plot_branch_spectrum", "CLASS_COLOURS", "PAPER_KAPPA_KT", "PAPER_H0_INV_NM"]

CLASS_COLOURS = {"sphere-like": "#1f5fa8", "icosahedral": "#b07d00", "platelet": "#b8401e", "other": "#555555"}
#: the paper's material values for the second axis (κ in k_BT, 1/H0 in nm)
PAPER_KAPPA_KT = 1e3
PAPER_H0_INV_NM = 58.0
_MARK = {"cool": "v", "heat": "^", "forward": ">", "back": "<"}
_LABEL = {"gamma": r"$\Gamma = \gamma/(\kappa H_0^2)$", "r": r"$r = H_0 R$", "upsilon": r"$\Upsilon$",
          "pi": r"$\Pi$"}


def _num(row, key):
    try:
        return float(row[key])
    except (TypeError, ValueError):
        return np.nan


def _steps(rows):
    return [r for r in rows if r["kind"] in ("start", "step", "critical")]


def plot_branch_energy(rows, critical, reference, path=None, param="gamma"):
    """E − E_sphere against the parameter.

    Parameters
    ----------
    rows : list of dict
        ``branch.csv`` rows (``value, E, class, direction, kind, status``).
    critical : list of dict
        ``critical.json``.
    reference : callable
        ``reference(value) -> E`` of the fixed sphere template (the zero of the plot).
    path : path, optional
    param : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    with matplotlib.rc_context(STYLE):
        fig = _new_figure(2.6)
        ax = fig.add_subplot(111)
        ys = []
        for direction in dict.fromkeys(r["direction"] for r in rows):
            pts = [r for r in _steps(rows) if r["direction"] == direction]
            for cls in dict.fromkeys(r["class"] for r in pts):
                sel = [r for r in pts if r["class"] == cls]
                x = np.array([_num(r, "value") for r in sel])
                y = np.array([_num(r, "E") - reference(_num(r, "value")) for r in sel])
                ys += list(y)
                ax.plot(x, y, _MARK.get(direction, "o"), ms=3.2, color=CLASS_COLOURS.get(cls, "#555555"),
                        mfc="none" if direction in ("heat", "back") else None, label=f"{cls}, {direction}")
        for r in rows:
            if r["kind"].startswith("jump"):
                x, y = _num(r, "value"), _num(r, "E") - reference(_num(r, "value"))
                if np.isfinite(y):
                    ys.append(y)
                    ax.plot([x], [y], "x", ms=4, color=CLASS_COLOURS.get(r["class"], "#555555"))
                    ax.annotate(r["status"], (x, y), textcoords="offset points", xytext=(3, -2), fontsize=5)
        for c in critical:
            ax.axvline(c["value"], color="#999999", lw=0.6, ls=":")
            j = c.get("jumped_to") or {}
            ax.text(c["value"], 0.98, f" {c['kind']}, l = {c['mode_l']}\n → {j.get('class', '?')}",
                    transform=ax.get_xaxis_transform(), fontsize=5, va="top", ha="left")
        ys = np.asarray([y for y in ys if np.isfinite(y)])
        if ys.size and np.ptp(ys) > 100 * max(np.median(np.abs(ys)), 1e-6):
            ax.set_yscale("symlog", linthresh=max(1e-3, float(np.median(np.abs(ys)))))
        ax.set_xlabel(_LABEL.get(param, param))
        ax.set_ylabel(r"$\mathcal{E} - \mathcal{E}_{\mathrm{sphere}}$ ($\kappa$)")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.legend(fontsize=5.5, loc="lower left")
        if param == "gamma":
            from ..phase.units import tension_scale_mN_per_m

            s = tension_scale_mN_per_m(PAPER_KAPPA_KT, PAPER_H0_INV_NM)
            top = ax.secondary_xaxis("top", functions=(lambda g: g * s, lambda t: t / s))
            top.xaxis.set_major_locator(MaxNLocator(5))
            top.set_xlabel(r"$\gamma$ (mN/m; $\kappa = 10^3 k_BT$, $H_0^{-1}$ = 58 nm)")
        if path is not None:
            save_figure(fig, path)
    return fig


def plot_branch_spectrum(rows, critical, path=None, param="gamma"):
    """λ_min (κ/R⁴, area metric) of every step against the parameter, critical points marked."""
    import matplotlib
    from matplotlib.ticker import MaxNLocator

    with matplotlib.rc_context(STYLE):
        fig = _new_figure(2.3)
        ax = fig.add_subplot(111)
        for direction in dict.fromkeys(r["direction"] for r in rows):
            pts = [r for r in _steps(rows) if r["direction"] == direction]
            x = np.array([_num(r, "value") for r in pts])
            y = np.array([_num(r, "lambda_min") for r in pts])
            o = np.argsort(x)
            ax.plot(x[o], y[o], _MARK.get(direction, "o") + "-", ms=3, lw=0.7, label=direction)
        ax.axhline(0.0, color="k", lw=0.5)
        for c in critical:
            ax.plot([c["value"]], [0.0], "x", color="#d62728", ms=6, mew=1.2)
            ax.annotate(f"{c['value']:.4g}: {c['kind']}, l = {c['mode_l']} ×{c['multiplicity']}", (c["value"], 0.0),
                        textcoords="offset points", xytext=(3, 6), fontsize=5.5)
        ax.set_xlabel(_LABEL.get(param, param))
        ax.set_ylabel(r"$\lambda_{\min}$ ($\kappa/R^4$)")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.legend(fontsize=6)
        if path is not None:
            save_figure(fig, path)
    return fig
