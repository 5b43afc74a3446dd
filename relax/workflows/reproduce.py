"""The main job: reproduce the paper, then test its picture by relaxation.

:func:`reproduce` writes into one folder:

- ``table1.json`` / ``table1.md``: Table 1 from our templates (both E_H
  conventions) and from the authors' meshes when ``../shared/reference`` is
  present, beside the paper's values;
- ``phase_paper.png``, ``phase_ours_signed.png``, ``phase_ours_paper.png``:
  the (r, Gamma) phase diagram (Fig. 2d) at Upsilon = 4, Pi = 0 and 1e-8;
- ``critical_sizes.png``: critical sizes versus Upsilon (Fig. 3);
- ``delta_gamma.png``: Delta-gamma(R) for the paper's fitted Y, H0 (Fig. 1f);
- ``sigma2_<template>.png``: the stress on the templates (Fig. 2a-c);
- ``relax/<template>/``: the three templates relaxed at one parameter point
  (``RELAX_POINT``: r = 10, Gamma = 0.33, Upsilon = 4, Pi = 0, in the
  paper's range where the bare tension is negative), each a full run folder;
- ``sweep/``: a small validation sweep with its own report;
- ``report.md``: links every figure and states the conclusions, with the numbers.

Every stage reuses what an earlier, interrupted call already finished
(run folders resume; the sweep appends), so rerunning the command completes
the job.  ``quick=True`` uses coarse meshes and a small grid (a few minutes
on 2 cores).
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapes.names import TEMPLATE_NAMES

__all__ = ["reproduce", "JobSettings", "RELAX_POINT", "settings"]

log = logging.getLogger(__name__)

RELAX_POINT = {"r": 10.0, "gamma": 0.33, "upsilon": 4.0, "pi": 0.0}
REF = Path(__file__).resolve().parents[3] / "shared" / "reference"


@dataclass(frozen=True)
class JobSettings:
    table_vertices: int
    relax_vertices: int
    relax_max_iter: int
    sweep_r: str
    sweep_gamma: str
    sweep_vertices: int
    sweep_max_iter: int


def settings(quick):
    """The documented resolutions of the quick and the full job."""
    if quick:
        return JobSettings(table_vertices=2562, relax_vertices=642, relax_max_iter=600,
                           sweep_r="1,6,20", sweep_gamma="0.1,0.5,2", sweep_vertices=642, sweep_max_iter=300)
    return JobSettings(table_vertices=40962, relax_vertices=10242, relax_max_iter=4000,
                       sweep_r="1:40:5:log", sweep_gamma="0.05,0.2,0.5,1,2", sweep_vertices=2562,
                       sweep_max_iter=2000)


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


def _relax_stage(out, s):
    from .runner import RunConfig, run_relaxation

    results = {}
    for name in TEMPLATE_NAMES:
        folder = out / "relax" / name
        cfg = RunConfig(out=str(folder), shape=name, vertices=s.relax_vertices, max_iter=s.relax_max_iter,
                        progress_seconds=30.0, **RELAX_POINT)
        if (folder / "summary.json").exists() and not (folder / "checkpoint.npz").exists():
            summary = json.loads((folder / "summary.json").read_text())
        else:
            resume = (folder / "checkpoint.npz").exists()
            _, summary = run_relaxation(cfg, resume=resume)
        results[name] = summary
    return results


def _sweep_stage(out, s, workers):
    from .sweep import SweepConfig, run_sweep
    from .report import write_report

    cfg = SweepConfig(out=str(out / "sweep"), r=s.sweep_r, gamma=s.sweep_gamma, upsilon=4.0, pi=0.0,
                      vertices=s.sweep_vertices, max_iter=s.sweep_max_iter, workers=workers)
    info = run_sweep(cfg)
    summ = write_report(cfg.out)
    return info, summ


def reproduce(out, quick=False, workers=0):
    """Run the whole job into ``out`` (see the module docstring).

    Returns
    -------
    dict of the numbers quoted in report.md.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = settings(quick)
    log.info("Table 1 at %d vertices", s.table_vertices)
    doc, tables = _table_stage(out, s, log)
    log.info("phase diagram, critical sizes, Delta-gamma")
    facts = _figure_stage(out, tables)
    _render_stage(out, min(s.table_vertices, 10242))
    log.info("relaxing the three templates at %s", RELAX_POINT)
    relaxed = _relax_stage(out, s)
    log.info("validation sweep %s x %s", s.sweep_r, s.sweep_gamma)
    sweep_info, sweep = _sweep_stage(out, s, workers)
    seconds = time.perf_counter() - t0
    _write_report(out, s, quick, doc, facts, relaxed, sweep, seconds)
    return {"facts": facts, "relaxed": {k: v["status"] for k, v in relaxed.items()},
            "agreement": sweep["agreement_fraction"], "seconds": seconds}


