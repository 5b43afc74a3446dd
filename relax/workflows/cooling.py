"""The cooling-path diagram and the relaxed Fig. 3, from branches of certified minima.

- :func:`cooling_diagram`: at each size r the sphere's branch followed in Γ from ``start`` down to
  ``stop`` (:func:`relax.workflows.continuation.run_continuation`, one branch folder per r): its
  first critical tension Γ_c(r), the mode (degree l, multiplicity, kind) and what the droplet falls
  to there.  Drawn over the fixed-template boundaries in both E_H conventions (the paper's Table 1
  and our templates): the relaxed counterpart of the paper's faceting line (``cooling_diagram.png``).
- :func:`faceting_sizes` (the relaxed Fig. 3): at fixed Γ and each r, the icosahedron template's
  branch followed in Υ from ``upsilon_max`` down to 0: the classes its certified minima take, so
  the smallest r with a certified faceted (``icosahedral``) minimum and the r from which it lies
  below the sphere branch at the same Υ; where none exists in the range, the spectrum along the
  branch says why (``faceting_sizes.png``).

Both write ``<name>.json`` (the numbers), their figure and a ``report.md`` into their folder, and
reuse finished branch folders (a rerun completes an interrupted diagram).
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from ..energy.total import Parameters
from ..io.meshio_io import write_json
from ..optimize import RelaxOptions
from ..options.continuation import ContinuationOptions
from .continuation import ContinuationError, NoStartingMinimum, read_branch, run_continuation

__all__ = ["cooling_diagram", "faceting_sizes"]

log = logging.getLogger(__name__)


def _relax_defaults(vertices):
    """The corrector's options of these branches: 400 iterations a step, a budget of 4x the template."""
    return RelaxOptions(max_iter=400, max_vertices=max(4 * vertices, 20000))


def _branch(folder, options, params, relax_options, shape):
    """A branch folder computed, or finished when interrupted, or reused when complete.  A branch whose
    first state is not a certified minimum is an answer too: ``{"critical": [], "no_start": {"status",
    "message"}}``, kept in the folder's ``no_start.json`` (a rerun reuses it)."""
    mark = folder / "no_start.json"
    if mark.exists():
        return {"critical": [], "no_start": json.loads(mark.read_text())}
    try:
        return _run_branch(folder, options, params, relax_options, shape)
    except NoStartingMinimum as exc:
        log.warning("%s: %s", folder, exc)
        folder.mkdir(parents=True, exist_ok=True)
        note = {"status": exc.status, "message": exc.message}
        write_json(mark, note, overwrite=True)
        return {"critical": [], "no_start": note}


def _run_branch(folder, options, params, relax_options, shape):
    done = folder / "continuation.json"
    if done.exists() and (folder / "branch.csv").exists():
        state = folder / "state.npz"
        try:
            info = run_continuation(folder, options, params, relax_options, shape=shape, resume=True)
            return info
        except NoStartingMinimum:
            raise
        except ContinuationError as exc:
            if state.exists():
                raise
            log.warning("%s: %s; recomputing", folder, exc)
    return run_continuation(folder, options, params, relax_options, shape=shape)


