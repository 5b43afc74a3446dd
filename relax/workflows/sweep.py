"""Does the fixed-template phase diagram survive relaxation?  The validation sweep.

At every grid point (r, Gamma) and for every template, the sweep records the
fixed-template energy (the template at the coarse resolution, unrelaxed) and
the template's resolved, certified minimum
(:func:`relax.workflows.resolved.resolved_minimum`: coarse level, adaptive
refinement, a fine level about 4x finer, Richardson extrapolation), or the
named status at which it ended instead (``under_resolved`` when a minimum
needs more vertices than the budget).

Output folder
-------------
- ``sweep.json``: the sweep's parameters (grid, Upsilon, Pi, resolution and
  budget, ...); a folder holding another sweep's parameters is refused,
  never overwritten.
- ``results.csv``: one row per (point, template), :data:`COLUMNS`, appended by
  the driver in task order as results arrive (out-of-order completions wait
  in memory), so an interrupted sweep leaves a prefix of the full file and a
  rerun appends the rest: no row is duplicated or lost, and serial,
  process-pool and Dask runs write byte-identical files.  Wall times are not
  in it (they differ from run to run) but in ``timings.csv``.
- ``meshes/<template>_<point>.vtu``: the last relaxed mesh of each row (H, K, area).

Columns of ``results.csv``
--------------------------
``point, r, gamma, template``; the resolution study (:data:`relax.workflows.resolved.ROW_KEYS`):
``status`` (:data:`relax.optimize.STATUSES`, ``under_resolved``, or ``failed``
when the task raised), ``lambda_min`` (lowest Hessian eigenvalue, area
metric, κ/R⁴, of the last level), ``E_relaxed`` (coarse level),
``E_relaxed_fine``, ``E_extrapolated``, ``E_error`` (minimum rows only),
``vertices``, ``vertices_fine`` (after adaptive refinement; 0 without a fine
level), ``H_edge`` (per-edge ``|H| x edge`` of the last level,
:func:`relax.mesh.refine.resolution_metric`), ``class``, ``flags``, ``order``;
the fixed template: ``E_fixed``, ``E_W_fixed`` ... ``E_G_fixed``,
``Phi_fixed`` (``E_S_fixed`` and ``Phi_fixed`` NaN at Υ = 0, where the stress is no part of the
energy and the start's is not solved); the relaxed terms of the last level (the fine one when there
is one): ``E_W_relaxed`` ... ``E_G_relaxed``, ``Phi_relaxed``; the work:
``iterations``, ``iterations_fine``, ``saddles`` (saddles met and escaped),
``mode_l`` (dominant degree of the lowest mode), ``gradient_norm`` (force
density, κ/R³), ``volume_error``, ``left_family`` (1 when the class at the end is not the
template's, or the run ran away); the shape descriptors of
the last level (:func:`relax.mesh.descriptors.shape_descriptors`; its global
``H_edge`` as ``H_edge_global``); ``message``; the shape analysis of the last level
(:data:`relax.mesh.descriptors.ANALYSIS_KEYS`: ``facet_count``, ``facet_fraction``,
``hull_deficit``, ``inertia_1`` ... ``inertia_3``); and ``transitions``, the changes of class the
relaxation went through, ``from>to@level:iteration`` joined by ``;`` (level 0 coarse, 1 fine).

Workers (local processes or a Dask cluster) only compute and return arrays
and numbers; the driver alone writes files, so workers need no shared disk.
Every task runs its numba kernels on one thread, so that results do not
depend on how many threads a worker has.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from dataclasses import InitVar, dataclass
from typing import ClassVar
from pathlib import Path

import numpy as np

from ..energy.terms import TERMS
from ..energy.total import Parameters
from ..io.meshio_io import atomic_write_text, to_json, write_vtu
from ..io.series import csv_line as series_csv_line
from ..options import REQUIRED, OptionError, from_mapping, from_sections, option, split_sections, to_mapping, validate
from ..options.provenance import provenance
from ..options.relaxer import RelaxOptions
from ..options.resolve import ResolveOptions
from ..mesh.descriptors import ANALYSIS_KEYS
from shapes.names import TEMPLATE_NAMES

__all__ = ["SweepConfig", "SweepError", "parse_grid", "grid_tasks", "run_task", "run_sweep", "read_results",
           "read_sweep_json", "sweep_relax_defaults", "COLUMNS", "TEMPLATES", "csv_line"]

log = logging.getLogger(__name__)

TEMPLATES = TEMPLATE_NAMES
DESCRIPTORS = ("area_ratio", "asphericity", "height_width", "max_abs_H", "flat_fraction")
COLUMNS = (["point", "r", "gamma", "template", "status", "lambda_min", "E_relaxed", "E_relaxed_fine",
            "E_extrapolated", "E_error", "vertices", "vertices_fine", "H_edge", "class", "flags", "order",
            "E_fixed"] + [f"{t}_fixed" for t in TERMS] + ["Phi_fixed"] + [f"{t}_relaxed" for t in TERMS]
           + ["Phi_relaxed", "iterations", "iterations_fine", "saddles", "mode_l", "gradient_norm",
              "volume_error", "left_family"] + list(DESCRIPTORS) + ["H_edge_global", "message"]
           + list(ANALYSIS_KEYS) + ["transitions"])


#: thread counts a process-pool worker starts with (unless the caller's environment sets them)
SINGLE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class SweepError(ValueError):
    """A sweep that cannot run (named field, reason)."""


def parse_grid(spec, name):
    """Grid values from ``"a,b,c"`` or ``"start:stop:count[:log]"``.

    Returns
    -------
    list of float
    """
    if isinstance(spec, (list, tuple)):
        vals = [float(x) for x in spec]
    else:
        s = str(spec).strip()
        if not s:
            raise SweepError(f"{name}: empty grid")
        if ":" in s:
            parts = s.split(":")
            if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("log", "lin")):
                raise SweepError(f"{name}: range must be start:stop:count[:log], got {s!r}")
            try:
                a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            except ValueError:
                raise SweepError(f"{name}: range must be start:stop:count[:log], got {s!r}") from None
            if n < 1:
                raise SweepError(f"{name}: count must be >= 1, got {n}")
            if len(parts) == 4 and parts[3] == "log":
                if a <= 0 or b <= 0:
                    raise SweepError(f"{name}: a log range needs positive ends, got {a}, {b}")
                vals = list(np.geomspace(a, b, n))
            else:
                vals = list(np.linspace(a, b, n))
        else:
            try:
                vals = [float(x) for x in s.split(",") if x.strip()]
            except ValueError:
                raise SweepError(f"{name}: not a comma-separated list of numbers: {s!r}") from None
    if not vals:
        raise SweepError(f"{name}: empty grid")
    bad = [v for v in vals if not math.isfinite(v)]
    if bad:
        raise SweepError(f"{name}: non-finite value {bad[0]} in the grid")
    return [float(v) for v in vals]


#: the relaxer options a sweep uses unless told otherwise, where they differ from the relaxer's own
#: defaults, and why (recorded in sweep.json under "overrides")
SWEEP_RELAX_DEFAULTS = {"max_iter": (1000, "a cap per level: runaways need room to reach their named status "
                                           "(left_family, unbounded, ...)")}

#: top-level sweep keys of config files before 0.3 that now live in another section: old key -> (section, key)
LEGACY_KEYS = {"vertices": ("resolve", "vertices"), "max_vertices": ("resolve", "max_vertices"),
               "target": ("relax", "target"), "core": ("resolve", "core"), "max_iter": ("relax", "max_iter")}


def sweep_relax_defaults():
    """The relaxer options of a sweep when none are given (:data:`SWEEP_RELAX_DEFAULTS` applied)."""
    return RelaxOptions(**{k: v for k, (v, _) in SWEEP_RELAX_DEFAULTS.items()})


@dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a sweep (dimensionless: R = 1, energies in kappa): the ``[sweep]`` section,
    with the resolution study's ``[resolve]`` options and the relaxer's ``[relax]`` ones.

    Parameters
    ----------
    out : str
        The sweep folder.
    r, gamma : tuple of float
        The grid (lists, or ``"a,b,c"`` / ``"start:stop:count[:log]"``, :func:`parse_grid`).
    upsilon, pi : float
    templates : tuple of str
    workers : int
        Local processes (0: all cores; 1: serial).
    scheduler : str or None
        A Dask scheduler address (or a ``dask.distributed.Client``).
    resolve : ResolveOptions
        Coarse level, vertex budget, H_edge target, core (:mod:`relax.workflows.resolved`).
    relax : RelaxOptions
        The relaxer's options at every level (default: :func:`sweep_relax_defaults`).
    """

    SECTION: ClassVar[str] = "sweep"

    out: str = option(REQUIRED, "str")
    r: tuple = option(REQUIRED, "grid")
    gamma: tuple = option(REQUIRED, "grid")
    upsilon: float = option(4.0, "float", low=0.0)
    pi: float = option(0.0, "float", low=0.0)
    templates: tuple = option(TEMPLATE_NAMES, "grid")
    workers: int = option(0, "int", low=0)
    scheduler: object = option(None, "grid", optional=True)
    resolve: ResolveOptions = option(None, "options", factory=ResolveOptions)
    relax: RelaxOptions = option(None, "options", factory=sweep_relax_defaults)
    # the flat keywords of the Python API before 0.3 (they set the same [resolve] / [relax] options)
    vertices: InitVar[int | None] = None
    max_vertices: InitVar[int | None] = None
    target: InitVar[float | None] = None
    core: InitVar[float | None] = None
    max_iter: InitVar[int | None] = None

    def __post_init__(self, vertices, max_vertices, target, core, max_iter):
        flat = {"vertices": vertices, "max_vertices": max_vertices, "target": target, "core": core,
                "max_iter": max_iter}
        for k, v in flat.items():
            if v is not None:
                sec, key = LEGACY_KEYS[k]
                cur = getattr(self, sec)
                d = to_mapping(cur) if not isinstance(cur, dict) else dict(cur)
                d[key] = v
                object.__setattr__(self, sec, d)
        object.__setattr__(self, "r", tuple(parse_grid(self.r, "r")))
        object.__setattr__(self, "gamma", tuple(parse_grid(self.gamma, "gamma")))
        if any(v <= 0 for v in self.r):
            raise SweepError(f"r must be positive, got {min(self.r)}")
        tpl = tuple(self.templates) if not isinstance(self.templates, str) else tuple(
            t.strip() for t in self.templates.split(",") if t.strip())
        if not tpl:
            raise SweepError("no templates given")
        unknown = [t for t in tpl if t not in TEMPLATE_NAMES]
        if unknown:
            raise SweepError(f"unknown template {unknown[0]!r}; choose from {TEMPLATE_NAMES}")
        object.__setattr__(self, "templates", tpl)
        for name, cls in (("resolve", ResolveOptions), ("relax", RelaxOptions)):
            v = getattr(self, name)
            if isinstance(v, dict):
                base = to_mapping(sweep_relax_defaults()) if name == "relax" else {}
                object.__setattr__(self, name, _options(cls, {**base, **v}))
            elif not isinstance(v, cls):
                raise SweepError(f"sweep option {name} must be {cls.__name__} or a table, got {type(v).__name__}")
        validate(self, SweepError)
        if self.resolve.vertices < 642:
            raise SweepError(f"vertices must be >= 642 (the coarsest template), got {self.resolve.vertices}")

    @classmethod
    def sections(cls, d, where="config"):
        """A config document sorted into ``{"sweep": {...}, "resolve": {...}, "relax": {...}}``:
        ``[sweep]`` keys at the top level (or in a ``[sweep]`` table), ``[resolve]`` and ``[relax]``
        tables; the flat keys of older files (``vertices, max_vertices, target, core, max_iter``)
        still work."""
        try:
            return split_sections(d, {"sweep": cls, "resolve": ResolveOptions, "relax": RelaxOptions}, "sweep",
                                  legacy=LEGACY_KEYS, where=where)
        except OptionError as exc:
            raise SweepError(str(exc)) from None

    @classmethod
    def from_sections(cls, parts):
        """From :meth:`sections`' tables (unknown keys refused, the valid ones listed)."""
        return from_sections(cls, parts, "sweep", ("resolve", "relax"), SweepError)

    @classmethod
    def from_dict(cls, d, where="config"):
        """From a config document (:meth:`sections`)."""
        return cls.from_sections(cls.sections(d, where))

    def physics(self):
        """The keys that must match for a folder's results to be reused (sweep.json)."""
        d = to_mapping(self)
        for k in ("out", "workers", "scheduler"):
            d.pop(k)
        return d

    def overrides(self):
        """Where this sweep's relaxer options differ from the relaxer's defaults, and why."""
        base, mine = to_mapping(RelaxOptions()), to_mapping(self.relax)
        out = {}
        for k in sorted(base):
            if base[k] != mine[k]:
                why = SWEEP_RELAX_DEFAULTS[k][1] if k in SWEEP_RELAX_DEFAULTS and mine[k] == \
                    SWEEP_RELAX_DEFAULTS[k][0] else "set by the user"
                out[f"relax.{k}"] = {"relaxer_default": base[k], "value": mine[k], "why": why}
        return out


