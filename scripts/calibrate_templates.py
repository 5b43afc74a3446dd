"""How the default shape parameters of the icosahedron and platelet templates were found.

1. Closed-form (Steiner) values of E_W, E_C, E_G across the rounding family,
   against Table 1, and the closed-form optimum: least squares in the
   relative residuals of E_W, E_C, E_G (equal weights).  Icosahedron: one
   parameter (rounding).  Platelet: the rounded prism of SPEC's nominal
   aspect 0.1 (one parameter), the flat-hexagon offset (rounding = h/2), and
   the two-parameter family (aspect, rounding).  This step explains the
   family; its optimum is only the starting point of step 2.
2. The mesh-level fit that gives the defaults: the same least squares on the
   mesh values at the finest default resolution (40,962 vertices).  The
   vertex-based E_W converges only at first order on these offset surfaces
   (curvature jumps), so at 40,962 vertices it is 2 % (icosahedron) and 4 %
   (platelet) below its closed form, while E_C and E_G agree to ~1e-4.  Each
   iteration builds the mesh at the current parameters, measures the
   mesh/closed-form ratio of E_W, E_C and E_G, multiplies the closed forms by
   these ratios and re-solves; the ratios barely depend on the parameters, so
   this fixed point converges in 3 builds per shape (tolerance 2e-5).
3. The mesh check of the defaults in shapes.templates at the finest
   resolution, against Table 1 and the closed forms (both E_H conventions
   are printed; E_H is not calibrated), with mesh quality and build times.

Result (printed by step 2, rounded into shapes.templates): icosahedron
rounding 0.3461; platelet aspect 0.10659, rounding 0.11544.

Usage: python scripts/calibrate_templates.py [--n 40962] [--json out.json] [--no-mesh] [--no-fit]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from relax.mesh import geometry as g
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


def build(name, params, n):
    """Template ``name`` with shape parameters ``params`` (rounding,) or (aspect, rounding)."""
    if name == "icosahedron":
        return tp.icosahedron(n_vertices=n, rounding=params[0])
    return tp.platelet(n_vertices=n, aspect=params[0], rounding=params[1])


def closed_form(name, params):
    if name == "icosahedron":
        return rnd.icosahedron_core(params[0])["steiner"]
    return rnd.prism_core(params[1], params[0])["steiner"]


def corrected_fit(name, ratio, p0):
    """Least squares of the relative residuals of ``ratio[k] * closed_form[k]`` against Table 1."""
    r = np.array([ratio[k] for k in KEYS])

    def res(p):
        try:
            st = closed_form(name, p)
        except ValueError:
            return np.full(3, 10.0)
        return r * np.array([st[k] for k in KEYS]) / np.array([TABLE1[name][k] for k in KEYS]) - 1.0

    if name == "icosahedron":
        lo, hi = [0.05], [0.95]
    else:
        lo, hi = [0.05, 0.02], [0.2, 0.3]
    opt = least_squares(res, p0, bounds=(lo, hi), xtol=1e-14, ftol=1e-14)
    return [float(x) for x in opt.x], res(opt.x)


def mesh_fit(name, p0, n, tol=2e-5, max_builds=5, verbose=True):
    """Fit the shape parameters on the mesh values at ``n`` vertices (fixed point).

    The mesh values differ from the closed forms mainly in E_W (first-order
    convergence of the vertex-based Willmore energy on the offset surfaces, a
    few per cent at 40,962 vertices); E_C and E_G agree to ~1e-3.  Each step
    builds the mesh at the current parameters, measures the mesh/closed-form
    ratio of each of E_W, E_C, E_G and re-solves the closed-form least squares
    with the closed forms multiplied by these ratios.  The ratios vary slowly
    with the parameters, so the iteration converges in 2-3 builds.
    """
    p = [float(x) for x in p0]
    history = []
    for _ in range(max_builds):
        t0 = time.perf_counter()
        t = build(name, p, n)
        dt = time.perf_counter() - t0
        mv = mesh_values(t)
        st = t.meta["steiner"]
        ratio = {k: mv[k] / st[k] for k in KEYS}
        p_new, pred = corrected_fit(name, ratio, p)
        history.append({"params": list(p), "mesh": {k: mv[k] for k in KEYS}, "ratio": ratio,
                        "mesh_rel": rel(mv, name).tolist(), "build_seconds": dt, "next": p_new,
                        "predicted_rel": pred.tolist()})
        if verbose:
            print(f"  build at {np.array2string(np.array(p), precision=6)}: mesh {fmt(mv)} rel "
                  f"{np.array2string(rel(mv, name), precision=4)}  mesh/closed "
                  f"{np.array2string(np.array([ratio[k] for k in KEYS]), precision=5)}  -> "
                  f"{np.array2string(np.array(p_new), precision=6)}", flush=True)
        if max(abs(a - b) for a, b in zip(p_new, p)) < tol:
            break
        p = p_new
    return p, history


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
    ap.add_argument("--no-mesh", action="store_true", help="skip the mesh-level fit and the mesh check")
    ap.add_argument("--no-fit", action="store_true", help="skip the mesh-level fit (step 2)")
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

    if not (args.no_mesh or args.no_fit):
        defaults = {"icosahedron": [tp.ICOSAHEDRON_ROUNDING], "platelet": [tp.PLATELET_ASPECT, tp.PLATELET_ROUNDING]}
        start = {"icosahedron": [r_opt], "platelet": list(p["two_param_opt"])}
        names = {"icosahedron": "rounding", "platelet": "aspect, rounding"}
        for name in ("icosahedron", "platelet"):
            print(f"== {name}: mesh-level fit at {args.n} vertices ({names[name]}), "
                  f"from the closed-form optimum {np.array2string(np.array(start[name]), precision=6)}")
            pf, hist = mesh_fit(name, start[name], args.n)
            last = hist[-1]
            print(f"  fitted {names[name]} = {np.array2string(np.array(pf), precision=6)} after {len(hist)} builds; "
                  f"mesh rel at the last build {np.array2string(np.array(last['mesh_rel']), precision=4)}; "
                  f"closed-form rel {np.array2string(rel(closed_form(name, pf), name), precision=4)}  "
                  f"(defaults {defaults[name]})")
            res[name]["mesh_fit"] = {"n_vertices": args.n, "params": pf, "history": hist,
                                     "closed_form_at_fit": closed_form(name, pf)}

    if not args.no_mesh:
        print(f"== mesh check at {args.n} vertices (defaults), vs Table 1")
        res["mesh"] = {}
        for name in tp.TEMPLATE_NAMES:
            t0 = time.perf_counter()
            t = tp.make_template(name, n_vertices=args.n)
            dt = time.perf_counter() - t0
            mv = mesh_values(t)
            ref = TABLE1[name]
            q = t.meta["quality"]
            print(f"  {name:12s} build {dt:5.2f}s  obtuse {q['obtuse_fraction']:.4f}  min angle "
                  f"{q['min_angle_deg']:.1f} deg  shortest edge {q['edge_min']:.4f}")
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