def cooling_diagram(out, rs, upsilon=4.0, pi=0.0, start=2.0, stop=0.01, vertices=2562, step=0.1,
                    relax_options=None, progress=None, jumps=True):
    """The sphere's first critical Γ_c at each r (module docstring).

    Returns
    -------
    dict
        ``points``: per r ``{"r", "gamma_c" (None: stable down to stop), "mode_l", "multiplicity",
        "kind", "jumped_to", "seconds", "folder"}``; ``seconds``; the settings.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ro = relax_options or _relax_defaults(vertices)
    points = []
    for r in rs:
        t = time.perf_counter()
        o = ContinuationOptions(start=start, stop=stop, step=step, max_step=max(step, 0.2), vertices=vertices,
                                max_critical=1, jumps=jumps)
        folder = out / f"r_{r:g}"
        info = _branch(folder, o, Parameters(float(r), start, upsilon, pi), ro, "sphere")
        c = info["critical"][0] if info["critical"] else {}
        points.append({"r": float(r), "no_start": info.get("no_start"), "gamma_c": c.get("value"),
                       **{k: c.get(k) for k in ("mode_l", "multiplicity", "kind", "jumped_to", "solves")},
                       "seconds": time.perf_counter() - t, "folder": folder.name})
        if progress is not None:
            progress(points[-1])
    doc = {"upsilon": upsilon, "pi": pi, "start": start, "stop": stop, "vertices": vertices, "points": points,
           "seconds": time.perf_counter() - t0}
    write_json(out / "cooling_diagram.json", doc, overwrite=True)
    from ..viz.cooling import plot_cooling_diagram

    plot_cooling_diagram(doc, out / "cooling_diagram.png")
    return doc


def _classes(folder):
    if not (folder / "branch.csv").exists():        # no certified first state (no_start.json)
        return []
    rows = [r for r in read_branch(folder) if r["kind"] in ("start", "step")]
    return [(float(r["value"]), r["class"], float(r["E"]), float(r["lambda_min"]), int(r["mode_l"])) for r in rows]


def faceting_sizes(out, gammas, rs, upsilon_max=20.0, pi=0.0, vertices=2562, step=2.0, relax_options=None,
                   progress=None):
    """The relaxed Fig. 3 (module docstring): branches in Υ of the icosahedron and of the sphere.

    Returns
    -------
    dict
        ``curves``: per Γ ``{"gamma", "r_faceted" (smallest r with a certified icosahedral minimum,
        per Υ), "r_lower" (smallest r where it lies below the sphere), "branches": [...]}``.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ro = relax_options or _relax_defaults(vertices)
    curves = []
    for g in gammas:
        branches = []
        for r in rs:
            rec = {"r": float(r)}
            for shape in ("icosahedron", "sphere"):
                o = ContinuationOptions(param="upsilon", start=upsilon_max, stop=0.0, step=step, max_step=step,
                                        vertices=vertices, jumps=False)
                folder = out / f"gamma_{g:g}" / f"{shape}_r_{r:g}"
                info = _branch(folder, o, Parameters(float(r), float(g), upsilon_max, pi), ro, shape)
                rec[shape] = {"folder": str(folder.relative_to(out)), "points": _classes(folder),
                              "critical": info["critical"], "no_start": info.get("no_start")}
            branches.append(rec)
            if progress is not None:
                progress(g, rec)
        curves.append(_fig3_curve(float(g), branches))
    doc = {"gammas": list(gammas), "rs": list(rs), "upsilon_max": upsilon_max, "pi": pi, "vertices": vertices,
           "curves": curves, "seconds": time.perf_counter() - t0}
    write_json(out / "faceting_sizes.json", doc, overwrite=True)
    from ..viz.cooling import plot_faceting_sizes

    plot_faceting_sizes(doc, out / "faceting_sizes.png")
    return doc


def _fig3_curve(gamma, branches):
    """Per Υ of the icosahedron's branch: the smallest r with a certified icosahedral minimum and the
    smallest r where it lies below the sphere's minimum at the same Υ."""
    ups = sorted({u for b in branches for (u, *_ ) in b["icosahedron"]["points"]})
    faceted, lower = {}, {}
    for u in ups:
        fr, lr = None, None
        for b in sorted(branches, key=lambda b: b["r"]):
            ico = {round(p[0], 9): p for p in b["icosahedron"]["points"]}
            sph = {round(p[0], 9): p for p in b["sphere"]["points"]}
            p = ico.get(round(u, 9))
            if p is None or p[1] != "icosahedral":
                continue
            fr = b["r"] if fr is None else fr
            q = sph.get(round(u, 9))
            if lr is None and q is not None and p[2] < q[2]:
                lr = b["r"]
        faceted[u], lower[u] = fr, lr
    return {"gamma": gamma, "upsilon": ups, "r_faceted": [faceted[u] for u in ups], "r_lower": [lower[u] for u in ups],
            "branches": branches, "any_faceted": any(v is not None for v in faceted.values())}