def _options(cls, mapping):
    try:
        return from_mapping(cls, mapping)
    except OptionError as exc:
        raise SweepError(str(exc)) from None


def _physics_of_saved(saved):
    """A sweep.json of either layout as the physics dict of this version (older files: flat keys)."""
    if "resolve" in saved:
        return saved
    d = {k: v for k, v in saved.items() if k not in LEGACY_KEYS}
    d["resolve"] = to_mapping(ResolveOptions(**{k: saved[k] for k in ("vertices", "max_vertices", "core")
                                                if k in saved}))
    relax = to_mapping(sweep_relax_defaults())
    for k in ("max_iter", "target"):
        if k in saved:
            relax[k] = saved[k]
    d["relax"] = relax
    return d


def read_sweep_json(folder):
    """A sweep folder's ``sweep.json`` as this version's physics dict (either layout): the grid,
    Upsilon, Pi, templates, and the ``resolve`` and ``relax`` tables."""
    d = json.loads((Path(folder) / "sweep.json").read_text())
    d.pop("provenance", None)
    d.pop("overrides", None)
    return _physics_of_saved(d)


def grid_tasks(cfg: SweepConfig):
    """Tasks in their canonical order: points (r outer, Gamma inner), then templates."""
    tasks = []
    p = 0
    resolve, relax = to_mapping(cfg.resolve), to_mapping(cfg.relax)
    for r in cfg.r:
        for g in cfg.gamma:
            for t in cfg.templates:
                tasks.append({"point": p, "r": r, "gamma": g, "template": t, "upsilon": cfg.upsilon,
                              "pi": cfg.pi, "resolve": resolve, "relax": relax})
            p += 1
    return tasks


