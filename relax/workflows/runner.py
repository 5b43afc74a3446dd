"""One relaxation run in an output folder: config, checks, checkpoints, outputs.

A run folder holds

- ``config.json``: the run's parameters (written first; a resumed run must match it);
- ``checkpoint.npz``: the full minimiser state, replaced atomically every
  ``checkpoint_every`` iterations and when the run is stopped (SIGINT/SIGTERM),
  the one it replaces kept as ``checkpoint.prev.npz`` (a resume whose newest
  checkpoint cannot be read warns and starts from that one);
- ``snapshots/step_NNNNNN.vtu``, ``trajectory.pvd`` and ``trajectory.csv``: the shape on a
  geometric schedule of about ``movie_frames`` frames, at phase events and at the end, with H
  and sigma2 (:mod:`relax.workflows.snapshots`; ParaView opens the .pvd as a time series,
  ``droplet-relax render`` makes it a movie);
- at the end, whatever the status: ``final.vtu`` (point data H, K, sigma,
  sigma2, area, defect_charge), ``final.png`` (off-screen render coloured by
  H) and ``summary.json`` (parameters, every term initial and final, Phi*,
  volume error, force density, iterations, evaluations, seconds, status,
  message, shape descriptors and family).

Every input is checked before any work: parameters finite and in range, the
template or mesh valid, defects summing to 4 pi, the folder writable and not
holding another run (``resume`` continues one, and refuses a checkpoint made
from a different mesh or parameters).  Files are written through temporary
files and ``os.replace``; a failing run never truncates what was written.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import tempfile
import time
from dataclasses import dataclass, field, replace
from typing import ClassVar
from pathlib import Path

import numpy as np

from ..mesh import geometry as geo
from ..mesh.defects import Defects
from ..energy.total import Parameters
from ..io.checkpoint import CheckpointError, load_latest_checkpoint, previous_path, save_checkpoint
from ..io.meshio_io import atomic_write_text, to_json, write_json, write_vtu
from ..optimize.minimize import RelaxOptions, relax_droplet
from .evolver import refined_vertex_count
from ..options import (REQUIRED, OptionError, from_mapping, from_sections, option, read_config, split_sections,
                       to_mapping, validate)
from ..options.provenance import provenance
from shapes.names import DEFAULT_CORE, TEMPLATE_NAMES
from ..tables.table1 import read_droplet

__all__ = ["RunConfig", "ConfigError", "prepare_run", "run_relaxation", "load_config_file"]

log = logging.getLogger(__name__)

class ConfigError(OptionError):
    """A run configuration that cannot be run (named field, reason)."""


#: top-level keys of run configs before 0.3 that now live in the [relax] section: old key -> new key
LEGACY_RELAX_KEYS = {"max_iter": "max_iter", "tol": "gtol", "upkeep": "upkeep", "certify": "certify",
                     "escape": "escape", "eigenvalues": "eigenvalues"}


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a relaxation run: the ``[run]`` section and the ``[relax]`` one.

    Lengths in R (the droplet is scaled to R = 1), energies in kappa.  Either ``shape`` (a
    template) or ``mesh`` (a file) is given; ``relax`` holds every option of the relaxer
    (:class:`relax.optimize.RelaxOptions`, its own defaults unless set).

    Parameters
    ----------
    out : str
        The run folder.
    r, gamma, upsilon, pi : float
        Material point (SPEC section 1): r = H0 R, Gamma, Upsilon, Pi.
    shape : {"sphere", "icosahedron", "platelet"} or None
    vertices : int
        Template resolution (with ``start_vertices``: the fine level's vertex count).
    start_vertices : int
        Coarse to fine (0: off): the template at this resolution is relaxed, subdivided 1 -> 4 and
        relaxed again until it has ``vertices`` (:func:`relax.optimize.coarse_to_fine`); the coarse
        levels carry the shape (no certificate), the fine level is the run.  ``vertices`` must be
        ``4^k (start_vertices - 2) + 2`` for some k >= 1 (642 -> 2562, 10242, 40962, ...).
    mesh, defects : str or None
        A closed mesh file and its defect file instead of a template.
    core : float
        Defect core size (R; 0: point charges).
    checkpoint_every : int
        Iterations between checkpoints.
    snapshot_every : int
        Most iterations between two trajectory snapshots.
    movie_frames : int
        About how many snapshots a run's trajectory gets (a geometric schedule over ``max_iter``,
        :mod:`relax.workflows.snapshots`).
    progress_seconds : float
        Seconds between progress lines (log level INFO).
    render : bool
        Write final.png.
    relax : RelaxOptions
    """

    SECTION: ClassVar[str] = "run"

    out: str = option(REQUIRED, "str")
    r: float = option(REQUIRED, "float")
    gamma: float = option(REQUIRED, "float")
    upsilon: float = option(0.0, "float", low=0.0)
    pi: float = option(0.0, "float", low=0.0)
    shape: str | None = option(None, "str", choices=TEMPLATE_NAMES, optional=True)
    vertices: int = option(2562, "int", low=12)
    start_vertices: int = option(0, "int", low=0)
    mesh: str | None = option(None, "str", optional=True)
    defects: str | None = option(None, "str", optional=True)
    core: float = option(DEFAULT_CORE, "float", low=0.0, unit="R")
    checkpoint_every: int = option(50, "int", low=1)
    snapshot_every: int = option(100, "int", low=1)
    movie_frames: int = option(24, "int", low=1)
    progress_seconds: float = option(5.0, "float", low=0.0)
    render: bool = option(True, "bool")
    relax: RelaxOptions = option(None, "options", factory=RelaxOptions)

    def __post_init__(self):
        if (self.shape is None) == (self.mesh is None):
            raise ConfigError("give exactly one of shape (a template name) or mesh (a file)")
        if self.defects is not None and self.mesh is None:
            raise ConfigError("defects (a file) goes with mesh")
        validate(self, ConfigError)
        if self.start_vertices:
            if self.shape is None:
                raise ConfigError("start_vertices (coarse to fine) goes with shape (a template), not with mesh")
            if _subdivisions(self.start_vertices, self.vertices) is None:
                counts = [refined_vertex_count(self.start_vertices, k) for k in (1, 2, 3)]
                raise ConfigError(f"vertices {self.vertices} is not a subdivision of start_vertices "
                                  f"{self.start_vertices}: 1 -> 4 subdivisions give "
                                  f"{', '.join(str(c) for c in counts)}, ...")
        if isinstance(self.relax, dict):
            object.__setattr__(self, "relax", _relax_options(self.relax))
        elif not isinstance(self.relax, RelaxOptions):
            raise ConfigError(f"run option relax must be RelaxOptions or a table, got {type(self.relax).__name__}")
        try:
            Parameters(self.r, self.gamma, self.upsilon, self.pi)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    @property
    def params(self) -> Parameters:
        return Parameters(self.r, self.gamma, self.upsilon, self.pi)

    def options(self) -> RelaxOptions:
        """The relaxer's options (every field, as recorded in config.json)."""
        return self.relax

    def as_dict(self):
        """``{"run": {...}, "relax": {...}}``: the record of config.json and summary.json."""
        d = to_mapping(self)
        return {"run": {k: v for k, v in d.items() if k != "relax"}, "relax": d["relax"]}

    @classmethod
    def sections(cls, d, where="config"):
        """A config document sorted into ``{"run": {...}, "relax": {...}}``: ``[run]`` keys at the top
        level (or in a ``[run]`` table) and a ``[relax]`` table; the top-level relax keys of older
        files (``max_iter, tol, upkeep, certify, escape, eigenvalues``) still work, any other relax
        option at the top level gets a one-line error naming ``[relax]``; a config.json of either
        layout is accepted."""
        d = {k: v for k, v in d.items() if k not in ("fingerprint", "provenance", "format", "coarse_to_fine")}
        gone = sorted(set(d) & {"ftol", "segment"})
        if gone:
            raise ConfigError(f"unknown configuration keys: {gone} ({', '.join(gone)}: removed in 0.2 — the "
                              f"relaxer now ends at a certified minimum, see README)")
        legacy = {k: ("relax", v) for k, v in LEGACY_RELAX_KEYS.items()}
        try:
            return split_sections(d, {"run": cls, "relax": RelaxOptions}, "run", legacy=legacy, where=where)
        except OptionError as exc:
            raise ConfigError(str(exc)) from None

    @classmethod
    def from_sections(cls, parts):
        """From :meth:`sections`' tables (unknown keys refused, the valid ones listed)."""
        return from_sections(cls, parts, "run", ("relax",), ConfigError)

    @classmethod
    def from_dict(cls, d, where="config"):
        """From a config document (:meth:`sections`)."""
        return cls.from_sections(cls.sections(d, where))

