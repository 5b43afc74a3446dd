"""The text of a sweep's report.md, written from its :class:`relax.phase.relaxed.RelaxedAnalysis` alone.

Every function here takes the analysis (data, as saved in ``analysis.json``) and returns markdown;
nothing is read from files or computed beyond formatting and selecting.  :func:`sweep_markdown`
is the whole report; the paragraphs (:func:`answer_paragraph`, :func:`agreement_text`,
:func:`error_bar_text`, :func:`resolution_text`, :func:`status_table`) are also quoted by the main
job's report (:mod:`relax.workflows.job_report`).

The figures a report shows are listed in :data:`SWEEP_FIGURES` (file, alt text, caption); adding a
figure to every sweep report (and to the main job's section on it) is one entry there.
"""
from __future__ import annotations

from relax.phase.relaxed import RUNAWAY
from shapes.names import TEMPLATE_NAMES

__all__ = ["SWEEP_FIGURES", "answer_paragraph", "agreement_text", "error_bar_text", "resolution_text",
           "status_table", "timing_table", "point_table", "figure_lines", "sweep_markdown"]


def _pt(r, g):
    return f"(r, Γ) = ({r:.3g}, {g:.3g})"


def _xy(p):
    return f"({p.r:.3g}, {p.gamma:.3g})"


def _s(n):
    return "s" if n != 1 else ""


def _keep(n):
    return "keeps" if n == 1 else "keep"


def _outcome_text(o):
    if o.status == "minimum":
        return f"{o.template}: minimum ({o.shape_class}, E = {o.E:.5g} ± {o.E_error:.2g})"
    extra = f", H_edge {o.H_edge:.2g}" if o.status in ("under_resolved",) + RUNAWAY else ""
    return f"{o.template}: {o.status}{extra}"


def answer_paragraph(a):
    """The answer: where the fixed-template winner is also the lowest certified minimum, where it is
    not, where no template family keeps a minimum, and each family's points."""
    pts = a.points
    if not pts:
        return "No results yet: results.csv holds no rows."
    ag = a.agreement
    agree = [p for p in pts if p.verdict == "agree"]
    differ = [p for p in pts if p.verdict == "differ"]
    none = [p for p in pts if p.verdict == "none"]
    L = [f"Of the {len(pts)} grid points, {ag.with_minimum} {_keep(ag.with_minimum)} at least one certified, "
         f"resolved minimum (status `minimum`) and {len(none)} {_keep(len(none))} none. The fixed-template winner is "
         f"taken from {a.fixed_source}."]
    if agree:
        L.append(f"**The fixed-template winner is also the lowest certified minimum** at {len(agree)} point"
                 f"{_s(len(agree))}: " + "; ".join(
                     f"{_pt(p.r, p.gamma)}, {p.fixed_winner}"
                     + ("" if p.decided else " (not decided within the error bars)") for p in agree) + ".")
    else:
        L.append("**At no point is the fixed-template winner also the lowest certified minimum.**")
    if differ:
        L.append(f"**It is not** at {len(differ)} point{_s(len(differ))}: " + "; ".join(_differ_text(p)
                                                                                     for p in differ) + ".")
    else:
        L.append("There is no point where a certified minimum of another family undercuts the fixed-template winner.")
    if none:
        L.append(f"**No template family keeps a certified minimum** at {len(none)} point{_s(len(none))}: "
                 + "; ".join(f"{_pt(p.r, p.gamma)} [" + ", ".join(_outcome_text(o) for o in p.outcomes.values())
                             + "]" for p in none) + ".")
    for fam in TEMPLATE_NAMES:
        own = [p for p in pts if fam in p.minima]
        L.append(f"The {fam} family keeps a certified minimum at {len(own)} of {len(pts)} points"
                 + (": " + ", ".join(_xy(p) for p in own) if own else "") + ".")
    moved = [(p, o) for p in pts for o in p.transitions()]
    if moved:
        L.append(f"{len(moved)} template{_s(len(moved))} relaxed into a certified minimum of another family: "
                 + "; ".join(f"{o.template} → {o.shape_class} at {_xy(p)}" for p, o in moved) + ".")
    und = [p for p in agree + differ if not p.decided]
    if und:
        L.append(f"At {len(und)} point{_s(len(und))} the two lowest minima of different families "
                 "lie within their combined error bars, so which is lowest is not decided at this resolution.")
    return " ".join(L)


