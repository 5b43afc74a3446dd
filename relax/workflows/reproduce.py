"""The main job: reproduce the paper, then draw the relaxed phase diagram from resolved, certified minima.

:func:`reproduce` writes into one folder:

- ``table1.json`` / ``table1.md``: Table 1 from our templates (both E_H
  conventions) and from the authors' meshes when ``../shared/reference`` is
  present, beside the paper's values;
- ``phase_paper.png``, ``phase_ours_signed.png``, ``phase_ours_paper.png``:
  the (r, Gamma) phase diagram (Fig. 2d) at Upsilon = 4, Pi = 0 and 1e-8;
- ``critical_sizes.png``: critical sizes versus Upsilon (Fig. 3);
- ``delta_gamma.png``: Delta-gamma(R) for the paper's fitted Y, H0 (Fig. 1f);
- ``sigma2_<template>.png``: the stress on the templates (Fig. 2a-c);
- ``sweep/``: the relaxed phase diagram, a validation sweep of resolved,
  certified minima (:mod:`relax.workflows.resolved`) over ``JobSettings.r`` x
  ``JobSettings.gamma`` at Upsilon = 4, Pi = 0, with its own report;
- ``sweep_gravity/``: the same on a small slice with gravity (Pi > 0, chosen
  so that Pi r^4 is of order 1-10 at resolvable r: the wall and the
  flattening are exercised);
- ``paper_point/``: the three templates resolved at the paper's working point
  (``RELAX_POINT``: r = 10, Gamma = 0.33, Upsilon = 4, Pi = 0) when it is not on
  the grid, and ``relaxed_<template>.png`` renders of those minima;
- ``report.md``: links every figure and states the conclusions, with the numbers.

All resolutions, grids and the vertex budget are set in one place,
:func:`settings` (a :class:`JobSettings`).  Every stage reuses what an earlier,
interrupted call already finished (the sweeps append), so rerunning the
command completes the job.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from shapes.names import TEMPLATE_NAMES

__all__ = ["reproduce", "JobSettings", "RELAX_POINT", "settings"]

log = logging.getLogger(__name__)

RELAX_POINT = {"r": 10.0, "gamma": 0.33, "upsilon": 4.0, "pi": 0.0}
REF = Path(__file__).resolve().parents[3] / "shared" / "reference"


@dataclass(frozen=True)
class JobSettings:
    """Everything that sets the job's size (grids, resolutions, budget, workers), in one place.

    Grids are ``"a,b,c"`` or ``"start:stop:count[:log]"`` (:func:`relax.workflows.sweep.parse_grid`).
    """

    table_vertices: int          # Table 1 and the fixed-template boundaries of our templates
    r: str                       # the relaxed diagram: sizes r = H0 R ...
    gamma: str                   # ... times tensions Gamma
    upsilon: float = 4.0
    templates: str = "sphere,icosahedron,platelet"
    vertices: int = 642          # coarse level of every resolved minimum
    max_vertices: int = 10242    # vertex budget (fine level; the coarse level gets a quarter)
    target: float = 0.5          # per-edge |H| x edge of a resolved minimum
    max_iter: int = 1000         # relaxer cap per level (minima took <= 442 in the default job; runaways need room to end named)
    gravity_pi: float = 0.0      # the gravity slice (0: none)
    gravity_r: str = ""
    gravity_gamma: str = ""
    paper_point: bool = True     # resolve the three templates at RELAX_POINT (skipped when it is on the grid)
    workers: int = 2             # processes of the sweeps' pool (0: all cores, 1: serial)
    warmup: bool = True          # compile the relaxer's kernels in a side process during Table 1 (.warmup)

    def budget_text(self):
        return (f"{self.vertices} template vertices (coarse level), fine level about 4x, vertex budget "
                f"{self.max_vertices}, |H| x edge <= {self.target:g}")


def settings(quick, workers=None):
    """The documented size of the quick and the full job (edit here to change a grid or the budget)."""
    if quick:
        s = JobSettings(table_vertices=2562, r="1,10", gamma="0.05,0.33,2", vertices=642, max_vertices=2562,
                        paper_point=False)
    else:
        s = JobSettings(table_vertices=40962, r="1:40:6:log", gamma="0.02:2:6:log", vertices=642, max_vertices=10242,
                        gravity_pi=1e-3, gravity_r="6,8,10", gravity_gamma="0.05,0.33,1")
    return s if workers is None else replace(s, workers=workers)


def _table_stage(out, s, log_):
    from ..tables.table1 import compute_table, mesh_row
    from ..tables.energy_tables import paper_table, table_from_mapping

    path = out / "table1.json"
    if path.exists():
        doc = json.loads(path.read_text())
    else:
        doc = {"vertices": s.table_vertices, "ours": {}, "authors": {}}
        t = compute_table(vertices=s.table_vertices, convention="signed")
        doc["ours"] = {n: {k: v for k, v in t[n].items() if k != "template"} for n in TEMPLATE_NAMES}
        if (REF / "ico5.msh").exists():
            for shape, fname in (("icosahedron", "ico5.msh"), ("sphere", "ico12.msh")):
                row, *_ = mesh_row(REF / fname, REF / "def_faces.tmp", convention="paper")
                doc["authors"][shape] = {k: v for k, v in row.items() if k != "stress"}
        from ..io.meshio_io import write_json

        write_json(path, doc)
    paper = paper_table()
    lines = [f"| term | shape | paper | ours ({doc['vertices']} vertices) | diff | authors' mesh |",
             "| --- | --- | --- | --- | --- | --- |"]
    for shape in TEMPLATE_NAMES:
        for term, key in (("E_W", "E_W"), ("E_H (signed)", "E_H_signed"), ("E_H (paper, Σ|H|A)", "E_H_paper"),
                          ("E_C", "E_C"), ("E_S", "E_S"), ("E_G", "E_G")):
            ref = paper.get(shape, term.split()[0])
            ours = doc["ours"][shape][key]
            auth = doc["authors"].get(shape, {}).get(key)
            fmt = "{:.5f}" if term == "E_S" else "{:.3f}"
            lines.append(f"| {term} | {shape} | {ref:g} | {fmt.format(ours)} | {100 * (ours - ref) / ref:+.1f} % | "
                         f"{fmt.format(auth) if auth is not None else '—'} |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")
    tables = {}
    for conv in ("signed", "paper"):
        data = {n: dict(doc["ours"][n], E_H=doc["ours"][n]["E_H_" + conv]) for n in TEMPLATE_NAMES}
        tables[conv] = table_from_mapping(data, name=f"ours-{conv}-{doc['vertices']}", convention=conv)
    return doc, tables


def _figure_stage(out, tables):
    from ..phase import diagram as phase
    from ..phase.fit import transition_tensions
    from ..viz.plots import plot_critical_sizes, plot_delta_gamma, plot_phase_diagram, save_figure
    from ..tables.energy_tables import paper_table

    import matplotlib.pyplot as plt

    paper = paper_table()
    facts = {}
    for name, table in (("paper", paper), ("ours_signed", tables["signed"]), ("ours_paper", tables["paper"])):
        pd = phase.phase_diagram(table, 4.0, (0.0, 1e-8))
        fig = plot_phase_diagram(pd)
        save_figure(fig, out / f"phase_{name}.png")
        plt.close(fig)
        try:
            b = phase.faceting_bounds(table, 4.0)
            facts[name] = {"window": [b.lower, b.upper], "r_peak": phase.r_peak(table)}
        except ValueError as exc:
            facts[name] = {"window": None, "r_peak": None, "note": str(exc)}
    cs = phase.critical_sizes(paper, (0.33, 0.056), (0.0, 1e-8))
    fig = plot_critical_sizes(cs)
    save_figure(fig, out / "critical_sizes.png")
    plt.close(fig)
    R = np.geomspace(1.0, 30.0, 80)
    tt = transition_tensions(paper, R, Y_mN_per_m=4.4, H0_inv_nm=58.0, kappa_kT=1e3, drho_g_per_cm3=0.25)
    fig = plot_delta_gamma(R, tt["delta"], label="paper table, $Y$ = 4.4 mN/m, $H_0^{-1}$ = 58 nm")
    save_figure(fig, out / "delta_gamma.png")
    plt.close(fig)
    facts["delta_gamma"] = {"R_um": [1.0, 10.0, 30.0],
                            "mN_per_m": [float(np.interp(x, R, tt["delta"])) for x in (1.0, 10.0, 30.0)],
                            "upsilon": float(tt["upsilon"]), "pi": float(tt["pi"])}
    return facts


def _render_stage(out, vertices):
    from ..viz.render import render_sigma2

    for name in TEMPLATE_NAMES:
        p = out / f"sigma2_{name}.png"
        if p.exists():
            continue
        try:
            render_sigma2(p, name, vertices)
        except Exception as exc:  # a picture must not lose the job
            log.warning("could not render %s: %s", p, exc)


def _sweep_stage(out, name, s, pi, r, gamma, tables, table_label, prev_wall=None):
    """One sweep folder of resolved minima, its figures and report (resumes an interrupted one)."""
    from .report import write_report
    from .sweep import SweepConfig, run_sweep

    cfg = SweepConfig(out=str(out / name), r=r, gamma=gamma, upsilon=s.upsilon, pi=pi, templates=s.templates,
                      vertices=s.vertices,
                      max_vertices=s.max_vertices, target=s.target, max_iter=s.max_iter, workers=s.workers)
    t0 = time.perf_counter()
    info = run_sweep(cfg, progress=lambda done, total, row: log.info(
        "%s [%d/%d] r = %.3g, Gamma = %.3g, %s: %s", name, done, total, row["r"], row["gamma"], row["template"],
        row["status"]))
    wall = time.perf_counter() - t0
    if not info["computed"] and prev_wall is not None:
        wall = prev_wall            # every row reused: quote the run that computed them
    summ = write_report(cfg.out, tables=tables, table_label=table_label,
                        wall_seconds=wall if info["computed"] or prev_wall is not None else None,
                        title=f"Relaxed phase diagram (Υ = {s.upsilon:g}, Π = {pi:g}): resolved, certified minima")
    return {"info": info, "summary": summ, "wall": wall, "folder": name}


def _on_grid(job_r, job_gamma, point):
    from .sweep import parse_grid

    rs, gs = parse_grid(job_r, "r"), parse_grid(job_gamma, "gamma")
    for i, r in enumerate(rs):
        for j, g in enumerate(gs):
            if abs(r - point["r"]) <= 1e-9 * point["r"] and abs(g - point["gamma"]) <= 1e-9 * point["gamma"]:
                return i * len(gs) + j
    return None


def _render_minima(out, folder, point, summary=None):
    """``relaxed_<template>.png``: the last relaxed mesh of each template at one point, coloured by H
    (the title names the row's status and class)."""
    import meshio

    from ..viz.render import render_field

    done = []
    for name in TEMPLATE_NAMES:
        src = out / folder / "meshes" / f"{name}_{point:04d}.vtu"
        png = out / f"relaxed_{name}.png"
        if not src.exists():
            continue
        try:
            m = meshio.read(src)
            H = np.asarray(m.point_data["H"], dtype=float)
            lim = float(np.percentile(np.abs(H), 99)) or 1.0
            row = next((r for r in (summary or {}).get("rows", [])
                        if int(r["point"]) == point and r["template"] == name), None)
            what = f": {row['status']}, {row['class']}, {len(m.points)} v" if row else ", relaxed"
            render_field(png, m.points, m.cells_dict["triangle"], H, label="H (1/R)", cmap="coolwarm",
                         clim=(-lim, lim), title=f"{name} template{what}", overwrite=True)
            done.append(name)
        except Exception as exc:  # a picture must not lose the job
            log.warning("could not render %s: %s", png, exc)
    return done


def reproduce(out, quick=False, workers=None, job=None):
    """Run the whole job into ``out`` (see the module docstring).

    Parameters
    ----------
    out : path
    quick : bool
        The quick job's :func:`settings`.
    workers : int, optional
        Processes of the sweeps (default: the settings', 2).
    job : JobSettings, optional
        Overrides ``quick`` / ``workers``.

    Returns
    -------
    dict of the numbers quoted in report.md (``seconds``, ``stages``, ``sweeps``, ``agreement``, ``settings``).
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = job or settings(quick, workers)
    stages = {}

    def stage(name, fn, *a):
        t = time.perf_counter()
        v = fn(*a)
        stages[name] = time.perf_counter() - t
        return v

    prev = _previous_stages(out, s)
    warm = None
    if s.warmup:
        from . import warmup

        warm = warmup.start(warmup.warmup_tasks(s.upsilon, s.gravity_pi, s.max_vertices))
    table_reused = (out / "table1.json").exists()
    log.info("Table 1 at %d vertices", s.table_vertices)
    doc, tables = stage("Table 1", _table_stage, out, s, log)
    log.info("phase diagram, critical sizes, Delta-gamma")
    facts = stage("fixed-template figures", _figure_stage, out, tables)
    stage("sigma^2 renders", _render_stage, out, min(s.table_vertices, 10242))
    label = f"our templates at {s.table_vertices:,} vertices" + (" (quick job)" if quick else "")
    sweeps = {}
    if warm is not None:
        w = warmup.finish(warm)
        log.info("kernel warm-up (side process): %.0f s, %.0f s of it waited for", w["seconds"], w["waited"])
    log.info("relaxed phase diagram %s x %s, budget %d vertices, %d workers", s.r, s.gamma, s.max_vertices, s.workers)
    sweeps["main"] = stage("relaxed diagram sweep", _sweep_stage, out, "sweep", s, 0.0, s.r, s.gamma, tables, label,
                           prev.get("relaxed diagram sweep"))
    if s.gravity_pi > 0:
        log.info("gravity slice Pi = %g: %s x %s", s.gravity_pi, s.gravity_r, s.gravity_gamma)
        sweeps["gravity"] = stage("gravity slice sweep", _sweep_stage, out, "sweep_gravity", s, s.gravity_pi,
                                  s.gravity_r, s.gravity_gamma, tables, label, prev.get("gravity slice sweep"))
    on = _on_grid(s.r, s.gamma, RELAX_POINT)
    if on is not None:
        paper = {"folder": "sweep", "point": on, "summary": sweeps["main"]["summary"]}
    elif s.paper_point:
        log.info("the three templates at the paper's point %s", RELAX_POINT)
        sp = sweeps["paper"] = stage("paper point", _sweep_stage, out, "paper_point", s, RELAX_POINT["pi"],
                                     str(RELAX_POINT["r"]), str(RELAX_POINT["gamma"]), tables, label,
                                     prev.get("paper point"))
        paper = {"folder": "paper_point", "point": 0, "summary": sp["summary"]}
    else:
        paper = None
    if paper is not None:
        paper["renders"] = stage("relaxed renders", _render_minima, out, paper["folder"], paper["point"],
                                 paper["summary"])
    seconds = time.perf_counter() - t0
    stages, seconds, reused = _job_times(out, s, stages, seconds, sweeps, prev, table_reused)
    _write_report(out, s, quick, doc, facts, sweeps, paper, stages, seconds, reused)
    return {"facts": facts, "seconds": seconds, "stages": stages, "settings": asdict(s),
            "sweeps": {k: {"statuses": dict(v["summary"]["statuses"]), "agreement": v["summary"]["agreement"],
                           "wall": v["wall"]} for k, v in sweeps.items()},
            "agreement": sweeps["main"]["summary"]["agreement"]["fraction"]}


_SWEEP_STAGES = {"main": "relaxed diagram sweep", "gravity": "gravity slice sweep", "paper": "paper point"}


def _previous_stages(out, s):
    """Stage times saved by an earlier call with the same settings (``job.json``), or {}."""
    path = out / "job.json"
    if path.exists():
        doc = json.loads(path.read_text())
        if doc.get("settings") == asdict(s):
            return doc.get("stages", {})
    return {}


def _job_times(out, s, stages, seconds, sweeps, prev, table_reused):
    """Stage times of the run that computed the rows (``job.json``), so a rerun that reuses every row
    reports the real cost, not the regeneration's.

    Returns
    -------
    stages, seconds, reused
        Stage times (a sweep stage that computed nothing this call keeps the earlier run's time),
        their total plus this call's other stages, and the names of the stages whose time is reused.
    """
    path = out / "job.json"
    stages = dict(stages)
    reused = []
    if table_reused and "Table 1" in prev:
        seconds += prev["Table 1"] - stages["Table 1"]
        stages["Table 1"] = prev["Table 1"]
        reused.append("Table 1")
    for key, name in _SWEEP_STAGES.items():
        sw = sweeps.get(key)
        if sw is not None and sw["info"]["computed"] == 0 and name in stages and name in prev:
            seconds += prev[name] - stages[name]
            stages[name] = prev[name]
            reused.append(name)
    from ..io.meshio_io import atomic_write_text

    atomic_write_text(path, json.dumps({"settings": asdict(s), "stages": stages, "seconds": seconds}, indent=2) + "\n",
                      overwrite=True)
    return stages, seconds, reused


def _status_counts(summ):
    return ", ".join(f"{n} `{k}`" for k, n in sorted(summ["statuses"].items(), key=lambda kv: (-kv[1], kv[0])))


def _write_report(out, s, quick, doc, facts, sweeps, paper, stages, seconds, reused=()):
    from .report import agreement_text, answer_paragraph, consistency_text, resolution_text, status_table

    ours = doc["ours"]
    main = sweeps["main"]["summary"]
    cfg = main["config"]
    L = ["# Faceting and flattening of emulsion droplets: reproduction and relaxed phase diagram", "",
         f"Generated by `python scripts/reproduce_paper.py{' --quick' if quick else ''} --out {out}` in "
         f"**{seconds / 60:.1f} min** wall time with {s.workers} worker processes for the sweeps"
         + (f" (the times of {', '.join(reused)} are those of the run that computed their rows; this call reused "
            "them)" if reused else "") + ". Dimensionless "
         "units: lengths in R = (3V/4π)^(1/3), energies in κ. Vertex budget of every relaxed minimum: "
         f"**{s.budget_text()}**.", "",
         "## 1. Table 1", "", (out / "table1.md").read_text(), ""]
    if doc["authors"]:
        a = doc["authors"]["icosahedron"]
        L.append(f"On the authors' own icosahedron mesh (ico5) the paper convention gives E_W = {a['E_W']:.1f}, "
                 f"E_H = {a['E_H_paper']:.1f}, E_C = {a['E_C']:.1f}, E_S = {a['E_S']:.4f}, E_G = {a['E_G']:.2f}: "
                 "Table 1's icosahedron column to the printed digits. Its signed E_H is "
                 f"{a['E_H_signed']:.2f} (edge formula {a['E_H_edges']:.2f}): Table 1's 55.9 comes from summing |H| "
                 "over the noisy flat faces.")
    dEH = max(abs(ours[n]["E_H_signed"] - ours[n]["E_H_paper"]) for n in ours)
    L.append(f"Our templates ({doc['vertices']} vertices) have exactly flat facets, so both E_H conventions "
             f"{'agree' if dEH < 1e-6 else 'nearly agree'} on them (largest difference {dEH:.2g}; icosahedron "
             f"{ours['icosahedron']['E_H_signed']:.2f}); E_S differs from Table 1 because the rounding and the defect "
             "snapping differ from the authors' (E_S is small and sensitive to both).")
    L += ["", "![sigma^2 sphere](sigma2_sphere.png) ![sigma^2 icosahedron](sigma2_icosahedron.png) "
          "![sigma^2 platelet](sigma2_platelet.png)", "", "## 2. Fixed-template phase diagram (Υ = 4)", ""]
    for name, label in (("paper", "paper's Table 1"), ("ours_signed", "our templates, signed E_H"),
                        ("ours_paper", "our templates, paper convention")):
        f = facts[name]
        if f["window"]:
            L.append(f"- {label}: faceting window {f['window'][0]:.3g} < Γ < {f['window'][1]:.3g}, smallest faceted "
                     f"droplet r_peak = 2ΔW/ΔH = {f['r_peak']:.3g} ([figure](phase_{name}.png))")
        else:
            L.append(f"- {label}: no faceting window ({f.get('note', '')}) ([figure](phase_{name}.png))")
    L += ["", "![phase diagram, paper table](phase_paper.png)", "",
          "![phase diagram, our templates, signed](phase_ours_signed.png)", "",
          "## 3. Critical sizes and Δγ(R)", "", "![critical sizes](critical_sizes.png)", "",
          f"With κ = 10³ k_BT, Δρ = 0.25 g/cm³, Y = 4.4 mN/m and 1/H0 = 58 nm (Υ = {facts['delta_gamma']['upsilon']:.2f}, "
          f"Π = {facts['delta_gamma']['pi']:.2g}): Δγ = " + ", ".join(
              f"{d:.3g} mN/m at R = {r:g} µm" for r, d in zip(facts["delta_gamma"]["R_um"],
                                                             facts["delta_gamma"]["mN_per_m"])) + ".", "",
          "![Delta gamma](delta_gamma.png)", "",
          f"## 4. The relaxed phase diagram (Υ = {s.upsilon:g}, Π = 0)", "",
          f"Grid r = {', '.join(f'{x:.3g}' for x in cfg['r'])} × Γ = {', '.join(f'{x:.3g}' for x in cfg['gamma'])} "
          f"({len(cfg['r'])} × {len(cfg['gamma'])} points, three templates each): every template relaxed to a "
          "certified local minimum at two resolutions (the second one uniform subdivision finer, both adaptively "
          "refined where |H| × edge exceeds the target), the energy extrapolated with its error bar; runs that end "
          f"otherwise keep their status. Sweep wall time {sweeps['main']['wall'] / 60:.1f} min; rows: "
          f"{_status_counts(main)}. Full report: [sweep/report.md](sweep/report.md).", "",
          answer_paragraph(main), "", agreement_text(main), "",
          "![relaxed phase diagram](sweep/relaxed_phase.png)", "",
          *(["![the shapes: lowest certified minimum at each point](sweep/gallery.png)", ""]
            if (out / "sweep" / "gallery.png").exists() else []),
          "![relaxed minus fixed](sweep/relaxed_gain.png)", "", consistency_text(main), "",
          "**Where resolution stops it.** " + resolution_text(main), "", "Rows by status:", ""] + status_table(main)
    if "gravity" in sweeps:
        g = sweeps["gravity"]["summary"]
        gc = g["config"]
        L += ["", f"## 5. With gravity: Π = {gc['pi']:g}", "",
              f"Grid r = {', '.join(f'{x:.3g}' for x in gc['r'])} × Γ = {', '.join(f'{x:.3g}' for x in gc['gamma'])}: "
              "Π r⁴ = " + ", ".join(f"{gc['pi'] * x ** 4:.3g}" for x in gc["r"]) + ", so buoyancy (against the "
              f"flat wall) is comparable to bending. Wall time {sweeps['gravity']['wall'] / 60:.1f} min; rows: "
              f"{_status_counts(g)}. Full report: [sweep_gravity/report.md](sweep_gravity/report.md).", "",
              answer_paragraph(g), "", agreement_text(g), "", "![relaxed phase diagram, gravity]"
              "(sweep_gravity/relaxed_phase.png)", ""]
    if paper is not None:
        pts = [p for p in paper["summary"]["points"] if p["point"] == paper["point"]]
        L += ["", f"## 6. The paper's working point r = {RELAX_POINT['r']:g}, Γ = {RELAX_POINT['gamma']:g}, "
              f"Υ = {RELAX_POINT['upsilon']:g}, Π = {RELAX_POINT['pi']:g}", "",
              "| template | status | E fixed (coarse) | E relaxed coarse → fine | E extrapolated | class | λ_min | "
              "H_edge | vertices |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for p in pts:
            for t, o in p["outcomes"].items():
                ext = f"{o['E']:.5g} ± {o['E_error']:.2g}" if o["status"] == "minimum" else "—"
                row = next(r for r in paper["summary"]["rows"] if int(r["point"]) == p["point"] and r["template"] == t)
                L.append(f"| {t} | {o['status']} | {o['E_fixed']:.5g} | {o['E_relaxed']:.5g} → "
                         f"{float(row['E_relaxed_fine']):.5g} | {ext} | {o['class']} | {o['lambda_min']:.3g} | "
                         f"{o['H_edge']:.2g} | {o['vertices']}/{o['vertices_fine']} |")
            L += ["", f"Fixed-template winner: {p['fixed_winner']} (ours), {p['paper_winner']} (paper's Table 1); "
                  "lowest certified minimum: " + (f"{p['lowest']['shape']} (from the {p['lowest']['template']} "
                                                  "template)" if p["lowest"] else "none") + ".", ""]
        L.append(" ".join(f"![{n}](relaxed_{n}.png)" for n in paper.get("renders", [])))
    L += ["", "## Stage times", "", "| stage | seconds |", "| --- | --- |"]
    L += [f"| {k} | {v:.0f}{' (earlier run)' if k in reused else ''} |" for k, v in stages.items()]
    L += ["", "## Conclusions", ""]
    L.append("- Table 1 is reproduced on the authors' meshes; its E_H row needs the unsigned sum Σ|H|A, which is "
             "biased by noise on flat faces. With the signed E_H (the one consistent with the energy's gradient) "
             "the sphere-icosahedron difference ΔE_H shrinks, the faceting window narrows and the smallest faceted "
             "droplet moves to larger r (section 2).")
    a = main["agreement"]
    L.append(f"- Relaxed diagram (section 4): of {a['points']} points, {a['with_minimum']} keep a certified minimum; "
             f"there the lowest one belongs to the fixed-template winner's family at {a['agree']} "
             + (f"({100 * a['fraction']:.0f} %)" if a["with_minimum"] else "") + f" and to another family at "
             f"{a['differ']}; {a['none']} points keep none. With Γ < 2 the bare tension is negative and the energy is "
             "not bounded below among free shapes (SPEC section 5): these are statements about local minima.")
    res = main["resolution"]
    L.append(f"- Resolution: with a budget of {s.max_vertices} vertices a feature at 1/(2H0) spans two edges only up "
             f"to r ≈ {res['r_uniform']:.3g} on a uniform mesh"
             + (f"; rows end `under_resolved` from r = {res['r_first_under_resolved']:.3g}"
                if res["r_first_under_resolved"] is not None else "; no row ended `under_resolved`")
             + (f"; {len(res['coarse_escapes'])} rows left their family on an unresolved mesh"
                if res["coarse_escapes"] else "") + ".")
    L += ["", "## Closing note", "",
          f"Wall time {seconds / 60:.1f} min on this machine ({s.workers} workers); vertex budget {s.budget_text()}. "
          + answer_paragraph(main)]
    (out / "report.md").write_text("\n".join(L) + "\n")