def _relax_options(mapping):
    try:
        return from_mapping(RelaxOptions, mapping)
    except OptionError as exc:
        raise ConfigError(str(exc)) from None


def load_config_file(path):
    """Read a run configuration (TOML or JSON) into a dict of keys."""
    try:
        return read_config(path)
    except OptionError as exc:
        raise ConfigError(str(exc)) from None


# ---------------------------------------------------------------------------
@dataclass
class Prepared:
    config: RunConfig
    vertices: np.ndarray
    faces: np.ndarray
    defects: Defects | None
    defect_vertices: np.ndarray | None
    fingerprint: str
    meta: dict = field(default_factory=dict)
    coarse: object = None       # CoarseStart of a coarse-to-fine run


def _subdivisions(start, target):
    """How many 1 -> 4 subdivisions take ``start`` vertices to ``target`` (>= 1), or None if none do."""
    k = 1
    while refined_vertex_count(start, k) < target:
        k += 1
    return k if refined_vertex_count(start, k) == target else None


def _coarse_levels(prep: Prepared, config: RunConfig) -> Prepared:
    """The coarse levels of a coarse-to-fine run: ``prep`` with the fine level's start mesh."""
    from ..optimize import coarse_to_fine

    t = time.perf_counter()
    cs = coarse_to_fine(prep.vertices, prep.faces, prep.defects, prep.defect_vertices, config.params,
                        config.options(), levels=_subdivisions(config.start_vertices, config.vertices))
    for lv in cs.levels:
        log.info("coarse level %d vertices: %s, %d iterations, E = %.10g, force density %.3g (%.1f s)",
                 lv["vertices"], lv["status"], lv["iterations"], lv["E"], lv["gnorm"], lv["seconds"])
    meta = dict(prep.meta, coarse_to_fine={"levels": cs.levels, "seconds": time.perf_counter() - t,
                                           "stopped": cs.stopped, "fine_vertices": int(len(cs.vertices))})
    return replace(prep, vertices=cs.vertices, faces=cs.faces, defect_vertices=cs.defect_vertices, meta=meta,
                   coarse=cs)


