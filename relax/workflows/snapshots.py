"""Snapshots of a relaxation run: the frames of ``trajectory.pvd`` and of its movie.

Runs end in tens of iterations, so a fixed cadence leaves a movie without frames.  The shape is
written on a geometric schedule of iterations instead (:func:`schedule_ratio`: about
``movie_frames`` frames if the run used all of ``max_iter``, closer together early, when the
shape changes most; never more than ``snapshot_every`` iterations apart), at every phase event
(L-BFGS to Newton and back, a mesh upkeep: the faces change) and at the end.

A series folder (a run, or a continuation branch: the same format) holds

- ``<name>.pvd``: a ParaView collection; each ``DataSet`` has ``timestep`` = the step and
  ``file`` = its frame;
- the frames, ``.vtu`` with point data ``H`` (signed mean curvature, 1/R) and ``sigma2`` (sigma^2
  at the optimal flux, when the droplet has defects; at Upsilon = 0, where the stress is no part of
  the energy, on the last frame only: with the start record's, these solves were 3 s of a 12.7 s
  coarse-to-fine 40,962-vertex run);
- ``<name>.csv``: one row per frame, columns ``step, parameter, value, E, status`` (for a run:
  the iteration, ``force density``, its value in kappa/R^3, the energy in kappa, the phase
  ``lbfgs``/``newton`` and, on the last frame, the run's status).

:func:`relax.io.series.read_series` reads it back.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from ..io.meshio_io import atomic_write_text, read_pvd, write_pvd, write_vtu
from ..io.series import read_series_csv, series_csv
from ..mesh import geometry as geo

__all__ = ["Snapshots", "schedule_ratio"]

log = logging.getLogger(__name__)


def _same(a, b):
    """The same triangles: the same array, or equal ones (the run's first frame is written from the prepared
    mesh, the next from the relaxer's copy of it; a new stress solver for equal faces cost a factorisation,
    2.9 s at 163,842 vertices)."""
    return a is b or (a.shape == b.shape and np.array_equal(a, b))


def schedule_ratio(movie_frames, max_iter):
    """Growth factor q of the geometric schedule: frame k near iteration q^k, ``movie_frames`` of
    them up to ``max_iter`` (at least 1.05)."""
    return max(1.05, float(max_iter) ** (1.0 / max(int(movie_frames) - 1, 1)))


class Snapshots:
    """Writes the frames of one run into ``out`` (``snapshots/``, ``trajectory.pvd``, ``trajectory.csv``).

    Parameters
    ----------
    out : Path
        The run folder.
    defects : relax.mesh.defects.Defects or None
        For ``sigma2``.
    movie_frames : int
        Frames of the geometric schedule over ``max_iter`` iterations.
    max_iter : int
    snapshot_every : int
        Largest gap between two frames (iterations).
    resume : bool
        Continue the series already in ``out``.
    stress_frames : bool
        ``sigma2`` on every frame (default; the run's Upsilon > 0), else on the last frame only.
    """

    def __init__(self, out, defects, *, movie_frames, max_iter, snapshot_every, resume=False, stress_frames=True):
        self.out = Path(out)
        self.defects = defects
        self.stress_frames = bool(stress_frames)
        self.ratio = schedule_ratio(movie_frames, max_iter)
        self.every = int(snapshot_every)
        self.pvd = self.out / "trajectory.pvd"
        self.csv = self.out / "trajectory.csv"
        self.entries, self.rows = [], []
        self._solver = None
        self._phase = None
        self._faces = None
        if resume and self.pvd.exists():
            self.entries = [(t, p.relative_to(self.out).as_posix()) for t, p in read_pvd(self.pvd)]
            if self.csv.exists():
                self.rows = read_series_csv(self.csv)
        (self.out / "snapshots").mkdir(exist_ok=True)
        self.next = self._after(int(self.entries[-1][0]) if self.entries else -1)

    def _after(self, it):
        """The first iteration due after a frame at ``it``."""
        if it < 0:
            return 0
        return min(max(it + 1, math.ceil(it * self.ratio)), it + self.every)

    def _sigma2(self, P, faces, dv, stress):
        if stress is None:
            if self.defects is None or dv is None or not self.stress_frames:
                return None
            from ..stress.poisson import StressError, StressSolver

            try:
                if self._solver is None or not _same(self._solver[0], faces) or not np.array_equal(self._solver[1], dv):
                    self._solver = (faces, np.array(dv), StressSolver(P, faces, self.defects, dv))
                stress = self._solver[2].solve(P)
            except StressError as exc:     # a picture field: the run goes on without it
                log.warning("sigma2 not written for a snapshot: %s", exc)
                return None
        return np.asarray(stress.sigma, dtype=np.float64) ** 2

    def write(self, step, P, faces, dv, *, energy, gnorm, status, stress=None):
        """Write the frame of iteration ``step`` (once per step) and update the collection and CSV."""
        if self.entries and int(self.entries[-1][0]) == int(step):
            return False
        data = {"H": geo.mean_curvature(P, faces)}
        s2 = self._sigma2(P, faces, dv, stress)
        if s2 is not None:
            data["sigma2"] = s2
        name = f"snapshots/step_{int(step):06d}.vtu"
        write_vtu(self.out / name, P, faces, data, overwrite=True, compress=False)
        self.entries.append((int(step), name))
        self.rows.append({"step": int(step), "parameter": "force density", "value": float(gnorm),
                          "E": float(energy), "status": status})
        write_pvd(self.pvd, self.entries)
        atomic_write_text(self.csv, series_csv(self.rows), overwrite=True)
        self.next = self._after(int(step))
        return True

    def first(self, vertices, faces, dv, energy=math.nan):
        """The initial shape (step 0) of a new run."""
        self._faces = faces
        self.write(0, vertices, faces, dv, energy=energy, gnorm=math.nan, status="initial")

    def __call__(self, info):
        """The relaxer's callback ``info``: a frame when one is due or at a phase event."""
        it = int(info["iteration"])
        event = (self._phase is not None and info["phase"] != self._phase) or (
            self._faces is not None and info["faces"] is not self._faces)
        self._phase, self._faces = info["phase"], info["faces"]
        if it < self.next and not (event and it > 0):
            return False
        P = info["physical"]()
        if P is None:
            return False
        return self.write(it, P, info["faces"], info["defect_vertices"], energy=info["energy"], gnorm=info["gnorm"],
                          status=info["phase"])

    def last(self, res):
        """The final shape of ``res`` (a RelaxResult) as the last frame, titled with its status."""
        if self.rows and int(self.rows[0]["step"]) == 0 and not math.isfinite(float(self.rows[0]["E"])):
            self.rows[0]["E"] = float(res.initial["E"])     # known once the relaxer has recorded it
        if self.entries and int(self.entries[-1][0]) == int(res.nit):
            self.entries.pop()
            self.rows.pop()
        self.write(res.nit, res.x, res.faces, res.defect_vertices, energy=res.fun, gnorm=res.gnorm,
                   status=res.status, stress=res.stress)
