"""Off-screen pictures and movies: of what a run, a sweep or a branch wrote, or of the templates.

``droplet-relax render`` takes the same options.

    python scripts/render.py runs/ico2sphere                   # final.png and trajectory.gif
    python scripts/render.py runs/ico2sphere --scalars sigma2 --movie ico.mp4
    python scripts/render.py out/quick/sweep                   # pictures/<mesh>.png and gallery.png
    python scripts/render.py branch_folder/                    # the branch movie (branch.pvd, branch.csv)
    python scripts/render.py final.vtu --camera top
    python scripts/render.py --vertices 10242 --out figures/   # sigma^2 on the templates (Fig. 2a-c)

A PATH is a mesh file (.vtu, .stl, ...), a .pvd series, a run folder (final.vtu,
trajectory.pvd), a branch folder (branch.pvd with branch.csv: step, parameter, value, E,
status) or a sweep folder (results.csv, meshes/).  Pictures go beside it (or into --out);
files that exist are kept unless --overwrite.  Movies are GIFs (imageio), or MP4s when
imageio-ffmpeg is installed; every frame is titled with its step, parameter, E and status.

Without PATH: <out>/sigma2_<template>.png, one per template, at the optimal screening flux,
with each template's defect layout and core size r0.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["build_parser", "main"]


def _camera(text):
    if text in ("iso", "top", "side"):
        return text
    try:
        d = tuple(float(x) for x in text.split(","))
    except ValueError:
        d = ()
    if len(d) != 3 or not any(d):
        raise argparse.ArgumentTypeError(f"--camera is iso, top, side or a direction x,y,z; got {text!r}")
    return d


def _size(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--window is WIDTHxHEIGHT in pixels, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--window must be 16 to 8192 pixels a side, got {text!r}")
    return w, h


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description="off-screen pictures and movies of runs, sweeps, branches "
                                "and meshes, or sigma^2 on the templates (Fig. 2a-c)",
                                epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("path", nargs="?", type=Path, help="a mesh file, a .pvd, or a run, branch or sweep folder")
    p.add_argument("--scalars", default="H", help="point-data field to colour by: H (default), sigma2, K, ...")
    p.add_argument("--camera", type=_camera, default="iso", help="iso (default), top, side or a direction x,y,z")
    p.add_argument("--movie", type=Path, help="movie file of a run's trajectory or of a branch (.gif, or .mp4 with "
                                              "imageio-ffmpeg); default trajectory.gif / <name>.gif")
    p.add_argument("--fps", type=float, default=4.0, help="movie frames per second (default 4)")
    p.add_argument("--window", type=_size, default=(900, 800), help="picture size WIDTHxHEIGHT (default 900x800)")
    p.add_argument("--vertices", type=int, default=10242, help="template resolution (template mode; default 10242)")
    p.add_argument("--core", type=float, default=0.04, help="defect core size in units of R (template mode; "
                                                            "default 0.04)")
    p.add_argument("--out", type=Path, help="output folder (required in template mode; default: beside PATH)")
    p.add_argument("--overwrite", action="store_true", help="replace existing pictures")
    return p


def _templates(args):
    from relax.tables import SHAPES
    from relax.viz.render import render_sigma2

    args.out.mkdir(parents=True, exist_ok=True)
    outs = {name: args.out / f"sigma2_{name}.png" for name in SHAPES}
    there = [p for p in outs.values() if p.exists()]
    if there and not args.overwrite:
        print(f"error: refusing to overwrite existing file {there[0]} (use --overwrite)", file=sys.stderr)
        return 2
    for name, out in outs.items():
        render_sigma2(out, name, args.vertices, core=args.core, overwrite=args.overwrite)
        print(out)
    return 0


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    bad = None
    if args.path is None and args.out is None:
        bad = "give a PATH to draw, or --out DIR for the template pictures"
    elif args.path is None and args.vertices <= 0:
        bad = f"--vertices must be positive, got {args.vertices}"
    elif not args.fps > 0:
        bad = f"--fps must be > 0, got {args.fps}"
    elif args.movie is not None and args.movie.suffix.lower() not in (".gif", ".mp4"):
        bad = f"--movie must end in .gif or .mp4, got {args.movie}"
    if bad:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    if args.path is None:
        return _templates(args)
    from relax.mesh import MeshError
    from relax.viz.folders import PathError, render_path

    try:
        done = render_path(args.path, out=args.out, scalars=args.scalars, view=args.camera, movie=args.movie,
                           fps=args.fps, window_size=args.window, overwrite=args.overwrite)
    except (PathError, MeshError, FileExistsError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for path, written in done:
        print(path if written else f"{path} (exists, kept; --overwrite to redraw)")
    return 0