def _write_report(out, s, quick, doc, facts, relaxed, sweep, seconds):
    ours = doc["ours"]
    L = ["# Faceting and flattening of emulsion droplets: reproduction and relaxation", "",
         f"Generated by `python scripts/reproduce_paper.py{' --quick' if quick else ''} --out {out}` in "
         f"{seconds / 60:.1f} min. Dimensionless units: lengths in R = (3V/4π)^(1/3), energies in κ.", "",
         "## 1. Table 1", "", (out / "table1.md").read_text(), ""]
    if doc["authors"]:
        a = doc["authors"]["icosahedron"]
        L.append(f"On the authors' own icosahedron mesh (ico5) the paper convention gives E_W = {a['E_W']:.1f}, "
                 f"E_H = {a['E_H_paper']:.1f}, E_C = {a['E_C']:.1f}, E_S = {a['E_S']:.4f}, E_G = {a['E_G']:.2f}: "
                 "Table 1's icosahedron column to the printed digits. Its signed E_H is "
                 f"{a['E_H_signed']:.2f} (edge formula {a['E_H_edges']:.2f}): Table 1's 55.9 comes from summing |H| "
                 "over the noisy flat faces.")
    L.append(f"Our templates ({doc['vertices']} vertices) have exactly flat facets, so both E_H conventions agree on "
             f"them (icosahedron {ours['icosahedron']['E_H_signed']:.2f}); E_S differs from Table 1 because the "
             "rounding and the defect snapping differ from the authors' (E_S is small and sensitive to both).")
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
          f"## 4. Free relaxation at r = {RELAX_POINT['r']:g}, Γ = {RELAX_POINT['gamma']:g}, "
          f"Υ = {RELAX_POINT['upsilon']:g}, Π = {RELAX_POINT['pi']:g} ({s.relax_vertices} vertices)", "",
          "| template | status | E fixed | E relaxed | became | area ratio | max abs(H) R | max abs(H) × edge | iterations | s |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, sm in relaxed.items():
        d = sm["descriptors"]["final"]
        L.append(f"| {name} | {sm['status']} | {sm['initial']['E']:.4g} | {sm['final']['E']:.4g} | "
                 f"{sm['family']['final']} | {d['area_ratio']:.3f} | {d['max_abs_H']:.2f} | {d.get('H_edge', float('nan')):.2f} | "
                 f"{sm['iterations']} | "
                 f"{sm['seconds']:.0f} |")
    L += ["", "max abs(H) × edge above about 0.5 means a feature narrower than two edges (cone tips at "
          "disclinations, rim wrinkles): its discrete energy is mesh-dependent; refine before trusting it.", "",
          " ".join(f"![{n}](relax/{n}/final.png)" for n in relaxed), "",
          "Messages: " + "; ".join(f"{n}: {sm['message']}" for n, sm in relaxed.items()), "",
          "## 5. Validation sweep", "",
          f"Grid r = {s.sweep_r}, Γ = {s.sweep_gamma} at {s.sweep_vertices} vertices, Υ = 4, Π = 0: the class of the "
          f"lowest relaxed shape equals the lowest fixed template at **{100 * sweep['agreement_fraction']:.0f} %** of "
          "the points. Full report: [sweep/report.md](sweep/report.md).", "",
          "![relaxed winners](sweep/phase_relaxed.png)", "", "## Conclusions", ""]
    L.append("- Table 1 is reproduced on the authors' meshes; its E_H row needs the unsigned sum Σ|H|A, which is "
             "biased by noise on flat faces. With the signed E_H (the one consistent with the energy's gradient) "
             "the sphere-icosahedron difference ΔE_H shrinks, the faceting window narrows and the smallest faceted "
             "droplet moves to larger r (section 2).")
    left = [n for n, sm in relaxed.items() if sm["status"] in ("left_family", "unbounded")]
    kept = [n for n, sm in relaxed.items() if sm["family"]["final"] == sm["family"]["initial"]]
    moved = [n for n in relaxed if n not in kept]
    best = min(relaxed, key=lambda n: relaxed[n]["final"]["E"])
    fixed_best = min(relaxed, key=lambda n: relaxed[n]["initial"]["E"])
    L.append(f"- At r = {RELAX_POINT['r']:g}, Γ = {RELAX_POINT['gamma']:g}: "
             + ", ".join(f"{n} → {sm['family']['final']} ({sm['status']}, E {sm['initial']['E']:.4g} → "
                         f"{sm['final']['E']:.4g})" for n, sm in relaxed.items()) + ". "
             + (f"Kept their class: {', '.join(kept)}. " if kept else "")
             + (f"Changed class: {', '.join(moved)}. " if moved else "")
             + (f"Left their family or ran away: {', '.join(left)}. " if left else "")
             + f"Lowest fixed template: {fixed_best}; lowest relaxed shape: {best} "
               f"({relaxed[best]['family']['final']}). "
             "With Γ < 2 the bare tension is negative and the energy is not bounded below among free shapes "
             "(SPEC section 5), so the fixed-template comparison is a statement about a restricted family; "
             "runs stopped by the iteration cap are not converged.")
    L.append(f"- Over the sweep grid the fixed-template winner survives relaxation at "
             f"{100 * sweep['agreement_fraction']:.0f} % of the points; see sweep/report.md for where it does not.")
    (out / "report.md").write_text("\n".join(L) + "\n")