def _differ_text(p):
    low = p.lowest_outcome()
    own = p.minimum(p.fixed_winner)
    return (f"{_pt(p.r, p.gamma)}, fixed winner {p.fixed_winner}, lowest certified minimum {low.family} (from the "
            f"{low.template} template, E = {low.E:.5g} ± {low.E_error:.2g}"
            + ("" if p.decided else ", not decided within the error bars") + ")"
            + (f"; the {p.fixed_winner} family keeps no certified minimum there" if own is None else
               f"; the {p.fixed_winner} minimum lies at E = {own.E:.5g}"))


def agreement_text(a):
    """The agreement number on certified minima, and the points where it fails."""
    ag = a.agreement
    if not ag.with_minimum:
        return "**Agreement on certified minima**: undefined (no point has a certified minimum)."
    differ = [p for p in a.points if p.verdict == "differ"]
    return (f"**Agreement on certified minima only**: the lowest certified minimum belongs to the fixed-template "
            f"winner's family at **{ag.agree} of the {ag.with_minimum} points** that have one "
            f"(**{100 * ag.fraction:.0f} %**; {100 * ag.fraction_all:.0f} % of all {ag.points} points, "
            f"{ag.none} without any certified minimum). "
            + ("It differs from the fixed diagram at: " + "; ".join(
                f"{_xy(p)} {p.fixed_winner} → {p.lowest_outcome().family}" for p in differ) + "."
               if differ else "It differs from the fixed diagram nowhere among those points."))


def error_bar_text(a):
    """The error-bar check (:class:`relax.phase.relaxed.ErrorBars`) as a paragraph ("" without minima)."""
    eb = a.error_bars
    if not eb.minima:
        return ""
    head = (f"**Check of the error bars.** A minimum reached by relaxing a template lies below that template in the "
            f"continuum limit; against {a.fixed_source}, ")
    if not eb.above:
        return head + f"all {eb.minima} certified minima do, within their error bars."
    return (head + f"{len(eb.above)} of {eb.minima} certified minima lie above it by more than their error bar "
            "E_error: " + "; ".join(f"{b.template} at ({b.r:.3g}, {b.gamma:.3g}) by {b.excess:.3g} "
                                    f"(E_error {b.E_error:.2g})" for b in eb.above)
            + ". There the error bar underestimates the discretisation error (the two levels are not yet in the "
              "asymptotic regime, or the fine level, a subdivided relaxed coarse mesh, carries a larger error than "
              "the template's own mesh), so energy differences between families smaller than that excess are not "
              "resolved." + ("" if eb.fixed_resolved else
                             " (Here E_fixed is the coarse template: the check mixes two resolutions.)"))


def resolution_text(a):
    """A paragraph: where resolution stops the sweep (from the budget and from the rows)."""
    cfg, res = a.config, a.resolution
    L = [f"Vertex budget {cfg['max_vertices']} (fine level; the coarse level gets a quarter, from "
         f"{cfg['vertices']} template vertices, refined by the relaxer where the shape needs it): spread "
         f"uniformly its mean edge on the unit droplet would be {res.edge_budget:.3g} R, so a feature at the "
         f"natural curvature radius 1/(2H0) = 1/(2r) R (|H| ≈ H0) covering the whole droplet spans two edges "
         f"(|H| × edge ≤ {res.target:g}) only for r ≤ {res.target:g}/{res.edge_budget:.3g} ≈ "
         f"**{res.r_uniform:.3g}**; the graded meshes resolve local features (cones, rims) far beyond that, and a "
         f"runaway's tubes and wrinkles, which cover the shape, up to about that r."]
    ur = res.under_resolved
    if ur:
        L.append(f"In the data, {len(ur)} row{_s(len(ur))} ended `under_resolved` (the shape needed more than "
                 f"the level's budget to keep H_edge ≤ {res.target:g}, or formed a crease faster than the mesh "
                 f"could follow), from r = {res.r_first_under_resolved:.3g}: "
                 + "; ".join(f"{u.template} at ({u.r:.3g}, {u.gamma:.3g}), H_edge {u.H_edge:.2g} at "
                             f"{u.vertices} v" for u in ur) + ".")
    else:
        L.append("No row ended `under_resolved`.")
    esc = res.coarse_escapes
    if esc:
        rs = sorted({e.r for e in esc})
        L.append(f"{len(esc)} row{_s(len(esc))} left {'their' if len(esc) != 1 else 'its'} family "
                 f"or ran away on a mesh that did not resolve it (H_edge > {res.target:g} when they stopped; at "
                 f"r = {', '.join(f'{x:.3g}' for x in rs)}): those escapes are real descents of the discrete energy, "
                 "but their shapes are not resolved, so they say only that the template keeps no minimum there.")
    if res.r_resolved_max is not None:
        L.append(f"The largest r with a certified, resolved minimum is {res.r_resolved_max:.3g}.")
    else:
        L.append("No row is a certified, resolved minimum.")
    return " ".join(L)


