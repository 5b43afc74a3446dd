"""Figures of the cooling-path diagram and of the relaxed Fig. 3 (:mod:`relax.workflows.cooling`).

- :func:`plot_cooling_diagram`: the sphere's first critical tension Γ_c against r, each point labelled
  by its mode and what the droplet falls to, over the fixed-template sphere–icosahedron and
  icosahedron–platelet boundaries of the paper's Table 1 and of our templates in both E_H conventions;
- :func:`plot_faceting_sizes`: per Γ, the smallest r with a certified faceted minimum against Υ,
  beside the fixed-template critical sizes of :func:`relax.phase.diagram.critical_sizes`.
"""
from __future__ import annotations

import numpy as np

from .plots import STYLE, _new_figure, save_figure

__all__ = ["plot_cooling_diagram", "plot_faceting_sizes"]


def _tables(vertices):
    from ..tables.energy_tables import paper_table, table_from_mapping
    from ..tables.table1 import compute_table
    from shapes.names import TEMPLATE_NAMES

    out = {"paper's Table 1": paper_table()}
    t = compute_table(vertices=vertices, convention="signed")
    for conv in ("signed", "paper"):
        data = {k: dict(t[k], E_H=t[k]["E_H_" + conv]) for k in TEMPLATE_NAMES}
        out[f"our templates, {conv} E_H"] = table_from_mapping(data, name=f"ours-{conv}", convention=conv)
    return out


def plot_cooling_diagram(doc, path=None, table_vertices=10242):
    """Γ_c(r) of the sphere branch over the fixed-template boundaries (see the module docstring)."""
    import matplotlib

    from ..phase import diagram as phase

    pts = doc["points"]
    rs = np.array([p["r"] for p in pts])
    with matplotlib.rc_context(STYLE):
        fig = _new_figure(2.8)
        ax = fig.add_subplot(111)
        rr = np.geomspace(max(0.5, rs.min() / 1.5), rs.max() * 1.5, 200)
        for (label, table), ls in zip(_tables(table_vertices).items(), ("-", "--", ":")):
            for a, b, col in (("sphere", "icosahedron", "#1f5fa8"), ("icosahedron", "platelet", "#b8401e")):
                g = phase.boundary_gamma(table, a, b, rr, doc["upsilon"], doc["pi"])
                ok = np.isfinite(g) & (g > 0)
                if ok.any():
                    ax.plot(rr[ok], g[ok], ls, color=col, lw=0.8, label=f"{a[:3]}–{b[:3]}, {label}")
        for p in pts:
            if p.get("no_start"):
                ax.text(p["r"], doc["start"], "no\nstart", fontsize=5, ha="center", va="top", color="#777777")
                continue
            if p["gamma_c"] is None:
                ax.annotate("", xy=(p["r"], doc["stop"]), xytext=(p["r"], doc["stop"] * 3),
                            arrowprops=dict(arrowstyle="->", color="#2e8b57", lw=1.0))
                ax.text(p["r"], doc["stop"] * 3.3, "stable", fontsize=5, ha="center", color="#2e8b57")
                continue
            j = p.get("jumped_to") or {}
            ax.plot([p["r"]], [p["gamma_c"]], "o", color="#d62728", ms=4)
            below = sum(q["gamma_c"] is not None for q in pts[:pts.index(p)]) % 2   # alternate, not to overlap
            ax.annotate(f"l = {p['mode_l']} ×{p['multiplicity']}, {p.get('kind') or '?'}\n→ {j.get('class', '?')} "
                        f"({j.get('status', '?')})", (p["r"], p["gamma_c"]),
                        textcoords="offset points", xytext=(4, -14 if below else 2), fontsize=5)
        ax.set_xscale("log")
        ax.set_xlim(rr[0], rr[-1])
        # the sizes of the study as plain tick labels (log minor labels overlap on a short range)
        from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

        ax.xaxis.set_major_locator(FixedLocator(sorted(set(rs.tolist()))))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x:g}"))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_yscale("log")
        ax.set_ylim(doc["stop"] * 0.7, doc["start"] * 1.3)
        ax.set_xlabel(r"$r = H_0 R$")
        ax.set_ylabel(r"$\Gamma$")
        ax.set_title(rf"sphere's first critical $\Gamma_c(r)$, $\Upsilon = {doc['upsilon']:g}$, $\Pi = {doc['pi']:g}$",
                     fontsize=7)
        # below the axes, so that it hides no point, arrow or label
        ax.legend(fontsize=4.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
        if path is not None:
            save_figure(fig, path)
    return fig


def plot_faceting_sizes(doc, path=None):
    """Smallest r with a certified faceted minimum (and where it beats the sphere) against Υ, per Γ,
    beside the fixed-template critical sizes of the paper's Table 1."""
    import matplotlib

    from ..phase import diagram as phase
    from ..tables.energy_tables import paper_table

    ups = np.linspace(0.0, doc["upsilon_max"], 81)
    with matplotlib.rc_context(STYLE):
        fig = _new_figure(2.8)
        ax = fig.add_subplot(111)
        cs = phase.critical_sizes(paper_table(), tuple(doc["gammas"]), (doc["pi"],), upsilon=ups)
        for i, c in enumerate(doc["curves"]):
            col = ("#1f5fa8", "#c0392b", "#2e8b57")[i % 3]
            roots = cs.faceting[i].roots
            for j in range(roots.shape[1]):
                ax.plot(cs.upsilon, roots[:, j], "-", color=col, lw=0.8,
                        label=rf"fixed templates (Table 1), $\Gamma$ = {c['gamma']:g}" if j == 0 else None)
            u = np.array(c["upsilon"], dtype=float)
            f = np.array([np.nan if x is None else x for x in c["r_faceted"]], dtype=float)
            lo = np.array([np.nan if x is None else x for x in c["r_lower"]], dtype=float)
            if np.isfinite(f).any():
                ax.plot(u, f, "o", color=col, ms=3, label=rf"certified faceted minimum exists, $\Gamma$ = {c['gamma']:g}")
            if np.isfinite(lo).any():
                ax.plot(u, lo, "s", color=col, ms=3, mfc="none", label=rf"faceted below the sphere, $\Gamma$ = {c['gamma']:g}")
            if not c["any_faceted"]:
                ax.text(0.02, 0.95 - 0.07 * i, rf"$\Gamma$ = {c['gamma']:g}: no certified faceted minimum for r in "
                        f"{min(doc['rs']):g}–{max(doc['rs']):g}, Υ ≤ {doc['upsilon_max']:g}", transform=ax.transAxes,
                        fontsize=5.5, color=col, va="top")
        ax.set_xlabel(r"$\Upsilon$")
        ax.set_ylabel(r"$r = H_0 R$")
        ax.set_yscale("log")
        ax.legend(fontsize=5, loc="lower right")
        if path is not None:
            save_figure(fig, path)
    return fig
