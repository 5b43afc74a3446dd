"""The cooling path: a branch of certified minima followed in one parameter, its critical points and jumps.

Which shape does a cooled droplet reach?  For Γ < 2 the energy is unbounded below among free
shapes (SPEC section 5), so the answer is a path, not a lowest energy: the droplet stays on its
branch of local minima until the branch loses stability, then falls along the critical mode to
another minimum (SPEC section 7).  :func:`run_continuation` follows that path from a template (or a
run folder's final state) from ``start`` to ``stop`` and, with ``heat``, back again, with the
numerical core of :mod:`relax.workflows.branches`:

1. each step: the secant predictor, the relaxer as corrector (escape off, resolution kept by its
   refinement), a certificate (lowest eigenvalues, their degree ``l`` and multiplicity);
2. where ``λ_min`` changes sign, or the branch ends (a fold), the critical value is located to
   ``locate_tol`` and named (``symmetry-breaking`` or ``fold``, its mode ``l`` and multiplicity);
3. past it the saddle is pushed along ± the critical mode and relaxed (escape on): the state it
   falls to is recorded (``jumped_to``) and, when it is a certified minimum, followed as a new branch.

Output folder
-------------
- ``continuation.json``: the options, the fixed parameters and the provenance (a folder holding
  another continuation's is refused);
- ``branch.csv``: one row per state (:data:`COLUMNS`): every accepted step, each located critical
  point and each jump's end, with its kind, direction (``cool``/``heat``) and branch number;
- ``critical.json``: the critical points, ``{"param", "value", "mode_l", "multiplicity", "kind",
  "E", "solves", "bracket", "jumped_to": {"class", "E", "status", "direction"}, "direction"}``;
- ``steps/row_NNNN.vtu`` (H, sigma2, ...) and ``branch.pvd``: every row's shape as a time series;
- ``state.npz`` (and ``state.prev.npz``): the last accepted step, to resume an interrupted branch;
  rows written after it are recomputed on resume, so the resumed ``branch.csv`` is the uninterrupted one.

The corrector starts every step from the predicted positions and factorises afresh: a resumed
branch repeats the uninterrupted one bit for bit.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..energy.terms import TERMS
from ..energy.total import Parameters
from ..io.checkpoint import DamagedCheckpoint, load_latest_checkpoint, save_checkpoint
from ..io.meshio_io import atomic_write_text, to_json, write_json, write_pvd, write_vtu
from ..io.series import csv_line
from ..mesh import geometry as geo
from ..options import REQUIRED, OptionError, to_mapping, validate
from ..options import option as field_option
from ..options.continuation import PARAMETERS, ContinuationOptions
from ..options.provenance import provenance
from ..optimize import RelaxOptions, relax_droplet
from .branches import Corrector, Point, jump, locate_critical, multiplicity, on_branch, predict, with_param

__all__ = ["ContinuationOptions", "ContinuationError", "COLUMNS", "DESCRIPTORS", "run_continuation",
           "read_branch", "start_from_template", "start_from_run", "write_branch_report", "RunSection"]

log = logging.getLogger(__name__)

DESCRIPTORS = ("area_ratio", "asphericity", "height_width", "max_abs_H", "flat_fraction")
COLUMNS = (["row", "step", "branch", "direction", "kind", "param", "value", "status", "E"] + list(TERMS)
           + ["lambda_min", "mode_l", "multiplicity", "class", "vertices", "H_edge", "iterations"]
           + list(DESCRIPTORS))
#: RMS drift (R) of a corrector from its prediction beyond which it has left the branch
DRIFT = 0.05
#: smaller steps tried after a corrector fails (not a saddle) before the branch is taken to end there
RETRIES = 3


class ContinuationError(OptionError):
    """A continuation that cannot run (named option, reason)."""


class NoStartingMinimum(ContinuationError):
    """The first state of a branch is not a certified minimum (``status`` and ``message`` say what it is)."""

    def __init__(self, text, status, message):
        super().__init__(text)
        self.status, self.message = status, message


# ---------------------------------------------------------------------------
# rows
# ---------------------------------------------------------------------------
def _row(index, step, point, direction, kind, name, opts):
    res = point.result
    st = res.stability or {}
    eig = st.get("eigenvalues") or []
    out = {"row": index, "step": step, "branch": point.branch, "direction": direction, "kind": kind,
           "param": name, "value": point.value, "status": res.status, "E": float(res.fun)}
    for t in TERMS:
        out[t] = float(res.final[t])
    out.update(lambda_min=float(st["lambda_min"]) if st else math.nan,
               mode_l=int((st.get("mode") or {}).get("l", -1)) if st else -1,
               multiplicity=multiplicity(eig, opts.multiplicity_rtol, opts.multiplicity_atol) if eig else 0,
               vertices=int(len(res.x)), H_edge=float(res.resolution.get("H_edge", math.nan)),
               iterations=int(res.nit))
    out["class"] = res.final["family"]
    for d in DESCRIPTORS:
        out[d] = float(res.final["descriptors"][d])
    return out


def _csv_line(row):
    return csv_line([row[c] for c in COLUMNS])


def read_branch(folder):
    """Rows of a branch folder's ``branch.csv`` as dicts of strings."""
    with open(Path(folder) / "branch.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != tuple(COLUMNS):
        raise ContinuationError(f"{folder}/branch.csv: not a branch of this version")
    return [dict(zip(COLUMNS, r)) for r in rows[1:]]


# ---------------------------------------------------------------------------
# the folder
# ---------------------------------------------------------------------------
class BranchFolder:
    """The output folder of a continuation: rows, shapes, critical points, state."""

    def __init__(self, out, physics):
        self.out = Path(out)
        self.physics = physics
        self.rows = []
        self.critical = []
        self.pvd = []

    def prepare(self, resume):
        """Create or check the folder; with ``resume`` return the saved state (or None)."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise ContinuationError(f"output path {out} exists and is not a folder")
        meta = out / "continuation.json"
        if meta.exists():
            saved = json.loads(meta.read_text())
            saved.pop("provenance", None)
            if saved != json.loads(to_json(self.physics)):
                raise ContinuationError(f"{out} holds another continuation; its files are left untouched")
            if not resume:
                raise ContinuationError(f"{out} already holds a continuation; resume it or choose another folder")
        elif resume:
            raise ContinuationError(f"nothing to resume in {out}: no continuation.json")
        try:
            (out / "steps").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ContinuationError(f"output folder {out} is not writable: {exc}") from None
        if not meta.exists():
            write_json(meta, {**self.physics, "provenance": provenance()})
            atomic_write_text(out / "branch.csv", ",".join(COLUMNS) + "\n")
            return None
        try:
            state, _ = load_latest_checkpoint(out / "state.npz", "continuation")
        except DamagedCheckpoint:
            return None
        return state

    def add(self, row, point):
        """Append a row, its shape and the PVD entry."""
        name = f"steps/row_{row['row']:04d}.vtu"
        # a time series, like a run's snapshots: raw binary, 3-10x faster to write than compressed
        write_vtu(self.out / name, point.x, point.faces, _fields(point), overwrite=True, compress=False)
        self.pvd.append((row["row"], name))
        write_pvd(self.out / "branch.pvd", self.pvd)
        with open(self.out / "branch.csv", "a") as fh:
            fh.write(_csv_line(row))
            fh.flush()
            os.fsync(fh.fileno())
        self.rows.append(row)

    def truncate(self, n_rows, critical):
        """Back to ``n_rows`` rows and the given critical points (resume)."""
        lines = (self.out / "branch.csv").read_text().splitlines(keepends=True)
        atomic_write_text(self.out / "branch.csv", "".join(lines[:1 + n_rows]), overwrite=True)
        self.rows = [dict(zip(COLUMNS, r)) for r in csv.reader(io.StringIO("".join(lines[1:1 + n_rows])))]
        self.pvd = [(i, f"steps/row_{i:04d}.vtu") for i in range(n_rows)]
        write_pvd(self.out / "branch.pvd", self.pvd)
        self.critical = list(critical)
        write_json(self.out / "critical.json", self.critical, overwrite=True)

    def add_critical(self, entry):
        self.critical.append(entry)
        write_json(self.out / "critical.json", self.critical, overwrite=True)


def _fields(point):
    from ..viz.fields import surface_fields

    res = point.result
    return surface_fields(res.x, res.faces, res.stress, res.defect_vertices, None)


# ---------------------------------------------------------------------------
# the start
# ---------------------------------------------------------------------------
def start_from_template(name, vertices, params, relax_options, core=None):
    """The first state: the template relaxed (escape on) to a certified minimum at ``params``.

    Returns
    -------
    (Point, Defects)
    """
    from shapes.names import DEFAULT_CORE
    from shapes.templates import make_template

    v, f, defects, dv = make_template(name, n_vertices=vertices, core=DEFAULT_CORE if core is None else core).arrays()
    res = relax_droplet(v, f, defects, dv, params, relax_options)
    return res, defects


def start_from_run(folder):
    """A run folder's final state and its defects: ``(x, faces, defects, defect_vertices, RunConfig)``."""
    from .runner import RunConfig, prepare_run

    folder = Path(folder)
    cfg_path, ck = folder / "config.json", folder / "checkpoint.final.npz"
    if not cfg_path.exists() or not ck.exists() or not (folder / "final.vtu").exists():
        raise ContinuationError(f"{folder} is not a finished run folder (config.json, checkpoint.final.npz, "
                                "final.vtu)")
    doc = json.loads(cfg_path.read_text())
    (doc["run"] if isinstance(doc.get("run"), dict) else doc)["out"] = str(folder)
    cfg = RunConfig.from_dict(doc)
    prep = prepare_run(cfg, resume=True)
    with np.load(ck) as z:
        faces = np.array(z["a_faces"], dtype=np.int64)
        dv = np.array(z["a_defect_vertices"], dtype=np.int64) if "a_defect_vertices" in z.files else None
    import meshio

    m = meshio.read(folder / "final.vtu")
    x = np.asarray(m.points, dtype=np.float64)
    if not np.array_equal(np.asarray(m.cells_dict["triangle"], dtype=np.int64), faces):
        raise ContinuationError(f"{folder}: final.vtu and checkpoint.final.npz have different meshes")
    return x, faces, prep.defects, dv, cfg


# ---------------------------------------------------------------------------
# states kept across a resume
# ---------------------------------------------------------------------------
@dataclass
class SavedResult:
    """The parts of a RelaxResult a branch needs to go on from a saved step."""

    x: np.ndarray
    faces: np.ndarray
    defect_vertices: np.ndarray | None
    stability: dict | None
    final: dict
    fun: float
    status: str = "minimum"
    modes: tuple | None = None


def _save_point(arrays, meta, key, point):
    if point is None:
        meta[key] = None
        return
    res = point.result
    arrays[f"{key}_x"] = np.array(res.x)
    arrays[f"{key}_faces"] = np.array(res.faces)
    if res.defect_vertices is not None:
        arrays[f"{key}_dv"] = np.array(res.defect_vertices)
    meta[key] = {"value": point.value, "branch": point.branch, "stability": res.stability,
                 "final": {"family": res.final["family"]}, "fun": float(res.fun)}


def _load_point(arrays, meta, key):
    m = meta.get(key)
    if m is None:
        return None
    dv = arrays.get(f"{key}_dv")
    res = SavedResult(x=np.array(arrays[f"{key}_x"], dtype=np.float64),
                      faces=np.array(arrays[f"{key}_faces"], dtype=np.int64),
                      defect_vertices=None if dv is None else np.array(dv, dtype=np.int64),
                      stability=m["stability"], final=m["final"], fun=float(m["fun"]))
    return Point(value=float(m["value"]), result=res, branch=int(m["branch"]))


# ---------------------------------------------------------------------------
# the continuation
# ---------------------------------------------------------------------------
class Continuation:
    """Follows a branch (and its jumps) through one parameter; writes into a :class:`BranchFolder`."""

    def __init__(self, options, params, relax_options, defects, folder, progress=None):
        self.o = options
        self.params = params
        self.name = options.param
        self.corr = Corrector(defects, params, options.param, relax_options)
        self.folder = folder
        self.progress = progress
        self.wall = params.pi > 0 or (options.param == "pi" and max(options.start, options.stop) > 0)
        self.volume = 4.0 * math.pi / 3.0
        self.step = 0

    # -- bookkeeping --------------------------------------------------------
    def _record(self, point, direction, kind):
        row = _row(len(self.folder.rows), self.step, point, direction, kind, self.name, self.o)
        self.folder.add(row, point)
        if self.progress is not None:
            self.progress(row)
        return row

    def _save(self, cur, prev, ds, direction, done):
        arrays, meta = {}, {}
        _save_point(arrays, meta, "cur", cur)
        _save_point(arrays, meta, "prev", prev)
        arrays.update({f"warm_{k}": v for k, v in self.corr.warm_state().items()})
        meta.update(ds=ds, direction=direction, done=list(done), step=self.step, rows=len(self.folder.rows),
                    critical=self.folder.critical)
        save_checkpoint(self.folder.out / "state.npz", {"arrays": arrays, "meta": meta}, "continuation")

    # -- one direction ------------------------------------------------------
    def follow(self, cur, prev, target, direction, ds, done):
        """Steps from ``cur`` toward ``target``; returns the last certified point."""
        o = self.o
        sign = 1.0 if target > cur.value else -1.0
        n = retries = 0
        while (target - cur.value) * sign > 1e-12 * max(1.0, abs(target)) and n < o.max_steps:
            value = target if abs(target - cur.value) <= ds * (1 + 1e-9) else cur.value + sign * ds
            X = predict(prev, cur, value, self.volume, self.wall)
            res = self.corr(cur, value, X)
            cls = cur.result.final["family"]
            if res.status == "minimum" and on_branch(res, X, cls, DRIFT):
                prev, cur, retries = cur, Point(value, res, cur.branch), 0
                n += 1
                self.step += 1
                self._record(cur, direction, "step")
                if res.nit <= o.easy_iterations:
                    ds = min(ds * o.grow, o.max_step)
                elif res.nit > o.slow_iterations:
                    ds = max(ds * o.shrink, o.min_step)
                self._save(cur, prev, ds, direction, done)
                continue
            lost = res.status in ("saddle", "marginal") and on_branch(res, X, cls, DRIFT)
            if not lost and ds > o.min_step * (1 + 1e-9) and retries < RETRIES:
                ds, retries = max(ds * o.shrink, o.min_step), retries + 1
                continue
            kind = "symmetry-breaking" if lost else "fold"
            new = self._critical(cur, prev, value, res, direction, kind)
            if new is None:
                return cur, False
            if o.max_critical and sum(c["direction"] == direction for c in self.folder.critical) >= o.max_critical:
                return new, False
            prev, cur = None, new
            self._save(cur, prev, o.step, direction, done)
            ds = o.step
        return cur, True

    # -- critical points and jumps ---------------------------------------------
    def _critical(self, cur, prev, value, res, direction, kind):
        """Locate the critical value between ``cur`` and ``value``, record it, jump; the new branch's
        first point (a certified minimum) or None."""
        o = self.o
        cls = cur.result.final["family"]
        cache = {}

        def lam(p):
            X = predict(prev, cur, p, self.volume, self.wall)
            r = self.corr(cur, p, X)
            cache[p] = r
            if r.stability is None or not on_branch(r, X, cls, DRIFT):
                return None
            if kind == "fold" and r.status != "minimum":
                return None
            return float(r.stability["lambda_min"])

        lb = float(res.stability["lambda_min"]) if kind == "symmetry-breaking" else None
        loc = locate_critical(lam, cur.value, cur.lambda_min, value, lb, o.locate_tol, o.max_locate,
                              None if prev is None else prev.value, None if prev is None else prev.lambda_min)
        near = min(cache, key=lambda p: abs(p - loc.value)) if cache else None
        crit_state = cache.get(near) if near is not None else None
        past = res
        if kind == "symmetry-breaking":
            beyond = [p for p, r in cache.items() if r.stability and r.stability["lambda_min"] < 0
                      and on_branch(r, predict(prev, cur, p, self.volume, self.wall), cls, DRIFT)]
            if beyond:
                pb = min(beyond, key=lambda p: abs(p - loc.value))
                past, value = cache[pb], pb
        # the critical mode: a saddle's unstable mode past the point, else (a fold, or a lost end that is
        # only marginal) the softest mode of the last certified minimum, the one that went soft
        src = past if (past.stability or {}).get("lambda_min", 1.0) < 0 else cur.result
        eig = (src.stability or {}).get("eigenvalues", []) if src is not None else []
        mult = multiplicity(eig, o.multiplicity_rtol, o.multiplicity_atol) if eig else 0
        mode_l = int(((src.stability or {}).get("mode") or {}).get("l", -1)) if src is not None else -1
        if crit_state is not None:
            self._record(Point(near, crit_state, cur.branch), direction, "critical")
        jumps = self._jumps(cur, past, value, mult, kind, direction) if o.jumps else []
        best = _landing(jumps)
        entry = {"param": self.name, "value": loc.value, "mode_l": mode_l, "multiplicity": mult, "kind": loc.kind,
                 "E": float(crit_state.fun) if crit_state is not None else float(cur.result.fun),
                 "solves": loc.solves, "bracket": list(loc.bracket), "converged": loc.converged,
                 "direction": direction, "from_branch": cur.branch, "from_class": cls,
                 "jump_value": value,
                 "jumped_to": None if best is None else {"class": best.final["family"], "E": float(best.fun),
                                                         "status": best.status},
                 "jumps": [{"sign": s, "direction": d, "status": r.status, "class": r.final["family"],
                            "E": float(r.fun)} for s, d, r in jumps]}
        self.folder.add_critical(entry)
        log.info("%s: critical %s = %.6g (%s, l = %d, x%d), jumped to %s", direction, self.name, loc.value, loc.kind,
                 mode_l, mult, entry["jumped_to"])
        if best is None or best.status != "minimum":
            return None
        return Point(value, best, cur.branch + 1)

    def _jumps(self, cur, past, value, mult, kind, direction):
        """Both pushes off the state past the critical point (a saddle), or, past a fold, the relaxation
        (escape on) from the branch's last state at ``value``; each end recorded as a row."""
        out = []
        if kind == "symmetry-breaking" and getattr(past, "modes", None) is not None:
            out = jump(self.corr, Point(value, past, cur.branch), value, max(mult, 1), self.o.jump_amplitude)
        if not out:
            X = predict(None, cur, value, self.volume, self.wall)
            out = [("0", "fall", self.corr(cur, value, X, escape=True))]
        for sign, _, r in out:
            self._record(Point(value, r, cur.branch + 1), direction, f"jump{sign}")
        return out


def _landing(jumps):
    """The state a jump lands on: the lowest certified minimum, else the first end reached."""
    minima = [r for _, _, r in jumps if r.status == "minimum"]
    if minima:
        return min(minima, key=lambda r: r.fun)
    return jumps[0][2] if jumps else None


def directions(options):
    """The names of the two directions: ``cool`` / ``heat`` for Γ falling / rising, else ``forward`` / ``back``."""
    if options.param == "gamma":
        return ("cool", "heat") if options.stop < options.start else ("heat", "cool")
    return "forward", "back"


def run_continuation(out, options, params, relax_options=None, *, shape="sphere", start_dir=None, resume=False,
                     progress=None):
    """Follow a branch of certified minima from ``options.start`` to ``options.stop`` (module docstring).

    Parameters
    ----------
    out : path
        The branch folder.
    options : ContinuationOptions
    params : Parameters
        The fixed parameters (the followed one is set to ``options.start`` at the first state).
    relax_options : RelaxOptions, optional
        The corrector's options (escape is switched off per step, on for the first state and jumps).
    shape : {"sphere", "icosahedron", "platelet"}
        The template of the first state (``options.vertices``), unless ``start_dir``.
    start_dir : path, optional
        A finished run folder whose final state is the first state.
    resume : bool
        Continue the branch in ``out``.
    progress : callable, optional
        ``progress(row)`` after each row.

    Returns
    -------
    dict
        ``rows`` (list of dicts), ``critical`` (list), ``seconds``, ``folder``.
    """
    t0 = time.perf_counter()
    ro = relax_options or RelaxOptions()
    first_params = with_param(params, options.param, options.start)
    physics = {"continue": to_mapping(options), "relax": to_mapping(ro),
               "params": {"r": params.r, "gamma": params.gamma, "upsilon": params.upsilon, "pi": params.pi},
               "shape": None if start_dir else shape, "start": None if start_dir is None else str(start_dir)}
    folder = BranchFolder(out, physics)
    state = folder.prepare(resume)
    if start_dir is not None:
        x, faces, defects, dv, _ = start_from_run(start_dir)
        first = relax_droplet(x, faces, defects, dv, first_params, ro)
    elif state is None:
        first, defects = start_from_template(shape, options.vertices, first_params, ro)
    else:
        from shapes.templates import make_template

        defects = make_template(shape, n_vertices=options.vertices).defects
    cont = Continuation(options, params, ro, defects, folder, progress=progress)
    names = directions(options)
    if state is None:
        if first.status != "minimum":
            raise NoStartingMinimum(f"the first state at {options.param} = {options.start:g} is not a certified "
                                    f"minimum ({first.status}: {first.message})", first.status, first.message)
        cur, prev, ds, done = Point(options.start, first, 0), None, options.step, []
        cont.corr.warm = first.warm
        cont._record(cur, names[0], "start")
        cont._save(cur, prev, ds, names[0], done)
    else:
        a, m = state["arrays"], state["meta"]
        cur, prev = _load_point(a, m, "cur"), _load_point(a, m, "prev")
        ds, done, cont.step = float(m["ds"]), list(m["done"]), int(m["step"])
        cont.corr.set_warm_state({k[5:]: v for k, v in a.items() if k.startswith("warm_")})
        folder.truncate(int(m["rows"]), m["critical"])
        log.info("resuming %s at %s = %.6g (%d rows)", out, options.param, cur.value, len(folder.rows))
    plan = [(names[0], options.stop)] + ([(names[1], options.start)] if options.heat else [])
    for direction, target in plan:
        if direction in done:
            continue
        cur, _ = cont.follow(cur, prev, target, direction, ds, done)
        prev, ds = None, options.step
        done.append(direction)
        cont._save(cur, prev, ds, direction, done)
    return {"rows": folder.rows, "critical": folder.critical, "seconds": time.perf_counter() - t0,
            "folder": str(folder.out)}


# ---------------------------------------------------------------------------
# the command's [run] section and the report
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSection:
    """The ``[run]`` section of ``droplet-relax continue``: the first state and the fixed parameters.

    ``gamma`` (or whichever parameter is followed) is set by the branch's ``start``; the others
    stay fixed along it.
    """

    SECTION = "run"

    out: str = field_option(REQUIRED, "str")
    r: float = field_option(REQUIRED, "float", low=0.0, low_open=True)
    shape: str = field_option("sphere", "str", choices=("sphere", "icosahedron", "platelet"))
    gamma: float | None = field_option(None, "float", optional=True)
    upsilon: float = field_option(0.0, "float", low=0.0)
    pi: float = field_option(0.0, "float", low=0.0)

    def __post_init__(self):
        validate(self, ContinuationError)


def _sphere_reference(folder, meta):
    """``E(value)`` of the fixed sphere template (the branch's resolution) at the branch's parameters."""
    from ..energy.total import combine
    from ..tables.table1 import table_row
    from shapes.templates import make_template

    o = meta["continue"]
    p = meta["params"]
    t = make_template("sphere", n_vertices=o["vertices"])
    terms = table_row(t.mesh.vertices, t.mesh.faces, t.defects, t.defect_vertices)
    base = Parameters(p["r"], p["gamma"], p["upsilon"], p["pi"])

    def ref(value):
        return combine(terms, with_param(base, o["param"], value))

    return ref


def write_branch_report(folder):
    """Figures (``branch_energy.png``, ``branch_spectrum.png``, renders at the jumps) and ``report.md``."""
    from ..viz.branches import plot_branch_energy, plot_branch_spectrum

    folder = Path(folder)
    meta = json.loads((folder / "continuation.json").read_text())
    rows = read_branch(folder)
    crit = json.loads((folder / "critical.json").read_text()) if (folder / "critical.json").exists() else []
    name = meta["continue"]["param"]
    ref = _sphere_reference(folder, meta)
    import matplotlib.pyplot as plt

    plt.close(plot_branch_energy(rows, crit, ref, folder / "branch_energy.png", param=name))
    plt.close(plot_branch_spectrum(rows, crit, folder / "branch_spectrum.png", param=name))
    shots = _jump_renders(folder, rows)
    from .branch_prose import branch_markdown

    (folder / "report.md").write_text(branch_markdown(meta, rows, crit, shots))
    return folder / "report.md"


def _jump_renders(folder, rows):
    """A picture of each jump's end and of each critical state (``jump_NNNN.png``), coloured by H."""
    done = []
    try:
        from ..io.meshio_io import read_vtu
        from ..viz.render import render_field
    except ImportError:  # pragma: no cover - pictures are optional
        return done
    for r in rows:
        if not (r["kind"].startswith("jump") or r["kind"] == "critical"):
            continue
        i = int(r["row"])
        png = folder / f"jump_{i:04d}.png"
        try:
            v, f, data, _ = read_vtu(folder / f"steps/row_{i:04d}.vtu")
            H = np.asarray(data["H"], dtype=float)
            lim = float(np.percentile(np.abs(H), 99)) or 1.0
            render_field(png, v, f, H, label="H (1/R)", cmap="coolwarm", clim=(-lim, lim),
                         title=f"{r['kind']} at {r['param']} = {float(r['value']):.4g}: {r['status']}, {r['class']}",
                         overwrite=True)
            done.append((r, png.name))
        except Exception as exc:  # a picture must not lose the branch
            log.warning("could not render %s: %s", png, exc)
    return done
