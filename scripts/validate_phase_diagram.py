#!/usr/bin/env python
"""Does the fixed-template phase diagram survive relaxation?  Relax all three templates on a grid.

    python scripts/validate_phase_diagram.py --r 2:40:3:log --gamma 0.05,0.3,1.0 --upsilon 4 --pi 0 \\
        --vertices 642 --out runs/sweep
    python scripts/validate_phase_diagram.py --config sweep.toml
    python scripts/validate_phase_diagram.py --r ... --scheduler tcp://host:8786 --out runs/big   # Dask

Lists are comma-separated values or start:stop:count[:log].  Rerunning the same command on the
same folder finishes an interrupted sweep (rows already in results.csv are not recomputed); a
folder holding a sweep with other parameters is refused.  Writes results.csv, timings.csv,
meshes/*.vtu, sweep.json, the figures phase_relaxed.png, agreement.png, gain.png and report.md.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from relax.workflows.runner import ConfigError, load_config_file
from relax.workflows.sweep import SweepConfig, SweepError, run_sweep
from relax.workflows.report import write_report
from shapes.defects import DEFAULT_CORE

KEYS = ("r", "gamma", "upsilon", "pi", "vertices", "core", "templates", "max_iter", "tol", "workers",
        "scheduler", "out")


def build_parser():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--r", help="sizes r = H0 R: 'a,b,c' or 'start:stop:count[:log]'")
    p.add_argument("--gamma", help="Gamma = gamma/(kappa H0^2): list or range")
    p.add_argument("--upsilon", type=float, help="Upsilon = Y/(kappa H0^2) (default 4)")
    p.add_argument("--pi", type=float, help="Pi = g drho/(kappa H0^4) (default 0)")
    p.add_argument("--vertices", type=int, help="template resolution (default 642)")
    p.add_argument("--core", type=float, help=f"defect core size in R (default {DEFAULT_CORE})")
    p.add_argument("--templates", help="comma-separated subset of sphere,icosahedron,platelet")
    p.add_argument("--max-iter", dest="max_iter", type=int, help="iteration cap per relaxation (default 1500)")
    p.add_argument("--tol", type=float, help="force-density tolerance (default 1e-4)")
    p.add_argument("--workers", type=int, help="local processes (default: all cores; 1 = serial)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (needs the [cluster] extra)")
    p.add_argument("--config", help="TOML or JSON file with the same keys")
    p.add_argument("--out", help="output folder")
    p.add_argument("--report-only", action="store_true", help="only redraw the figures and report.md")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    try:
        if args.report_only:
            if not args.out:
                raise SweepError("--report-only needs --out")
            s = write_report(args.out)
            print(f"agreement {100 * s['agreement_fraction']:.0f} %; report: {Path(args.out) / 'report.md'}")
            return 0
        d = load_config_file(args.config) if args.config else {}
        for k in KEYS:
            if getattr(args, k, None) is not None:
                d[k] = getattr(args, k)
        missing = [k for k in ("r", "gamma", "out") if k not in d]
        if missing:
            raise SweepError(f"missing required options: {', '.join('--' + m for m in missing)}")
        unknown = sorted(set(d) - set(KEYS))
        if unknown:
            raise SweepError(f"unknown configuration keys: {unknown}")
        cfg = SweepConfig(**d)

        def progress(done, total, row):
            if not args.quiet:
                print(f"[{done}/{total}] r = {row['r']:g}, Gamma = {row['gamma']:g}, {row['template']}: "
                      f"{row['status']}, E {row['E_fixed']:.4g} -> {row['E_relaxed']:.4g} ({row['class']})",
                      file=sys.stderr, flush=True)

        info = run_sweep(cfg, progress=progress)
        s = write_report(cfg.out)
    except (SweepError, ConfigError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{info['computed']} relaxations computed, {info['skipped']} already done, {info['seconds']:.1f} s; "
          f"agreement {100 * s['agreement_fraction']:.0f} %; report: {Path(cfg.out) / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
