"""Reproduce the paper and test it by free relaxation: every figure and one report.md.

``droplet-relax reproduce`` takes the same options.

    python scripts/reproduce_paper.py --quick --out out/quick     # coarse meshes, small grid: about a minute
    python scripts/reproduce_paper.py --out out/full              # the documented default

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
    p.add_argument("--quick", action="store_true", help="coarse meshes and a 3 x 3 sweep (about a minute)")
    p.add_argument("--workers", type=int, default=0, help="processes for the sweep (default: all cores)")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    if args.workers < 0:
        raise SystemExit("error: --workers must be >= 0")
    import logging

    from relax.workflows.reproduce import reproduce, settings

    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    s = settings(args.quick)
    print(f"settings: {s}", file=sys.stderr)
    info = reproduce(args.out, quick=args.quick, workers=args.workers)
    print(f"done in {info['seconds'] / 60:.1f} min: relaxations {info['relaxed']}, sweep agreement "
          f"{100 * info['agreement']:.0f} %; report: {args.out}/report.md")
    return 0
