"""Fixed-template (r, Γ) phase diagram of paper Fig. 2d for any energy table.

``droplet-relax phase-diagram`` takes the same options.

Examples
--------
    python scripts/phase_diagram.py --table paper --upsilon 4 --pi 0 --pi 1e-8 --png fig2d.png
    python scripts/phase_diagram.py --table computed --convention signed --json
    python scripts/phase_diagram.py --table my_table.toml --upsilon 3.6 --pdf diagram.pdf
"""
from __future__ import annotations

import argparse
import json
import sys

from relax.workflows.cli import add_figure_options, add_table_options, figure_paths, write_figures


def build_parser(prog=None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_table_options(ap)
    ap.add_argument("--upsilon", type=float, default=4.0, help="Υ = Y/(κH0²) (default: 4)")
    ap.add_argument("--pi", type=float, action="append", default=None,
                    help="Π = gΔρ/(κH0⁴); repeat for several (default: 0 and 1e-8)")
    ap.add_argument("--r-min", type=float, default=1.0, help="smallest r (default: 1)")
    ap.add_argument("--r-max", type=float, default=1e4, help="largest r (default: 1e4)")
    ap.add_argument("--gamma-min", type=float, default=0.0, help="lowest Γ (default: 0)")
    ap.add_argument("--gamma-max", type=float, default=1.3, help="highest Γ (default: 1.3)")
    ap.add_argument("--n-r", type=int, default=400, help="samples in r (default: 400)")
    ap.add_argument("--n-gamma", type=int, default=300, help="samples in Γ for the regions (default: 300)")
    add_figure_options(ap)
    ap.add_argument("--json", action="store_true", help="print bounds, r_peak and sampled boundaries as JSON")
    return ap


def main(argv=None, prog=None) -> int:
    args = build_parser(prog).parse_args(argv)
    from relax import phase
    from relax.tables import TableUnavailableError, load_table

    try:
        figs = figure_paths(args)
        table = load_table(args.table, vertices=args.vertices, convention=args.convention)
        pis = args.pi if args.pi is not None else [0.0, 1e-8]
        pd = phase.phase_diagram(table, args.upsilon, pis, r_range=(args.r_min, args.r_max),
                                 gamma_range=(args.gamma_min, args.gamma_max), n_r=args.n_r,
                                 n_gamma=args.n_gamma)
        write_figures(figs, "plot_phase_diagram", pd)
    except (ValueError, TableUnavailableError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(pd.to_dict(), indent=1, allow_nan=False))
    else:
        b = pd.bounds
        print(f"table {table.name!r} (E_H convention: {table.convention}), Υ = {pd.upsilon:g}")
        print(f"Eq. (5) faceting window: {b.lower:.4g} < Γ < {b.upper:.4g}")
        print(f"peak of the sphere–icosahedron boundary: r = 2ΔW/ΔH = {pd.r_peak:.4g}")
        for p in figs:
            print(f"wrote {p}")
    return 0
