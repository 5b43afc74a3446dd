"""Table 1 of the paper, computed from our templates (or one external mesh).

``droplet-relax table1`` takes the same options.  Examples
--------
    python scripts/table1.py                       # three templates, 40,962 vertices
    python scripts/table1.py --vertices 2562 --json
    python scripts/table1.py --mesh ../shared/reference/ico5.msh \\
        --defects ../shared/reference/def_faces.tmp --convention paper
    python scripts/table1.py --vertices 10242 --vtu out/table1   # .vtu files with H, K, sigma, ...

All numbers are dimensionless, for shapes scaled to R = (3V/4 pi)^(1/3) = 1.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from shapes.names import DEFAULT_CORE

__all__ = ["build_parser", "main", "format_table", "DEFAULT_VERTICES"]

#: the default resolution (``relax.tables.table1.DEFAULT_VERTICES``; a test keeps the two equal, so
#: that ``--help`` needs no numerics)
DEFAULT_VERTICES = 40962

ROWS = [("E_W", "E_W"), ("E_H", "E_H"), ("E_H_signed", "E_H signed"), ("E_H_paper", "E_H paper"),
        ("E_C", "E_C"), ("E_S", "E_S"), ("E_G", "E_G")]


def _fmt(x, term):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.5f}" if term == "E_S" else f"{x:.3f}"


def _rel(ours, ref):
    if ref is None or ours is None or math.isnan(ours):
        return ""
    return f"{100 * (ours - ref) / ref:+.1f}%"


def format_table(rows, convention, core):
    from relax.tables import SHAPES, paper_table

    paper = paper_table()
    names = [n for n in SHAPES if n in rows] or list(rows)
    lines = [f"Table 1 (dimensionless, R = 1); E_H convention: {convention}; defect core r0 = {core}"]
    head = f"{'':12s}" + "".join(f"{n:>30s}" for n in names)
    sub = f"{'':12s}" + "".join(f"{'ours':>12s}{'paper':>9s}{'diff':>9s}" for _ in names)
    lines += [head, sub]
    for key, label in ROWS:
        cells = []
        for n in names:
            ours = rows[n].get(key)
            term = key[:3] if key.startswith("E_H") else key
            ref = paper.get(n, term) if n in SHAPES else None
            # the paper's E_H row is the unsigned sum: compare E_H_signed to it only for information
            cells.append(f"{_fmt(ours, term):>12s}{_fmt(ref, term):>9s}{_rel(ours, ref):>9s}")
        lines.append(f"{label:12s}" + "".join(cells))
    lines.append(f"{'Phi*':12s}" + "".join(f"{_fmt(rows[n]['Phi'], 'E_S'):>12s}{'':18s}" for n in names))
    lines.append("")
    lines.append("mesh: vertices, obtuse-triangle fraction, min angle (deg), edge length min/mean/max (R = 1)")
    for n in names:
        s = rows[n]["stats"]
        lines.append(f"  {n:12s} {s['vertices']:7d}  {s['obtuse_fraction']:.4f}  {s['min_angle_deg']:5.1f}  "
                     f"{s['edge_min']:.4f}/{s['edge_mean']:.4f}/{s['edge_max']:.4f}")
    return "\n".join(lines)


def _public(row):
    return {k: v for k, v in row.items() if k not in ("stress", "template_object")}


def build_parser(prog=None):
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--vertices", type=int, default=DEFAULT_VERTICES,
                   help=f"template resolution (default {DEFAULT_VERTICES})")
    p.add_argument("--convention", choices=("signed", "paper"), default="signed",
                   help="E_H as 4 sum H A (signed, default) or 4 sum |H| A (the paper's Table 1)")
    p.add_argument("--core", type=float, default=None,
                   help="Gaussian defect core size in units of R (0 = point charges); "
                        f"default {DEFAULT_CORE} for templates, the defect file's value for --mesh")
    p.add_argument("--phi", type=float, default=None, help="screening flux (default: optimal)")
    p.add_argument("--mesh", type=Path, help="compute one external mesh instead of the templates")
    p.add_argument("--defects", type=Path, help="defect file for --mesh (authors' format or our CSV)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--vtu", type=Path, metavar="DIR",
                   help="also write each mesh as DIR/<name>.vtu with H, K, sigma, sigma2, area, defect charge")
    return p


def main(argv=None, prog=None):
    args = build_parser(prog).parse_args(argv)
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    if args.vertices <= 0:
        raise SystemExit(f"error: --vertices must be positive, got {args.vertices}")
    if args.core is not None and not (math.isfinite(args.core) and args.core >= 0):
        raise SystemExit(f"error: --core must be finite and >= 0, got {args.core}")
    if args.defects and not args.mesh:
        raise SystemExit("error: --defects goes with --mesh")
    if args.vtu is not None:
        args.vtu.mkdir(parents=True, exist_ok=True)
    from relax.io import to_json, write_vtu
    from relax.tables import SHAPES
    from relax.tables.table1 import compute_table, mesh_row
    from relax.viz.fields import surface_fields

    try:
        if args.mesh:
            row, mesh, defects, dv = mesh_row(args.mesh, args.defects, convention=args.convention,
                                              core=args.core, phi=args.phi)
            core = "file" if args.core is None else args.core
            if args.vtu is not None:
                from relax.energy.total import normalise_to_unit_radius
                v1, _ = normalise_to_unit_radius(mesh.vertices, mesh.faces)
                write_vtu(args.vtu / f"{args.mesh.stem}.vtu", v1, mesh.faces,
                          surface_fields(v1, mesh.faces, row["stress"], dv, defects))
            if args.json:
                print(to_json(_public(row)))
            else:
                print(format_table({args.mesh.stem: row}, args.convention, core))
            return 0
        core = DEFAULT_CORE if args.core is None else args.core
        table = compute_table(args.vertices, convention=args.convention, core=core, phi=args.phi,
                              keep=args.vtu is not None)
        if args.vtu is not None:
            for n in SHAPES:
                t = table[n]["template_object"]
                v, f = t.mesh.vertices, t.mesh.faces
                write_vtu(args.vtu / f"{n}_{args.vertices}.vtu", v, f,
                          surface_fields(v, f, table[n]["stress"], t.defect_vertices, t.defects))
        rows = {n: _public(table[n]) for n in SHAPES}
        if args.json:
            print(to_json({**rows, "convention": args.convention, "core": core}))
        else:
            print(format_table(rows, args.convention, core))
    except (ValueError, FileExistsError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
