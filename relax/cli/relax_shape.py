"""Relax a droplet template (or any closed mesh with defects) under the full energy.

    E = E_W - r E_H + (Gamma E_C + Upsilon E_S) r^2 + Pi E_G r^4      (energies in kappa, R = 1)

at fixed volume, against the top wall.  Examples (``droplet-relax relax`` takes the same options):

    python scripts/relax_shape.py --shape icosahedron --vertices 2562 --r 0.5 --gamma 3 --out runs/ico2sphere
    python scripts/relax_shape.py --shape icosahedron --vertices 163842 --start-vertices 642 --r 0.5 --gamma 3 \
        --out runs/big                                          # coarse to fine: 642 -> 2562 -> ... -> 163842
    python scripts/relax_shape.py --mesh drop.vtu --defects drop_defects.csv --r 10 --gamma 0.33 --upsilon 4 --out runs/x
    python scripts/relax_shape.py --config run.toml            # [run] keys at the top, a [relax] table
    python scripts/relax_shape.py --resume runs/ico2sphere     # continue a stopped run

Writes into --out: config.json, checkpoint.npz (while running), snapshots/, trajectory.pvd and
trajectory.csv, and at the end final.vtu, final.png and summary.json (``droplet-relax render
DIR`` draws the trajectory as a movie).  Progress goes to stderr every few seconds
(--quiet silences it); Ctrl-C or SIGTERM writes a checkpoint and stops cleanly.
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["KEYS", "build_parser", "main"]

#: command-line options of the [run] section, and of the [relax] section (flag dest -> option)
RUN_KEYS = ("shape", "vertices", "start_vertices", "mesh", "defects", "r", "gamma", "upsilon", "pi", "core", "out",
            "checkpoint_every", "snapshot_every", "movie_frames")
RELAX_FLAGS = {"max_iter": "max_iter", "tol": "gtol", "eigenvalues": "eigenvalues"}
KEYS = RUN_KEYS + tuple(RELAX_FLAGS)


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("what to relax")
    src.add_argument("--shape", help="template: sphere, icosahedron or platelet")
    src.add_argument("--vertices", type=int, help="template resolution (default 2562)")
    src.add_argument("--start-vertices", dest="start_vertices", type=int,
                     help="coarse to fine: relax the template at this resolution, subdivide 1 -> 4 and relax "
                          "again up to --vertices (e.g. 642 -> 40962); the certificate is the fine level's")
    src.add_argument("--mesh", help="a closed triangle mesh file instead of a template")
    src.add_argument("--defects", help="defect file for --mesh (authors' format or our CSV); "
                                       "default: the icosahedral layout")
    phys = p.add_argument_group("physics (dimensionless)")
    phys.add_argument("--r", type=float, help="size r = H0 R")
    phys.add_argument("--gamma", type=float, help="Gamma = gamma / (kappa H0^2)")
    phys.add_argument("--upsilon", type=float, help="Upsilon = Y / (kappa H0^2) (default 0)")
    phys.add_argument("--pi", type=float, help="Pi = g drho / (kappa H0^4) (default 0)")
    phys.add_argument("--core", type=float, help="defect core size in units of R (default 0.04; 0 = point charges)")
    run = p.add_argument_group("run")
    run.add_argument("--max-iter", dest="max_iter", type=int,
                     help="cap on L-BFGS iterations + Newton steps (default 500)")
    run.add_argument("--tol", type=float, help="force-density tolerance, kappa/R^3 (default 1e-6)")
    run.add_argument("--eigenvalues", type=int, help="lowest Hessian eigenvalues computed and reported (default 8)")
    run.add_argument("--no-escape", action="store_true",
                     help="end at a saddle (status saddle) instead of stepping off along its mode")
    run.add_argument("--no-certify", action="store_true",
                     help="skip the Hessian check at the stationary point (status stationary)")
    run.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, help="default 50 iterations")
    run.add_argument("--snapshot-every", dest="snapshot_every", type=int,
                     help="largest gap between two snapshots (default 100 iterations)")
    run.add_argument("--movie-frames", dest="movie_frames", type=int,
                     help="snapshots on a geometric schedule: about this many if the run uses all of --max-iter, "
                          "plus one at each phase event and the end (default 24)")
    run.add_argument("--out", help="output folder (must not hold another run)")
    run.add_argument("--config", help="TOML (or JSON) file: the [run] keys (the options above) at the top, every "
                                      "relaxer option in a [relax] table (README: Configuration files)")
    run.add_argument("--resume", metavar="DIR", help="continue the stopped run in DIR")
    run.add_argument("--no-render", action="store_true", help="skip final.png")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    import json
    import logging
    from pathlib import Path

    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    # the library is loaded only now: --help and option errors need none of it
    from relax.mesh import MeshError
    from relax.mesh.defects import DefectError
    from relax.workflows.runner import ConfigError, RunConfig, load_config_file, run_relaxation
    from relax.cli import library_loaded

    library_loaded()

    run_given = {k: getattr(args, k) for k in RUN_KEYS if getattr(args, k, None) is not None}
    relax_given = {RELAX_FLAGS[k]: getattr(args, k) for k in RELAX_FLAGS if getattr(args, k, None) is not None}
    relax_given.update({k: False for k, flag in (("escape", args.no_escape), ("certify", args.no_certify)) if flag})
    try:
        if args.resume:
            cfg_file = Path(args.resume) / "config.json"
            if not cfg_file.is_file():
                raise ConfigError(f"nothing to resume in {args.resume}: no config.json")
            doc = json.loads(cfg_file.read_text())
            (doc["run"] if isinstance(doc.get("run"), dict) else doc)["out"] = args.resume
            saved = RunConfig.from_dict(doc, where=str(cfg_file))
            rec = saved.as_dict()
            clash = {k: v for k, v in run_given.items() if k != "out" and rec["run"].get(k) != v}
            clash.update({k: v for k, v in relax_given.items() if rec["relax"].get(k) != v})
            if clash:
                raise ConfigError(f"--resume continues the saved run; these options differ from it: {clash}")
            res, summary = run_relaxation(saved, resume=True)
        else:
            d = load_config_file(args.config) if args.config else {}
            if args.no_render:
                run_given["render"] = False
            parts = RunConfig.sections(d, where=args.config or "config")
            parts["run"].update(run_given)
            parts["relax"].update(relax_given)
            missing = [k for k in ("r", "gamma", "out") if k not in parts["run"]]
            if missing:
                raise ConfigError(f"missing required options: {', '.join('--' + m for m in missing)}")
            config = RunConfig.from_sections(parts)
            res, summary = run_relaxation(config)
    except (ConfigError, MeshError, DefectError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    f = summary["final"]
    print(f"status: {summary['status']} — {summary['message']}")
    print(f"E: {summary['initial']['E']:.6f} -> {f['E']:.6f}   iterations {summary['iterations']}, "
          f"{summary['seconds']:.1f} s, volume error {summary['volume_error']:.1e}")
    st = summary.get("stability")
    if st:
        print(f"lowest Hessian eigenvalues (area metric): {', '.join(f'{x:.4g}' for x in st['eigenvalues'][:6])}; "
              f"lowest mode l = {st['mode']['l']}; certified: {st['certified']}")
    for sd in summary.get("saddles", []):
        print(f"saddle at iteration {sd['iteration']}: E {sd['energy']:.6f}, lambda {sd['lambda']:.4g} "
              f"(l = {sd['l']}){'' if sd.get('escaped') else ', not escaped'}")
    print(f"family: {summary['family']['initial']} -> {summary['family']['final']}; outputs in "
          f"{args.resume or summary['config']['run']['out']}")
    return 0 if summary["status"] != "interrupted" else 3
