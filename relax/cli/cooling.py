"""The cooling path over sizes: the sphere's first critical tension Γ_c(r), and the relaxed Fig. 3.

``droplet-relax cooling`` takes the same options.

    python scripts/cooling.py --r 2,4,8,16,32 --upsilon 4 --pi 0 --out runs/cooling          # Γ_c(r)
    python scripts/cooling.py --fig3 --gamma 0.33,0.056 --r 4,8,16,32 --out runs/fig3         # Υ branches

Each point is a branch of certified minima (droplet-relax continue) in its own folder under --out;
a rerun reuses finished branches.  Writes cooling_diagram.json/.png (or faceting_sizes.json/.png)
and report.md.  All quantities are dimensionless (R = 1, energies in kappa).
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["build_parser", "main"]


def _floats(s):
    return [float(x) for x in str(s).split(",") if x.strip()]


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--r", required=True, help="sizes r = H0 R, comma-separated")
    p.add_argument("--upsilon", type=float, default=4.0, help="Upsilon (default 4)")
    p.add_argument("--pi", type=float, default=0.0, help="Pi (default 0)")
    p.add_argument("--from", dest="start", type=float, default=2.0, help="first Gamma (default 2)")
    p.add_argument("--to", dest="stop", type=float, default=0.01, help="last Gamma (default 0.01)")
    p.add_argument("--vertices", type=int, default=2562, help="template resolution (default 2562)")
    p.add_argument("--no-jumps", dest="no_jumps", action="store_true",
                   help="locate and name each Gamma_c without pushing along its mode")
    p.add_argument("--fig3", action="store_true", help="the relaxed Fig. 3: branches in Upsilon at each --gamma")
    p.add_argument("--gamma", default="0.33,0.056", help="with --fig3: the tensions (default 0.33,0.056)")
    p.add_argument("--upsilon-max", dest="upsilon_max", type=float, default=20.0,
                   help="with --fig3: Upsilon from this down to 0 (default 20)")
    p.add_argument("--out", required=True, help="the folder")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    import logging

    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    from relax.options import OptionError
    from relax.workflows.cooling import cooling_diagram, faceting_sizes, write_cooling_report
    from relax.cli import library_loaded

    library_loaded()

    try:
        rs = _floats(args.r)
        if not rs or min(rs) <= 0:
            raise OptionError(f"--r must be positive sizes, got {args.r!r}")
        if args.fig3:
            doc = faceting_sizes(args.out, _floats(args.gamma), rs, upsilon_max=args.upsilon_max, pi=args.pi,
                                 vertices=args.vertices,
                                 progress=None if args.quiet else lambda g, rec: print(
                                     f"Gamma {g:g}, r {rec['r']:g}: icosahedron classes "
                                     f"{sorted({p[1] for p in rec['icosahedron']['points']})}", file=sys.stderr))
        else:
            doc = cooling_diagram(args.out, rs, upsilon=args.upsilon, pi=args.pi, start=args.start, stop=args.stop,
                                  vertices=args.vertices, jumps=not args.no_jumps,
                                  progress=None if args.quiet else lambda p: print(
                                      f"r {p['r']:g}: Gamma_c {p['gamma_c']}, l {p['mode_l']}, {p['kind']}, "
                                      f"jumped to {p['jumped_to']} ({p['seconds']:.0f} s)", file=sys.stderr))
        path = write_cooling_report(args.out)
    except (OptionError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"done in {doc['seconds']:.0f} s; report: {path}")
    return 0