def status_table(a):
    """Markdown lines: rows by status and template, with the points."""
    tpl = a.config["templates"]
    by = {}
    for p in a.points:
        for t, o in p.outcomes.items():
            by.setdefault(o.status, {}).setdefault(t, []).append(p)
    L = ["| status | rows | " + " | ".join(tpl) + " |", "| --- | --- |" + " --- |" * len(tpl)]
    for st in sorted(by, key=lambda k: (-sum(len(v) for v in by[k].values()), k)):
        L.append(f"| `{st}` | {sum(len(v) for v in by[st].values())} | " + " | ".join(
            ", ".join(_xy(p) for p in by[st].get(t, [])) or "—" for t in tpl) + " |")
    return L


def timing_table(a):
    """Markdown lines: per-task seconds by template and r (median / max over Γ)."""
    tm = a.timings
    if tm is None:
        return ["(no timings.csv)"]
    rv = sorted(set(a.config["r"]))
    cell = {(c.template, c.r): c for c in tm.cells}
    L = ["| template | " + " | ".join(f"r = {r:.3g}" for r in rv) + " |", "| --- |" + " --- |" * len(rv)]
    for t in a.config["templates"]:
        L.append(f"| {t} | " + " | ".join(f"{cell[t, r].median:.1f} / {cell[t, r].max:.1f}" if (t, r) in cell
                                          else "—" for r in rv) + " |")
    return L + ["", f"Per-task seconds, median / max over Γ (one task = one template at one point, both levels); "
                f"sum over the {tm.tasks} tasks in timings.csv: {tm.seconds:.0f} s of worker time."]


def _cell(o):
    if o is None:
        return "—"
    flags = f", {o.flags}" if o.flags else ""
    if o.status == "minimum":
        return (f"minimum → {o.shape_class}, {o.E:.5g} ± {o.E_error:.2g}, λ {o.lambda_min:.3g}, "
                f"{o.vertices}/{o.vertices_fine} v{flags}")
    return f"{o.status} ({o.shape_class or '—'}, H_edge {o.H_edge:.2g}, {o.vertices} v){flags}"


def point_table(a):
    """Markdown lines: every point, its winners, verdict and each template's outcome."""
    tpl = a.config["templates"]
    L = ["| r | Γ | fixed winner (ours / paper) | lowest certified minimum | verdict | "
         + " | ".join(tpl) + " |", "| --- | --- | --- | --- | --- |" + " --- |" * len(tpl)]
    for p in a.points:
        low = p.lowest_outcome()
        lo = "—" if low is None else (f"{low.family} (from {low.template}), {low.E:.5g} ± {low.E_error:.2g}"
                                      + ("" if p.decided else ", undecided"))
        L.append(f"| {p.r:.3g} | {p.gamma:.3g} | {p.fixed_winner} / {p.paper_winner} | {lo} | {p.verdict} | "
                 + " | ".join(_cell(p.outcomes.get(t)) for t in tpl) + " |")
    return L


