"""The text of the main job's report.md, written from its :class:`relax.workflows.job_analysis.JobAnalysis` alone.

:func:`job_markdown` is the whole report; :func:`table1_markdown` is also the job's ``table1.md``.
The sweeps' paragraphs and figure list are those of :mod:`relax.workflows.prose`.
"""
from __future__ import annotations

from .prose import (SWEEP_FIGURES, agreement_text, answer_paragraph, error_bar_text, figure_lines, resolution_text,
                    status_table)

__all__ = ["JOB_FIGURES", "job_markdown", "table1_markdown", "budget_text", "figure_index"]

#: The job folder's own figures, in the order of the report's list of figures: (file, what it shows).
#: The sweeps' figures (:data:`relax.workflows.prose.SWEEP_FIGURES`) and the renders at the paper's point follow.
JOB_FIGURES = (
    ("sigma2_sphere.png", "σ² on the sphere template (Fig. 2a)"),
    ("sigma2_icosahedron.png", "σ² on the icosahedron template (Fig. 2b)"),
    ("sigma2_platelet.png", "σ² on the platelet template (Fig. 2c)"),
    ("phase_paper.png", "fixed-template phase diagram, paper's Table 1 (Fig. 2d)"),
    ("phase_ours_signed.png", "fixed-template phase diagram, our templates, signed E_H"),
    ("phase_ours_paper.png", "fixed-template phase diagram, our templates, paper convention"),
    ("critical_sizes.png", "critical sizes versus Υ (Fig. 3)"),
    ("delta_gamma.png", "Δγ(R) for the paper's Y and H0 (Fig. 1f)"),
)


#: The figure of each kind of cooling study (:func:`relax.workflows.job_analysis.cooling_studies`).
COOLING_FIGURES = {"diagram": ("cooling_diagram.png", "the sphere's first critical Γ_c(r) on cooling, its mode "
                                                      "and what it falls to (cooling-path diagram)"),
                   "fig3": ("faceting_sizes.png", "the relaxed Fig. 3: smallest r of a certified faceted minimum "
                                                  "and where it lies below the sphere, against Υ")}


def _cooling_section(j):
    """The cooling-path studies found in the job folder (``droplet-relax cooling --out <job>/<name>``)."""
    if not j.cooling:
        return ["", "## The cooling path", "",
                "No cooling study in this folder. `droplet-relax cooling --r 2,4,8,16,32 --upsilon 4 --out "
                f"{j.out}/cooling` and `droplet-relax cooling --fig3 --gamma 0.33,0.056 --out {j.out}/fig3`, then "
                "this command again, add them here."]
    L = ["", "## The cooling path", ""]
    for c in j.cooling:
        name, what = COOLING_FIGURES[c["kind"]]
        wall = "" if c["seconds"] is None else f", {c['seconds'] / 60:.1f} min"
        if c["kind"] == "diagram":
            L.append(f"`{c['folder']}/` ({what}; Υ {c['upsilon']:g}, Π {c['pi']:g}, {c['vertices']} start "
                     f"vertices{wall}):")
            L += ["", "| r | Γ_c | mode l | multiplicity | kind | falls to |", "| --- | --- | --- | --- | --- | --- |"]
            for p in c["points"]:
                gc = "stable" if p["gamma_c"] is None else f"{p['gamma_c']:.5g}"
                if p.get("no_start"):
                    gc = f"no certified start ({p['no_start']['status']})"
                to = p["jumped_to"] or {}
                fall = f"{to.get('class', '—')} ({to.get('status', '—')})" if to else "—"
                L.append(f"| {p['r']:g} | {gc} | {p['mode_l'] if p['mode_l'] is not None else '—'} | "
                         f"{p['multiplicity'] if p['multiplicity'] is not None else '—'} | {p['kind'] or '—'} | {fall} |")
        else:
            L.append(f"`{c['folder']}/` ({what}; branches in Υ from {c['upsilon_max']:g} to 0, "
                     f"{c['vertices']} start vertices{wall}):")
            L.append("")
            for cv in c["curves"]:
                if not cv["any_faceted"]:
                    L.append(f"- Γ = {cv['gamma']:g}: no certified faceted minimum at any r and Υ of the study.")
                    continue
                pairs = [f"Υ {u:g}: r ≥ {f:g}" + ("" if lo is None else f" (below the sphere from r {lo:g})")
                         for u, f, lo in zip(cv["upsilon"], cv["r_faceted"], cv["r_lower"]) if f is not None]
                L.append(f"- Γ = {cv['gamma']:g}: a certified faceted minimum at " + "; ".join(pairs) + ".")
        L += ["", f"![{name}]({c['folder']}/{name})", ""]
    return L