def _fingerprint(vertices, faces, defect_vertices, config: RunConfig):
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, np.int64).tobytes())
    if defect_vertices is not None:
        h.update(np.ascontiguousarray(defect_vertices, np.int64).tobytes())
    physics = {k: getattr(config, k) for k in ("r", "gamma", "upsilon", "pi", "core")}
    if config.start_vertices:     # coarse to fine: the start mesh is the template's coarse one
        physics["levels_to"] = config.vertices
    h.update(json.dumps(physics, sort_keys=True).encode())
    return h.hexdigest()[:16]


def _check_writable(folder: Path):
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ConfigError(f"output folder {folder} is not writable: {exc}") from None


def prepare_run(config: RunConfig, resume=False) -> Prepared:
    """Build the initial mesh and defects and check the folder; no relaxation yet.

    Raises
    ------
    ConfigError, relax.mesh.MeshError, relax.mesh.defects.DefectError
    """
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output path {out} exists and is not a folder")
    if config.shape is not None:
        from shapes.templates import make_template

        t = make_template(config.shape, n_vertices=config.start_vertices or config.vertices, core=config.core)
        v, f, defects, dv = t.arrays()
        meta = {"template": t.meta}
    else:
        d = read_droplet(config.mesh, config.defects, core=config.core)
        v, f = d.vertices, np.array(d.mesh.faces)
        defects, dv = d.defects, d.defect_vertices
        meta = {"mesh": str(config.mesh), "flipped": bool(d.mesh.flipped)}
    fp = _fingerprint(v, f, dv, config)
    _check_writable(out)
    ck = out / "checkpoint.npz"
    cfg_path = out / "config.json"
    if resume:
        if not ck.exists() and not previous_path(ck).exists() and not (out / "summary.json").exists():
            raise ConfigError(f"nothing to resume in {out}: no checkpoint.npz")
        if cfg_path.exists():
            saved = json.loads(cfg_path.read_text())
            if saved.get("fingerprint") != fp:
                raise ConfigError(
                    f"the checkpoint in {out} is from a different mesh or parameters "
                    f"(fingerprint {saved.get('fingerprint')} != {fp}); refusing to resume")
            if saved.get("coarse_to_fine"):       # the coarse levels ran before the interruption
                meta["coarse_to_fine"] = saved["coarse_to_fine"]
    else:
        if ck.exists() or (out / "summary.json").exists() or cfg_path.exists():
            raise ConfigError(f"{out} already holds a run; use resume to continue it or choose another folder")
    return Prepared(config, v, f, defects, dv, fp, meta)


