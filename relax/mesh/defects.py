"""Topological defects: disclinations and screening sinks.

A defect set is a list of point charges.  Charge ``a`` carries

    s_a(Phi) = (pi / 3) * q[a] + q_off[a] * Phi

so that a disclination of coordination z has ``q = 6 - z``, ``q_off = -1``
and a screening sink has ``q = 0``, ``q_off > 0`` (the authors' convention,
their file's ``q`` and ``qOff`` columns).  Gauss–Bonnet needs the total charge
to be ``4 pi`` for every flux ``Phi``:

    sum (pi/3) q = 4 pi      and      sum q_off = 0.

Each charge may carry a core size ``core`` (Gaussian standard deviation, in
units of the droplet radius R); ``core = 0`` is a point charge.

Two file formats are read:

- the authors' ``def_faces.tmp``: six header lines, then whitespace-separated
  rows ``x y z q qOff core_ratio``;
- ours, a CSV with the header ``x,y,z,q,q_off,core`` (``#`` comment lines
  allowed), written by :func:`write_defects`.
"""
from __future__ import annotations

import csv
import io as _io
import logging
import os
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Defects", "DefectError", "read_defects", "write_defects", "snap_to_vertices", "resnap_sinks",
           "core_size_field", "CORE_REACH"]

log = logging.getLogger(__name__)

_COLUMNS = ("x", "y", "z", "q", "q_off", "core")


class DefectError(ValueError):
    """Invalid defect layout or defect file."""