def budget_text(settings):
    """The vertex budget of every relaxed minimum, from the job's settings (a dict; the resolution
    options in its ``resolve`` table)."""
    r = settings["resolve"]
    return (f"{r['vertices']} template vertices (refined where the shape needs it), fine level 4x the coarse, "
            f"vertex budget {r['max_vertices']} (a quarter at the coarse level), |H| x edge <= "
            f"{settings['relax']['target']:g}")


def table1_markdown(rows, vertices):
    """Markdown lines of Table 1 (:func:`relax.workflows.job_analysis.table1_rows`) beside the paper's."""
    L = [f"| term | shape | paper | ours ({vertices} vertices) | diff | authors' mesh |",
         "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        fmt = "{:.5f}" if r["term"] == "E_S" else "{:.3f}"
        auth = fmt.format(r["authors"]) if r["authors"] is not None else "—"
        L.append(f"| {r['term']} | {r['shape']} | {r['paper']:g} | {fmt.format(r['ours'])} | "
                 f"{r['diff_percent']:+.1f} % | {auth} |")
    return L


def figure_index(j):
    """Markdown lines: the list of every figure of the job (:data:`JOB_FIGURES`, each sweep's
    :data:`relax.workflows.prose.SWEEP_FIGURES`, the renders at the paper's point), linked."""
    L = ["## Figures", ""] + [f"- [{name}]({name}): {what}" for name, what in JOB_FIGURES]
    for key, run in j.sweeps.items():
        L += [f"- [{run.folder}/{name}]({run.folder}/{name}): {alt} ({key} sweep)" for name, alt, _ in SWEEP_FIGURES]
    if j.paper_point is not None:
        L += [f"- [relaxed_{n}.png](relaxed_{n}.png): the {n} template relaxed at the paper's point"
              for n in j.paper_point.renders]
    for c in j.cooling:
        name, what = COOLING_FIGURES[c["kind"]]
        L.append(f"- [{c['folder']}/{name}]({c['folder']}/{name}): {what}")
    return L + [""]


def _grid(cfg):
    return f"r = {', '.join(f'{x:.3g}' for x in cfg['r'])} × Γ = {', '.join(f'{x:.3g}' for x in cfg['gamma'])}"


def _status_counts(a):
    return ", ".join(f"{n} `{k}`" for k, n in sorted(a.statuses.items(), key=lambda kv: (-kv[1], kv[0])))


def _intro(j):
    s = j.settings
    L = ["# Faceting and flattening of emulsion droplets: reproduction and relaxed phase diagram", "",
         f"Generated by `python scripts/reproduce_paper.py{' --quick' if j.quick else ''} --out {j.out}` in "
         f"**{j.seconds / 60:.1f} min** wall time with {s['workers']} worker processes for the sweeps"
         + (f" (the times of {', '.join(j.reused)} are those of the run that computed their rows; this call reused "
            "them)" if j.reused else "") + ". Dimensionless "
         "units: lengths in R = (3V/4π)^(1/3), energies in κ. Vertex budget of every relaxed minimum: "
         f"**{budget_text(s)}**.", "",
         "## 1. Table 1", ""] + table1_markdown(j.table1["rows"], j.table1["vertices"]) + ["", ""]
    t1 = j.table1
    if t1["authors"]:
        a = t1["authors"]["icosahedron"]
        L.append(f"On the authors' own icosahedron mesh (ico5) the paper convention gives E_W = {a['E_W']:.1f}, "
                 f"E_H = {a['E_H_paper']:.1f}, E_C = {a['E_C']:.1f}, E_S = {a['E_S']:.4f}, E_G = {a['E_G']:.2f}: "
                 "Table 1's icosahedron column to the printed digits. Its signed E_H is "
                 f"{a['E_H_signed']:.2f} (edge formula {a['E_H_edges']:.2f}): Table 1's 55.9 comes from summing |H| "
                 "over the noisy flat faces.")
    gap = t1["eh_gap"]
    L.append(f"Our templates ({t1['vertices']} vertices) have exactly flat facets, so both E_H conventions "
             f"{'agree' if gap < 1e-6 else 'nearly agree'} on them (largest difference {gap:.2g}; icosahedron "
             f"{t1['ours']['icosahedron']['E_H_signed']:.2f}); E_S differs from Table 1 because the rounding and the "
             "defect snapping differ from the authors' (E_S is small and sensitive to both).")
    return L


def _fixed_section(j):
    L = ["", "![sigma^2 sphere](sigma2_sphere.png) ![sigma^2 icosahedron](sigma2_icosahedron.png) "
         "![sigma^2 platelet](sigma2_platelet.png)", "", "## 2. Fixed-template phase diagram (Υ = 4)", ""]
    for name, label in (("paper", "paper's Table 1"), ("ours_signed", "our templates, signed E_H"),
                        ("ours_paper", "our templates, paper convention")):
        f = j.fixed[name]
        if f["window"]:
            L.append(f"- {label}: faceting window {f['window'][0]:.3g} < Γ < {f['window'][1]:.3g}, smallest faceted "
                     f"droplet r_peak = 2ΔW/ΔH = {f['r_peak']:.3g} ([figure](phase_{name}.png))")
        else:
            L.append(f"- {label}: no faceting window ({f.get('note', '')}) ([figure](phase_{name}.png))")
    dg = j.fixed["delta_gamma"]
    return L + ["", "![phase diagram, paper table](phase_paper.png)", "",
                "![phase diagram, our templates, signed](phase_ours_signed.png)", "",
                "## 3. Critical sizes and Δγ(R)", "", "![critical sizes](critical_sizes.png)", "",
                f"With κ = 10³ k_BT, Δρ = 0.25 g/cm³, Y = 4.4 mN/m and 1/H0 = 58 nm (Υ = {dg['upsilon']:.2f}, "
                f"Π = {dg['pi']:.2g}): Δγ = " + ", ".join(f"{d:.3g} mN/m at R = {r:g} µm"
                                                         for r, d in zip(dg["R_um"], dg["mN_per_m"])) + ".", "",
                "![Delta gamma](delta_gamma.png)", ""]


def _relaxed_section(j):
    run = j.sweeps["main"]
    a, cfg = run.analysis, run.analysis.config
    L = [f"## 4. The relaxed phase diagram (Υ = {j.settings['upsilon']:g}, Π = 0)", "",
         f"Grid {_grid(cfg)} ({len(cfg['r'])} × {len(cfg['gamma'])} points, three templates each): every template "
         "relaxed to a certified local minimum at two resolutions (the second one uniform subdivision finer, both "
         "adaptively refined where |H| × edge exceeds the target), the energy extrapolated with its error bar; runs "
         f"that end otherwise keep their status. Sweep wall time {run.wall / 60:.1f} min; rows: {_status_counts(a)}. "
         f"Full report: [{run.folder}/report.md]({run.folder}/report.md).", "",
         answer_paragraph(a), "", agreement_text(a), "", error_bar_text(a), ""]
    L += figure_lines(a, run.folder + "/")
    L += ["**Where resolution stops it.** " + resolution_text(a), "", "Rows by status:", ""] + status_table(a)
    if "gravity" in j.sweeps:
        run = j.sweeps["gravity"]
        g, gc = run.analysis, run.analysis.config
        L += ["", f"## 5. With gravity: Π = {gc['pi']:g}", "",
              f"Grid {_grid(gc)}: Π r⁴ = " + ", ".join(f"{gc['pi'] * x ** 4:.3g}" for x in gc["r"])
              + ", so buoyancy (against the flat wall) is comparable to bending. Wall time "
              f"{run.wall / 60:.1f} min; rows: {_status_counts(g)}. Full report: "
              f"[{run.folder}/report.md]({run.folder}/report.md).", "",
              answer_paragraph(g), "", agreement_text(g), "",
              f"![relaxed phase diagram, gravity]({run.folder}/relaxed_phase.png)", ""]
    return L


def _paper_point_section(j):
    pp = j.paper_point
    if pp is None:
        return []
    x = pp.parameters
    L = ["", f"## 6. The paper's working point r = {x['r']:g}, Γ = {x['gamma']:g}, Υ = {x['upsilon']:g}, "
         f"Π = {x['pi']:g}", "",
         "| template | status | E fixed (coarse) | E relaxed coarse → fine | E extrapolated | class | λ_min | "
         "H_edge | vertices |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for p in j.sweeps[pp.sweep].analysis.points:
        if p.point != pp.point:
            continue
        for t, o in p.outcomes.items():
            ext = f"{o.E:.5g} ± {o.E_error:.2g}" if o.status == "minimum" else "—"
            L.append(f"| {t} | {o.status} | {o.E_fixed:.5g} | {o.E_relaxed:.5g} → {o.E_relaxed_fine:.5g} | {ext} | "
                     f"{o.shape_class} | {o.lambda_min:.3g} | {o.H_edge:.2g} | {o.vertices}/{o.vertices_fine} |")
        low = p.lowest_outcome()
        L += ["", f"Fixed-template winner: {p.fixed_winner} (ours), {p.paper_winner} (paper's Table 1); "
              "lowest certified minimum: " + (f"{low.family} (from the {low.template} template)" if low else "none")
              + ".", ""]
    L.append(" ".join(f"![{n}](relaxed_{n}.png)" for n in pp.renders))
    return L


def _closing(j):
    L = ["", "## Stage times", "", "| stage | seconds |", "| --- | --- |"]
    L += [f"| {k} | {v:.0f}{' (earlier run)' if k in j.reused else ''} |" for k, v in j.stages.items()]
    L += ["", "## Conclusions", "",
          "- Table 1 is reproduced on the authors' meshes; its E_H row needs the unsigned sum Σ|H|A, which is "
          "biased by noise on flat faces. With the signed E_H (the one consistent with the energy's gradient) "
          "the sphere-icosahedron difference ΔE_H shrinks, the faceting window narrows and the smallest faceted "
          "droplet moves to larger r (section 2)."]
    main = j.sweeps["main"].analysis
    ag, res = main.agreement, main.resolution
    L.append(f"- Relaxed diagram (section 4): of {ag.points} points, {ag.with_minimum} keep a certified minimum; "
             f"there the lowest one belongs to the fixed-template winner's family at {ag.agree} "
             + (f"({100 * ag.fraction:.0f} %)" if ag.with_minimum else "") + f" and to another family at "
             f"{ag.differ}; {ag.none} points keep none. With Γ < 2 the bare tension is negative and the energy is "
             "not bounded below among free shapes (SPEC section 5): these are statements about local minima.")
    L.append(f"- Resolution: with a budget of {j.settings['resolve']['max_vertices']} vertices a feature at 1/(2H0) spans two "
             f"edges only up to r ≈ {res.r_uniform:.3g} on a uniform mesh"
             + (f"; rows end `under_resolved` from r = {res.r_first_under_resolved:.3g}"
                if res.r_first_under_resolved is not None else "; no row ended `under_resolved`")
             + (f"; {len(res.coarse_escapes)} rows left their family on an unresolved mesh"
                if res.coarse_escapes else "") + ".")
    return L + ["", "## Closing note", "",
                f"Wall time {j.seconds / 60:.1f} min on this machine ({j.settings['workers']} workers); vertex budget "
                f"{budget_text(j.settings)}. " + answer_paragraph(main)]


def job_markdown(j):
    """The main job's whole report.md from its :class:`relax.workflows.job_analysis.JobAnalysis`."""
    return "\n".join(_intro(j) + _fixed_section(j) + _relaxed_section(j) + _paper_point_section(j)
                     + _cooling_section(j) + _closing(j) + ["", *figure_index(j)]).rstrip("\n") + "\n"
