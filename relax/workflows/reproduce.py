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
- ``analysis.json``: every number of the report as data (:class:`.job_analysis.JobAnalysis`);
- ``report.md``: links every figure and states the conclusions, with the numbers, written from
  ``analysis.json`` alone (:func:`.job_prose.job_markdown`).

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
from typing import ClassVar
from pathlib import Path

import numpy as np

from ..options import REQUIRED, from_mapping, option, split_sections, to_mapping, validate
from ..options.relaxer import RelaxOptions
from ..options.resolve import ResolveOptions
from .sweep import sweep_relax_defaults
from shapes.names import TEMPLATE_NAMES

from .job_analysis import JobAnalysis, PaperPoint, SweepRun, cooling_studies, table1_data, table1_rows
from .job_prose import job_markdown, table1_markdown

__all__ = ["reproduce", "JobSettings", "RELAX_POINT", "settings", "job_settings", "sweep_config"]

log = logging.getLogger(__name__)

RELAX_POINT = {"r": 10.0, "gamma": 0.33, "upsilon": 4.0, "pi": 0.0}
REF = Path(__file__).resolve().parents[3] / "shared" / "reference"


#: top-level job keys of config files before 0.3 that now live in another section: old key -> (section, key)
LEGACY_JOB_KEYS = {"vertices": ("resolve", "vertices"), "max_vertices": ("resolve", "max_vertices"),
                   "target": ("relax", "target"), "max_iter": ("relax", "max_iter")}


@dataclass(frozen=True)
class JobSettings:
    """Everything that sets the job's size (grids, resolutions, budget, workers), in one place: the
    ``[job]`` section, with the ``[resolve]`` and ``[relax]`` options of every sweep it runs.

    Grids are ``"a,b,c"`` or ``"start:stop:count[:log]"`` (:func:`relax.workflows.sweep.parse_grid`).

    Parameters
    ----------
    table_vertices : int
        Table 1 and the fixed-template boundaries of our templates.
    r, gamma : str
        The relaxed diagram: sizes r = H0 R times tensions Gamma.
    upsilon : float
    templates : str
    gravity_pi : float
        The gravity slice's Pi (0: none), on ``gravity_r`` x ``gravity_gamma``.
    paper_point : bool
        Resolve the three templates at :data:`RELAX_POINT` (skipped when it is on the grid).
    workers : int
        Processes of the sweeps' pool (0: all cores, 1: serial).
    warmup : bool
        Compile the relaxer's kernels in a side process during Table 1 (:mod:`.warmup`).
    resolve : ResolveOptions
        Coarse level, vertex budget and H_edge target of every resolved minimum.
    relax : RelaxOptions
        The relaxer's options (default: the sweep's, :func:`relax.workflows.sweep.sweep_relax_defaults`).
    """

    SECTION: ClassVar[str] = "job"

    table_vertices: int = option(REQUIRED, "int", low=12)
    r: str = option(REQUIRED, "str")
    gamma: str = option(REQUIRED, "str")
    upsilon: float = option(4.0, "float", low=0.0)
    templates: str = option(",".join(TEMPLATE_NAMES), "str")
    gravity_pi: float = option(0.0, "float", low=0.0)
    gravity_r: str = option("", "str")
    gravity_gamma: str = option("", "str")
    paper_point: bool = option(True, "bool")
    workers: int = option(2, "int", low=0)
    warmup: bool = option(True, "bool")
    resolve: ResolveOptions = option(None, "options", factory=ResolveOptions)
    relax: RelaxOptions = option(None, "options", factory=sweep_relax_defaults)

    def __post_init__(self):
        for name, cls in (("resolve", ResolveOptions), ("relax", RelaxOptions)):
            v = getattr(self, name)
            if isinstance(v, dict):
                base = to_mapping(sweep_relax_defaults()) if name == "relax" else {}
                object.__setattr__(self, name, from_mapping(cls, {**base, **v}))
        validate(self)

    # the budget, as the report quotes it
    @property
    def vertices(self):
        return self.resolve.vertices

    @property
    def max_vertices(self):
        return self.resolve.max_vertices

    @property
    def target(self):
        return self.relax.target

    def record(self):
        """The full settings as plain data (job.json, settings.json, the job's analysis)."""
        return to_mapping(self)


#: vertex budgets (fine level; the coarse level gets a quarter).  The quick job's holds the sphere with
#: stretching resolved (its graded defect cores take the 642-vertex template to about 5,500 vertices at
#: the coarse level, 4x at the fine one); the full job's resolves the sphere's minima and the runaways up
#: to r = 19 at the coarse level (16,384 vertices), beyond which a runaway's features at 1/(2r) need more
#: (under_resolved rows).
QUICK_BUDGET = 24576
FULL_BUDGET = 65536


def settings(quick, workers=None):
    """The documented size of the quick and the full job (edit here to change a grid or the budget)."""
    if quick:
        s = JobSettings(table_vertices=2562, r="1,10", gamma="0.05,0.33,2", paper_point=False,
                        resolve=ResolveOptions(vertices=642, max_vertices=QUICK_BUDGET))
    else:
        s = JobSettings(table_vertices=40962, r="1:40:6:log", gamma="0.02:2:6:log",
                        gravity_pi=1e-3, gravity_r="6,8,10", gravity_gamma="0.05,0.33,1",
                        resolve=ResolveOptions(vertices=642, max_vertices=FULL_BUDGET))
    return s if workers is None else replace(s, workers=workers)


