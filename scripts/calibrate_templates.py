"""How the default roundings of the icosahedron and platelet templates were found.

1. Closed-form (Steiner) values of E_W, E_C, E_G across the rounding family,
   against Table 1.
2. The optimum: least squares in the relative residuals of E_W, E_C, E_G
   (equal weights).  Icosahedron: one parameter (rounding).  Platelet: the
   rounded prism of SPEC's nominal aspect 0.1 (one parameter), the
   flat-hexagon offset (rounding = h/2), and the two-parameter family
   (aspect, rounding).
3. The mesh check of the defaults at the finest resolution (both E_H
   conventions are printed; E_H is not calibrated).

Usage: python scripts/calibrate_templates.py [--n 40962] [--json out.json] [--no-mesh]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from relax import geometry as g
from shapes import rounding as rnd
from shapes import templates as tp

TABLE1 = {
    "sphere": {"E_W": 25.4, "E_H": 50.3, "E_C": 12.6, "E_G": 4.19},
    "icosahedron": {"E_W": 49.2, "E_H": 55.9, "E_C": 12.9, "E_G": 4.00},
    "platelet": {"E_W": 209.6, "E_H": 112.0, "E_C": 34.6, "E_G": 0.555},
}
KEYS = ("E_W", "E_C", "E_G")


def rel(st, name):
    return np.array([st[k] / TABLE1[name][k] - 1.0 for k in KEYS])


def ico_scan():
    rows = [(r, rnd.icosahedron_core(r)["steiner"]) for r in np.round(np.arange(0.30, 0.4001, 0.01), 3)]
    opt = least_squares(lambda p: rel(rnd.icosahedron_core(p[0])["steiner"], "icosahedron"),
                        [0.35], bounds=([0.05], [0.95]), xtol=1e-14, ftol=1e-14)
    return rows, float(opt.x[0])


def platelet_scan():
    out = {}
    rmax = rnd._max_prism_rho(0.1, rnd.UNIT_VOLUME)
    out["aspect_0.1_scan"] = [(r, rnd.prism_core(r, 0.1)["steiner"])
                              for r in np.round(np.linspace(0.3, 1.0, 8) * rmax, 4)[:-1]] + \
                             [(rmax * (1 - 1e-12), rnd.prism_core(rmax * (1 - 1e-12), 0.1)["steiner"])]
    o = minimize_scalar(lambda r: np.sum(rel(rnd.prism_core(r, 0.1)["steiner"], "platelet") ** 2),
                        bounds=(0.02, rmax * (1 - 1e-12)), method="bounded")
    out["aspect_0.1_opt"] = float(o.x)

    # flat hexagon offset: rounding = h/2 for each aspect (one parameter)
    def flat(a):
        r = rnd._max_prism_rho(a, rnd.UNIT_VOLUME) * (1 - 1e-12)
        return r, rnd.prism_core(r, a)["steiner"]
    o = minimize_scalar(lambda a: np.sum(rel(flat(a)[1], "platelet")[1:] ** 2), bounds=(0.05, 0.2), method="bounded")
    out["flat_opt"] = (float(o.x),) + flat(o.x)

    def res(p):
        try:
            return rel(rnd.prism_core(p[1], p[0])["steiner"], "platelet")
        except ValueError:
            return np.full(3, 10.0)
    opt = least_squares(res, [0.105, 0.12], bounds=([0.05, 0.02], [0.2, 0.3]), xtol=1e-14, ftol=1e-14)
    out["two_param_opt"] = (float(opt.x[0]), float(opt.x[1]))
    return out


def mesh_values(t):
    v, f = t.mesh.vertices, t.mesh.faces
    A = g.mixed_voronoi_areas(v, f)
    H = g.mean_curvature(v, f, A)
    return {"E_W": float(2 * np.sum(H * H * A)), "E_H": float(4 * np.sum(H * A)),
            "E_H_unsigned": float(4 * np.sum(np.abs(H) * A)),
            "E_H_edges": float(4 * g.integrated_mean_curvature_edges(v, f)),
            "E_C": float(A.sum()), "E_G": float(g.buoyancy_integral(v, f))}


def fmt(st):
    return " ".join(f"{k}={st[k]:9.4f}" for k in KEYS)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=40962, help="vertices of the mesh check (default 40962)")
    ap.add_argument("--json", help="write the results to this JSON file")
    ap.add_argument("--no-mesh", action="store_true", help="skip the mesh check")
    args = ap.parse_args(argv)
    res = {}

    print("== icosahedron: Minkowski offset, Steiner closed forms vs Table 1 (49.2, 12.9, 4.00)")
    rows, r_opt = ico_scan()
    for r, st in rows:
        print(f"  rounding {r:.3f}  {fmt(st)}  rel {np.array2string(rel(st, 'icosahedron'), precision=4)}")
    st = rnd.icosahedron_core(r_opt)["steiner"]
    print(f"  least-squares optimum rounding = {r_opt:.5f}: {fmt(st)} rel "
          f"{np.array2string(rel(st, 'icosahedron'), precision=4)}  (default {tp.ICOSAHEDRON_ROUNDING})")
    res["icosahedron"] = {"optimum_rounding": r_opt, "steiner": st}

    print("== platelet: rounded hexagonal prism vs Table 1 (209.6, 34.6, 0.555)")
    p = platelet_scan()
    print("  SPEC aspect h/s = 0.1, rounding scan:")
    for r, st in p["aspect_0.1_scan"]:
        print(f"  rounding {r:.4f}  {fmt(st)}  rel {np.array2string(rel(st, 'platelet'), precision=4)}")
    st = rnd.prism_core(p["aspect_0.1_opt"], 0.1)["steiner"]
    print(f"  aspect 0.1 optimum rounding {p['aspect_0.1_opt']:.4f}: rel {np.array2string(rel(st, 'platelet'), precision=4)}")
    a, r, st = p["flat_opt"]
    print(f"  flat-hexagon offset (rounding = h/2), E_C/E_G fit: aspect {a:.4f} rounding {r:.4f}: "
          f"{fmt(st)} rel {np.array2string(rel(st, 'platelet'), precision=4)}")
    a, r = p["two_param_opt"]
    st = rnd.prism_core(r, a)["steiner"]
    print(f"  two-parameter optimum aspect {a:.5f} rounding {r:.5f}: {fmt(st)} rel "
          f"{np.array2string(rel(st, 'platelet'), precision=4)}  (defaults {tp.PLATELET_ASPECT}, {tp.PLATELET_ROUNDING})")
    res["platelet"] = {"two_param_optimum": {"aspect": a, "rounding": r, "steiner": st},
                       "aspect_0.1_optimum_rounding": p["aspect_0.1_opt"],
                       "flat_hexagon": {"aspect": p["flat_opt"][0], "rounding": p["flat_opt"][1],
                                        "steiner": p["flat_opt"][2]}}

    if not args.no_mesh:
        print(f"== mesh check at {args.n} vertices (defaults), vs Table 1")
        res["mesh"] = {}
        for name in tp.TEMPLATE_NAMES:
            t0 = time.perf_counter()
            t = tp.make_template(name, n_vertices=args.n)
            dt = time.perf_counter() - t0
            mv = mesh_values(t)
            ref = TABLE1[name]
            print(f"  {name:12s} build {dt:5.2f}s  obtuse {t.meta['obtuse_fraction']:.4f}")
            for k in ("E_W", "E_H", "E_H_unsigned", "E_H_edges", "E_C", "E_G"):
                tk = ref["E_H" if k.startswith("E_H") else k]
                exact = t.meta.get("steiner", {}).get("E_H" if k.startswith("E_H") else k)
                ex = f" closed form {exact:9.4f} ({mv[k] / exact - 1:+.4f})" if exact is not None else ""
                print(f"    {k:13s} {mv[k]:9.4f}  Table 1 {tk:7.3f} ({mv[k] / tk - 1:+.4f}){ex}")
            res["mesh"][name] = {"values": mv, "build_seconds": dt, "obtuse_fraction": t.meta["obtuse_fraction"],
                                 "quality": t.meta["quality"]}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
