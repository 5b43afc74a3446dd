"""The report of a branch folder (``report.md``), written from its data alone.

:func:`branch_markdown` takes the folder's ``continuation.json`` (options, fixed parameters), the
rows of ``branch.csv``, ``critical.json`` and the list of pictures, and says what the droplet did:
the branch it followed, where it lost stability, what mode, what it fell to, and, on the way back,
whether it returned (the hysteresis).
"""
from __future__ import annotations

__all__ = ["branch_markdown"]


def _f(x, fmt=".4g"):
    try:
        return format(float(x), fmt)
    except (TypeError, ValueError):
        return str(x)


def _direction_text(direction, rows, crit, name):
    steps = [r for r in rows if r["direction"] == direction and r["kind"] in ("start", "step")]
    if not steps:
        return f"- {direction}: no step."
    first, last = steps[0], steps[-1]
    cs = [c for c in crit if c["direction"] == direction]
    text = (f"- **{direction}**: {len(steps)} certified minima from {name} = {_f(first['value'])} "
            f"({first['class']}) to {_f(last['value'])} ({last['class']})")
    if not cs:
        return text + "; the branch stayed stable all the way (no eigenvalue crossed zero)."
    parts = []
    for c in cs:
        j = c.get("jumped_to") or {}
        parts.append(f"at {name} = {_f(c['value'], '.6g')} the {c['from_class']} branch loses stability ({c['kind']}, "
                     f"mode l = {c['mode_l']}, multiplicity {c['multiplicity']}, located in {c['solves']} corrector "
                     f"solves) and the droplet falls to a {j.get('class', '?')} state ({j.get('status', '?')}, "
                     f"E = {_f(j.get('E'))})")
    return text + "; " + "; then ".join(parts) + "."


def branch_markdown(meta, rows, critical, pictures=()):
    """``report.md`` of a branch folder (see the module docstring)."""
    o, p = meta["continue"], meta["params"]
    name = o["param"]
    fixed = ", ".join(f"{k} = {p[k]:g}" for k in ("r", "gamma", "upsilon", "pi") if k != name)
    src = f"the run folder {meta['start']}" if meta.get("start") else f"the {meta['shape']} template"
    L = [f"# Branch of certified minima in {name}: {_f(o['start'])} → {_f(o['stop'])}", "",
         f"From {src} at {o['vertices']} vertices (refined where the shape needs it); fixed {fixed} "
         f"(dimensionless: R = 1, energies in κ). Steps of at most {_f(o['max_step'])}, each a predicted shape "
         f"relaxed (escape off) and certified; critical values located to {o['locate_tol']:g} relative"
         + ("; then back from the end state (heating)" if o["heat"] else "") + ".", "", "## What the droplet does", ""]
    for direction in dict.fromkeys(r["direction"] for r in rows):
        L.append(_direction_text(direction, rows, critical, name))
    L += ["", "![E relative to the sphere](branch_energy.png)", "",
          "Figure: E − E_sphere (the fixed sphere template at the same parameters) along the branch; colours: the "
          "shape's class; arrows: the jumps." + (" Top axis: the tension γ for κ = 10³ k_BT, 1/H0 = 58 nm."
                                                 if name == "gamma" else ""), "",
          "![lowest eigenvalue](branch_spectrum.png)", "",
          "Figure: the lowest Hessian eigenvalue (κ/R⁴, area metric) of every step; crosses: the critical values.", ""]
    if critical:
        L += ["## Critical points", "", f"| direction | {name} | kind | l | multiplicity | solves | E | jumped to |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for c in critical:
            j = c.get("jumped_to") or {}
            L.append(f"| {c['direction']} | {_f(c['value'], '.6g')} | {c['kind']} | {c['mode_l']} | {c['multiplicity']} "
                     f"| {c['solves']} | {_f(c['E'])} | {j.get('class', '—')} ({j.get('status', '—')}, "
                     f"E {_f(j.get('E'))}) |")
        L.append("")
    if pictures:
        L += ["## Shapes at the critical points and jumps", ""]
        L += [f"![{r['kind']} at {name} = {_f(r['value'])}]({png})" for r, png in pictures]
        L.append("")
    L += ["Rows: `branch.csv` (every step, critical state and jump end); shapes: `branch.pvd` with `steps/*.vtu` "
          "(`droplet-relax render <this folder> --movie branch.gif` makes the movie); critical points: "
          "`critical.json`.", ""]
    return "\n".join(L)
