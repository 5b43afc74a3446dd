"""Δγ(R) = γ_sph-ico − γ_ico-pla in mN/m versus R in µm (paper Fig. 1f): predict, or fit Y and 1/H0.

``droplet-relax delta-gamma`` takes the same options.

Examples
--------
    python scripts/delta_gamma.py --table paper --predict --Y 4.4 --H0-inv 58 --kappa-kT 1000 --drho 0.25 --png dg.png
    python scripts/delta_gamma.py --table paper --fit data.csv --kappa-kT 1000 --drho 0.25 --json --png fit.png

The CSV has columns R_um, delta_gamma_mN_per_m and optionally sigma_mN_per_m
(header row optional; see relax/phase/fit.py).
"""
from __future__ import annotations

import argparse
import json
import sys

from relax.workflows.cli import add_figure_options, add_table_options, figure_paths, write_figures


def build_parser(prog=None) -> argparse.ArgumentParser:
    from relax.phase.units import G_DEFAULT, T_DEFAULT     # the defaults shown by --help (numpy)

    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_table_options(ap)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--predict", action="store_true", help="compute Δγ(R) from --Y and --H0-inv")
    mode.add_argument("--fit", metavar="CSV", help="fit Y and 1/H0 to measured (R, Δγ) in this CSV")
    ap.add_argument("--Y", type=float, help="2D Young modulus Y, mN/m (--predict)")
    ap.add_argument("--H0-inv", type=float, help="1/H0, nm (--predict)")
    ap.add_argument("--kappa-kT", type=float, default=1e3, help="bending rigidity κ, k_BT (default: 1000)")
    ap.add_argument("--drho", type=float, default=0.25, help="Δρ = ρ_water − ρ_oil, g/cm³ (default: 0.25)")
    ap.add_argument("--temperature", type=float, default=T_DEFAULT, help=f"T, K (default: {T_DEFAULT:g})")
    ap.add_argument("--g", type=float, default=G_DEFAULT, help=f"gravity, m/s² (default: {G_DEFAULT:g})")
    ap.add_argument("--R-min", type=float, default=None, help="smallest R of the curve, µm (default: 1, or from data)")
    ap.add_argument("--R-max", type=float, default=None, help="largest R of the curve, µm (default: 30, or from data)")
    ap.add_argument("--n", type=int, default=200, help="points on the curve (default: 200)")
    add_figure_options(ap)
    ap.add_argument("--json", action="store_true", help="print results as JSON")
    return ap


def _grid(lo, hi, n):
    import numpy as np

    if n < 2:
        raise ValueError(f"--n must be >= 2, got {n}")
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"need 0 < R-min < R-max, got R-min = {lo!r}, R-max = {hi!r}")
    return np.geomspace(lo, hi, n)


def main(argv=None, prog=None) -> int:
    args = build_parser(prog).parse_args(argv)
    from relax.phase import fit as dgfit
    from relax.phase import json_safe
    from relax.tables import TableUnavailableError, load_table

    fixed = dict(kappa_kT=args.kappa_kT, drho_g_per_cm3=args.drho, temperature_K=args.temperature, g=args.g)
    try:
        figs = figure_paths(args)
        if args.predict:
            missing = [f for f, v in (("--Y", args.Y), ("--H0-inv", args.H0_inv)) if v is None]
            if missing:
                raise ValueError(f"--predict needs {' and '.join(missing)}")
        else:
            data = dgfit.read_delta_gamma_csv(args.fit)
        table = load_table(args.table, vertices=args.vertices, convention=args.convention)
        if args.predict:
            R = _grid(1.0 if args.R_min is None else args.R_min, 30.0 if args.R_max is None else args.R_max, args.n)
            tt = dgfit.transition_tensions(table, R, Y_mN_per_m=args.Y, H0_inv_nm=args.H0_inv, **fixed)
            result = {
                "table": table.name, "convention": table.convention,
                "parameters": {"Y_mN_per_m": args.Y, "H0_inv_nm": args.H0_inv, **fixed},
                "upsilon": tt["upsilon"], "pi": tt["pi"], "tension_scale_mN_per_m": tt["tension_scale"],
                "R_um": R, "gamma_sph_ico_mN_per_m": tt["sph-ico"], "gamma_ico_pla_mN_per_m": tt["ico-pla"],
                "delta_gamma_mN_per_m": tt["delta"],
            }
            curve, res = tt["delta"], None
        else:
            res = dgfit.fit_delta_gamma(table, data, **fixed)
            lo = data.R_um.min() / 1.2 if args.R_min is None else args.R_min
            hi = data.R_um.max() * 1.2 if args.R_max is None else args.R_max
            R = _grid(lo, hi, args.n)
            curve = dgfit.predict_delta_gamma(table, R, Y_mN_per_m=res.Y_mN_per_m, H0_inv_nm=res.H0_inv_nm, **fixed)
            result = res.to_dict()
            result["curve"] = {"R_um": R, "delta_gamma_mN_per_m": curve}
        write_figures(figs, "plot_delta_gamma", R, curve, fit=res,
                      label=f"$Y$ = {args.Y:g} mN/m, $H_0^{{-1}}$ = {args.H0_inv:g} nm" if args.predict else "model")
    except (ValueError, TableUnavailableError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(json_safe(result), indent=1, allow_nan=False))
    elif args.predict:
        print(f"table {table.name!r}: Υ = {result['upsilon']:.4g}, Π = {result['pi']:.3g}, "
              f"κH0² = {result['tension_scale_mN_per_m']:.4g} mN/m")
        for r_, d_ in zip(R[:: max(1, len(R) // 8)], curve[:: max(1, len(R) // 8)]):
            print(f"  R = {r_:8.3g} µm   Δγ = {d_:.4g} mN/m")
    else:
        print(f"table {table.name!r}, κ = {args.kappa_kT:g} k_BT, Δρ = {args.drho:g} g/cm³, {res.data.R_um.size} points")
        print(f"Y    = {res.Y_mN_per_m:.4g} ± {res.Y_err:.2g} mN/m")
        print(f"1/H0 = {res.H0_inv_nm:.4g} ± {res.H0_inv_err:.2g} nm   (correlation {res.correlation:+.2f})")
        print(f"χ² = {res.chi2:.4g} for {res.dof} dof (reduced {res.reduced_chi2:.3g}); "
              f"Υ = {res.upsilon:.4g}, Π = {res.pi:.3g}")
        print("residuals (mN/m): " + " ".join(f"{x:+.3g}" for x in res.residuals))
    if not args.json:
        for p in figs:
            print(f"wrote {p}")
    return 0