def job_settings(doc=None, quick=False, workers=None, where="config"):
    """The settings of a job: :func:`settings` (quick or full) with a config document's ``[job]``,
    ``[resolve]`` and ``[relax]`` tables on top (the flat ``vertices, max_vertices, target, max_iter``
    of older files still work)."""
    base = to_mapping(settings(quick))
    parts = split_sections(doc or {}, {"job": JobSettings, "resolve": ResolveOptions, "relax": RelaxOptions}, "job",
                           legacy=LEGACY_JOB_KEYS, where=where)
    base.update(parts["job"])
    base["resolve"].update(parts["resolve"])
    base["relax"].update(parts["relax"])
    if workers is not None:
        base["workers"] = workers
    return from_mapping(JobSettings, base)


def sweep_config(s, out, pi, r, gamma):
    """The SweepConfig of one of the job's sweeps (its folder ``out``): the job's grid point options,
    its ``[resolve]`` and ``[relax]`` options."""
    from .sweep import SweepConfig

    return SweepConfig(out=str(out), r=r, gamma=gamma, upsilon=s.upsilon, pi=pi, templates=s.templates,
                       resolve=s.resolve, relax=s.relax, workers=s.workers)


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
    (out / "table1.md").write_text("\n".join(table1_markdown(table1_rows(doc, paper_table()), doc["vertices"])) + "\n")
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
    from .sweep import run_sweep

    cfg = sweep_config(s, out / name, pi, r, gamma)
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


def _render_minima(out, folder, point, analysis=None):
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
            o = next((p.outcomes.get(name) for p in (analysis.points if analysis else []) if p.point == point), None)
            what = f": {o.status}, {o.shape_class}, {len(m.points)} v" if o else ", relaxed"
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
    _record_settings(out, s)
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

        warm = warmup.start(warmup.warmup_tasks(s.upsilon, s.gravity_pi, s.max_vertices, relax=s.relax))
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
        paper = {"sweep": "main", "point": on}
    elif s.paper_point:
        log.info("the three templates at the paper's point %s", RELAX_POINT)
        sweeps["paper"] = stage("paper point", _sweep_stage, out, "paper_point", s, RELAX_POINT["pi"],
                                str(RELAX_POINT["r"]), str(RELAX_POINT["gamma"]), tables, label,
                                prev.get("paper point"))
        paper = {"sweep": "paper", "point": 0}
    else:
        paper = None
    if paper is not None:
        sw = sweeps[paper["sweep"]]
        paper["renders"] = stage("relaxed renders", _render_minima, out, sw["folder"], paper["point"], sw["summary"])
    seconds = time.perf_counter() - t0
    stages, seconds, reused = _job_times(out, s, stages, seconds, sweeps, prev, table_reused)
    job = _job_analysis(out, s, quick, doc, facts, sweeps, paper, stages, seconds, reused)
    job.save(out / "analysis.json")
    (out / "report.md").write_text(job_markdown(job))
    return {"facts": facts, "seconds": seconds, "stages": stages, "settings": s.record(),
            "sweeps": {k: {"statuses": dict(v["summary"].statuses), "agreement": asdict(v["summary"].agreement),
                           "wall": v["wall"]} for k, v in sweeps.items()},
            "agreement": sweeps["main"]["summary"].agreement.fraction}


def _job_analysis(out, s, quick, doc, facts, sweeps, paper, stages, seconds, reused):
    """The :class:`JobAnalysis` of a finished job from its stages' results."""
    from ..tables.energy_tables import paper_table

    runs = {k: SweepRun(folder=v["folder"], wall=v["wall"], computed=v["info"]["computed"], analysis=v["summary"])
            for k, v in sweeps.items()}
    pp = None if paper is None else PaperPoint(parameters=dict(RELAX_POINT), sweep=paper["sweep"],
                                               point=paper["point"], renders=list(paper["renders"]))
    return JobAnalysis(out=str(out), quick=bool(quick), settings=s.record(), seconds=seconds, stages=dict(stages),
                       reused=list(reused), table1=table1_data(doc, paper_table()), fixed=facts, sweeps=runs,
                       paper_point=pp, cooling=cooling_studies(out))


_SWEEP_STAGES = {"main": "relaxed diagram sweep", "gravity": "gravity slice sweep", "paper": "paper point"}


def _record_settings(out, s):
    """``settings.json``: the job's full settings (every [job], [resolve] and [relax] option) and the
    provenance, written when the folder has none (a folder with other settings keeps its own: its
    sweeps refuse the new ones)."""
    from ..io.meshio_io import write_json
    from ..options.provenance import provenance

    path = out / "settings.json"
    if path.exists():
        if json.loads(path.read_text()).get("settings") != s.record():
            log.warning("%s holds other settings; it is kept (the sweeps refuse settings that differ)", path)
        return
    write_json(path, {"settings": s.record(), "provenance": provenance()})


def _previous_stages(out, s):
    """Stage times saved by an earlier call with the same settings (``job.json``), or {}."""
    path = out / "job.json"
    if path.exists():
        doc = json.loads(path.read_text())
        if doc.get("settings") == s.record():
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

    atomic_write_text(path, json.dumps({"settings": s.record(), "stages": stages, "seconds": seconds}, indent=2) + "\n",
                      overwrite=True)
    return stages, seconds, reused
