"""Figures and report.md of a validation sweep (:mod:`relax.workflows.sweep`), from its results.csv.

The question is about **local minima** (SPEC section 5: for Γ < 2 the energy
is not bounded below among free shapes): which template families keep a
certified, resolved minimum at each grid point, and which of those minima is
lowest.  Only rows with status ``minimum`` (λ_min > 0, H_edge within the
target at both levels, an extrapolated energy with its error bar) count;
every other row is shown as what it is.

Definitions used here
---------------------
- **family of a minimum**: its shape class, sphere-like -> sphere,
  icosahedral -> icosahedron, platelet, other (an icosahedron template that
  relaxes into a sphere gives a minimum of the sphere family);
- **lowest certified minimum** at a point: the lowest ``E_extrapolated``
  among its minimum rows; it is *undecided* when a minimum of another family
  lies within the sum of the two error bars;
- **fixed-template winner**: the lowest of the three templates, unrelaxed,
  by the fixed table given (our templates at their finest calibrated
  resolution in the main job, :func:`save_fixed_tables`), or, when no table
  is given or saved in the folder, by the rows' own ``E_fixed`` (the templates
  at the sweep's coarse resolution);
- **agreement**: the lowest certified minimum belongs to the fixed-template
  winner's family, over the points that have a certified minimum.

Files written
-------------
- ``relaxed_phase.png``: the relaxed phase diagram in (r, Γ) (:func:`plot_relaxed_phase`);
- ``relaxed_gain.png``: E_relaxed − E_fixed per template versus r with the
  error bars (:func:`plot_relaxed_gain`);
- ``report.md``: grid, budget, times, where resolution stops, rows by status,
  the answer paragraph (:func:`answer_paragraph`), the agreement number and
  every point.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from shapes.names import TEMPLATE_NAMES

from .sweep import read_results

__all__ = ["summarise", "write_report", "answer_paragraph", "resolution_limit", "consistency", "save_fixed_tables",
           "load_fixed_tables", "plot_relaxed_phase", "plot_relaxed_gain", "FIGURES"]

FIGURES = ("relaxed_phase.png", "relaxed_gain.png")
FAMILIES = ("sphere", "icosahedron", "platelet")
CLASS_TO_SHAPE = {"sphere-like": "sphere", "icosahedral": "icosahedron", "platelet": "platelet", "other": "other"}
MARKERS = {"sphere": "o", "icosahedron": "^", "platelet": "h", "other": "D"}
FILL = {"sphere": "#cfe2f3", "icosahedron": "#fbe38e", "platelet": "#f4b6a6", "other": "#d9d9d9", "none": "#ffffff"}
INK = {"sphere": "#1f5fa8", "icosahedron": "#b07d00", "platelet": "#b8401e", "other": "#555555"}
RUNAWAY = ("left_family", "unbounded")
DIFFER = "#d62728"
FIXED_TABLES = "fixed_tables.json"


def _f(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _pt(r, g):
    return f"(r, Γ) = ({r:.3g}, {g:.3g})"


# ----------------------------------------------------------------------------
# fixed tables
# ----------------------------------------------------------------------------
def save_fixed_tables(out, tables, label):
    """Keep the fixed tables a report used in ``out/fixed_tables.json`` (so ``--report-only`` reuses them).

    Parameters
    ----------
    tables : dict
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates.
    label : str
        How the legend and report name them (e.g. "our templates at 40,962 vertices").
    """
    from ..io.meshio_io import atomic_write_text

    doc = {"label": label, "tables": {k: t.as_dict() for k, t in tables.items()}}
    atomic_write_text(Path(out) / FIXED_TABLES, json.dumps(doc, indent=2) + "\n", overwrite=True)


def load_fixed_tables(out):
    """``(tables, label)`` from ``out/fixed_tables.json``, or ``(None, None)``."""
    from ..tables.energy_tables import table_from_mapping

    p = Path(out) / FIXED_TABLES
    if not p.exists():
        return None, None
    doc = json.loads(p.read_text())
    return {k: table_from_mapping(v) for k, v in doc["tables"].items()}, doc["label"]


def _conventions_coincide(tables, cfg=None, tol=0.01):
    """True when the two E_H conventions of our templates give the same picture.

    Without a grid (``cfg``): the tables' entries agree to 1e-9.  With one: the
    fixed-template winner is the same at every grid point and no pairwise
    boundary moves by more than ``tol`` of the Γ range shown (the panels would be
    indistinguishable).  On our templates the facets are exactly flat, so the
    two sums differ only on the rounded parts (4e-4 relative on the platelet at
    2,562 vertices).
    """
    if tables is None or "paper" not in tables or "signed" not in tables:
        return True
    a, b = tables["signed"].values, tables["paper"].values
    if np.all(np.abs(a - b) <= 1e-9 * np.maximum(1.0, np.abs(a))):
        return True
    if cfg is None:
        return False
    from ..phase import diagram as phase

    rs, gs = np.asarray(cfg["r"], float), np.asarray(cfg["gamma"], float)
    R, G = np.meshgrid(rs, gs)
    if np.any(phase.lowest_shape(tables["signed"], R, G, cfg["upsilon"], cfg["pi"])
              != phase.lowest_shape(tables["paper"], R, G, cfg["upsilon"], cfg["pi"])):
        return False
    span = max(gs.max() - max(gs.min(), 0.0), 1e-12)
    r = np.geomspace(rs.min() / 1.5, rs.max() * 1.5, 400)
    for x, y in phase.PAIRS.values():
        d = np.abs(phase.boundary_gamma(tables["signed"], x, y, r, cfg["upsilon"], cfg["pi"])
                   - phase.boundary_gamma(tables["paper"], x, y, r, cfg["upsilon"], cfg["pi"]))
        g = phase.boundary_gamma(tables["signed"], x, y, r, cfg["upsilon"], cfg["pi"])
        shown = (g >= 0) & (g <= gs.max() * 1.5)
        if np.any(d[shown] > tol * span):
            return False
    return True


# ----------------------------------------------------------------------------
# the numbers
# ----------------------------------------------------------------------------
def mean_edge_at(vertices):
    """Mean edge of a uniform closed triangulation of the unit-R sphere with ``vertices`` vertices (R)."""
    faces = 2 * int(vertices) - 4
    return math.sqrt(4.0 * (4.0 * math.pi / faces) / math.sqrt(3.0))


def resolution_limit(cfg, rows):
    """Where resolution stops the sweep, from the budget and from the rows.

    The features a free droplet makes at large r (rim wrinkles, cones at the
    disclinations) have the natural curvature radius ``1/(2 H0)``: a cylinder
    of that radius has ``|H| = H0``, i.e. ``r`` in units of 1/R.  A mesh
    resolves it when ``r × edge ≤ target``; a uniform mesh at the vertex budget
    does so up to ``r_uniform = target / edge(max_vertices)`` (adaptive
    refinement can go a little further where the feature is local).

    Returns
    -------
    dict
        ``edge_budget`` (R), ``half_radius_at`` (1/(2 r) at the largest grid r),
        ``r_uniform``, ``under_resolved`` (rows: r, gamma, template, H_edge,
        vertices), ``r_first_under_resolved`` (smallest r with such a row, or
        None), ``coarse_escapes`` (left_family / unbounded rows whose mesh had
        H_edge above the target when they stopped: their escape is on an
        under-resolved mesh), ``r_resolved_max`` (largest r with a minimum row).
    """
    h = mean_edge_at(cfg["max_vertices"])
    target = cfg["target"]
    ur, esc = [], []
    for row in rows:
        item = {"r": _f(row["r"]), "gamma": _f(row["gamma"]), "template": row["template"],
                "H_edge": _f(row["H_edge"]), "vertices": int(max(_f(row["vertices"]), _f(row["vertices_fine"])))}
        if row["status"] == "under_resolved":
            ur.append(item)
        elif row["status"] in RUNAWAY and item["H_edge"] > target:
            esc.append(item)
    mins = [_f(row["r"]) for row in rows if row["status"] == "minimum"]
    return {"edge_budget": h, "target": target, "r_uniform": target / h,
            "half_radius_at": 1.0 / (2.0 * max(cfg["r"])), "under_resolved": ur,
            "r_first_under_resolved": min((u["r"] for u in ur), default=None), "coarse_escapes": esc,
            "r_resolved_max": max(mins, default=None)}


def _fixed_energy(table, template, r, g, cfg):
    from ..phase import diagram as phase

    return float(phase.energy(table, template, np.array([r]), np.array([g]), cfg["upsilon"], cfg["pi"])[0])


def summarise(out, tables=None, table_label=None):
    """Per-point outcomes, winners and agreement from ``out/results.csv`` (module docstring).

    Parameters
    ----------
    out : path
        A sweep folder (``sweep.json``, ``results.csv``).
    tables : dict, optional
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates for the
        fixed-template winner and the boundaries; default: ``fixed_tables.json``
        in the folder, else the rows' own ``E_fixed``.
    table_label : str, optional

    Returns
    -------
    dict
        ``config``, ``rows``, ``points`` (per point: r, gamma, fixed_winner,
        paper_winner, outcomes {template: dict}, minima {family: outcome},
        lowest (outcome or None), decided, verdict "agree" | "differ" | "none",
        complete), ``agreement`` {agree, differ, none, with_minimum, points,
        fraction, fraction_all}, ``statuses`` (Counter), ``resolution``
        (:func:`resolution_limit`), ``fixed_source``, ``tables``,
        ``conventions_coincide``.
    """
    from ..phase import diagram as phase
    from ..tables.energy_tables import SHAPES, paper_table

    out = Path(out)
    cfg = json.loads((out / "sweep.json").read_text())
    rows = read_results(out / "results.csv")
    if tables is None:
        tables, table_label = load_fixed_tables(out)
    if tables is not None:
        fixed_source = table_label or tables["signed"].name
    else:
        fixed_source = f"the sweep's own templates at {cfg['vertices']} vertices (E_fixed of the rows)"
    paper = paper_table()
    by_point = {}
    for row in rows:
        by_point.setdefault(int(row["point"]), []).append(row)
    points = []
    for p in sorted(by_point):
        rs = by_point[p]
        r, g = _f(rs[0]["r"]), _f(rs[0]["gamma"])
        outcomes = {}
        for row in rs:
            t = row["template"]
            E_ref = _fixed_energy(tables["signed"], t, r, g, cfg) if tables is not None else _f(row["E_fixed"])
            outcomes[t] = {"template": t, "status": row["status"], "shape": CLASS_TO_SHAPE.get(row["class"], "other"),
                           "class": row["class"], "E": _f(row["E_extrapolated"]), "E_error": _f(row["E_error"]),
                           "E_relaxed": _f(row["E_relaxed"]), "E_fixed": _f(row["E_fixed"]), "E_fixed_ref": E_ref,
                           "lambda_min": _f(row["lambda_min"]), "H_edge": _f(row["H_edge"]),
                           "vertices": int(_f(row["vertices"])), "vertices_fine": int(_f(row["vertices_fine"])),
                           "flags": row["flags"], "message": row["message"]}
        if tables is not None:
            fixed = SHAPES[int(phase.lowest_shape(tables["signed"], r, g, cfg["upsilon"], cfg["pi"]))]
        else:
            fixed = min(outcomes.values(), key=lambda o: o["E_fixed"])["template"]
        paper_w = SHAPES[int(phase.lowest_shape(paper, r, g, cfg["upsilon"], cfg["pi"]))]
        certified = [o for o in outcomes.values() if o["status"] == "minimum" and math.isfinite(o["E"])]
        minima = {}
        for o in sorted(certified, key=lambda o: (o["E"], TEMPLATE_NAMES.index(o["template"]))):
            minima.setdefault(o["shape"], o)
        lowest = min(minima.values(), key=lambda o: o["E"]) if minima else None
        decided = True
        if lowest is not None:
            for o in minima.values():
                if o is not lowest and o["E"] - lowest["E"] <= (_nz(o["E_error"]) + _nz(lowest["E_error"])):
                    decided = False
        verdict = "none" if lowest is None else ("agree" if lowest["shape"] == fixed else "differ")
        points.append({"point": p, "r": r, "gamma": g, "fixed_winner": fixed, "paper_winner": paper_w,
                       "outcomes": outcomes, "minima": minima, "lowest": lowest, "decided": decided,
                       "verdict": verdict, "complete": len(rs) == len(cfg["templates"])})
    n = Counter(p["verdict"] for p in points)
    with_min = n["agree"] + n["differ"]
    agreement = {"agree": n["agree"], "differ": n["differ"], "none": n["none"], "with_minimum": with_min,
                 "points": len(points), "fraction": n["agree"] / with_min if with_min else math.nan,
                 "fraction_all": n["agree"] / len(points) if points else math.nan}
    return {"config": cfg, "rows": rows, "points": points, "agreement": agreement,
            "statuses": Counter(r["status"] for r in rows), "resolution": resolution_limit(cfg, rows),
            "fixed_source": fixed_source, "tables": tables, "conventions_coincide": _conventions_coincide(tables, cfg),
            "complete": len(points) == len(cfg["r"]) * len(cfg["gamma"]) and all(p["complete"] for p in points)}


def _nz(x):
    return x if math.isfinite(x) else 0.0


def _outcome_text(o):
    if o["status"] == "minimum":
        return (f"{o['template']}: minimum ({o['class']}, E = {o['E']:.5g} ± {o['E_error']:.2g})")
    extra = f", H_edge {o['H_edge']:.2g}" if o["status"] in ("under_resolved",) + RUNAWAY else ""
    return f"{o['template']}: {o['status']}{extra}"


def _keep(n):
    return "keeps" if n == 1 else "keep"


def consistency(s):
    """Certified minima that lie above the template they started from by more than their error bar.

    Relaxation only lowers the energy, at every resolution, so in the continuum limit a minimum
    reached from a template lies below it: ``E_extrapolated − E_fixed > E_error`` means the error bar
    is too small (the two levels are not in the asymptotic regime, or the fine level's mesh, a
    subdivided relaxed coarse mesh, has a larger discretisation error than the template's own mesh).
    Meaningful when E_fixed is resolved (a fine fixed table); with the coarse E_fixed it mixes two
    resolutions.

    Returns
    -------
    list of dict: r, gamma, template, excess (E_extrapolated − E_fixed), E_error
    """
    bad = []
    for p in s["points"]:
        for o in p["outcomes"].values():
            if o["status"] == "minimum" and math.isfinite(o["E_fixed_ref"]):
                ex = o["E"] - o["E_fixed_ref"]
                if ex > _nz(o["E_error"]):
                    bad.append({"r": p["r"], "gamma": p["gamma"], "template": o["template"], "excess": ex,
                                "E_error": o["E_error"]})
    return bad


def consistency_text(s):
    bad = consistency(s)
    n = sum(o["status"] == "minimum" for p in s["points"] for o in p["outcomes"].values())
    if not n:
        return ""
    head = (f"**Check of the error bars.** A minimum reached by relaxing a template lies below that template in the "
            f"continuum limit; against {s['fixed_source']}, ")
    if not bad:
        return head + f"all {n} certified minima do, within their error bars."
    return (head + f"{len(bad)} of {n} certified minima lie above it by more than their error bar E_error: "
            + "; ".join(f"{b['template']} at ({b['r']:.3g}, {b['gamma']:.3g}) by {b['excess']:.3g} "
                        f"(E_error {b['E_error']:.2g})" for b in bad)
            + ". There the error bar underestimates the discretisation error (the two levels are not yet in the "
              "asymptotic regime, or the fine level, a subdivided relaxed coarse mesh, carries a larger error than "
              "the template's own mesh), so energy differences between families smaller than that excess are not "
              "resolved." + ("" if s["tables"] is not None else
                             " (Here E_fixed is the coarse template: the check mixes two resolutions.)"))


def answer_paragraph(s):
    """The answer, written from the data: where the fixed-template winner is also the lowest
    certified minimum, where it is not, and where no template family keeps a minimum."""
    pts = s["points"]
    if not pts:
        return "No results yet: results.csv holds no rows."
    a = s["agreement"]
    agree = [p for p in pts if p["verdict"] == "agree"]
    differ = [p for p in pts if p["verdict"] == "differ"]
    none = [p for p in pts if p["verdict"] == "none"]
    src = s["fixed_source"]
    L = [f"Of the {len(pts)} grid points, {a['with_minimum']} {_keep(a['with_minimum'])} at least one certified, "
         f"resolved minimum (status `minimum`) and {len(none)} {_keep(len(none))} none. The fixed-template winner is "
         f"taken from {src}."]
    if agree:
        L.append(f"**The fixed-template winner is also the lowest certified minimum** at {len(agree)} point"
                 f"{'s' if len(agree) != 1 else ''}: " + "; ".join(
                     f"{_pt(p['r'], p['gamma'])}, {p['fixed_winner']}"
                     + ("" if p["decided"] else " (not decided within the error bars)") for p in agree) + ".")
    else:
        L.append("**At no point is the fixed-template winner also the lowest certified minimum.**")
    if differ:
        L.append(f"**It is not** at {len(differ)} point{'s' if len(differ) != 1 else ''}: " + "; ".join(
            f"{_pt(p['r'], p['gamma'])}, fixed winner {p['fixed_winner']}, lowest certified minimum "
            f"{p['lowest']['shape']} (from the {p['lowest']['template']} template, E = {p['lowest']['E']:.5g} ± "
            f"{p['lowest']['E_error']:.2g}" + ("" if p["decided"] else ", not decided within the error bars") + ")"
            + (f"; the {p['fixed_winner']} family keeps no certified minimum there"
               if p["fixed_winner"] not in p["minima"] else
               f"; the {p['fixed_winner']} minimum lies at E = {p['minima'][p['fixed_winner']]['E']:.5g}")
            for p in differ) + ".")
    else:
        L.append("There is no point where a certified minimum of another family undercuts the fixed-template winner.")
    if none:
        L.append(f"**No template family keeps a certified minimum** at {len(none)} point"
                 f"{'s' if len(none) != 1 else ''}: " + "; ".join(
                     f"{_pt(p['r'], p['gamma'])} [" + ", ".join(_outcome_text(o) for o in p["outcomes"].values())
                     + "]" for p in none) + ".")
    for fam in FAMILIES:
        own = [p for p in pts if fam in p["minima"]]
        L.append(f"The {fam} family keeps a certified minimum at {len(own)} of {len(pts)} points"
                 + (": " + ", ".join(f"({p['r']:.3g}, {p['gamma']:.3g})" for p in own) if own else "") + ".")
    und = [p for p in agree + differ if not p["decided"]]
    if und:
        L.append(f"At {len(und)} point{'s' if len(und) != 1 else ''} the two lowest minima of different families "
                 "lie within their combined error bars, so which is lowest is not decided at this resolution.")
    return " ".join(L)


# ----------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------
def _edges(values, log):
    v = np.asarray(sorted(set(values)), dtype=float)
    if len(v) == 1:
        return (np.array([v[0] / 1.6, v[0] * 1.6]) if log else np.array([max(0.0, v[0] - 0.5), v[0] + 0.5]))
    if log:
        mid = np.sqrt(v[1:] * v[:-1])
        return np.concatenate([[v[0] ** 2 / mid[0]], mid, [v[-1] ** 2 / mid[-1]]])
    mid = 0.5 * (v[1:] + v[:-1])
    e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    e[0] = max(e[0], 0.0)            # Γ ≥ 0 only
    return e


def _gamma_log(gammas):
    g = np.asarray(sorted(set(gammas)), dtype=float)
    return bool(len(g) > 2 and g[0] > 0 and g[-1] / g[0] >= 10)


def _grid_ticks(axis, values):
    """Major ticks at the grid's values, labelled plainly (no 6×10⁰ on short log axes)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    v = sorted(set(float(x) for x in values))
    axis.set_major_locator(FixedLocator(v))
    axis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:.3g}"))
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def _boundaries(ax, table, cfg, r_lim, g_lim, **style):
    from ..phase import diagram as phase

    r = np.geomspace(r_lim[0], r_lim[1], 400)
    for a, b in phase.PAIRS.values():
        g = phase.boundary_gamma(table, a, b, r, cfg["upsilon"], cfg["pi"])
        ok = phase.boundary_is_stable(table, a, b, r, cfg["upsilon"], cfg["pi"]) & (g >= max(g_lim[0], 0.0)) \
            & (g <= g_lim[1])
        ax.plot(r, np.where(ok, g, np.nan), **style)