def write_cooling_report(out):
    """``report.md`` of a cooling folder from its ``cooling_diagram.json`` and/or ``faceting_sizes.json``."""
    out = Path(out)
    L = ["# The cooling path over sizes", ""]
    cd = out / "cooling_diagram.json"
    if cd.exists():
        d = json.loads(cd.read_text())
        L += [f"## The sphere's first critical tension Γ_c(r) (Υ = {d['upsilon']:g}, Π = {d['pi']:g})", "",
              f"At each r the sphere template ({d['vertices']} vertices) relaxed at Γ = {d['start']:g} and followed as a "
              f"branch of certified minima down to Γ = {d['stop']:g}; where its lowest eigenvalue crosses zero the "
              "critical value is located, its mode named and the droplet pushed along it. "
              f"Wall time {d['seconds'] / 60:.1f} min.", "",
              "| r | Γ_c | mode l | multiplicity | kind | jumps to | time (s) |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for p in d["points"]:
            j = p.get("jumped_to") or {}
            gc = "stable down to %g" % d["stop"] if p["gamma_c"] is None else f"{p['gamma_c']:.5g}"
            if p.get("no_start"):
                gc = f"no certified sphere at Γ {d['start']:g} ({p['no_start']['status']})"
            L.append(f"| {p['r']:g} | {gc} | {p['mode_l'] if p['mode_l'] is not None else '—'} | "
                     f"{p['multiplicity'] if p['multiplicity'] is not None else '—'} | {p['kind'] or '—'} | "
                     f"{j.get('class', '—')} ({j.get('status', '—')}) | {p['seconds']:.0f} |")
        L += ["", "![cooling-path diagram](cooling_diagram.png)", "",
              "Figure: Γ_c(r) (red, labelled with its mode and what the droplet falls to; green arrows: stable "
              "down to the last Γ) over the fixed-template boundaries (blue: sphere–icosahedron, red: "
              "icosahedron–platelet; solid: the paper's Table 1, dashed and dotted: our templates, signed and "
              "paper E_H): the relaxed counterpart of the paper's faceting line.", ""]
    fs = out / "faceting_sizes.json"
    if fs.exists():
        d = json.loads(fs.read_text())
        L += [f"## The relaxed Fig. 3: faceted minima along branches in Υ (0 … {d['upsilon_max']:g})", "",
              f"At each r in {', '.join(f'{r:g}' for r in d['rs'])} and Γ in {', '.join(f'{g:g}' for g in d['gammas'])} "
              f"the icosahedron and the sphere templates ({d['vertices']} vertices) relaxed at Υ = {d['upsilon_max']:g} "
              f"and followed down to Υ = 0. Wall time {d['seconds'] / 60:.1f} min.", ""]
        for c in d["curves"]:
            if c["any_faceted"]:
                ok = [(u, r) for u, r in zip(c["upsilon"], c["r_faceted"]) if r is not None]
                L.append(f"- Γ = {c['gamma']:g}: certified faceted minima exist; smallest r per Υ: "
                         + ", ".join(f"Υ {u:g}: r {r:g}" for u, r in ok) + ".")
            else:
                ev = []
                for b in c["branches"]:
                    cls = sorted({p[1] for p in b["icosahedron"]["points"]})
                    l6 = [p for p in b["sphere"]["points"] if p[4] == 6]
                    if b["icosahedron"].get("no_start"):
                        ev.append(f"r {b['r']:g}: the icosahedron template keeps no certified minimum at "
                                  f"Υ {d['upsilon_max']:g} ({b['icosahedron']['no_start']['status']})")
                        continue
                    ev.append(f"r {b['r']:g}: the icosahedron's branch is {'/'.join(cls) or 'empty'}"
                              + (f", the sphere's softest mode l = 6 at {len(l6)} of {len(b['sphere']['points'])} "
                                 "steps" if b["sphere"]["points"] else ""))
                L.append(f"- Γ = {c['gamma']:g}: **no certified faceted minimum** in the range: " + "; ".join(ev) + ".")
        L += ["", "![relaxed Fig. 3](faceting_sizes.png)", "",
              "Figure: the smallest r with a certified icosahedral minimum (dots) and from which it lies below the "
              "sphere (squares), against Υ, beside the fixed-template faceting sizes of the paper's Table 1 (lines).", ""]
    path = out / "report.md"
    path.write_text("\n".join(L))
    return path
