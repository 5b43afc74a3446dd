"""A validation sweep's report (:mod:`relax.workflows.sweep`): analysis, figures and report.md from its folder.

The question is about **local minima** (SPEC section 5: for Γ < 2 the energy is not bounded below
among free shapes): which template families keep a certified, resolved minimum at each grid point,
and which of those minima is lowest.  The definitions (family, certified minimum, lowest,
fixed-template winner, agreement) are those of :mod:`relax.phase.relaxed`.

:func:`write_report` reads the folder (``sweep.json``, ``results.csv``, ``timings.csv``, the
fixed tables), computes the analysis (:func:`relax.phase.relaxed.analyse`) and writes

- ``analysis.json``: the analysis as data (:meth:`relax.phase.relaxed.RelaxedAnalysis.save`);
- ``relaxed_phase.png``, ``relaxed_gain.png`` (:data:`FIGURES`): drawn from it by
  :mod:`relax.viz.diagrams`;
- ``report.md``: written from it by :func:`relax.workflows.prose.sweep_markdown`.

The fixed-template winner comes from the tables passed in (saved to ``fixed_tables.json`` so that
``--report-only`` uses the same), else from the saved ones, else from the rows' own ``E_fixed``; in
that last case the figure's dashed boundaries are our templates at the sweep's coarse resolution,
computed here (:func:`coarse_tables`).
"""
from __future__ import annotations

import json
from pathlib import Path

from shapes.names import TEMPLATE_NAMES

from .sweep import read_results, read_sweep_json

__all__ = ["summarise", "write_report", "save_fixed_tables", "load_fixed_tables", "read_timings", "coarse_tables",
           "FIGURES", "ANALYSIS"]

FIGURES = ("relaxed_phase.png", "relaxed_gain.png")
FIXED_TABLES = "fixed_tables.json"
ANALYSIS = "analysis.json"


def save_fixed_tables(out, tables, label):
    """Keep the fixed tables a report used in ``out/fixed_tables.json`` (so ``--report-only`` reuses them).

    Parameters
    ----------
    tables : dict
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates.
    label : str
        How the legend and report name them (e.g. "our templates at 40,962 vertices").
    """
    from ..io.meshio_io import atomic_write_text

    doc = {"label": label, "tables": {k: t.as_dict() for k, t in tables.items()}}
    atomic_write_text(Path(out) / FIXED_TABLES, json.dumps(doc, indent=2) + "\n", overwrite=True)


def load_fixed_tables(out):
    """``(tables, label)`` from ``out/fixed_tables.json``, or ``(None, None)``."""
    from ..tables.energy_tables import table_from_mapping

    p = Path(out) / FIXED_TABLES
    if not p.exists():
        return None, None
    doc = json.loads(p.read_text())
    return {k: table_from_mapping(v) for k, v in doc["tables"].items()}, doc["label"]


def sweep_settings(out):
    """A sweep folder's parameters as the one flat dict the analysis reads: the grid, Upsilon, Pi,
    templates, the ``[resolve]`` options and the relaxer's iteration cap (sweep.json of either layout)."""
    raw = read_sweep_json(out)
    return {**{k: v for k, v in raw.items() if k not in ("resolve", "relax")}, **raw["resolve"],
            "max_iter": raw["relax"]["max_iter"], "target": raw["relax"]["target"]}


def read_timings(out):
    """``{(point, template): wall seconds}`` from ``out/timings.csv`` (empty when absent)."""
    p = Path(out) / "timings.csv"
    if not p.exists():
        return {}
    t = {}
    for line in p.read_text().splitlines()[1:]:
        parts = line.split(",")
        if len(parts) == 3:
            t[(int(parts[0]), parts[1])] = float(parts[2])
    return t


def coarse_tables(config):
    """``({"signed": t, "paper": t}, label)``: our templates at the sweep's coarse resolution (computed)."""
    from ..tables.energy_tables import table_from_mapping
    from ..tables.table1 import compute_table

    v = config["vertices"]
    t = compute_table(vertices=v, convention="signed", core=config["core"])
    tables = {conv: table_from_mapping({k: dict(t[k], E_H=t[k]["E_H_" + conv]) for k in TEMPLATE_NAMES},
                                       name=f"ours-{v}" if conv == "signed" else f"ours-paper-{v}", convention=conv)
              for conv in ("signed", "paper")}
    return tables, f"our templates at {v} v (sweep resolution)"


def summarise(out, tables=None, table_label=None, boundary_tables=None, boundary_label=None, wall_seconds=None):
    """The :class:`relax.phase.relaxed.RelaxedAnalysis` of a sweep folder (nothing written).

    Parameters
    ----------
    out : path
        A sweep folder (``sweep.json``, ``results.csv``; ``timings.csv`` when present).
    tables : dict, optional
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates for the fixed-template
        winner; default: ``fixed_tables.json`` in the folder, else the rows' own ``E_fixed``.
    table_label : str, optional
    boundary_tables, boundary_label : optional
        The tables of the figure's dashed boundaries and their name (default: the fixed tables).
    wall_seconds : float, optional
        The sweep's wall time.
    """
    from ..phase.relaxed import analyse

    out = Path(out)
    cfg = sweep_settings(out)
    rows = read_results(out / "results.csv")
    if tables is None:
        tables, table_label = load_fixed_tables(out)
    return analyse(cfg, rows, tables, table_label, boundary_tables=boundary_tables, boundary_label=boundary_label,
                   timings=read_timings(out), wall_seconds=wall_seconds)


def write_report(out, tables=None, table_label=None, wall_seconds=None, title=None):
    """Write ``analysis.json``, the figures (:data:`FIGURES`) and ``report.md`` into the sweep folder ``out``.

    Parameters
    ----------
    out : path
        A sweep folder.
    tables : dict, optional
        ``{"signed": EnergyTable, "paper": EnergyTable}`` of our templates (the main job passes its
        Table 1 stage's); saved to ``fixed_tables.json`` so that a later ``--report-only`` uses the
        same.  Default: the saved ones, else the rows' own coarse ``E_fixed`` (and the figure's dashed
        boundaries from our templates at the sweep's coarse resolution, :func:`coarse_tables`).
    table_label : str, optional
        How to name ``tables`` in the legend and text.
    wall_seconds : float, optional
        Wall time of the sweep, quoted in the report.
    title : str, optional
        The report's first heading.

    Returns
    -------
    relax.phase.relaxed.RelaxedAnalysis
    """
    from ..viz.diagrams import plot_relaxed_gain, plot_relaxed_phase
    from .prose import sweep_markdown

    out = Path(out)
    if tables is not None:
        save_fixed_tables(out, tables, table_label or tables["signed"].name)
    else:
        tables, table_label = load_fixed_tables(out)
    bounds, bounds_label = (None, None)
    if tables is None:
        bounds, bounds_label = coarse_tables(sweep_settings(out))
    a = summarise(out, tables, table_label, bounds, bounds_label, wall_seconds)
    a.save(out / ANALYSIS)
    plot_relaxed_phase(a, out / "relaxed_phase.png")
    plot_relaxed_gain(a, out / "relaxed_gain.png")
    from ..viz.gallery import write_gallery

    write_gallery(out)      # gallery.png (logged, not raised, when it cannot be drawn)
    (out / "report.md").write_text(sweep_markdown(a, title))
    return a