def _phase_caption(a):
    conv = ""
    if a.boundary_label is not None:
        conv = (f" Dashed: {a.boundary_label}." + (
            " The two E_H conventions give the same diagram on our templates (flat facets: the boundaries move by "
            "less than 1 % of the Γ range shown), so one panel." if a.conventions_coincide else
            " One panel per E_H convention (they differ on these templates)."))
    return ("The relaxed phase diagram. Fill: the family (shape class) of the lowest certified minimum at each point, by E_extrapolated, from "
            "whichever template it came; white: no certified minimum; hatched: the two lowest minima of different "
            "families lie within their error bars; red outline: the lowest certified minimum is not of the "
            "fixed-template winner's family. Markers, one per template (sphere ○, icosahedron △, platelet ⬡; left to "
            "right): filled where the template relaxed to a certified minimum of its own family; the template's "
            "outline around a smaller marker of another family where it relaxed to a certified minimum of that "
            "family (e.g. sphere → icosahedral); × where it left its family or ran away; hollow where it ended "
            "otherwise (saddle, under_resolved, mesh_failure, ...). Solid lines: fixed-template boundaries of the "
            "paper's Table 1." + conv)


def _gain_caption(a):
    return (f"E_extrapolated − E_fixed of every certified minimum with its error bar E_error (fixed: "
            f"{a.fixed_source}); marker: the family of the minimum; grey dots: the same-mesh difference at the "
            "coarse level.")


#: The figures of a sweep report, in order: (file in the sweep folder, alt text, caption: text or a
#: function of the analysis).
SWEEP_FIGURES = (
    ("relaxed_phase.png", "relaxed phase diagram", _phase_caption),
    ("gallery.png", "the lowest certified minimum at each point",
     "the shape of the lowest certified minimum at each grid point (the cell's colour in the diagram above), "
     "coloured by H on one scale shared by all thumbnails; the wall is drawn where Π > 0."),
    ("relaxed_gain.png", "relaxed minus fixed", _gain_caption),
)


def figure_lines(a, folder=""):
    """Markdown lines of :data:`SWEEP_FIGURES`: each image (under ``folder``) with its caption."""
    L = []
    for name, alt, caption in SWEEP_FIGURES:
        text = caption(a) if callable(caption) else caption
        L += [f"![{alt}]({folder}{name})", "", f"Figure: {text}", ""]
    return L


def _head(a, title):
    cfg = a.config
    grid = (f"r = {', '.join(f'{x:.3g}' for x in cfg['r'])} × Γ = {', '.join(f'{x:.3g}' for x in cfg['gamma'])} "
            f"({len(cfg['r'])} × {len(cfg['gamma'])} points); Υ = {cfg['upsilon']:g}, Π = {cfg['pi']:g}")
    pi_note = ""
    if cfg["pi"] > 0:
        pi_note = (" Gravity: Π r⁴ = " + ", ".join(f"{cfg['pi'] * x ** 4:.3g}" for x in cfg["r"])
                   + " at the grid's r (the droplet presses on the wall, which the relaxer holds as a fixed plane).")
    n = len(cfg["r"]) * len(cfg["gamma"]) * len(cfg["templates"])
    wall = a.wall_seconds
    return [f"# {title or 'Relaxed phase diagram: resolved, certified minima'}", "",
            f"Grid: {grid}; templates {', '.join(cfg['templates'])}, defect core {cfg['core']:g} R.{pi_note}",
            f"Resolution: coarse level {cfg['vertices']} template vertices, fine level one uniform subdivision "
            f"(about 4×), adaptive refinement where |H| × edge > {cfg['target']:g}, vertex budget "
            f"{cfg['max_vertices']}; at most {cfg['max_iter']} relaxer iterations per level."
            + (f" Wall time of the sweep: {wall / 60:.1f} min." if wall is not None else ""),
            f"Rows: {a.rows} of {n}" + ("" if a.complete else " (incomplete: rerun the sweep to finish it)") + "."]


def sweep_markdown(a, title=None):
    """The whole report.md of a sweep, from its analysis (``title``: the first heading)."""
    L = _head(a, title) + ["", "## The answer", "", answer_paragraph(a), "", agreement_text(a), "",
                           error_bar_text(a), "", "## Figures", ""]
    L += figure_lines(a)
    L += ["## Where resolution stops it", "", resolution_text(a), "", "## Rows by status", ""] + status_table(a)
    L += ["", "## Per-task times", ""] + timing_table(a) + ["", "## Every point", ""] + point_table(a)
    L += ["", "Rows: `results.csv` (one per point and template); the numbers of this report: `analysis.json`; wall "
          "times: `timings.csv`; last relaxed meshes: `meshes/`. Regenerate this report with `python "
          "scripts/validate_phase_diagram.py --report-only --out <this folder>`.", ""]
    return "\n".join(L)
