"""The relaxed phase diagram as plain data: what a validation sweep found at each grid point.

:func:`analyse` turns a sweep's rows (``results.csv``) and the fixed-template tables into a
:class:`RelaxedAnalysis`: every template's outcome at every point, the fixed-template winner, the
lowest certified minimum and its family, the agreement of the two, where resolution stops the
sweep and the error-bar check.  It reads no file, draws nothing and writes no prose.
:meth:`RelaxedAnalysis.save` / :func:`load_analysis` keep it as strict JSON (:mod:`relax.io.records`) (``analysis.json`` beside a
report); :mod:`relax.viz.diagrams` draws from it and :mod:`relax.workflows.prose` writes from it.

Definitions
-----------
- **family** of a relaxed shape: its shape class (the ``class`` column,
  :func:`relax.mesh.descriptors.classify_shape`) named by the template of that family
  (:data:`CLASS_FAMILY`: sphere-like -> sphere, icosahedral -> icosahedron, platelet -> platelet,
  anything else -> other).  A template whose certified minimum is of another family *changed
  family* (:attr:`Outcome.changed_family`), e.g. an icosahedron template relaxed into a sphere.
- **certified minimum**: a row with status ``minimum`` (λ_min > 0, resolved at both levels) and a
  finite extrapolated energy E (``E_extrapolated``) with its error bar ``E_error``.
- **lowest certified minimum** at a point: the lowest E among its certified minima (ties: template
  order), wherever it came from; *undecided* when a minimum of another family lies within the sum
  of the two error bars.
- **fixed-template winner**: the lowest of the unrelaxed templates by the fixed table given, or,
  without one, by the rows' own ``E_fixed`` (the templates at the sweep's coarse resolution).
- **agreement**: the lowest certified minimum is of the fixed-template winner's family, counted
  over the points that have a certified minimum.

Energies are dimensionless (units of κ), lengths in R, r = H0 R, Γ = γ/(κH0²).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from shapes.names import TEMPLATE_NAMES

from ..io.records import Record, number
from . import diagram as phase

__all__ = ["CLASS_FAMILY", "RUNAWAY", "Outcome", "Point", "Agreement", "RowRef", "Resolution", "Excess",
           "ErrorBars", "TimingCell", "Timings", "RelaxedAnalysis", "analyse", "load_analysis", "mean_edge_at",
           "conventions_coincide"]

SCHEMA = 1
#: Family (a template name, or "other") of each shape class of :func:`relax.mesh.descriptors.classify_shape`.
CLASS_FAMILY = {"sphere-like": "sphere", "icosahedral": "icosahedron", "platelet": "platelet", "other": "other"}
#: Statuses of runs that left their template's family or ran away.
RUNAWAY = ("left_family", "unbounded")
MINIMUM = "minimum"
CONFIG_KEYS = ("r", "gamma", "upsilon", "pi", "vertices", "max_vertices", "target", "templates")
ROW_KEYS = ("point", "r", "gamma", "template", "status", "class", "E_extrapolated", "E_error", "E_relaxed",
            "E_relaxed_fine", "E_fixed", "lambda_min", "H_edge", "vertices", "vertices_fine", "flags", "message")


def _nz(x: float) -> float:
    return x if math.isfinite(x) else 0.0


# ----------------------------------------------------------------------------
# the records
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome(Record):
    """How one template's run ended at one grid point (one results.csv row).

    ``E`` is the extrapolated energy (nan unless a minimum) with its error bar ``E_error``;
    ``E_relaxed`` / ``E_relaxed_fine`` the relaxed energies at the coarse and fine level;
    ``E_fixed`` the unrelaxed template at the sweep's coarse resolution; ``E_fixed_ref`` the
    unrelaxed template by the fixed table (``E_fixed`` when there is none).  ``H_edge``: largest
    per-edge |H| × edge at the decision; ``vertices`` / ``vertices_fine``: the two levels' sizes.
    """

    template: str
    status: str
    shape_class: str
    family: str
    E: float
    E_error: float
    E_relaxed: float
    E_relaxed_fine: float
    E_fixed: float
    E_fixed_ref: float
    lambda_min: float
    H_edge: float
    vertices: int
    vertices_fine: int
    flags: str
    message: str

    @property
    def certified(self) -> bool:
        """A certified minimum with a finite extrapolated energy."""
        return self.status == MINIMUM and math.isfinite(self.E)

    @property
    def changed_family(self) -> bool:
        """A certified minimum of another family than its template (e.g. sphere -> icosahedral)."""
        return self.certified and self.family != self.template


@dataclass(frozen=True)
class Point(Record):
    """One grid point: its outcomes (by template, in results.csv order) and what they add up to.

    ``minima`` maps each family with a certified minimum to the template whose minimum is that
    family's lowest; ``lowest`` is the template of the lowest certified minimum (None: none);
    ``verdict`` is "agree", "differ" (the lowest minimum's family is not the fixed winner) or
    "none" (no certified minimum).
    """

    point: int
    r: float
    gamma: float
    fixed_winner: str
    paper_winner: str
    outcomes: dict
    minima: dict
    lowest: Optional[str]
    decided: bool
    verdict: str
    complete: bool

    def lowest_outcome(self) -> Optional[Outcome]:
        """The lowest certified minimum, or None."""
        return None if self.lowest is None else self.outcomes[self.lowest]

    def minimum(self, family: str) -> Optional[Outcome]:
        """The lowest certified minimum of ``family`` here, or None."""
        t = self.minima.get(family)
        return None if t is None else self.outcomes[t]

    def transitions(self) -> list:
        """The outcomes whose template turned into a certified minimum of another family."""
        return [o for o in self.outcomes.values() if o.changed_family]

    NESTED = {"outcomes": ("dict", Outcome)}


@dataclass(frozen=True)
class Agreement(Record):
    """Points where the lowest certified minimum is (``agree``) or is not (``differ``) of the fixed
    winner's family, points without a certified minimum (``none``), and the fractions over the points
    with a minimum (``fraction``, nan when none has one) and over all points (``fraction_all``)."""

    agree: int
    differ: int
    none: int
    with_minimum: int
    points: int
    fraction: float
    fraction_all: float


@dataclass(frozen=True)
class RowRef(Record):
    """One row named by its point, template, H_edge at the decision and its largest level's vertices."""

    r: float
    gamma: float
    template: str
    H_edge: float
    vertices: int


@dataclass(frozen=True)
class Resolution(Record):
    """Where resolution stops the sweep, from the vertex budget and from the rows.

    A feature at the natural curvature radius 1/(2 H0) has |H| ≈ r (units of 1/R); a mesh resolves
    it when r × edge ≤ ``target``, so a uniform mesh at the budget (mean edge ``edge_budget``, R) does
    up to ``r_uniform``.  ``half_radius_at``: 1/(2r) at the largest grid r (R).  ``under_resolved``:
    the rows of that status; ``coarse_escapes``: rows that left their family or ran away with
    H_edge > target (on a mesh that did not resolve them); ``r_first_under_resolved`` /
    ``r_resolved_max``: smallest r of an under_resolved row, largest r of a minimum row (None: no such row).
    """

    edge_budget: float
    target: float
    r_uniform: float
    half_radius_at: float
    under_resolved: list
    r_first_under_resolved: Optional[float]
    coarse_escapes: list
    r_resolved_max: Optional[float]

    NESTED = {"under_resolved": ("list", RowRef), "coarse_escapes": ("list", RowRef)}


@dataclass(frozen=True)
class Excess(Record):
    """A minimum above the template it started from: ``excess`` = E − E_fixed_ref > ``E_error``."""

    r: float
    gamma: float
    template: str
    excess: float
    E_error: float


@dataclass(frozen=True)
class ErrorBars(Record):
    """The error-bar check: relaxation only lowers the energy, so in the continuum limit a minimum lies
    below its template; ``above`` lists the ``minima`` (rows of status minimum) that lie above it by
    more than their error bar.  ``fixed_resolved``: E_fixed_ref is a fixed table's (False: the rows'
    coarse E_fixed, so the check mixes two resolutions)."""

    minima: int
    above: list
    fixed_resolved: bool

    NESTED = {"above": ("list", Excess)}


@dataclass(frozen=True)
class TimingCell(Record):
    """Wall seconds of the tasks of one template at one r: median and max over Γ, and their count."""

    template: str
    r: float
    median: float
    max: float
    tasks: int


@dataclass(frozen=True)
class Timings(Record):
    """Per-task wall seconds by template and r (``cells``), and all tasks of timings.csv (count, seconds)."""

    cells: list
    tasks: int
    seconds: float

    NESTED = {"cells": ("list", TimingCell)}


@dataclass(frozen=True)
class RelaxedAnalysis(Record):
    """Everything a sweep's report and figures say, as data (module docstring).

    Attributes
    ----------
    config : dict
        The sweep's physics (``sweep.json``: r, gamma, upsilon, pi, vertices, max_vertices, target,
        core, templates, max_iter).
    points : list of Point
        In point order.
    statuses : dict
        Rows per status, most first (ties by name).
    rows : int
        Rows in results.csv.
    complete : bool
        Every point has every template.
    agreement, resolution, error_bars, timings
        :class:`Agreement`, :class:`Resolution`, :class:`ErrorBars`, :class:`Timings` (None: no timings).
    fixed_source : str
        What the fixed-template winner is taken from.
    tables : dict
        ``{"paper": table, "fixed": {"signed": table, "paper": table} or None, "boundaries": ... or None}``
        as :meth:`relax.tables.EnergyTable.as_dict` mappings: the paper's Table 1, the fixed tables of
        the winner, and those of the figure's dashed boundaries (our templates).
    boundary_label : str or None
        How the dashed boundaries are named.
    conventions_coincide : bool
        The two E_H conventions of the boundary tables give the same picture on this grid.
    wall_seconds : float or None
        Wall time of the sweep (s).
    """

    config: dict
    points: list
    statuses: dict
    rows: int
    complete: bool
    agreement: Agreement
    resolution: Resolution
    error_bars: ErrorBars
    fixed_source: str
    tables: dict
    boundary_label: Optional[str]
    conventions_coincide: bool
    timings: Optional[Timings]
    wall_seconds: Optional[float]
    schema: int = SCHEMA
    NESTED = {"points": ("list", Point), "agreement": ("one", Agreement), "resolution": ("one", Resolution),
              "error_bars": ("one", ErrorBars), "timings": ("one", Timings)}

    @property
    def has_fixed_table(self) -> bool:
        """The fixed-template winner comes from a fixed table (False: from the rows' coarse E_fixed)."""
        return self.tables["fixed"] is not None

    def table(self, which: str, convention: str = "signed"):
        """An :class:`relax.tables.EnergyTable` of ``tables``: which "paper" (the paper's Table 1),
        "fixed" or "boundaries" (None when absent)."""
        from ..tables.energy_tables import table_from_mapping

        t = self.tables.get(which)
        if t is None:
            return None
        return table_from_mapping(t if which == "paper" else t[convention])


def load_analysis(path) -> RelaxedAnalysis:
    """A :class:`RelaxedAnalysis` from an ``analysis.json`` (:meth:`RelaxedAnalysis.save`)."""
    return RelaxedAnalysis.load(path)


# ----------------------------------------------------------------------------
# the computation
# ----------------------------------------------------------------------------
def mean_edge_at(vertices: int) -> float:
    """Mean edge (R) of a uniform closed triangulation of the unit-R sphere with ``vertices`` vertices."""
    faces = 2 * int(vertices) - 4
    return math.sqrt(4.0 * (4.0 * math.pi / faces) / math.sqrt(3.0))


def conventions_coincide(tables, config=None, tol=0.01) -> bool:
    """True when the two E_H conventions of our templates give the same picture.

    Parameters
    ----------
    tables : dict or None
        ``{"signed": EnergyTable, "paper": EnergyTable}`` (None, or one convention only: True).
    config : dict, optional
        The sweep's grid (r, gamma, upsilon, pi).  Without it: the tables' entries agree to 1e-9.
        With it: the fixed-template winner is the same at every grid point and no pairwise boundary
        moves by more than ``tol`` of the Γ range shown (the panels would be indistinguishable).
    """
    if tables is None or "paper" not in tables or "signed" not in tables:
        return True
    a, b = tables["signed"].values, tables["paper"].values
    if np.all(np.abs(a - b) <= 1e-9 * np.maximum(1.0, np.abs(a))):
        return True
    if config is None:
        return False
    u, pi = config["upsilon"], config["pi"]
    rs, gs = np.asarray(config["r"], float), np.asarray(config["gamma"], float)
    R, G = np.meshgrid(rs, gs)
    if np.any(phase.lowest_shape(tables["signed"], R, G, u, pi) != phase.lowest_shape(tables["paper"], R, G, u, pi)):
        return False
    span = max(gs.max() - max(gs.min(), 0.0), 1e-12)
    r = np.geomspace(rs.min() / 1.5, rs.max() * 1.5, 400)
    for x, y in phase.PAIRS.values():
        g = phase.boundary_gamma(tables["signed"], x, y, r, u, pi)
        d = np.abs(g - phase.boundary_gamma(tables["paper"], x, y, r, u, pi))
        shown = (g >= 0) & (g <= gs.max() * 1.5)
        if np.any(d[shown] > tol * span):
            return False
    return True


def _check_input(config, rows, tables):
    missing = [k for k in CONFIG_KEYS if k not in config]
    if missing:
        raise ValueError(f"relaxed analysis: the sweep configuration lacks {', '.join(missing)}")
    for i, row in enumerate(rows):
        absent = [k for k in ROW_KEYS if k not in row]
        if absent:
            raise ValueError(f"relaxed analysis: row {i} lacks the column(s) {', '.join(absent)}")
        if row["template"] not in TEMPLATE_NAMES:
            raise ValueError(f"relaxed analysis: row {i} has template {row['template']!r}, not one of "
                             f"{', '.join(TEMPLATE_NAMES)}")
    if tables is not None and "signed" not in tables:
        raise ValueError("relaxed analysis: the fixed tables need a 'signed' convention")


def _outcome(row, E_ref) -> Outcome:
    return Outcome(template=row["template"], status=row["status"], shape_class=row["class"],
                   family=CLASS_FAMILY.get(row["class"], "other"), E=number(row["E_extrapolated"]),
                   E_error=number(row["E_error"]), E_relaxed=number(row["E_relaxed"]),
                   E_relaxed_fine=number(row["E_relaxed_fine"]), E_fixed=number(row["E_fixed"]), E_fixed_ref=E_ref,
                   lambda_min=number(row["lambda_min"]), H_edge=number(row["H_edge"]), vertices=int(number(row["vertices"])),
                   vertices_fine=int(number(row["vertices_fine"])), flags=row["flags"], message=row["message"])


def _point(p, rows, config, tables, paper) -> Point:
    """One grid point from its rows: outcomes, the two fixed winners, the minima, verdict."""
    from ..tables.energy_tables import SHAPES

    u, pi = config["upsilon"], config["pi"]
    r, g = number(rows[0]["r"]), number(rows[0]["gamma"])
    outcomes = {}
    for row in rows:
        t = row["template"]
        ref = (float(phase.energy(tables["signed"], t, np.array([r]), np.array([g]), u, pi)[0])
               if tables is not None else number(row["E_fixed"]))
        outcomes[t] = _outcome(row, ref)
    if tables is not None:
        fixed = SHAPES[int(phase.lowest_shape(tables["signed"], r, g, u, pi))]
    else:
        fixed = min(outcomes.values(), key=lambda o: o.E_fixed).template
    minima = {}
    for o in sorted((o for o in outcomes.values() if o.certified),
                    key=lambda o: (o.E, TEMPLATE_NAMES.index(o.template))):
        minima.setdefault(o.family, o.template)
    lowest = min(minima.values(), key=lambda t: outcomes[t].E) if minima else None
    decided = True
    if lowest is not None:
        lo = outcomes[lowest]
        for t in minima.values():
            o = outcomes[t]
            if t != lowest and o.E - lo.E <= _nz(o.E_error) + _nz(lo.E_error):
                decided = False
    verdict = "none" if lowest is None else ("agree" if outcomes[lowest].family == fixed else "differ")
    return Point(point=p, r=r, gamma=g, fixed_winner=fixed,
                 paper_winner=SHAPES[int(phase.lowest_shape(paper, r, g, u, pi))], outcomes=outcomes,
                 minima=minima, lowest=lowest, decided=decided, verdict=verdict,
                 complete=len(rows) == len(config["templates"]))


def _agreement(points) -> Agreement:
    n = {k: sum(p.verdict == k for p in points) for k in ("agree", "differ", "none")}
    with_min = n["agree"] + n["differ"]
    return Agreement(agree=n["agree"], differ=n["differ"], none=n["none"], with_minimum=with_min,
                     points=len(points), fraction=n["agree"] / with_min if with_min else math.nan,
                     fraction_all=n["agree"] / len(points) if points else math.nan)


def resolution_limit(config, rows) -> Resolution:
    """:class:`Resolution` of a sweep from its configuration (budget, target, grid) and its rows."""
    h = mean_edge_at(config["max_vertices"])
    target = config["target"]
    ur, esc = [], []
    for row in rows:
        item = RowRef(r=number(row["r"]), gamma=number(row["gamma"]), template=row["template"],
                      H_edge=number(row["H_edge"]),
                      vertices=int(max(number(row["vertices"]), number(row["vertices_fine"]))))
        if row["status"] == "under_resolved":
            ur.append(item)
        elif row["status"] in RUNAWAY and item.H_edge > target:
            esc.append(item)
    mins = [number(row["r"]) for row in rows if row["status"] == MINIMUM]
    return Resolution(edge_budget=h, target=target, r_uniform=target / h,
                      half_radius_at=1.0 / (2.0 * max(config["r"])), under_resolved=ur,
                      r_first_under_resolved=min((u.r for u in ur), default=None), coarse_escapes=esc,
                      r_resolved_max=max(mins, default=None))


def error_bars(points, fixed_resolved) -> ErrorBars:
    """:class:`ErrorBars`: the minima above their template's fixed energy by more than their error bar."""
    above, n = [], 0
    for p in points:
        for o in p.outcomes.values():
            if o.status != MINIMUM:
                continue
            n += 1
            if math.isfinite(o.E_fixed_ref) and o.E - o.E_fixed_ref > _nz(o.E_error):
                above.append(Excess(r=p.r, gamma=p.gamma, template=o.template, excess=o.E - o.E_fixed_ref,
                                    E_error=o.E_error))
    return ErrorBars(minima=n, above=above, fixed_resolved=fixed_resolved)


def _timings(points, config, seconds) -> Optional[Timings]:
    if not seconds:
        return None
    by = {}
    for p in points:
        for t in p.outcomes:
            if (p.point, t) in seconds:
                by.setdefault((t, p.r), []).append(seconds[(p.point, t)])
    cells = [TimingCell(template=t, r=r, median=float(np.median(v)), max=float(max(v)), tasks=len(v))
             for t in config["templates"] for r in sorted(set(config["r"])) if (v := by.get((t, r)))]
    return Timings(cells=cells, tasks=len(seconds), seconds=float(sum(seconds.values())))


def analyse(config: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], tables=None, fixed_label=None,
            boundary_tables=None, boundary_label=None, timings=None, wall_seconds=None) -> RelaxedAnalysis:
    """The :class:`RelaxedAnalysis` of a sweep.

    Parameters
    ----------
    config : mapping
        The sweep's physics (``sweep.json``): r, gamma (lists), upsilon, pi, vertices, max_vertices,
        target, templates (and core, max_iter, quoted by the report).
    rows : sequence of mapping
        results.csv rows (strings or numbers; the columns of :data:`ROW_KEYS` at least).
    tables : dict, optional
        ``{"signed": EnergyTable, "paper": EnergyTable}``: the fixed tables of the winner and of
        ``E_fixed_ref``; default: the rows' own ``E_fixed``.
    fixed_label : str, optional
        How ``tables`` are named (default: the signed table's name).
    boundary_tables : dict, optional
        The tables of the figure's dashed boundaries (default: ``tables``).
    boundary_label : str, optional
        Their name (default: ``fixed_label``).
    timings : dict, optional
        ``{(point, template): wall seconds}`` of the tasks (timings.csv).
    wall_seconds : float, optional
        The sweep's wall time (s).

    Raises
    ------
    ValueError
        A configuration key or a row column is missing, or a row names an unknown template.
    """
    from ..tables.energy_tables import paper_table

    _check_input(config, rows, tables)
    config = json.loads(json.dumps(dict(config)))
    if tables is not None:
        fixed_source = fixed_label or tables["signed"].name
    else:
        fixed_source = f"the sweep's own templates at {config['vertices']} vertices (E_fixed of the rows)"
    boundary_tables = tables if boundary_tables is None else boundary_tables
    paper = paper_table()
    by_point = {}
    for row in rows:
        by_point.setdefault(int(number(row["point"])), []).append(row)
    points = [_point(p, by_point[p], config, tables, paper) for p in sorted(by_point)]
    counts = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    as_dicts = (lambda ts: None if ts is None else {k: t.as_dict() for k, t in ts.items()})
    return RelaxedAnalysis(
        config=config, points=points, statuses=dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
        rows=len(rows), agreement=_agreement(points), resolution=resolution_limit(config, rows),
        error_bars=error_bars(points, tables is not None),
        complete=len(points) == len(config["r"]) * len(config["gamma"]) and all(p.complete for p in points),
        fixed_source=fixed_source,
        tables={"paper": paper.as_dict(), "fixed": as_dicts(tables), "boundaries": as_dicts(boundary_tables)},
        boundary_label=(boundary_label or fixed_source) if boundary_tables is not None else None,
        conventions_coincide=conventions_coincide(boundary_tables, config),
        timings=_timings(points, config, timings), wall_seconds=None if wall_seconds is None else float(wall_seconds))