@dataclass(frozen=True, eq=False)
class Defects:
    """A set of disclinations and sinks.

    Parameters
    ----------
    positions : (k, 3) float64
        Reference positions; only their directions from the mesh centroid
        matter when snapping.
    q : (k,) float64
        Topological charge in units of pi/3 (1 for a fivefold disclination).
    q_off : (k,) float64
        Coefficient of the screening flux Phi.
    core : (k,) float64
        Gaussian core size in units of R (0 for a point charge).
    check : bool
        Verify the Gauss–Bonnet charge sums (default True).
    """

    positions: np.ndarray
    q: np.ndarray
    q_off: np.ndarray
    core: np.ndarray
    check: bool = True
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        p = np.ascontiguousarray(np.asarray(self.positions, dtype=np.float64))
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise DefectError(f"defect positions must have shape (k, 3) with k >= 1, got {p.shape}")
        k = len(p)
        arrs = {}
        for name in ("q", "q_off", "core"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim == 0:
                a = np.full(k, float(a))
            if a.shape != (k,):
                raise DefectError(f"defect column {name!r} has shape {a.shape}, expected ({k},)")
            arrs[name] = np.ascontiguousarray(a)
        for name, a in [("positions", p)] + list(arrs.items()):
            bad = np.flatnonzero(~np.all(np.isfinite(a.reshape(k, -1)), axis=1))
            if bad.size:
                raise DefectError(f"non-finite {name} for defect {bad[0]}")
        if (arrs["core"] < 0).any():
            raise DefectError(f"negative core size for defect {int(np.flatnonzero(arrs['core'] < 0)[0])}")
        if self.check:
            tq = np.pi / 3.0 * arrs["q"].sum()
            if abs(tq - 4.0 * np.pi) > 1e-6 * 4.0 * np.pi:
                raise DefectError(
                    f"total disclination charge is {tq:.6g} (sum q = {arrs['q'].sum():.6g}), "
                    f"Gauss–Bonnet needs 4 pi = {4 * np.pi:.6g} (sum q = 12)"
                )
            to = arrs["q_off"].sum()
            if abs(to) > 1e-6 * max(1.0, np.abs(arrs["q_off"]).sum()):
                raise DefectError(
                    f"screening coefficients q_off sum to {to:.6g}; they must sum to 0 "
                    "so that the total charge stays 4 pi for every flux Phi"
                )
        object.__setattr__(self, "positions", p)
        for name, a in arrs.items():
            object.__setattr__(self, name, a)

    def __len__(self):
        return len(self.positions)

    def charges(self, phi):
        """Charge of each defect at flux ``phi``, (k,) float64."""
        return np.pi / 3.0 * self.q + self.q_off * float(phi)

    def with_core(self, core) -> "Defects":
        """Same layout, every core set to ``core`` (units of R)."""
        return Defects(self.positions, self.q, self.q_off, np.full(len(self), float(core)),
                       check=self.check, meta=dict(self.meta))


def snap_to_vertices(positions, vertices, center=None):
    """Index of the mesh vertex nearest in direction to each position.

    Parameters
    ----------
    positions : (k, 3) float64
    vertices : (n, 3) float64
    center : (3,) float64, optional
        Origin of the directions; default the vertex centroid.

    Returns
    -------
    (k,) int64
        Exact ties (to 1e-12 in the cosine) go to the lowest vertex index.
    """
    v = np.asarray(vertices, dtype=np.float64)
    c = v.mean(axis=0) if center is None else np.asarray(center, dtype=np.float64)
    d = v - c
    d /= np.linalg.norm(d, axis=1)[:, None]
    p = np.asarray(positions, dtype=np.float64) - c
    p /= np.linalg.norm(p, axis=1)[:, None]
    # round before argmax so that exact ties (a sink equidistant from three
    # vertices of a symmetric mesh) go to the lowest index, not to round-off
    cos = np.round(p @ d.T, 12)
    return np.argmax(cos, axis=1).astype(np.int64)


def _parse_rows(rows, source):
    data = []
    for lineno, row in rows:
        if len(row) != 6:
            raise DefectError(f"{source}, line {lineno}: expected 6 columns (x y z q q_off core), got {len(row)}")
        try:
            data.append([float(x) for x in row])
        except ValueError:
            raise DefectError(f"{source}, line {lineno}: not a number in {row!r}") from None
    if not data:
        raise DefectError(f"{source}: no defect rows")
    a = np.array(data)
    return Defects(a[:, :3], a[:, 3], a[:, 4], a[:, 5], meta={"source": str(source)})


def read_defects(path, fmt=None):
    """Read a defect file.

    Parameters
    ----------
    path : str or path-like
    fmt : {"authors", "csv"}, optional
        Guessed from the content when omitted: a first line starting with
        ``$`` means the authors' format.

    Returns
    -------
    Defects
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise DefectError(f"defect file not found: {path}")
    with open(path) as fh:
        text = fh.read()
    lines = text.splitlines()
    if fmt is None:
        fmt = "authors" if lines and lines[0].lstrip().startswith("$") else "csv"
    if fmt == "authors":
        if len(lines) < 7:
            raise DefectError(f"{path}: the authors' format has 6 header lines then rows; file too short")
        rows = [(i + 1, ln.split()) for i, ln in enumerate(lines) if i >= 6 and ln.strip()]
        d = _parse_rows(rows, path)
        try:
            declared = int(lines[3].strip())
        except ValueError:
            declared = None
        if declared is not None and declared != len(d):
            raise DefectError(f"{path}: header declares {declared} defects, file has {len(d)} rows")
        return d
    if fmt == "csv":
        body = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
        if not body:
            raise DefectError(f"{path}: empty defect file")
        header = [h.strip() for h in body[0][1].split(",")]
        if tuple(header) != _COLUMNS:
            raise DefectError(f"{path}: header must be {','.join(_COLUMNS)}, got {body[0][1]!r}")
        rows = [(i, next(csv.reader(_io.StringIO(ln)))) for i, ln in body[1:]]
        return _parse_rows(rows, path)
    raise DefectError(f"unknown defect file format {fmt!r} (use 'authors' or 'csv')")


def write_defects(path, defects: Defects):
    """Write ``defects`` in our CSV format (refuses to overwrite)."""
    path = os.fspath(path)
    a = np.column_stack([defects.positions, defects.q, defects.q_off, defects.core])
    with open(path, "x") as fh:
        fh.write("# droplet-relax defect file: charge = (pi/3) q + q_off * Phi; core in units of R\n")
        fh.write(",".join(_COLUMNS) + "\n")
        for row in a:
            fh.write(",".join(repr(float(x)) for x in row) + "\n")


def resnap_sinks(defects, vertices, faces, defect_vertices):
    """Defect vertices with every sink (``q == 0``) moved to the vertex nearest its nominal direction.

    Directions are taken from the volume centroid of the mesh.  Disclinations keep their vertices;
    if a sink would land on a vertex that another defect holds, the input is returned unchanged.
    After a refinement the sinks, snapped on a coarser mesh up to half an edge from where the model
    puts them, go back to their nominal points (the disclinations carry their cones and stay).

    Parameters
    ----------
    defects : Defects
    vertices : (n, 3) float64
    faces : (m, 3) int64
    defect_vertices : (k,) int64

    Returns
    -------
    (k,) int64
    """
    dv = np.asarray(defect_vertices, dtype=np.int64)
    sinks = np.flatnonzero(np.asarray(defects.q) == 0)
    if sinks.size == 0:
        return dv
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    tv = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    centre = (tv @ (a + b + c)) / (4.0 * tv.sum())
    out = dv.copy()
    out[sinks] = snap_to_vertices(np.asarray(defects.positions)[sinks], V, center=centre)
    if len(np.unique(out)) < len(out):
        log.warning("re-snapping the sinks would put two defects on one vertex; sinks left where they were")
        return dv
    return out


#: a defect's Gaussian core is resolved when every edge within CORE_REACH core radii of it is at most
#: ``core_edge`` core radii long (the option of :func:`core_size_field`)
CORE_REACH = 2.0


#: beyond the core, the longest edge allowed grows by this much per unit distance (a gentle grading:
#: abrupt size jumps make the discrete energy stiff against smooth modes across the jump)
CORE_GRADING = 1.0


def core_size_field(defects, core_edge, reach=CORE_REACH, grading=CORE_GRADING):
    """A size field for :func:`relax.mesh.refine.refine_adaptive` that resolves the defect cores.

    Edges within ``reach x core`` (Euclidean, R) of a defect with a core (``core > 0``) may be at
    most ``core_edge x core`` long, and farther out at most that plus ``grading`` times the extra
    distance (the mesh coarsens gradually away from the core); point charges (``core == 0``) add
    nothing.

    Parameters
    ----------
    defects : Defects
    core_edge : float
        Longest edge near a core, in units of the core size (0: no size field).

    Returns
    -------
    callable or None
        ``max_length(V, defect_vertices) -> (n,) float64`` (R; ``inf`` away from the cores), or
        None when nothing is to be resolved.
    """
    core = np.asarray(defects.core, dtype=np.float64)
    if not core_edge > 0 or not np.any(core > 0):
        return None
    has = np.flatnonzero(core > 0)

    def max_length(V, defect_vertices):
        from scipy.spatial import cKDTree

        V = np.asarray(V, dtype=np.float64)
        out = np.full(len(V), np.inf)
        dv = np.asarray(defect_vertices, dtype=np.int64)
        tree = cKDTree(V)
        for k in has:
            h0 = core_edge * core[k]
            r_in = reach * core[k]
            # beyond r_in the ramp reaches the mesh's own scale at a distance no edge there exceeds
            r_out = r_in + max(1.0, 0.0) / grading if grading > 0 else r_in
            near = np.asarray(tree.query_ball_point(V[dv[k]], r_out), dtype=np.int64)
            if near.size == 0:
                continue
            d = np.linalg.norm(V[near] - V[dv[k]], axis=1)
            np.minimum.at(out, near, h0 + grading * np.maximum(d - r_in, 0.0))
        return out

    return max_length
