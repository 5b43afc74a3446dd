"""Does the fixed-template phase diagram survive relaxation?  The validation sweep.

At every grid point (r, Gamma) and for every template, the sweep records the
fixed-template energy (the same mesh, unrelaxed), relaxes the template under
the full energy (:func:`relax.optimize.minimize.relax_droplet`) and records the relaxed
energy with every term, the status, shape descriptors and the class of the
relaxed shape (:func:`relax.mesh.descriptors.classify_shape`).

Output folder
-------------
- ``sweep.json``: the sweep's parameters (grid, Upsilon, Pi, resolution, ...);
  a folder holding another sweep's parameters is refused, never overwritten.
- ``results.csv``: one row per (point, template), appended by the driver in
  task order as results arrive (out-of-order completions wait in memory), so
  an interrupted sweep leaves a prefix of the full file and a rerun appends
  the rest: no row is duplicated or lost, and serial, process-pool and Dask
  runs write byte-identical files.  Wall times are not in it (they differ
  from run to run) but in ``timings.csv``.
- ``meshes/<template>_<point>.vtu``: the relaxed meshes (H, K, area).

Workers (local processes or a Dask cluster) only compute and return arrays
and numbers; the driver alone writes files, so workers need no shared disk.
Every task runs its numba kernels on one thread, so that results do not
depend on how many threads a worker has.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..energy.terms import TERMS
from ..energy.total import Parameters
from ..io.meshio_io import atomic_write_text, write_vtu
from shapes.defects import DEFAULT_CORE
from shapes.names import TEMPLATE_NAMES

__all__ = ["SweepConfig", "SweepError", "parse_grid", "grid_tasks", "run_task", "run_sweep", "read_results",
           "COLUMNS"]

log = logging.getLogger(__name__)

DESCRIPTORS = ("area_ratio", "asphericity", "height_width", "max_abs_H", "flat_fraction", "H_edge")
COLUMNS = (["point", "r", "gamma", "template", "status", "class", "left_family", "iterations", "evaluations",
            "E_fixed"] + [f"{t}_fixed" for t in TERMS] + ["E_relaxed"] + [f"{t}_relaxed" for t in TERMS]
           + ["Phi_fixed", "Phi_relaxed", "volume_error", "gradient_norm", "vertices_final"] + list(DESCRIPTORS))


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


@dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a sweep (dimensionless: R = 1, energies in kappa)."""

    out: str
    r: tuple
    gamma: tuple
    upsilon: float = 4.0
    pi: float = 0.0
    vertices: int = 642
    core: float = DEFAULT_CORE
    templates: tuple = TEMPLATE_NAMES
    max_iter: int = 1500
    tol: float = 1e-4
    workers: int = 0          # 0: all cores; 1: serial
    scheduler: str | None = None

    def __post_init__(self):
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
        for k in ("upsilon", "pi", "core", "tol"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise SweepError(f"{k} must be a finite number, got {v!r}")
        if self.upsilon < 0 or self.pi < 0 or self.core < 0 or self.tol <= 0:
            raise SweepError("upsilon, pi and core must be >= 0 and tol > 0")
        for k in ("vertices", "max_iter"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise SweepError(f"{k} must be a positive integer, got {v!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, (int, np.integer)) or self.workers < 0:
            raise SweepError(f"workers must be an integer >= 0, got {self.workers!r}")

    def physics(self):
        """The keys that must match for a folder's results to be reused."""
        d = asdict(self)
        for k in ("out", "workers", "scheduler"):
            d.pop(k)
        d["r"] = list(d["r"])
        d["gamma"] = list(d["gamma"])
        d["templates"] = list(d["templates"])
        return d


def grid_tasks(cfg: SweepConfig):
    """Tasks in their canonical order: points (r outer, Gamma inner), then templates."""
    tasks = []
    p = 0
    for r in cfg.r:
        for g in cfg.gamma:
            for t in cfg.templates:
                tasks.append({"point": p, "r": r, "gamma": g, "template": t, "upsilon": cfg.upsilon,
                              "pi": cfg.pi, "vertices": cfg.vertices, "core": cfg.core,
                              "max_iter": cfg.max_iter, "tol": cfg.tol})
            p += 1
    return tasks


def _key(point, template):
    return f"{int(point)}:{template}"


def run_task(task):
    """Relax one template at one grid point (runs in a worker; writes nothing).

    Returns
    -------
    dict
        ``row`` (the CSV row as a dict), ``seconds``, ``vertices``, ``faces``
        and ``fields`` (per-vertex arrays of the relaxed mesh).
    """
    import numba

    from ..mesh import geometry as geo
    from ..optimize.minimize import RelaxOptions, relax_droplet
    from shapes.templates import make_template

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        t0 = time.perf_counter()
        tpl = make_template(task["template"], n_vertices=task["vertices"], core=task["core"])
        params = Parameters(task["r"], task["gamma"], task["upsilon"], task["pi"])
        v0, f0, defects, dv0 = tpl.arrays()      # writable: the kernels compiled for the runner serve
        res = relax_droplet(v0, f0, defects, dv0, params,
                            RelaxOptions(max_iter=task["max_iter"], gtol=task["tol"]))
    finally:
        numba.set_num_threads(threads)   # a serial sweep runs in the caller's process: leave it as found
    from ..mesh.descriptors import left_family

    row = {"point": task["point"], "r": task["r"], "gamma": task["gamma"], "template": task["template"],
           "status": res.status, "class": res.final["family"],
           "left_family": bool(left_family(res.initial["descriptors"], res.final["descriptors"])
                               or res.status in ("left_family", "unbounded")),
           "iterations": res.nit, "evaluations": res.nfev, "E_fixed": res.initial["E"]}
    for t in TERMS:
        row[f"{t}_fixed"] = res.initial[t]
    row["E_relaxed"] = res.fun
    for t in TERMS:
        row[f"{t}_relaxed"] = res.final[t]
    row.update(Phi_fixed=res.initial["Phi"], Phi_relaxed=res.final["Phi"], volume_error=res.volume_error,
               gradient_norm=res.gnorm, vertices_final=len(res.x))
    for d in DESCRIPTORS:
        row[d] = res.final["descriptors"][d]
    A = geo.mixed_voronoi_areas(res.x, res.faces)
    fields = {"H": geo.mean_curvature(res.x, res.faces, areas=A), "K": geo.angle_deficit(res.x, res.faces) / A,
              "area": A}
    return {"row": row, "seconds": time.perf_counter() - t0, "vertices": res.x, "faces": res.faces,
            "fields": fields, "message": res.message}


def _fmt(v):
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def _csv_line(row):
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_fmt(row[c]) for c in COLUMNS])
    return buf.getvalue()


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
        saved = json.loads(meta_path.read_text())
        if saved != physics:
            diff = sorted(k for k in set(saved) | set(physics) if saved.get(k) != physics.get(k))
            raise SweepError(f"{out} holds a sweep with different parameters ({', '.join(diff)}); "
                             "its results.csv is left untouched: choose another folder")
    elif results.exists():
        raise SweepError(f"{results} exists without sweep.json: not a sweep of this tool; left untouched")
    else:
        atomic_write_text(meta_path, json.dumps(physics, indent=2) + "\n")
    done = set()
    if results.exists():
        text = results.read_text()
        if text and not text.endswith("\n"):
            # a torn last line from a killed run: drop it (it is recomputed), keep every complete row
            keep = text[: text.rfind("\n") + 1]
            atomic_write_text(results, keep, overwrite=True)
            log.warning("%s: dropped an incomplete last line left by an interrupted run", results)
        for row in read_results(results):
            done.add(_key(row["point"], row["template"]))
    else:
        _append(results, _csv_line({c: c for c in COLUMNS}))
    if not (out / "timings.csv").exists():
        _append(out / "timings.csv", "point,template,seconds\n")
    return out, done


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

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(task):
        return pool.submit(run_task, task)

    def done(futs):
        for fut in as_completed(futs):
            yield fut, fut.result()

    return submit, done, (lambda: pool.shutdown(cancel_futures=True))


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
                write_vtu(out / "meshes" / f"{row['template']}_{int(row['point']):04d}.vtu", r["vertices"],
                          r["faces"], r["fields"], overwrite=True)
                _append(out / "results.csv", _csv_line(row))
                _append(out / "timings.csv", f"{row['point']},{row['template']},{r['seconds']:.3f}\n")
                written += 1
                nxt += 1
                if progress is not None:
                    progress(len(done_keys) + written, len(tasks), row)
    finally:
        close()
    return {"total": len(tasks), "computed": written, "skipped": len(done_keys),
            "seconds": time.perf_counter() - t0}