def _key(point, template):
    return f"{int(point)}:{template}"


def _num(x):
    return math.nan if x is None else float(x)


def task_row(task, row):
    """The CSV row (a dict over :data:`COLUMNS`) of one task from a :func:`resolved_minimum` row."""
    out = {"point": task["point"], "r": task["r"], "gamma": task["gamma"], "template": task["template"]}
    for k in ("status", "lambda_min", "E_relaxed", "E_relaxed_fine", "E_extrapolated", "E_error", "vertices",
              "vertices_fine", "H_edge", "class", "flags", "order"):
        out[k] = row[k]
    fx = row["fixed"]
    out["E_fixed"] = fx["E"]
    for t in TERMS:
        out[f"{t}_fixed"] = fx[t]
    out["Phi_fixed"] = _num(fx.get("Phi"))
    res = row["result"]
    for t in TERMS:
        out[f"{t}_relaxed"] = row["terms"][t]
    out["Phi_relaxed"] = _num(res.final.get("Phi"))
    st = row["stability"] or {}
    out.update(iterations=row["iterations"], iterations_fine=row["iterations_fine"], saddles=row["saddles"],
               mode_l=(st.get("mode") or {}).get("l", -1), gradient_norm=res.gnorm, volume_error=res.volume_error)
    # the shape's class at the end is not its template's (a change of family), or it ran away
    out["left_family"] = bool(row["class"] != fx["family"] or row["status"] in ("left_family", "unbounded"))
    out["transitions"] = ";".join(f"{t['from']}>{t['to']}@{t['level']}:{t['iteration']}"
                                  for t in row.get("transitions", []))
    for d in DESCRIPTORS:
        out[d] = row["descriptors"][d]
    out["H_edge_global"] = row["descriptors"]["H_edge"]
    out["message"] = " ".join(str(row["message"]).split())
    for d in ANALYSIS_KEYS:
        out[d] = row["descriptors"][d]
    return out


