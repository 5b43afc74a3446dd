"""Critical droplet sizes for faceting and flattening versus Υ (paper Fig. 3).

``droplet-relax critical-sizes`` takes the same options.

Examples
--------
    python scripts/critical_sizes.py --table paper --gamma 0.33 --gamma 0.056 --pi 0 --pi 1e-8 --png fig3.png
    python scripts/critical_sizes.py --table computed --json
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from relax.workflows.cli import add_figure_options, add_table_options, figure_paths, write_figures


def build_parser(prog=None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_table_options(ap)
    ap.add_argument("--gamma", type=float, action="append", default=None,
                    help="Γ; repeat for several (default: 0.33 and 0.056)")
    ap.add_argument("--pi", type=float, action="append", default=None,
                    help="Π; repeat for several (default: 0 and 1e-8)")
    ap.add_argument("--upsilon-max", type=float, default=None,
                    help="largest Υ on the axis (default: 1.25 × the largest all-icosahedral Υ, at least 10)")
    ap.add_argument("--n-upsilon", type=int, default=400, help="samples in Υ (default: 400)")
    add_figure_options(ap)
    ap.add_argument("--json", action="store_true", help="print the curves as JSON")
    return ap


def main(argv=None, prog=None) -> int:
    args = build_parser(prog).parse_args(argv)
    import numpy as np

    from relax import phase
    from relax.tables import TableUnavailableError, load_table

    try:
        figs = figure_paths(args)
        table = load_table(args.table, vertices=args.vertices, convention=args.convention)
        gammas = args.gamma if args.gamma is not None else [0.33, 0.056]
        pis = args.pi if args.pi is not None else [0.0, 1e-8]
        ups = None
        if args.upsilon_max is not None or args.n_upsilon != 400:
            if args.n_upsilon < 2:
                raise ValueError(f"--n-upsilon must be >= 2, got {args.n_upsilon}")
            top = args.upsilon_max
            if top is None:
                lims = [phase.upsilon_all_icosahedral(table, g, p) for g in gammas for p in pis]
                top = max([10.0] + [1.25 * v for v in lims if math.isfinite(v)])
            if not (math.isfinite(top) and top > 0):
                raise ValueError(f"--upsilon-max must be a finite number > 0, got {top!r}")
            ups = np.linspace(0.0, top, args.n_upsilon)
        cs = phase.critical_sizes(table, gammas, pis, ups)
        write_figures(figs, "plot_critical_sizes", cs)
    except (ValueError, TableUnavailableError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(cs.to_dict(), indent=1, allow_nan=False))
    else:
        print(f"table {table.name!r} (E_H convention: {table.convention}); r_min = 2ΔW/ΔH = {cs.r_min:.4g}")
        for (g, p), v in cs.upsilon_all_ico.items():
            print(f"Γ = {g:g}, Π = {p:g}: every droplet with r > r_min is icosahedral for Υ > {v:.4g}")
        for p in figs:
            print(f"wrote {p}")
    return 0
