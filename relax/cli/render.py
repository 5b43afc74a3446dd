"""Off-screen pictures of sigma^2 on the three templates (the paper's Fig. 2a-c).

``droplet-relax render`` takes the same options.

    python scripts/render.py --vertices 10242 --out figures/

Writes <out>/sigma2_<template>.png (one per template) at the optimal screening
flux, with each template's defect layout and core size r0.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["build_parser", "main"]


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description="sigma^2 on the three templates, off screen (Fig. 2a-c)",
                                epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vertices", type=int, default=10242, help="template resolution (default 10242)")
    p.add_argument("--core", type=float, default=0.04, help="defect core size in units of R (default 0.04)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="replace existing PNGs")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    if args.vertices <= 0:
        raise SystemExit(f"error: --vertices must be positive, got {args.vertices}")
    from relax.stress import solve_stress
    from relax.tables import SHAPES
    from relax.viz.render import render_field
    from shapes.templates import make_template

    args.out.mkdir(parents=True, exist_ok=True)
    for name in SHAPES:
        v, f, defects, dv = make_template(name, n_vertices=args.vertices, core=args.core).arrays()
        res = solve_stress(v, f, defects, dv)
        out = args.out / f"sigma2_{name}.png"
        s2 = res.sigma**2
        try:
            render_field(out, v, f, s2, label="sigma^2 (dimensionless, log scale)",
                         title=f"{name}: sigma^2 at Phi* = {res.phi:.3f}, core r0 = {args.core} R",
                         cmap="inferno", clim=(s2.max() * 1e-4, s2.max()), log_scale=True,
                         overwrite=args.overwrite)
        except FileExistsError as exc:
            print(f"error: {exc} (use --overwrite)", file=sys.stderr)
            return 2
        print(out)
    return 0