def plot_relaxed_phase(s, path, paper_label="paper's Table 1", ours_label=None):
    """The relaxed phase diagram (r, Γ): one marker per family, fill = lowest certified minimum.

    At each grid point three slots (sphere left, icosahedron middle, platelet
    right): a filled marker where that family has a certified minimum (from
    any template), a hollow one where its template ended otherwise (saddle,
    under_resolved, stalled, ..., or a minimum of another family), an x where
    it left its family or ran away.  A certified minimum of class "other" is
    a grey diamond in the slot of its template.  The cell's fill is the family
    of the lowest certified minimum (white: none; hatched: not decided within
    the error bars); a red outline where it is not the fixed-template winner's family.  Lines: the fixed-template boundaries of the paper's
    Table 1 (solid) and of our templates (dashed), at the sweep's Υ and Π; one
    panel per E_H convention only where the conventions differ on our templates.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    from ..tables.energy_tables import paper_table
    from ..viz.plots import COLUMN_WIDTH_IN

    cfg, pts, tables = s["config"], s["points"], s["tables"]
    glog = _gamma_log(cfg["gamma"])
    re, ge = _edges(cfg["r"], True), _edges(cfg["gamma"], glog)
    convs = ["signed"] if s["conventions_coincide"] else ["signed", "paper"]
    fig = Figure(figsize=(COLUMN_WIDTH_IN * len(convs), 3.9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(convs), sharey=True, squeeze=False)[0]
    order = ("sphere", "icosahedron", "platelet", "other", "none")
    cmap = ListedColormap([FILL[k] for k in order])
    rv, gv = sorted(set(cfg["r"])), sorted(set(cfg["gamma"]))
    grid = np.full((len(gv), len(rv)), order.index("none"), dtype=float)
    for p in pts:
        i, j = gv.index(p["gamma"]), rv.index(p["r"])
        grid[i, j] = order.index(p["lowest"]["shape"]) if p["lowest"] else order.index("none")
    for ax, conv in zip(axes, convs):
        ax.pcolormesh(re, ge, grid, cmap=cmap, vmin=-0.5, vmax=len(order) - 0.5, edgecolors="0.8", linewidth=0.3)
        for p in pts:
            i, j = gv.index(p["gamma"]), rv.index(p["r"])
            if p["lowest"] is not None and not p["decided"]:
                ax.add_patch(Rectangle((re[j], ge[i]), re[j + 1] - re[j], ge[i + 1] - ge[i], fill=False, hatch="////",
                                       edgecolor="0.55", lw=0))
            if p["verdict"] == "differ":
                ax.add_patch(Rectangle((re[j], ge[i]), re[j + 1] - re[j], ge[i + 1] - ge[i], fill=False,
                                       edgecolor=DIFFER, lw=1.6, zorder=3))
        ax.set_xscale("log")
        if glog:
            ax.set_yscale("log")
        ax.set_xlim(re[0], re[-1])
        ax.set_ylim(ge[0], ge[-1])
        _grid_ticks(ax.xaxis, cfg["r"])
        _grid_ticks(ax.yaxis, cfg["gamma"])
        _boundaries(ax, paper_table(), cfg, (re[0], re[-1]), (ge[0], ge[-1]), color="k", lw=1.0, ls="-", zorder=2)
        if tables is not None:
            t = tables[conv]
            _boundaries(ax, t, cfg, (re[0], re[-1]), (ge[0], ge[-1]), color="0.25", lw=1.0, ls=(0, (4, 2)), zorder=2)
        for p in pts:
            j = rv.index(p["r"])
            w = (re[j + 1] / re[j]) ** 0.22
            for k, fam in enumerate(FAMILIES):
                x = p["r"] * w ** (k - 1)
                o = p["outcomes"].get(fam)
                if fam in p["minima"]:
                    ax.plot(x, p["gamma"], MARKERS[fam], ms=4.2, mfc=INK[fam], mec="k", mew=0.4, zorder=4)
                elif o is not None and o["status"] == "minimum" and o["shape"] == "other":
                    ax.plot(x, p["gamma"], MARKERS["other"], ms=3.6, mfc=INK["other"], mec="k", mew=0.4, zorder=4)
                elif o is not None and o["status"] in RUNAWAY:
                    ax.plot(x, p["gamma"], "x", ms=3.8, color=INK[fam], mew=0.9, zorder=4)
                elif o is not None:
                    ax.plot(x, p["gamma"], MARKERS[fam], ms=4.2, mfc="none", mec=INK[fam], mew=0.8, zorder=4)
        ax.set_xlabel(r"droplet size $r = H_0 R$")
        if len(convs) > 1:
            ax.set_title(f"our templates, E_H {conv}")
    axes[0].set_ylabel(r"surface tension $\Gamma = \gamma/(\kappa H_0^2)$")
    handles = [Patch(facecolor=FILL[k], edgecolor="0.5", lw=0.4, label=f"lowest: {k}") for k in FAMILIES]
    if any(p["lowest"] is not None and p["lowest"]["shape"] == "other" for p in pts):
        handles.append(Patch(facecolor=FILL["other"], edgecolor="0.5", lw=0.4, label="lowest: other"))
    handles.append(Patch(facecolor=FILL["none"], edgecolor="0.5", lw=0.4, label="no certified minimum"))
    handles.append(Patch(facecolor="white", edgecolor="0.55", hatch="////", lw=0.4, label="within error bars"))
    handles.append(Patch(facecolor="none", edgecolor=DIFFER, lw=1.6, label="lowest ≠ fixed winner"))
    handles += [Line2D([], [], marker=MARKERS[f], ls="", ms=4.2, mfc=INK[f], mec="k", mew=0.4,
                       label=f"{f}: certified minimum") for f in FAMILIES]
    handles.append(Line2D([], [], marker="o", ls="", ms=4.2, mfc="none", mec="0.3", mew=0.8,
                          label="hollow: template ended otherwise"))
    handles.append(Line2D([], [], marker="x", ls="", ms=3.8, color="0.3", mew=0.9, label="x: left family / ran away"))
    handles.append(Line2D([], [], color="k", lw=1.0, label=paper_label))
    if tables is not None:
        handles.append(Line2D([], [], color="0.25", lw=1.0, ls=(0, (4, 2)), label=ours_label or s["fixed_source"]))
    fig.legend(handles=handles, loc="outside lower center", ncol=2 * len(convs), handlelength=1.6,
               columnspacing=0.8, fontsize=6)
    fig.suptitle(rf"Resolved minima, $\Upsilon = {cfg['upsilon']:g}$, $\Pi = {cfg['pi']:g}$ "
                 f"({cfg['vertices']} v, budget {cfg['max_vertices']} v)", fontsize=7)
    fig.savefig(path, dpi=300)
    return fig


def plot_relaxed_gain(s, path, fixed_label=None):
    """E_extrapolated − E_fixed per template versus r, error bars E_error (certified minima only).

    E_fixed is the unrelaxed template at the fixed table's resolution (our
    finest calibrated one in the main job) or, without a table, at the
    sweep's coarse resolution.  Colour: Γ; marker: the family of the minimum.
    Small grey dots: the same-mesh difference E_relaxed − E_fixed at the
    coarse level (relaxation alone, without the resolution change).
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from ..viz.plots import COLUMN_WIDTH_IN

    cfg, pts = s["config"], s["points"]
    tpl = list(cfg["templates"])
    gv = sorted(set(cfg["gamma"]))
    cmap = colormaps["viridis"]
    col = {g: cmap(0.9 * k / max(1, len(gv) - 1)) for k, g in enumerate(gv)}
    fig = Figure(figsize=(COLUMN_WIDTH_IN, 1.25 * len(tpl) + 1.1), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(tpl), 1, sharex=True, squeeze=False)[:, 0]
    for ax, t in zip(axes, tpl):
        n = 0
        big = 0.0
        for p in pts:
            o = p["outcomes"].get(t)
            if o is None or o["status"] != "minimum":
                continue
            k = gv.index(p["gamma"])
            x = p["r"] * 1.04 ** (k - (len(gv) - 1) / 2)
            ax.errorbar(x, o["E"] - o["E_fixed_ref"], yerr=_nz(o["E_error"]), fmt=MARKERS[o["shape"]], ms=3.4,
                        color=col[p["gamma"]], mec="k", mew=0.3, elinewidth=0.8, capsize=1.5, zorder=3)
            ax.plot(x, o["E_relaxed"] - o["E_fixed"], ".", ms=2.5, color="0.55", zorder=2)
            big = max(big, abs(o["E"] - o["E_fixed_ref"]) + _nz(o["E_error"]), abs(o["E_relaxed"] - o["E_fixed"]))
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
                       label=f"minimum: {f}") for f in FAMILIES]
    handles.append(Line2D([], [], marker=".", ls="", ms=3, color="0.55", label="same mesh, coarse level"))
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=6, handlelength=1.2, columnspacing=0.8)
    fig.suptitle(r"certified minima: $\Delta\mathcal{E} = \mathcal{E}_{\mathrm{extrapolated}} - "
                 r"\mathcal{E}_{\mathrm{fixed}}$" + f"\n({fixed_label or 'fixed: ' + str(cfg['vertices']) + ' v'})",
                 fontsize=6.5)
    fig.savefig(path, dpi=300)
    return fig


