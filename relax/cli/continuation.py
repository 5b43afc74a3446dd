"""Follow a branch of certified minima in one parameter: the cooling path of a droplet.

``droplet-relax continue`` takes the same options.

    python scripts/continue_branch.py --shape sphere --vertices 10242 --r 10 --upsilon 0 --pi 0 \\
        --param gamma --from 1.5 --to 0.2 --out runs/cool
    python scripts/continue_branch.py --start runs/ico2sphere --param gamma --from 1.5 --to 0.2 --out runs/cool2
    python scripts/continue_branch.py ... --heat            # and back from the end state (hysteresis)
    python scripts/continue_branch.py --config cool.toml    # [run] keys at the top, [continue] and [relax] tables
    python scripts/continue_branch.py --resume runs/cool    # finish an interrupted branch

Each step: a secant predictor, the relaxer as corrector, a certificate (lowest eigenvalues, their
degree l and multiplicity); where the lowest eigenvalue crosses zero the critical value is located
and named (symmetry-breaking or fold), and the droplet jumps along the critical mode to whatever it
falls to.  Writes branch.csv, critical.json, branch.pvd with steps/*.vtu, the figures and report.md
into --out (README: Continuation).  All quantities are dimensionless (R = 1, energies in kappa).
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["build_parser", "main"]

RUN_KEYS = ("shape", "r", "gamma", "upsilon", "pi", "out")
CONTINUE_FLAGS = {"param": "param", "start_value": "start", "stop_value": "stop", "step": "step",
                  "max_dparam": "max_step", "vertices": "vertices"}


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("the first state")
    src.add_argument("--shape", help="template: sphere, icosahedron or platelet (default sphere)")
    src.add_argument("--vertices", type=int, help="template resolution (default 2562)")
    src.add_argument("--start", metavar="RUN_DIR", help="a finished run folder whose final state is the first state")
    phys = p.add_argument_group("the fixed parameters (dimensionless)")
    for k, h in (("r", "size r = H0 R"), ("gamma", "Gamma"), ("upsilon", "Upsilon (default 0)"),
                 ("pi", "Pi (default 0)")):
        phys.add_argument(f"--{k}", type=float, help=h)
    br = p.add_argument_group("the branch")
    br.add_argument("--param", help="the parameter followed: gamma (default), r, upsilon or pi")
    br.add_argument("--from", dest="start_value", type=float, help="its first value")
    br.add_argument("--to", dest="stop_value", type=float, help="its last value")
    br.add_argument("--step", type=float, help="first step (default 0.05)")
    br.add_argument("--max-dparam", dest="max_dparam", type=float, help="largest step (default 0.1)")
    br.add_argument("--heat", action="store_true", help="then back to --from from the end state (hysteresis)")
    br.add_argument("--no-jumps", dest="no_jumps", action="store_true",
                    help="end the branch at its first critical point (located and named, no push along the mode)")
    p.add_argument("--config", help="TOML or JSON: [run] keys (shape, r, gamma, upsilon, pi, out) at the top, "
                                    "[continue] and [relax] tables")
    p.add_argument("--out", help="the branch folder")
    p.add_argument("--resume", metavar="DIR", help="finish the interrupted branch in DIR")
    p.add_argument("--no-figures", action="store_true", help="skip the figures and report.md")
    p.add_argument("--quiet", action="store_true")
    return p


def _config(args):
    """``(run dict, ContinuationOptions, RelaxOptions, start dir)`` from the file, the flags or a folder."""
    import json
    from pathlib import Path

    from relax.options import from_mapping, read_config, split_sections
    from relax.options.continuation import ContinuationOptions
    from relax.options.relaxer import RelaxOptions
    from relax.workflows.continuation import ContinuationError, RunSection

    if args.resume:
        meta = Path(args.resume) / "continuation.json"
        if not meta.is_file():
            raise ContinuationError(f"nothing to resume in {args.resume}: no continuation.json")
        d = json.loads(meta.read_text())
        run = {**d["params"], "shape": d["shape"] or "sphere", "out": args.resume}
        return run, from_mapping(ContinuationOptions, d["continue"]), from_mapping(RelaxOptions, d["relax"]), \
            d["start"]
    doc = read_config(args.config) if args.config else {}
    parts = split_sections(doc, {"run": RunSection, "continue": ContinuationOptions, "relax": RelaxOptions}, "run",
                           where=args.config or "config")
    parts["run"].update({k: getattr(args, k) for k in RUN_KEYS if getattr(args, k, None) is not None})
    parts["continue"].update({v: getattr(args, k) for k, v in CONTINUE_FLAGS.items()
                              if getattr(args, k, None) is not None})
    if args.heat:
        parts["continue"]["heat"] = True
    if args.no_jumps:
        parts["continue"]["jumps"] = False
    missing = [f"--{k}" for k in ("r", "out") if k not in parts["run"]]
    missing += [f"--{f}" for k, f in (("start", "from"), ("stop", "to")) if k not in parts["continue"]]
    if missing:
        raise ContinuationError(f"missing required options: {', '.join(missing)}")
    run = from_mapping(RunSection, parts["run"])
    return (vars(run), from_mapping(ContinuationOptions, parts["continue"]), from_mapping(RelaxOptions, parts["relax"]),
            args.start)


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    import logging

    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    from relax.energy.total import Parameters
    from relax.mesh import MeshError
    from relax.options import OptionError
    from relax.workflows.continuation import ContinuationError, run_continuation, write_branch_report
    from relax.cli import library_loaded

    library_loaded()

    try:
        run, opts, ro, start = _config(args)
        gamma = run["gamma"] if run.get("gamma") is not None else opts.start
        params = Parameters(run["r"], gamma, run.get("upsilon") or 0.0, run.get("pi") or 0.0)

        def progress(row):
            if not args.quiet:
                print(f"[{row['row']}] {row['kind']:9s} {row['param']} = {row['value']:.6g}: {row['status']}, "
                      f"{row['class']}, E {row['E']:.6g}, lambda_min {row['lambda_min']:.4g} (l = {row['mode_l']}, "
                      f"x{row['multiplicity']}), {row['vertices']} v", file=sys.stderr, flush=True)

        info = run_continuation(run["out"], opts, params, ro, shape=run.get("shape") or "sphere", start_dir=start,
                                resume=bool(args.resume), progress=progress)
        if not args.no_figures:
            write_branch_report(run["out"])
    except (ContinuationError, OptionError, MeshError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for c in info["critical"]:
        j = c["jumped_to"] or {}
        print(f"critical {c['param']} = {c['value']:.6g} ({c['direction']}): {c['kind']}, l = {c['mode_l']} x"
              f"{c['multiplicity']}, {c['solves']} solves; jumped to {j.get('class')} ({j.get('status')}, "
              f"E {j.get('E', float('nan')):.6g})")
    print(f"{len(info['rows'])} rows, {len(info['critical'])} critical points in {info['seconds']:.0f} s; "
          f"outputs in {run['out']}")
    return 0
