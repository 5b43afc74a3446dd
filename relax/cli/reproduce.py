"""Reproduce the paper and draw the relaxed phase diagram from certified minima: every figure, one report.md.

``droplet-relax reproduce`` takes the same options.

    python scripts/reproduce_paper.py --quick --out out/quick     # coarse meshes, 3 x 3 grid
    python scripts/reproduce_paper.py --out out/full              # the documented default (6 x 6 + gravity slice)

Grids, resolutions and the vertex budget are set in one place: relax.workflows.reproduce.settings;
--config job.toml changes them ([job] keys at the top, [resolve] and [relax] tables).
Rerunning the command on the same folder finishes an interrupted job.
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["build_parser", "main"]


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="coarse meshes and a 3 x 3 sweep")
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the sweeps (default 2; 0: all cores; 1: serial)")
    p.add_argument("--config", help="TOML or JSON file: [job] keys (grids, budget, workers; JobSettings) at the "
                                    "top, [resolve] and [relax] tables, on top of the quick or full settings")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    if args.workers is not None and args.workers < 0:
        raise SystemExit("error: --workers must be >= 0")
    import logging

    from relax.options import OptionError, read_config
    from relax.workflows.reproduce import job_settings, reproduce
    from relax.cli import library_loaded

    library_loaded()

    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    try:
        doc = read_config(args.config) if args.config else None
        s = job_settings(doc, quick=args.quick, workers=args.workers, where=args.config or "config")
    except OptionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"settings: {s}", file=sys.stderr)
    info = reproduce(args.out, job=s, quick=args.quick)
    a = info["sweeps"]["main"]["agreement"]
    print(f"done in {info['seconds'] / 60:.1f} min: rows {info['sweeps']['main']['statuses']}; lowest certified "
          f"minimum = fixed winner at {a['agree']} of {a['with_minimum']} points with a minimum; "
          f"report: {args.out}/report.md")
    return 0