# ----------------------------------------------------------------------------
# report.md
# ----------------------------------------------------------------------------
def _timings(out):
    p = Path(out) / "timings.csv"
    if not p.exists():
        return {}
    t = {}
    for line in p.read_text().splitlines()[1:]:
        parts = line.split(",")
        if len(parts) == 3:
            t[(int(parts[0]), parts[1])] = float(parts[2])
    return t


def timing_table(s, out):
    """Markdown lines: per-task seconds by template and r (median / max over Γ), from timings.csv."""
    t = _timings(out)
    if not t:
        return ["(no timings.csv)"]
    rv = sorted(set(s["config"]["r"]))
    by = {}
    for p in s["points"]:
        for tpl in p["outcomes"]:
            if (p["point"], tpl) in t:
                by.setdefault((tpl, p["r"]), []).append(t[(p["point"], tpl)])
    L = ["| template | " + " | ".join(f"r = {r:.3g}" for r in rv) + " |",
         "| --- |" + " --- |" * len(rv)]
    for tpl in s["config"]["templates"]:
        cells = []
        for r in rv:
            v = by.get((tpl, r))
            cells.append(f"{np.median(v):.1f} / {max(v):.1f}" if v else "—")
        L.append(f"| {tpl} | " + " | ".join(cells) + " |")
    total = sum(t.values())
    L += ["", f"Per-task seconds, median / max over Γ (one task = one template at one point, both levels); "
          f"sum over the {len(t)} tasks in timings.csv: {total:.0f} s of worker time."]
    return L