def _failed_row(task, exc):
    out = {c: math.nan for c in COLUMNS}
    out.update(point=task["point"], r=task["r"], gamma=task["gamma"], template=task["template"], status="failed",
               vertices=0, vertices_fine=0, iterations=0, iterations_fine=0, saddles=0, mode_l=-1, left_family=False,
               flags="", message=" ".join(f"{type(exc).__name__}: {exc}".split()))
    out["class"] = ""
    out["transitions"] = ""
    return out


def run_task(task):
    """Resolve one template at one grid point (runs in a worker; writes nothing).

    Returns
    -------
    dict
        ``row`` (the CSV row as a dict), ``seconds``, ``vertices``, ``faces``
        and ``fields`` (per-vertex arrays of the last relaxed mesh; None when
        the task failed), ``message``, ``record`` (the task's full options and
        the worker's provenance: code and library versions, thread counts).
    """
    import numba

    from ..mesh import geometry as geo
    from ..mesh.base import MeshError
    from .resolved import resolved_minimum

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    t0 = time.perf_counter()
    record = {k: task[k] for k in ("point", "template", "r", "gamma", "upsilon", "pi", "resolve", "relax")}
    record["provenance"] = provenance()
    try:
        params = Parameters(task["r"], task["gamma"], task["upsilon"], task["pi"])
        row = resolved_minimum(task["template"], params, from_mapping(ResolveOptions, task["resolve"]),
                               from_mapping(RelaxOptions, task["relax"]))
    except (MeshError, np.linalg.LinAlgError, FloatingPointError, ArithmeticError, RuntimeError) as exc:
        # a numerical failure of one task is a row (named, deterministic), not a lost sweep
        log.warning("task %s %s failed: %s", task["point"], task["template"], exc)
        return {"row": _failed_row(task, exc), "seconds": time.perf_counter() - t0, "vertices": None,
                "faces": None, "fields": None, "message": str(exc), "record": record}
    finally:
        numba.set_num_threads(threads)   # a serial sweep runs in the caller's process: leave it as found
    res = row["result"]
    A = geo.mixed_voronoi_areas(res.x, res.faces)
    fields = {"H": geo.mean_curvature(res.x, res.faces, areas=A), "K": geo.angle_deficit(res.x, res.faces) / A,
              "area": A}
    return {"row": task_row(task, row), "seconds": time.perf_counter() - t0, "vertices": res.x, "faces": res.faces,
            "fields": fields, "message": row["message"], "record": record}