# ---------------------------------------------------------------------------
def _load_checkpoint(path: Path, fingerprint: str):
    """The newest readable checkpoint of the run (a damaged newest one: a warning and the previous one)."""
    try:
        return load_latest_checkpoint(path, fingerprint)[0]
    except CheckpointError as exc:
        raise ConfigError(str(exc)) from None


def _summary(prep: Prepared, res, extra=None):
    cfg = prep.config
    term_keys = ("E_W", "E_H", "E_C", "E_S", "E_G")
    s = {
        "parameters": {k: getattr(cfg, k) for k in ("r", "gamma", "upsilon", "pi", "core")},
        "units": "lengths in R = (3V/4 pi)^(1/3) (the droplet is scaled to R = 1); energies in kappa; "
                 "E_H signed; force density (gradient_norm) in kappa / R^3, the normal force per area after "
                 "pressure, net force and torque are removed; Hessian eigenvalues in kappa / R^4 (area metric)",
        "source": prep.meta,
        "config": cfg.as_dict(),
        "provenance": provenance(),
        "status": res.status,
        "message": res.message,
        "success": res.success,
        "initial": {**{k: res.initial[k] for k in term_keys}, "E": res.initial["E"], "Phi": res.initial["Phi"]},
        "final": {**{k: res.final[k] for k in term_keys}, "E": res.final["E"], "Phi": res.final["Phi"]},
        "Phi": res.final["Phi"],
        "volume_error": res.volume_error,
        "gradient_norm": res.gnorm,
        "iterations": res.nit,
        "evaluations": res.nfev,
        "seconds": res.seconds,
        "stability": res.stability,
        "saddles": res.saddles,
        "upkeep": res.upkeep,
        "work": res.work,
        "descriptors": {"initial": res.initial["descriptors"], "final": res.final["descriptors"]},
        "family": {"initial": res.initial["family"], "final": res.final["family"]},
        "vertices": {"initial": int(prep.meta.get("coarse_to_fine", {}).get("fine_vertices", len(prep.vertices))),
                     "final": int(len(res.x))},
        "z_wall": res.final["z_top"],
    }
    if extra:
        s.update(extra)
    return s


def _write_outputs(prep: Prepared, res, out: Path, fields_fn):
    v, f = res.x, res.faces
    # raw binary, like the run's snapshots of the same mesh beside it (zlib, a third of the size, took 0.13 s
    # at 40,962 vertices and seconds at 655,362; the folder already holds tens of raw frames)
    write_vtu(out / "final.vtu", v, f, fields_fn(v, f, res.defect_vertices, stress=res.stress), overwrite=True,
              compress=False)
    png = None
    if prep.config.render:
        try:
            from ..viz.render import render_field

            H = geo.mean_curvature(v, f)
            render_field(out / "final.png", v, f, H, label="H (1/R)",
                         title=f"{prep.config.shape or Path(prep.config.mesh).stem}: {res.status}",
                         cmap="coolwarm", overwrite=True)
            png = "final.png"
        except Exception as exc:  # rendering must not lose a run
            log.warning("could not render final.png: %s", exc)
    write_json(out / "summary.json", _summary(prep, res, {"outputs": {"vtu": "final.vtu", "png": png,
                                                                     "trajectory": "trajectory.pvd"}}),
               overwrite=True)