def resolution_text(s):
    """A paragraph: where resolution stops the sweep (from the budget and from the rows)."""
    cfg, res = s["config"], s["resolution"]
    L = [f"Vertex budget {cfg['max_vertices']} (fine level; the coarse level gets a quarter, from "
         f"{cfg['vertices']} template vertices): its mean edge on the unit droplet is {res['edge_budget']:.3g} R. "
         f"A feature at the natural curvature radius 1/(2H0) = 1/(2r) R has |H| ≈ H0, so it spans two edges "
         f"(|H| × edge ≤ {res['target']:g}) on a uniform mesh at the budget only for "
         f"r ≤ {res['target']:g}/{res['edge_budget']:.3g} ≈ **{res['r_uniform']:.3g}**; at the largest grid size "
         f"r = {max(cfg['r']):.3g}, 1/(2H0) = {res['half_radius_at']:.3g} R, "
         f"{res['half_radius_at'] / res['edge_budget']:.2g} budget edges."]
    ur = res["under_resolved"]
    if ur:
        L.append(f"In the data, {len(ur)} row{'s' if len(ur) != 1 else ''} ended `under_resolved` (a minimum whose "
                 f"H_edge stayed above {res['target']:g} within the budget), from r = {res['r_first_under_resolved']:.3g}: "
                 + "; ".join(f"{u['template']} at ({u['r']:.3g}, {u['gamma']:.3g}), H_edge {u['H_edge']:.2g} at "
                             f"{u['vertices']} v" for u in ur) + ".")
    else:
        L.append("No row ended `under_resolved`.")
    esc = res["coarse_escapes"]
    if esc:
        rs = sorted({e["r"] for e in esc})
        L.append(f"{len(esc)} row{'s' if len(esc) != 1 else ''} left {'their' if len(esc) != 1 else 'its'} family "
                 f"or ran away on a mesh that did not resolve it (H_edge > {res['target']:g} when they stopped; at "
                 f"r = {', '.join(f'{x:.3g}' for x in rs)}): those escapes are real descents of the discrete energy, "
                 "but their shapes are not resolved, so they say only that the template keeps no minimum there.")
    if res["r_resolved_max"] is not None:
        L.append(f"The largest r with a certified, resolved minimum is {res['r_resolved_max']:.3g}.")
    else:
        L.append("No row is a certified, resolved minimum.")
    return " ".join(L)


