"""Does the fixed-template phase diagram survive relaxation?  Resolved, certified minima on a grid.

``droplet-relax sweep`` takes the same options.

    python scripts/validate_phase_diagram.py --r 2:40:3:log --gamma 0.05,0.3,1.0 --upsilon 4 --pi 0 \\
        --vertices 642 --max-vertices 10242 --out runs/sweep
    python scripts/validate_phase_diagram.py --config sweep.toml
    python scripts/validate_phase_diagram.py --r ... --scheduler tcp://host:8786 --out runs/big   # Dask

Lists are comma-separated values or start:stop:count[:log].  Rerunning the same command on the
same folder finishes an interrupted sweep (rows already in results.csv are not recomputed); a
folder holding a sweep with other parameters is refused.  Every template at every point is relaxed
to a certified minimum at two resolutions (--vertices, then one subdivision, adaptively refined up
to --max-vertices) and extrapolated, or ends in a named status (under_resolved beyond the budget).
Writes results.csv, timings.csv, meshes/*.vtu, sweep.json, the figures relaxed_phase.png and
relaxed_gain.png, analysis.json and report.md (--report-only redraws them from results.csv; --table FILE gives
the fixed-template table, e.g. a table1.py --json output, else the one saved in the folder or the
sweep's own coarse templates are used).
"""
from __future__ import annotations

import argparse
import sys

from shapes.names import TEMPLATE_NAMES

__all__ = ["KEYS", "build_parser", "main"]

#: command-line options by section: [sweep], [resolve], [relax] (flag dest -> option)
SWEEP_KEYS = ("r", "gamma", "upsilon", "pi", "templates", "workers", "scheduler", "out")
RESOLVE_KEYS = ("vertices", "max_vertices", "target", "core")
RELAX_KEYS = ("max_iter",)
KEYS = SWEEP_KEYS + RESOLVE_KEYS + RELAX_KEYS


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--r", help="sizes r = H0 R: 'a,b,c' or 'start:stop:count[:log]'")
    p.add_argument("--gamma", help="Gamma = gamma/(kappa H0^2): list or range")
    p.add_argument("--upsilon", type=float, help="Upsilon = Y/(kappa H0^2) (default 4)")
    p.add_argument("--pi", type=float, help="Pi = g drho/(kappa H0^4) (default 0)")
    p.add_argument("--vertices", type=int, help="template resolution of the coarse level (default 642)")
    p.add_argument("--max-vertices", dest="max_vertices", type=int,
                   help="vertex budget of the fine level; the coarse level gets a quarter (default 10242)")
    p.add_argument("--target", type=float, help="largest per-edge |H| x edge of a resolved minimum (default 0.5)")
    p.add_argument("--core", type=float, help="defect core size in R (default 0.04)")
    p.add_argument("--templates", help=f"comma-separated subset of {','.join(TEMPLATE_NAMES)}")
    p.add_argument("--max-iter", dest="max_iter", type=int, help="relaxer iteration cap per level (default 1000)")
    p.add_argument("--workers", type=int, help="local processes (default: all cores; 1 = serial)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (needs the [cluster] extra)")
    p.add_argument("--config", help="TOML or JSON file: the [sweep] keys (the grid options above) at the top, "
                                    "[resolve] and [relax] tables (README: Configuration files)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--report-only", action="store_true", help="only redraw the figures and report.md")
    p.add_argument("--table", help="fixed-template energy table (JSON, as table1.py --json writes) for the "
                                   "fixed winner and the dashed boundaries")
    p.add_argument("--quiet", action="store_true")
    return p


def tables_from_json(path, error=ValueError):
    """``({"signed": t, "paper": t}, label)`` from a table1.py --json file, or ``(None, None)``."""
    if not path:
        return None, None
    import json
    from pathlib import Path

    from relax.tables.energy_tables import SHAPES, table_from_mapping

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise error(f"--table {path}: {exc}") from None
    out = {}
    for conv in ("signed", "paper"):
        data = {n: dict(doc[n], E_H=doc[n].get("E_H_" + conv, doc[n]["E_H"])) for n in SHAPES}
        out[conv] = table_from_mapping(data, name=f"{Path(path).stem}-{conv}", convention=conv)
    return out, f"the table {Path(path).name}"


def config_from(doc, args, where="config"):
    """The SweepConfig of a config document with the command line's flags on top."""
    from relax.workflows.sweep import SweepConfig, SweepError

    parts = SweepConfig.sections(doc, where)
    for sec, keys in (("sweep", SWEEP_KEYS), ("resolve", RESOLVE_KEYS), ("relax", RELAX_KEYS)):
        parts[sec].update({k: getattr(args, k) for k in keys if getattr(args, k, None) is not None})
    missing = [k for k in ("r", "gamma", "out") if k not in parts["sweep"]]
    if missing:
        raise SweepError(f"missing required options: {', '.join('--' + m for m in missing)}")
    return SweepConfig.from_sections(parts)


def _agreement(analysis):
    a = analysis.agreement
    return (f"lowest certified minimum = fixed winner at {a.agree} of {a.with_minimum} points with a minimum "
            f"({a.none} without)")


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    import logging
    from pathlib import Path

    from relax.workflows.report import write_report
    from relax.workflows.runner import ConfigError, load_config_file
    from relax.workflows.sweep import SweepError, run_sweep
    from relax.cli import library_loaded

    library_loaded()

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    try:
        if args.report_only:
            if not args.out:
                raise SweepError("--report-only needs --out")
            tables, label = tables_from_json(args.table, SweepError)
            s = write_report(args.out, tables=tables, table_label=label)
            print(f"{_agreement(s)}; report: {Path(args.out) / 'report.md'}")
            return 0
        d = load_config_file(args.config) if args.config else {}
        cfg = config_from(d, args, where=args.config or "command line")
        tables, label = tables_from_json(args.table, SweepError)

        def progress(done, total, row):
            if not args.quiet:
                print(f"[{done}/{total}] r = {row['r']:g}, Gamma = {row['gamma']:g}, {row['template']}: "
                      f"{row['status']}, E fixed {row['E_fixed']:.4g}, relaxed {row['E_relaxed']:.4g} -> "
                      f"extrapolated {row['E_extrapolated']:.4g} ({row['class']}, H_edge {row['H_edge']:.2g})",
                      file=sys.stderr, flush=True)

        info = run_sweep(cfg, progress=progress)
        s = write_report(cfg.out, tables=tables, table_label=label, wall_seconds=info["seconds"])
    except (SweepError, ConfigError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{info['computed']} relaxations computed, {info['skipped']} already done, {info['seconds']:.1f} s; "
          f"{_agreement(s)}; report: {Path(cfg.out) / 'report.md'}")
    return 0
