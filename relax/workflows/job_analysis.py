"""The main job's analysis as plain data (``analysis.json`` beside its report.md).

:class:`JobAnalysis` holds every number the main job's report quotes: Table 1 beside the paper's
(:func:`table1_rows`), the fixed-template facts (faceting windows, r_peak, Δγ), each sweep's
:class:`relax.phase.relaxed.RelaxedAnalysis` with its wall time, the paper's working point, the
stage times.  :mod:`relax.workflows.job_prose` writes the report from it alone.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from shapes.names import TEMPLATE_NAMES

from ..io.records import Record
from ..phase.relaxed import RelaxedAnalysis

__all__ = ["TABLE1_TERMS", "SweepRun", "PaperPoint", "JobAnalysis", "table1_rows", "table1_data", "load_job_analysis",
           "cooling_studies"]

SCHEMA = 1
#: Rows of the Table 1 comparison: (label, key in a table1.json row, the paper's term).
TABLE1_TERMS = (("E_W", "E_W", "E_W"), ("E_H (signed)", "E_H_signed", "E_H"), ("E_H (paper, Σ|H|A)", "E_H_paper", "E_H"),
                ("E_C", "E_C", "E_C"), ("E_S", "E_S", "E_S"), ("E_G", "E_G", "E_G"))


def table1_rows(doc, paper):
    """Table 1 of our templates (and the authors' meshes) beside the paper's, one dict per shape and term.

    Parameters
    ----------
    doc : dict
        ``table1.json``: ``vertices``, ``ours`` {shape: row}, ``authors`` {shape: row} (may be empty).
    paper : relax.tables.EnergyTable
        The paper's Table 1.

    Returns
    -------
    list of dict
        ``term`` (label), ``shape``, ``paper``, ``ours``, ``diff_percent`` (100 (ours − paper)/paper),
        ``authors`` (None where there is no authors' mesh).
    """
    rows = []
    for shape in TEMPLATE_NAMES:
        for label, key, term in TABLE1_TERMS:
            ref, ours = paper.get(shape, term), doc["ours"][shape][key]
            rows.append({"term": label, "shape": shape, "paper": ref, "ours": ours,
                         "diff_percent": 100 * (ours - ref) / ref, "authors": doc["authors"].get(shape, {}).get(key)})
    return rows


def table1_data(doc, paper):
    """:attr:`JobAnalysis.table1`: ``table1.json``'s ``doc`` with its :func:`table1_rows` and ``eh_gap``, the
    largest |E_H signed − E_H paper| over our templates."""
    ours = doc["ours"]
    return dict(doc, rows=table1_rows(doc, paper),
                eh_gap=max(abs(ours[n]["E_H_signed"] - ours[n]["E_H_paper"]) for n in ours))


@dataclass(frozen=True)
class SweepRun(Record):
    """One sweep of the job: its folder (relative to the job's), wall time (s), rows computed by this
    call, and its analysis."""

    folder: str
    wall: float
    computed: int
    analysis: RelaxedAnalysis
    NESTED = {"analysis": ("one", RelaxedAnalysis)}


@dataclass(frozen=True)
class PaperPoint(Record):
    """The paper's working point: ``parameters`` (r, gamma, upsilon, pi), the sweep (a key of
    :attr:`JobAnalysis.sweeps`) and point index that hold it, and the templates rendered there."""

    parameters: dict
    sweep: str
    point: int
    renders: list


@dataclass(frozen=True)
class JobAnalysis(Record):
    """Everything the main job's report.md says, as data.

    Attributes
    ----------
    out : str
        The job's folder as given on the command line.
    quick : bool
        The quick job's settings.
    settings : dict
        :class:`relax.workflows.reproduce.JobSettings` as a dict.
    seconds : float
        Wall time of the job (s; a stage reused from an earlier call counts that call's time).
    stages : dict
        Seconds per stage, in order.
    reused : list of str
        The stages whose time is that of the earlier run that computed them.
    table1 : dict
        ``vertices``, ``ours`` and ``authors`` (``table1.json``), ``rows`` (:func:`table1_rows`) and
        ``eh_gap`` (largest |E_H signed − E_H paper| over our templates).
    fixed : dict
        The fixed-template facts: per table ("paper", "ours_signed", "ours_paper") the faceting
        ``window`` [lower, upper] (None, with a ``note``, when there is none) and ``r_peak``;
        ``delta_gamma``: R_um, mN_per_m, upsilon, pi.
    sweeps : dict
        ``{"main" | "gravity" | "paper": SweepRun}``.
    paper_point : PaperPoint or None
    cooling : list of dict
        The cooling-path studies found in the job's folder (``droplet-relax cooling --out
        <job>/<name>``), one per folder: ``folder``, ``kind`` ("diagram" or "fig3"), ``seconds`` and
        the per-size (diagram) or per-Γ (fig3) results (:func:`cooling_studies`).
    """

    out: str
    quick: bool
    settings: dict
    seconds: float
    stages: dict
    reused: list
    table1: dict
    fixed: dict
    sweeps: dict
    paper_point: Optional[PaperPoint]
    cooling: list = field(default_factory=list)
    schema: int = SCHEMA
    NESTED = {"sweeps": ("dict", SweepRun), "paper_point": ("one", PaperPoint)}


def cooling_studies(out):
    """The cooling-path studies in the job folder ``out``: every sub-folder holding a
    ``cooling_diagram.json`` (the sphere's first critical Γ over sizes) or a ``faceting_sizes.json``
    (the relaxed Fig. 3), as :attr:`JobAnalysis.cooling` entries, sorted by folder name."""
    found = []
    for d in sorted(p for p in Path(out).iterdir() if p.is_dir()):
        for name, kind in (("cooling_diagram.json", "diagram"), ("faceting_sizes.json", "fig3")):
            if not (d / name).is_file():
                continue
            doc = json.loads((d / name).read_text())
            entry = {"folder": d.name, "kind": kind, "seconds": doc.get("seconds"), "upsilon": doc.get("upsilon"),
                     "pi": doc.get("pi"), "vertices": doc.get("vertices")}
            if kind == "diagram":
                entry["points"] = [{k: p.get(k) for k in ("r", "gamma_c", "mode_l", "multiplicity", "kind",
                                                          "jumped_to", "no_start")} for p in doc["points"]]
            else:
                entry["upsilon_max"] = doc.get("upsilon_max")
                entry["curves"] = [{k: c.get(k) for k in ("gamma", "upsilon", "r_faceted", "r_lower", "any_faceted")}
                                   for c in doc["curves"]]
            found.append(entry)
    return found


def load_job_analysis(path):
    """A :class:`JobAnalysis` from the main job's ``analysis.json`` (:meth:`JobAnalysis.save`)."""
    return JobAnalysis.load(path)