def status_table(s):
    """Markdown lines: rows by status and template, with the points."""
    tpl = s["config"]["templates"]
    by = {}
    for p in s["points"]:
        for t, o in p["outcomes"].items():
            by.setdefault(o["status"], {}).setdefault(t, []).append(p)
    L = ["| status | rows | " + " | ".join(tpl) + " |", "| --- | --- |" + " --- |" * len(tpl)]
    for st in sorted(by, key=lambda k: (-sum(len(v) for v in by[k].values()), k)):
        L.append(f"| `{st}` | {sum(len(v) for v in by[st].values())} | " + " | ".join(
            ", ".join(f"({p['r']:.3g}, {p['gamma']:.3g})" for p in by[st].get(t, [])) or "—" for t in tpl) + " |")
    return L


def point_table(s):
    tpl = s["config"]["templates"]
    L = ["| r | Γ | fixed winner (ours / paper) | lowest certified minimum | verdict | "
         + " | ".join(tpl) + " |", "| --- | --- | --- | --- | --- |" + " --- |" * len(tpl)]
    for p in s["points"]:
        low = p["lowest"]
        lo = "—" if low is None else (f"{low['shape']} (from {low['template']}), {low['E']:.5g} ± {low['E_error']:.2g}"
                                      + ("" if p["decided"] else ", undecided"))
        cells = []
        for t in tpl:
            o = p["outcomes"].get(t)
            if o is None:
                cells.append("—")
            elif o["status"] == "minimum":
                cells.append(f"minimum → {o['class']}, {o['E']:.5g} ± {o['E_error']:.2g}, λ {o['lambda_min']:.3g}, "
                             f"{o['vertices']}/{o['vertices_fine']} v" + (f", {o['flags']}" if o["flags"] else ""))
            else:
                cells.append(f"{o['status']} ({o['class'] or '—'}, H_edge {o['H_edge']:.2g}, {o['vertices']} v)"
                             + (f", {o['flags']}" if o["flags"] else ""))
        L.append(f"| {p['r']:.3g} | {p['gamma']:.3g} | {p['fixed_winner']} / {p['paper_winner']} | {lo} | "
                 f"{p['verdict']} | " + " | ".join(cells) + " |")
    return L


