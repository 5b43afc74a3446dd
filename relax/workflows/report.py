"""Figures and report.md of a validation sweep (:mod:`relax.workflows.sweep`).

- ``phase_relaxed.png``: the fixed-template phase diagram of our own templates
  at the sweep's resolution, under the paper and the signed E_H conventions
  (coloured regions), with the relaxed winner at each grid point on top
  (markers; a cross where the winning relaxation left its template family);
- ``agreement.png``: where the relaxed winner equals the fixed-template one;
- ``gain.png``: E_relaxed - E_fixed per template over the grid.

The fixed-template winner at a grid point is the lowest ``E_fixed`` among the
templates (the same meshes, unrelaxed, signed E_H: what the relaxer starts
from).  The relaxed winner is the *shape class* (sphere-like -> sphere,
icosahedral -> icosahedron, platelet, other) of the lowest ``E_relaxed``
(two templates that relax to the same shape differ only by discretisation);
the template it started from is listed too.  Relaxations that left
their family or ran away still count in the comparison (their energy is real)
but are listed, because their shape is no longer the template's.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shapes.names import TEMPLATE_NAMES

from .sweep import read_results

__all__ = ["summarise", "write_report"]

COLORS = {"sphere": "#cfe2f3", "icosahedron": "#fbe38e", "platelet": "#f4b6a6", "other": "#d9d9d9"}
MARKER_COLORS = {"sphere": "#1f5fa8", "icosahedron": "#c08a00", "platelet": "#b8401e", "other": "#7f7f7f"}
CLASS_TO_SHAPE = {"sphere-like": "sphere", "icosahedral": "icosahedron", "platelet": "platelet", "other": "other"}


def summarise(out):
    """Per-point winners and agreement from ``out/results.csv``.

    Returns
    -------
    dict with ``points`` (list of dicts: r, gamma, fixed_winner, relaxed_winner,
    agree, left (templates that left their family)), ``agreement_fraction``,
    ``complete`` (every template of every point present), ``config``.
    """
    out = Path(out)
    cfg = json.loads((out / "sweep.json").read_text())
    rows = read_results(out / "results.csv")
    by_point = {}
    for row in rows:
        by_point.setdefault(int(row["point"]), []).append(row)
    points = []
    for p in sorted(by_point):
        rs = by_point[p]
        names = [r["template"] for r in rs]
        Ef = np.array([float(r["E_fixed"]) for r in rs])
        Er = np.array([float(r["E_relaxed"]) for r in rs])
        left = [r["template"] for r in rs if r["left_family"] == "1"]
        fixed = names[int(np.argmin(Ef))]
        best = rs[int(np.argmin(Er))]
        relaxed = CLASS_TO_SHAPE.get(best["class"], "other")
        points.append({"point": p, "r": float(rs[0]["r"]), "gamma": float(rs[0]["gamma"]),
                       "fixed_winner": fixed, "relaxed_winner": relaxed, "relaxed_from": best["template"],
                       "agree": fixed == relaxed,
                       "left": left, "complete": len(rs) == len(cfg["templates"]),
                       "statuses": {r["template"]: r["status"] for r in rs},
                       "classes": {r["template"]: r["class"] for r in rs},
                       "gain": {r["template"]: float(r["E_relaxed"]) - float(r["E_fixed"]) for r in rs}})
    full = [p for p in points if p["complete"]]
    frac = float(np.mean([p["agree"] for p in full])) if full else float("nan")
    return {"points": points, "agreement_fraction": frac,
            "complete": len(full) == len(cfg["r"]) * len(cfg["gamma"]), "config": cfg}


def _background(ax, table, upsilon, pi, r_lim, g_lim):
    from matplotlib.colors import ListedColormap

    from ..phase import diagram as phase

    r = np.geomspace(r_lim[0], r_lim[1], 300)
    g = np.linspace(g_lim[0], g_lim[1], 240)
    Rg, Gg = np.meshgrid(r, g)
    idx = np.asarray(phase.lowest_shape(table, Rg, Gg, upsilon, pi))   # 0 sphere, 1 icosahedron, 2 platelet
    cmap = ListedColormap([COLORS[t] for t in TEMPLATE_NAMES])
    ax.pcolormesh(Rg, Gg, idx, cmap=cmap, vmin=-0.5, vmax=2.5, shading="auto", rasterized=True)
    ax.set_xscale("log")


def _limits(values, log=False):
    v = np.asarray(sorted(set(values)))
    if len(v) == 1:
        return (v[0] / 2, v[0] * 2) if log else (v[0] - 0.5, v[0] + 0.5)
    if log:
        f = (v[-1] / v[0]) ** (0.5 / (len(v) - 1))
        return v[0] / f, v[-1] * f
    d = 0.5 * (v[-1] - v[0]) / (len(v) - 1)
    return v[0] - d, v[-1] + d


def write_report(out, tables=None, overwrite=True):
    """Write the three figures and ``report.md`` into ``out``.

    Parameters
    ----------
    out : path
        A sweep folder.
    tables : dict, optional
        ``{"paper": EnergyTable, "signed": EnergyTable}`` of our templates at the
        sweep's resolution; computed when omitted.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from ..viz.plots import MATHTEXT

    out = Path(out)
    s = summarise(out)
    cfg = s["config"]
    if tables is None:
        from ..tables.table1 import compute_table
        from ..tables.energy_tables import table_from_mapping

        tables = {}
        t = compute_table(vertices=cfg["vertices"], convention="signed", core=cfg["core"])   # rows hold both E_H
        for conv in ("paper", "signed"):
            rows = {k: dict(t[k], E_H=t[k]["E_H_" + conv]) for k in TEMPLATE_NAMES}
            tables[conv] = table_from_mapping(rows, name=f"ours-{conv}-{cfg['vertices']}", convention=conv)
    pts = s["points"]
    r_lim = _limits([p["r"] for p in pts] or cfg["r"], log=True)
    g_lim = _limits([p["gamma"] for p in pts] or cfg["gamma"])

    # Computer Modern math: DejaVu Sans has no calligraphic E, and the fallback logs
    # "Substituting symbol E from STIXNonUnicode" into every job's output
    with matplotlib.rc_context(MATHTEXT):
        # 1. phase diagrams with the relaxed winners
        fig, axes = plt.subplots(1, 2, figsize=(7.0, 3.4), sharey=True, constrained_layout=True)
        for ax, conv in zip(axes, ("paper", "signed")):
            _background(ax, tables[conv], cfg["upsilon"], cfg["pi"], r_lim, g_lim)
            for p in pts:
                w = p["relaxed_winner"]
                mk = "X" if p["relaxed_from"] in p["left"] else "o"
                ax.scatter(p["r"], p["gamma"], s=46, marker=mk, color=MARKER_COLORS[w], edgecolor="black",
                           linewidth=0.6, zorder=3)
            ax.set_xlabel(r"droplet size $r = H_0 R$")
            ax.set_title(f"fixed templates, $\\mathcal{{E}}_H$ {conv}", fontsize=9)
        axes[0].set_ylabel(r"$\Gamma = \gamma/(\kappa H_0^2)$")
        handles = [Patch(facecolor=COLORS[t], edgecolor="grey", label=f"{t} (fixed)") for t in TEMPLATE_NAMES]
        handles += [Line2D([], [], marker="o", ls="", color=MARKER_COLORS[t], markeredgecolor="black",
                           label=f"relaxed winner: {t}") for t in TEMPLATE_NAMES + ("other",)]
        handles += [Line2D([], [], marker="X", ls="", color="grey", markeredgecolor="black",
                           label="winner left its family")]
        fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=7, frameon=False)
        fig.suptitle(f"Relaxed winners on the fixed-template diagram ($\\Upsilon$ = {cfg['upsilon']:g}, "
                     f"$\\Pi$ = {cfg['pi']:g}, {cfg['vertices']} vertices)", fontsize=9)
        fig.savefig(out / "phase_relaxed.png", dpi=200)
        plt.close(fig)

        # 2. agreement map
        fig, ax = plt.subplots(figsize=(3.6, 3.0), constrained_layout=True)
        for p in pts:
            ax.scatter(p["r"], p["gamma"], s=70, marker="s", color="#4daf4a" if p["agree"] else "#e41a1c",
                       edgecolor="black", linewidth=0.5)
        ax.set_xscale("log")
        ax.set_xlim(*r_lim)
        ax.set_ylim(*g_lim)
        ax.set_xlabel(r"$r = H_0 R$")
        ax.set_ylabel(r"$\Gamma$")
        ax.set_title(f"relaxed winner = fixed winner: {100 * s['agreement_fraction']:.0f} %", fontsize=9)
        ax.legend(handles=[Patch(color="#4daf4a", label="agree"), Patch(color="#e41a1c", label="differ")],
                  fontsize=7, loc="best")
        fig.savefig(out / "agreement.png", dpi=200)
        plt.close(fig)

        # 3. energy gain per template
        fig, axes = plt.subplots(1, len(cfg["templates"]), figsize=(7.0, 2.6), constrained_layout=True, squeeze=False)
        for ax, t in zip(axes[0], cfg["templates"]):
            xs = [p["r"] for p in pts if t in p["gain"]]
            ys = [p["gamma"] for p in pts if t in p["gain"]]
            cs = [p["gain"][t] for p in pts if t in p["gain"]]
            sc = ax.scatter(xs, ys, c=cs, s=80, marker="s", cmap="viridis_r", edgecolor="black", linewidth=0.4)
            fig.colorbar(sc, ax=ax, label=r"$\mathcal{E}_{relaxed} - \mathcal{E}_{fixed}$ ($\kappa$)")
            ax.set_xscale("log")
            ax.set_xlim(*r_lim)
            ax.set_ylim(*g_lim)
            ax.set_title(t, fontsize=9)
            ax.set_xlabel(r"$r$")
        axes[0][0].set_ylabel(r"$\Gamma$")
        fig.savefig(out / "gain.png", dpi=200)
        plt.close(fig)

    # report.md
    lines = [f"# Validation sweep: does the fixed-template phase diagram survive relaxation?", "",
             f"Grid: r = {', '.join(f'{x:g}' for x in cfg['r'])}; Γ = {', '.join(f'{x:g}' for x in cfg['gamma'])}; "
             f"Υ = {cfg['upsilon']:g}, Π = {cfg['pi']:g}; templates {', '.join(cfg['templates'])} at "
             f"{cfg['vertices']} vertices, defect core {cfg['core']:g} R; at most {cfg['max_iter']} iterations, "
             f"force-density tolerance {cfg['tol']:g}.", "",
             f"Points complete: {sum(p['complete'] for p in pts)} of {len(cfg['r']) * len(cfg['gamma'])}.",
             f"**Agreement** (class of the lowest relaxed shape = lowest fixed template, same meshes, signed E_H): "
             f"**{100 * s['agreement_fraction']:.0f} %** of the complete points.", "",
             "![phase diagram with relaxed winners](phase_relaxed.png)", "",
             "![agreement](agreement.png)", "", "![relaxed energy gain](gain.png)", "",
             "## Every point", "",
             "| r | Γ | fixed winner | relaxed winner (from) | agree | left family | statuses | relaxed classes |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for p in pts:
        lines.append(f"| {p['r']:g} | {p['gamma']:g} | {p['fixed_winner']} | {p['relaxed_winner']} "
                     f"({p['relaxed_from']}) | "
                     f"{'yes' if p['agree'] else 'no'} | {', '.join(p['left']) or '—'} | "
                     f"{', '.join(f'{k}: {v}' for k, v in p['statuses'].items())} | "
                     f"{', '.join(f'{k}: {v}' for k, v in p['classes'].items())} |")
    left_pts = [p for p in pts if p["left"]]
    lines += ["", "## What the diagram looks like after relaxation", ""]
    changed = [p for p in pts if not p["agree"]]
    if not pts:
        lines.append("No results yet.")
    else:
        lines.append(f"- The relaxed winner differs from the fixed-template winner at {len(changed)} of "
                     f"{len(pts)} points" + (": " + "; ".join(f"(r = {p['r']:g}, Γ = {p['gamma']:g}) "
                                                             f"{p['fixed_winner']} → {p['relaxed_winner']}"
                                                             for p in changed) if changed else "") + ".")
        lines.append(f"- Relaxations that left their template family (SPEC section 5): {len(left_pts)} points"
                     + (": " + "; ".join(f"(r = {p['r']:g}, Γ = {p['gamma']:g}) {', '.join(p['left'])}"
                                         for p in left_pts) if left_pts else "") + ".")
        cls = {}
        for p in pts:
            for t, c in p["classes"].items():
                cls.setdefault(t, {}).setdefault(c, 0)
                cls[t][c] += 1
        for t, d in cls.items():
            lines.append(f"- relaxed {t} templates became: " + ", ".join(f"{c} ×{n}" for c, n in sorted(d.items())))
    lines += ["", "Rows: `results.csv` (one per point and template); wall times: `timings.csv`; relaxed meshes: "
              "`meshes/`. Regenerate this report with `python scripts/validate_phase_diagram.py --report-only "
              "--out <this folder>`.", ""]
    (out / "report.md").write_text("\n".join(lines))
    return s