def run_relaxation(config: RunConfig, resume=False, stop_after=None, handle_signals=True):
    """Run (or resume) a relaxation into ``config.out``.

    Parameters
    ----------
    config : RunConfig
    resume : bool
        Continue the run in ``config.out`` from its checkpoint.
    stop_after : int, optional
        Stop (as if interrupted) after this many iterations: for tests.
    handle_signals : bool
        Turn SIGINT/SIGTERM into a checkpoint and a clean stop.

    Returns
    -------
    (RelaxResult, dict)
        The result and the summary written to ``summary.json``.
    """
    prep = prepare_run(config, resume=resume)
    out = Path(config.out)
    (out / "snapshots").mkdir(exist_ok=True)
    ck = out / "checkpoint.npz"
    state = None
    if resume:
        if ck.exists() or previous_path(ck).exists():
            state = _load_checkpoint(ck, prep.fingerprint)
            log.info("resuming %s at iteration %d", out, state["meta"].get("control", state["meta"]).get("nit"))
        else:
            log.info("%s already finished; recomputing its summary from scratch is not needed", out)
            return None, json.loads((out / "summary.json").read_text())
    else:
        if config.start_vertices:
            # the coarse levels (seconds) run before anything is written: an interrupted one leaves the
            # folder free for a new start; the fine level is the run (checkpoints, snapshots, resume)
            prep = _coarse_levels(prep, config)
        write_json(out / "config.json", {"format": 2, **config.as_dict(), "fingerprint": prep.fingerprint,
                                         "provenance": provenance(),
                                         **({"coarse_to_fine": prep.meta["coarse_to_fine"]}
                                            if "coarse_to_fine" in prep.meta else {})})

    from ..viz.fields import surface_fields
    from ..stress.poisson import solve_stress

    def fields_fn(v, f, dv, stress=None):
        st = stress    # the final shape's solution from its record: no second solve
        if st is None and prep.defects is not None and dv is not None:
            try:
                st = solve_stress(v, f, prep.defects, dv)
            except Exception as exc:  # pragma: no cover - output only
                log.warning("stress fields not written: %s", exc)
        return surface_fields(v, f, st, dv, prep.defects)

    from .snapshots import Snapshots

    snaps = Snapshots(out, prep.defects, movie_frames=config.movie_frames, max_iter=config.relax.max_iter,
                      snapshot_every=config.snapshot_every, resume=resume, stress_frames=config.upsilon != 0)
    if not resume:
        snaps.first(prep.vertices, prep.faces, prep.defect_vertices)
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True
        log.warning("signal %d: writing a checkpoint and stopping", signum)

    old = {}
    if handle_signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, on_signal)
    last_progress = [time.monotonic()]

    def callback(info):
        it = info["iteration"]
        now = time.monotonic()
        if now - last_progress[0] >= config.progress_seconds:
            last_progress[0] = now
            log.info("iter %6d  E = %.10g  force density = %.3g  (%.0f s)", it, info["energy"], info["gnorm"],
                     info["seconds"])
        want_stop = stop["flag"] or (stop_after is not None and it >= stop_after)
        snaps(info)
        if want_stop or (it > 0 and it % config.checkpoint_every == 0):
            save_checkpoint(ck, info["checkpoint"](), prep.fingerprint)
        return want_stop

    try:
        if prep.coarse is not None and prep.coarse.stopped:
            res = prep.coarse.result      # a coarse level ended the run (not stationary): its outcome
        else:
            res = relax_droplet(prep.vertices, prep.faces, prep.defects, prep.defect_vertices, config.params,
                                config.options(), state=state, callback=callback,
                                modes=None if prep.coarse is None else prep.coarse.modes,
                                metric=None if prep.coarse is None or state is not None else prep.coarse.metric)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    if stop["flag"] and res.status != "interrupted":
        log.warning("the run had ended (%s) before the stop request took effect; its outputs are complete",
                    res.status)
    snaps.last(res)
    _write_outputs(prep, res, out, fields_fn)
    if res.status != "interrupted" and ck.exists():
        os.replace(ck, out / "checkpoint.final.npz")
        previous_path(ck).unlink(missing_ok=True)
    return res, json.loads((out / "summary.json").read_text())