def agreement_text(s):
    a = s["agreement"]
    if not a["with_minimum"]:
        return "**Agreement on certified minima**: undefined (no point has a certified minimum)."
    differ = [p for p in s["points"] if p["verdict"] == "differ"]
    return (f"**Agreement on certified minima only**: the lowest certified minimum belongs to the fixed-template "
            f"winner's family at **{a['agree']} of the {a['with_minimum']} points** that have one "
            f"(**{100 * a['fraction']:.0f} %**; {100 * a['fraction_all']:.0f} % of all {a['points']} points, "
            f"{a['none']} without any certified minimum). "
            + ("It differs from the fixed diagram at: " + "; ".join(
                f"({p['r']:.3g}, {p['gamma']:.3g}) {p['fixed_winner']} → {p['lowest']['shape']}" for p in differ) + "."
               if differ else "It differs from the fixed diagram nowhere among those points.")
            + " (The earlier report's 68 % of 25 points compared the lowest *relaxed* shape of uncertified runs, "
              "most stopped by the iteration cap on 2,562-vertex meshes; it is replaced by this number.)")


def write_report(out, tables=None, table_label=None, wall_seconds=None, title=None):
    """Write the figures (:data:`FIGURES`) and ``report.md`` into the sweep folder ``out``.

    Parameters
    ----------
    out : path
        A sweep folder.
    tables : dict, optional
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates (the
        main job passes its Table 1 stage's); saved to ``fixed_tables.json``
        so that a later ``--report-only`` uses the same.  Default: the saved
        ones, else the rows' own coarse ``E_fixed`` (and the figure's dashed
        boundaries from our templates at the sweep's coarse resolution).
    table_label : str, optional
        How to name ``tables`` in the legend and text.
    wall_seconds : float, optional
        Wall time of the sweep, quoted in the report.

    Returns
    -------
    dict
        :func:`summarise`'s summary.
    """
    import matplotlib

    from ..viz.plots import STYLE

    out = Path(out)
    if tables is not None:
        save_fixed_tables(out, tables, table_label or tables["signed"].name)
    s = summarise(out, tables, table_label)
    cfg = s["config"]
    with matplotlib.rc_context(STYLE):
        if s["tables"] is None:
            from ..tables.energy_tables import table_from_mapping
            from ..tables.table1 import compute_table

            t = compute_table(vertices=cfg["vertices"], convention="signed", core=cfg["core"])
            data = {k: dict(t[k], E_H=t[k]["E_H_signed"]) for k in TEMPLATE_NAMES}
            coarse = {"signed": table_from_mapping(data, name=f"ours-{cfg['vertices']}", convention="signed"),
                      "paper": table_from_mapping({k: dict(t[k], E_H=t[k]["E_H_paper"]) for k in TEMPLATE_NAMES},
                                                  name=f"ours-paper-{cfg['vertices']}", convention="paper")}
            s_fig = dict(s, tables=coarse, conventions_coincide=_conventions_coincide(coarse, cfg))
            ours_label = f"our templates at {cfg['vertices']} v (sweep resolution)"
        else:
            s_fig, ours_label = s, s["fixed_source"]
        plot_relaxed_phase(s_fig, out / "relaxed_phase.png", ours_label=ours_label)
        plot_relaxed_gain(s, out / "relaxed_gain.png",
                          fixed_label="fixed: " + (s["fixed_source"] if s["tables"] is not None
                                                   else f"templates at {cfg['vertices']} v"))
    from ..viz.gallery import write_gallery

    gallery = write_gallery(out)    # gallery.png, or None when it could not be drawn
    a = s["agreement"]
    grid = (f"r = {', '.join(f'{x:.3g}' for x in cfg['r'])} × Γ = {', '.join(f'{x:.3g}' for x in cfg['gamma'])} "
            f"({len(cfg['r'])} × {len(cfg['gamma'])} points); Υ = {cfg['upsilon']:g}, Π = {cfg['pi']:g}")
    pi_note = ""
    if cfg["pi"] > 0:
        pi_note = (" Gravity: Π r⁴ = " + ", ".join(f"{cfg['pi'] * x ** 4:.3g}" for x in cfg["r"])
                   + " at the grid's r (the droplet presses on the wall, which the relaxer holds as a fixed plane).")
    lines = [f"# {title or 'Relaxed phase diagram: resolved, certified minima'}", "",
             f"Grid: {grid}; templates {', '.join(cfg['templates'])}, defect core {cfg['core']:g} R.{pi_note}",
             f"Resolution: coarse level {cfg['vertices']} template vertices, fine level one uniform subdivision "
             f"(about 4×), adaptive refinement where |H| × edge > {cfg['target']:g}, vertex budget "
             f"{cfg['max_vertices']}; at most {cfg['max_iter']} relaxer iterations per level."
             + (f" Wall time of the sweep: {wall_seconds / 60:.1f} min." if wall_seconds is not None else ""),
             f"Rows: {len(s['rows'])} of {len(cfg['r']) * len(cfg['gamma']) * len(cfg['templates'])}"
             + ("" if s["complete"] else " (incomplete: rerun the sweep to finish it)") + ".", "",
             "## The answer", "", answer_paragraph(s), "", agreement_text(s), "",
             "![relaxed phase diagram](relaxed_phase.png)", "",
             "Figure: at each point one marker per family (sphere ○, icosahedron △, platelet ⬡; left to right): "
             "filled where the family has a certified minimum, hollow where its template's run ended otherwise, × "
             "where it left its family or ran away. Fill: the family of the lowest certified minimum (by "
             "E_extrapolated); red outline: the lowest certified minimum is not of the fixed-template winner's family. Solid lines: fixed-template boundaries of the paper's Table 1; dashed: "
             f"{ours_label}." + (" The two E_H conventions give the same diagram on our templates (flat facets: the "
                                 "boundaries move by less than 1 % of the Γ range shown), so one panel."
                                 if s_fig["conventions_coincide"] else " One panel per E_H convention (they differ "
                                 "on these templates)."), "",
             *([f"![the lowest certified minimum at each point, coloured by H]({gallery})", ""] if gallery else []),
             "![relaxed minus fixed](relaxed_gain.png)", "",
             f"Figure: E_extrapolated − E_fixed of every certified minimum with its error bar E_error (fixed: "
             f"{s['fixed_source']}); grey dots: the same-mesh difference at the coarse level.", "",
             consistency_text(s), "",
             "## Where resolution stops it", "", resolution_text(s), "",
             "## Rows by status", ""] + status_table(s) + [
             "", "## Per-task times", ""] + timing_table(s, out) + [
             "", "## Every point", ""] + point_table(s) + [
             "", "Rows: `results.csv` (one per point and template); wall times: `timings.csv`; last relaxed meshes: "
             "`meshes/`. Regenerate this report with `python scripts/validate_phase_diagram.py --report-only "
             "--out <this folder>`.", ""]
    (out / "report.md").write_text("\n".join(lines))
    return s
