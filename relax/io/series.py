"""Series of shapes on disk: a run's trajectory, a continuation branch.

The format (written by :mod:`relax.workflows.snapshots`, and by anything that writes a branch):
``<name>.pvd`` lists the frames (``timestep`` = step, ``file`` = a ``.vtu`` with point data
``H`` and ``sigma2``); ``<name>.csv`` beside it, the columns :data:`SERIES_COLUMNS` (``step,
parameter, value, E, status``), describes each step.  Without the CSV, a frame's VTK field data
``step``, ``value``, ``E`` are used when it has them (as VTK and pyvista write them; parameter
and status are then unnamed), else the ``timestep`` alone.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .meshio_io import read_pvd, read_vtu

__all__ = ["Frame", "read_series", "read_series_csv", "series_csv", "csv_float", "csv_cell", "csv_line", "SERIES_COLUMNS"]

#: columns of a series' sidecar CSV: the step (an integer, the PVD's timestep), the name of the
#: parameter that moves along the series and its value, the energy (kappa), a status word
SERIES_COLUMNS = ("step", "parameter", "value", "E", "status")


def series_csv(rows):
    """The sidecar CSV text of ``rows`` (dicts over :data:`SERIES_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SERIES_COLUMNS)
    for r in rows:
        w.writerow([int(float(r["step"])), r["parameter"], repr(float(r["value"])), repr(float(r["E"])), r["status"]])
    return buf.getvalue()


def read_series_csv(path):
    """Rows of a sidecar CSV as a list of dicts of strings (columns checked)."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if not set(SERIES_COLUMNS) <= set(reader.fieldnames or ()):
            raise ValueError(f"{path}: needs the columns {list(SERIES_COLUMNS)}, has {reader.fieldnames}")
        return list(reader)


@dataclass
class Frame:
    """One step of a series: where its mesh is and what to title it with."""

    step: int
    file: Path
    parameter: str = ""
    value: float = math.nan
    E: float = math.nan
    status: str = ""

    def load(self):
        """``(vertices (n, 3), faces (m, 3), point_data dict)`` of the frame's mesh."""
        v, f, pdata, _ = read_vtu(self.file)
        return v, f, pdata


def csv_cell(v):
    """One CSV cell of our tables: floats as ``repr`` (they read back exactly), booleans as 0/1."""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def csv_line(values):
    """One CSV line (``\\n``-terminated) of :func:`csv_cell` cells."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([csv_cell(v) for v in values])
    return buf.getvalue()


def csv_float(x):
    """A CSV cell as a float (NaN when empty or not a number)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _field(fd, key):
    a = fd.get(key)
    return float(np.asarray(a).ravel()[0]) if a is not None and np.asarray(a).size else math.nan


def read_series(pvd):
    """The frames of a series, in the collection's order.

    Parameters
    ----------
    pvd : path
        The ``.pvd`` collection; its sidecar is the ``.csv`` of the same stem.

    Returns
    -------
    list of Frame

    Raises
    ------
    ValueError
        No frames, a frame file missing, or a sidecar without the columns.
    """
    pvd = Path(pvd)
    entries = read_pvd(pvd)
    if not entries:
        raise ValueError(f"{pvd}: no data sets in the collection")
    missing = [p for _, p in entries if not p.is_file()]
    if missing:
        raise ValueError(f"{pvd}: frame file {missing[0]} is missing ({len(missing)} of {len(entries)})")
    side = pvd.with_suffix(".csv")
    rows = {int(float(r["step"])): r for r in read_series_csv(side)} if side.is_file() else {}
    frames = []
    for t, path in entries:
        step = int(round(t))
        r = rows.get(step)
        if r is not None:
            frames.append(Frame(step, path, r["parameter"], csv_float(r["value"]), csv_float(r["E"]), r["status"]))
        elif side.is_file():
            frames.append(Frame(step, path))
        else:
            fd = read_vtu(path)[3]
            frames.append(Frame(int(_field(fd, "step")) if math.isfinite(_field(fd, "step")) else step, path,
                                "", _field(fd, "value"), _field(fd, "E"), ""))
    return frames