def csv_line(row):
    """One results.csv line (floats as ``repr``, booleans as 0/1: :func:`relax.io.series.csv_cell`)."""
    return series_csv_line([row[c] for c in COLUMNS])


def read_results(path):
    """Rows of a results.csv as dicts of strings (header checked)."""
    path = Path(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return []
    if tuple(rows[0]) != tuple(COLUMNS):
        raise SweepError(f"{path}: header does not match this version's columns; refusing to append")
    return [dict(zip(COLUMNS, r)) for r in rows[1:] if len(r) == len(COLUMNS)]


def _append(path, text):
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, text.encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def _prepare_folder(cfg: SweepConfig):
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"output path {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "meshes").mkdir(exist_ok=True)
    except OSError as exc:
        raise SweepError(f"output folder {out} is not writable: {exc}") from None
    meta_path = out / "sweep.json"
    results = out / "results.csv"
    physics = cfg.physics()
    if meta_path.exists():
        saved = read_sweep_json(out)
        if saved != physics:
            diff = sorted(k for k in set(saved) | set(physics) if saved.get(k) != physics.get(k))
            raise SweepError(f"{out} holds a sweep with different parameters ({', '.join(diff)}); "
                             "its results.csv is left untouched: choose another folder")
    elif results.exists():
        raise SweepError(f"{results} exists without sweep.json: not a sweep of this tool; left untouched")
    else:
        doc = {**physics, "overrides": cfg.overrides(), "provenance": provenance()}
        atomic_write_text(meta_path, to_json(doc) + "\n")
    done = set()
    records = out / "records.jsonl"
    if results.exists():
        text = results.read_text()
        if text and not text.endswith("\n"):
            # a torn last line from a killed run: drop it (it is recomputed), keep every complete row
            keep = text[: text.rfind("\n") + 1]
            atomic_write_text(results, keep, overwrite=True)
            log.warning("%s: dropped an incomplete last line left by an interrupted run", results)
        for row in read_results(results):
            done.add(_key(row["point"], row["template"]))
        _keep_records(records, done)
    else:
        _append(results, csv_line({c: c for c in COLUMNS}))
    if not (out / "timings.csv").exists():
        _append(out / "timings.csv", "point,template,seconds\n")
    return out, done


def _keep_records(path, done):
    """Keep the records of rows that are in results.csv (a killed run may leave one more, or a torn line)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines(keepends=True):
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if line.endswith("\n") and _key(rec["point"], rec["template"]) in done:
            keep.append(line)
    atomic_write_text(path, "".join(keep), overwrite=True)


def _executor(cfg: SweepConfig):
    """(submit, as_completed, close) for serial, local processes or Dask."""
    if cfg.scheduler:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise SweepError("--scheduler needs dask.distributed: pip install -e '.[cluster]'") from None
        client = cfg.scheduler if not isinstance(cfg.scheduler, str) else Client(cfg.scheduler)

        def submit(task):
            return client.submit(run_task, task, pure=False)

        def done(futs):
            for fut in as_completed(futs):
                yield fut, fut.result()

        return submit, done, (lambda: client.close() if isinstance(cfg.scheduler, str) else None)
    workers = cfg.workers or os.cpu_count() or 1
    if workers == 1:
        def submit(task):
            return task

        def done(tasks):
            for t in tasks:
                yield t, run_task(t)

        return submit, done, (lambda: None)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # each task runs its kernels on one thread; so must BLAS (LOBPCG's block products): the spawned
    # workers read these at import, and two workers x two BLAS threads oversubscribe two cores
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    for k in SINGLE_THREAD_ENV:
        os.environ.setdefault(k, "1")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(task):
        return pool.submit(run_task, task)

    def done(futs):
        for fut in as_completed(futs):
            yield fut, fut.result()

    def close():
        pool.shutdown(cancel_futures=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    return submit, done, close


def run_sweep(cfg: SweepConfig, progress=None):
    """Run (or finish) a sweep into ``cfg.out``.

    Parameters
    ----------
    cfg : SweepConfig
    progress : callable, optional
        ``progress(done, total, row)`` after each row is written.

    Returns
    -------
    dict
        ``total``, ``computed`` (this call), ``skipped`` (already in the file), ``seconds``.
    """
    t0 = time.perf_counter()
    out, done_keys = _prepare_folder(cfg)
    tasks = grid_tasks(cfg)
    todo = [t for t in tasks if _key(t["point"], t["template"]) not in done_keys]
    # rows already in the file must be a prefix of the canonical order (they are, by construction)
    order = {_key(t["point"], t["template"]): i for i, t in enumerate(todo)}
    submit, completed, close = _executor(cfg)
    handles = {}
    written = 0
    pending = {}
    nxt = 0
    try:
        futs = []
        for t in todo:
            h = submit(t)
            handles[id(h)] = t
            futs.append(h)
        for h, result in completed(futs):
            t = handles[id(h)]
            pending[order[_key(t["point"], t["template"])]] = result
            while nxt in pending:
                r = pending.pop(nxt)
                row = r["row"]
                if r["vertices"] is not None:
                    write_vtu(out / "meshes" / f"{row['template']}_{int(row['point']):04d}.vtu", r["vertices"],
                              r["faces"], r["fields"], overwrite=True)
                _append(out / "records.jsonl", to_json({**r["record"], "seconds": r["seconds"]}, indent=None) + "\n")
                _append(out / "results.csv", csv_line(row))
                _append(out / "timings.csv", f"{row['point']},{row['template']},{r['seconds']:.3f}\n")
                written += 1
                nxt += 1
                if progress is not None:
                    progress(len(done_keys) + written, len(tasks), row)
    finally:
        close()
    return {"total": len(tasks), "computed": written, "skipped": len(done_keys),
            "seconds": time.perf_counter() - t0}
