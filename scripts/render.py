#!/usr/bin/env python
"""Off-screen pictures of sigma^2 on the three templates (the paper's Fig. 2a-c).

    python scripts/render.py --vertices 10242 --out figures/

Writes <out>/sigma2_<template>.png (one per template) at the optimal screening
flux, with each template's defect layout and core size r0.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from relax.viz.render import render_sigma2
from relax.tables import SHAPES
from shapes.defects import DEFAULT_CORE


def main(argv=None):
    p = argparse.ArgumentParser(description="sigma^2 on the three templates, off screen (Fig. 2a-c)")
    p.add_argument("--vertices", type=int, default=10242, help="template resolution (default 10242)")
    p.add_argument("--core", type=float, default=DEFAULT_CORE,
                   help=f"defect core size in units of R (default {DEFAULT_CORE})")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="replace existing PNGs")
    args = p.parse_args(argv)
    if args.vertices <= 0:
        raise SystemExit(f"error: --vertices must be positive, got {args.vertices}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in SHAPES:
        out = args.out / f"sigma2_{name}.png"
        try:
            render_sigma2(out, name, args.vertices, core=args.core, overwrite=args.overwrite)
        except FileExistsError as exc:
            print(f"error: {exc} (use --overwrite)", file=sys.stderr)
            return 2
        print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
