#!/usr/bin/env python
"""Speed of the hot paths, as a table and as JSON.

    python scripts/benchmark.py                  # all cases
    python scripts/benchmark.py --case stress22k --repeat 9 --json bench.json

Every case reports the median (and min/max) wall time of ``--repeat`` runs
after a warm-up (numba compilation excluded), its target where the issues set
one, and the ratio against a baseline measured in the same run:

- ``stress22k``: E_S at the optimal flux on a 22k-vertex mesh (the authors'
  ico5.msh when ../shared/reference is present, else our icosahedron at
  22,380 vertices), from raw arrays, factorisation included.  Baseline: the
  textbook route, scipy's ``spsolve`` on the bordered (KKT) system for the two
  right-hand sides.  Target: well under 1 s on one core.
- ``geometric10k``: energy + gradient of E_W, E_H, E_C, E_G (and dV/dx) at
  10,242 vertices through the fused kernel.  Baseline: the five per-term
  modules called one after the other.  Target: <= 1 ms.
- ``stretching10k``: E_S + gradient at 10,242 vertices as the relaxer calls it: random walks of
  small normal displacements (1e-4 and 1e-3 of the edge length per call) after a cache reset,
  stale-factor PCG (sigma and the adjoint in one four-column iteration) with refactorisations
  timed as they occur.  Baseline: the same calls
  factorising every time.  Target: <= 20 ms (median per call).
- ``relax10k``: the same target inside a real relaxation: ``relax_droplet`` on the 10,242-vertex
  icosahedron template at r = 10, Gamma = 0.33, Upsilon = 4, Pi = 0 for 150 iterations; median and
  mean wall time of ``DropletObjective.__call__`` (every term, stretching included, factorisations
  included where they occur), factorisations and sweeps of the factor per call; the run is
  deterministic, so it is repeated (min(3, --repeat // 2) times) and each evaluation's best time
  kept.  Baseline: the same relaxation with the stress solver's reuse path off.  Target: <= 20 ms
  (median per evaluation).
- ``relax2562``: the icosahedron-to-sphere relaxation (r = 0.5, Gamma = 3,
  Upsilon = Pi = 0) at 2,562 vertices to convergence.  Baseline: Surface
  Evolver on the same mesh, when installed.
- ``import``: first import + first energy evaluation in a fresh interpreter,
  with a cold numba cache (empty NUMBA_CACHE_DIR) and with a warm one.
  Targets: < 30 s cold, < 3 s warm.
- ``process2562``, ``process10242``: the WHOLE PROCESS of ``scripts/relax_shape.py --shape
  icosahedron --vertices N --r 0.5 --gamma 3 --out <tmp>`` (final.png included) as a subprocess,
  warm caches (numba, templates; one untimed run first), median of the repeats.  Baseline: Surface
  Evolver's coarse-to-fine run of the same problem in the same benchmark run: the 642-vertex
  template relaxed (g steps, then hessian_seek to convergence), refined (``r``) and relaxed again
  up to N vertices, its whole process timed; ours and Evolver's runs alternate, and the medians of
  the pairwise ratios are printed beside the ratio of the medians (the machine's speed drifts by
  tens of per cent over minutes).  Printed: the time ratio ours / Evolver (issue 10's
  targets: <= 0.5 at 2,562, <= 0.25 at 10,242), and the process minus its relaxation
  (summary.json's ``seconds``) with and without the render (targets <= 2 s and <= 1 s).
- ``startup``: warm ``scripts/relax_shape.py --help`` (target <= 0.3 s), ``python -c "import
  relax"`` and ``"import shapes.templates"`` against a bare ``python -c pass``, each a fresh process.
- ``templates``: the icosahedron template at 2,562, 10,242 and 40,962 vertices built afresh
  (``make_template(..., cache=False)``, kernels compiled) against loaded from the template cache
  (a temporary cache folder).
- ``factorisations``: the two factorisations the relaxer keeps (the stress problem's pinned
  cotangent Laplacian, the bending metric's ``L + alpha M``) at 10,242 and 40,962 vertices: factor
  time, solves of 1 and 12 right-hand sides, peak and kept memory, for ours (relax.linalg: SuperLU
  without pivoting in nested-dissection order, compiled LDL^T sweeps) and for every library
  installed (``pip install -e '.[bench]'``: cholespy's CHOLMOD, pyamg; scikit-sparse's CHOLMOD
  when present), each in its own single-threaded process (scripts/linalg_bench.py); ratios
  library / ours from the same run.
- ``linalg_scaling``: the same for ours and the CHOLMOD libraries at 10,242 / 40,962 / 163,842 /
  655,362 vertices, with the log-log slopes of time and peak memory against N (a few minutes).
- ``metric_backends``: the whole icosahedron -> sphere relaxation (r 0.5, Gamma 3) at 40,962
  vertices with the bending metric factorised by ours and by cholespy (an adapter in
  scripts/linalg_bench.py), interleaved in one process: time ratio, energy and lambda_min differences.
- ``c2f_vs_evolver``: the scaling case's coarse-to-fine process (from 642) and Surface Evolver's
  coarse-to-fine + hessian_seek at 40,962 and 163,842 vertices in alternating pairs
  (min(5, --repeat) and min(3, --repeat)): medians, and the median of the pairwise ratios (the machine's speed
  drifts by tens of per cent over minutes, so one run of each is not a ratio).  Target 0.15.
- ``render``: ``relax.viz.render.render_field`` of H on the 2,562-vertex template in fresh
  processes: the first picture of each (pyvista import, plotter, GL context; target <= 2 s) and
  the later ones (median; target <= 0.4 s), and any VTK warning printed.
- ``descriptors``: the shape analysis (facets, principal moments, convex-hull deficit) and the
  whole descriptor set at 10,242 and 163,842 vertices.  Baseline: trimesh's implementation of
  each piece (``Trimesh.facets``, ``principal_inertia_components``, ``convex_hull.volume``).
- ``vtu``: ``write_vtu`` of a 10,242-vertex mesh with final.vtu's fields, raw binary (the
  snapshots) against meshio's zlib compression (final.vtu, the sweep's meshes).
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REF = HERE.parent.parent / "shared" / "reference"


def _times(fn, repeat, warmup=1):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "runs": repeat}


def case_stress22k(repeat):
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from relax.mesh import geometry as geo
    from relax.mesh.defects import read_defects, snap_to_vertices
    from relax.energy.total import normalise_to_unit_radius
    from relax.stress import charge_density, solve_stress

    if (REF / "ico5.msh").exists():
        from relax.io import read_mesh

        m = read_mesh(REF / "ico5.msh")
        v, _ = normalise_to_unit_radius(m.vertices, m.faces)
        f = np.asarray(m.faces)
        d = read_defects(REF / "def_faces.tmp")
        dv = snap_to_vertices(d.positions, v, center=np.zeros(3))
        source = "ico5.msh (authors')"
    else:
        from shapes.templates import icosahedron

        t = icosahedron(n_vertices=22380)
        v, f, d, dv = t.mesh.vertices, t.mesh.faces, t.defects, t.defect_vertices
        source = "icosahedron template"

    def ours():
        return solve_stress(v, f, d, dv).energy

    def baseline():
        L = geo.cotan_laplacian(v, f)
        A = geo.mixed_voronoi_areas(v, f)
        K = geo.angle_deficit(v, f)
        e0, e1 = charge_density(v, f, d, dv, areas=A)
        n = len(v)
        kkt = sp.bmat([[L, sp.csr_matrix(A[:, None])], [sp.csr_matrix(A[None, :]), None]], format="csc")
        rhs = np.zeros((n + 1, 2))
        rhs[:n, 0] = K - e0
        rhs[:n, 1] = -e1
        sol = spla.spsolve(kkt, rhs)
        s0, s1 = sol[:n, 0], sol[:n, 1]
        a, b, c = A @ (s0 * s0), A @ (s0 * s1), A @ (s1 * s1)
        phi = -b / c
        s = s0 + phi * s1
        return 0.5 * A @ (s * s)

    e_ours, e_base = ours(), baseline()
    t_ours = _times(ours, repeat)
    t_base = _times(baseline, max(3, repeat // 2))
    return {"case": "stress22k", "what": f"E_S at optimal Phi, {len(v)} vertices, {source}, from raw arrays",
            "ours": t_ours, "baseline": t_base, "baseline_what": "scipy spsolve on the bordered system",
            "ratio": t_base["median_s"] / t_ours["median_s"], "target_s": 1.0,
            "check": {"E_S": e_ours, "E_S_baseline": e_base}}


def _template10k():
    from shapes.templates import icosahedron

    t = icosahedron(n_vertices=10242)
    return np.array(t.mesh.vertices), np.array(t.mesh.faces), t.defects, np.array(t.defect_vertices)


def case_geometric10k(repeat):
    from relax.energy.buoyancy import buoyancy_energy_and_gradient
    from relax.energy.capillary import capillary_energy_and_gradient
    from relax.energy.fused import FusedWorkspace, geometric_energies_and_gradients
    from relax.energy.spontaneous import spontaneous_curvature_energy_and_gradient
    from relax.energy.volume import volume_and_gradient
    from relax.energy.willmore import willmore_energy_and_gradient

    v, f, _, _ = _template10k()
    ws = FusedWorkspace(len(v), len(f))

    def ours():
        return geometric_energies_and_gradients(v, f, 1.0, -0.5, 0.75, 1e-3, workspace=ws)

    def baseline():
        willmore_energy_and_gradient(v, f)
        spontaneous_curvature_energy_and_gradient(v, f)
        capillary_energy_and_gradient(v, f)
        buoyancy_energy_and_gradient(v, f)
        volume_and_gradient(v, f)

    t_ours = _times(ours, repeat * 20, warmup=5)
    t_base = _times(baseline, repeat * 10, warmup=3)
    return {"case": "geometric10k", "what": f"E_W, E_H, E_C, E_G values + gradient + dV/dx, {len(v)} vertices",
            "ours": t_ours, "baseline": t_base, "baseline_what": "the five per-term kernels in turn",
            "ratio": t_base["median_s"] / t_ours["median_s"], "target_s": 1e-3}


def case_stretching10k(repeat):
    from relax.energy.stretching import reset_stretching_cache, stretching_energy_and_gradient
    from relax.energy import stretching as _st
    from relax.stress import StressSolver

    v, f, d, dv = _template10k()
    edge = float(np.mean(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)))
    calls = max(40, 15 * repeat)
    warm = StressSolver(v, f, d, dv)            # compile every kernel outside the timings
    warm.energy_and_gradient(v)
    warm.energy_and_gradient(v * (1 + 1e-6))

    def walk(rel, seed):
        rng = np.random.default_rng(seed)
        x, out = v.copy(), []
        for _ in range(calls):
            x = x + rel * edge * rng.standard_normal(v.shape)
            out.append(x)
        return out

    def sequences(xs):
        """Per-call wall times through the relaxer's entry point (the wrapper's cache) after a reset,
        and of the baseline on the same calls, interleaved so that both see the same machine load."""
        reset_stretching_cache()
        # the baseline is built like the cache's solver (ordering from the first call's positions):
        # the pinned vertex changes the results at ~1e-12, the reuse path changes them at ~1e-13
        base = StressSolver(xs[0], f, d, dv, reuse=False)
        ts, tb, out, ref = [], [], [], []
        for x in xs:
            t0 = time.perf_counter()
            out.append(stretching_energy_and_gradient(x, f, d, dv))
            t1 = time.perf_counter()
            ref.append(stretching_energy_and_gradient(x, f, d, dv, solver=base))
            t2 = time.perf_counter()
            ts.append(t1 - t0)
            tb.append(t2 - t1)
        return ts, tb, out, ref, dict(_st._LAST["solver"].stats)

    def summary(t):
        return {"median_s": statistics.median(t), "mean_s": statistics.fmean(t), "min_s": min(t),
                "max_s": max(t), "runs": len(t)}

    row = {"case": "stretching10k", "target_s": 20e-3, "sequences": {}}
    for rel in (1e-4, 1e-3):
        xs = walk(rel, seed=int(rel * 1e4) + 1)
        ts, tb, out, ref, stats = sequences(xs)
        err_e = max(abs(a[0] - b[0]) / abs(b[0]) for a, b in zip(out, ref))
        err_g = max(np.linalg.norm(a[1] - b[1]) / np.linalg.norm(b[1]) for a, b in zip(out, ref))
        t_ours, t_base = summary(ts), summary(tb)
        row["sequences"][f"{rel:g}"] = {
            "ours": t_ours, "baseline": t_base, "ratio": t_base["median_s"] / t_ours["median_s"],
            "factorizations": stats["factorizations"], "calls": stats["calls"],
            "preconditioner_applications_per_call": stats["applications"] / stats["calls"],
            "fallbacks": stats["fallbacks"], "max_rel_err_energy": err_e, "max_rel_err_gradient": err_g}
    main = row["sequences"]["0.001"]
    row.update(ours=main["ours"], baseline=main["baseline"], ratio=main["ratio"],
               what=(f"E_S + gradient, {len(v)} vertices, {calls}-call random walks (1e-4 and 1e-3 edge "
                     f"per call) after a reset, stale-factor PCG, refactorisations timed as they occur; "
                     f"row: 1e-3 walk ({main['factorizations']} factorisations, "
                     f"{main['preconditioner_applications_per_call']:.2f} sweeps of the factor per call), "
                     f"1e-4: median {row['sequences']['0.0001']['ours']['median_s'] * 1e3:.2f} ms "
                     f"({row['sequences']['0.0001']['factorizations']} factorisations, "
                     f"{row['sequences']['0.0001']['preconditioner_applications_per_call']:.2f} sweeps)"),
               baseline_what="the same calls factorising every time (reuse=False)")
    return row


def case_relax2562(repeat):
    from relax.energy.total import Parameters
    from relax.workflows.evolver import evolver_available, run_evolver
    from relax.optimize import RelaxOptions, relax_droplet
    from shapes.templates import icosahedron

    t = icosahedron(n_vertices=2562)
    v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
    params = Parameters(r=0.5, gamma=3.0)
    last = {}

    def ours():
        res = relax_droplet(v, f, None, None, params, RelaxOptions())
        last["ours"] = res

    reps = max(3, repeat // 2)
    t_ours = _times(ours, reps)
    res = last["ours"]
    row = {"case": "relax2562", "what": f"icosahedron -> sphere, r = 0.5, Gamma = 3, {len(v)} vertices, to convergence",
           "ours": t_ours, "target_s": None,
           "check": {"E": res.fun, "E_over_3pi_minus_1": res.fun / (3 * np.pi) - 1, "status": res.status,
                     "iterations": res.nit, "volume_error": res.volume_error}}
    if evolver_available():
        def evo():
            last["evo"] = run_evolver(v, f, 0.5, 3.0)

        t_evo = _times(evo, reps, warmup=0)
        e = last["evo"]
        row.update(baseline=t_evo, baseline_what="Surface Evolver 2.70 (star_perp_sq_mean_curvature, h_zero, "
                                                 "fixed-volume body, g then hessian_seek), same mesh",
                   ratio=t_evo["median_s"] / t_ours["median_s"])
        row["check"].update(E_evolver=e["energy"], evolver_converged=e["converged"])
    else:
        row["baseline_what"] = "Surface Evolver not installed (apt-get install evolver-nox)"
    return row


def case_relax10k(repeat):
    """The objective evaluations of a real relaxation at 10,242 vertices (issue 4's target)."""
    from relax import stress as _stress
    from relax.energy.total import Parameters
    from relax.optimize import DropletObjective, RelaxOptions, relax_droplet
    from shapes.templates import make_template

    t = make_template("icosahedron", n_vertices=10242)
    v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
    d, dv = t.defects, np.array(t.defect_vertices)
    params = Parameters(10, 0.33, 4, 0)

    def run(max_iter, reuse=True):
        """One relaxation; per evaluation: wall time of DropletObjective.__call__ and the stress
        solver's record of the call (class-level wrappers, removed afterwards)."""
        rec = []
        call0, init0 = DropletObjective.__call__, _stress.StressSolver.__init__

        def call(self, u):
            t0 = time.perf_counter()
            out = call0(self, u)
            dt = time.perf_counter() - t0
            s = self.stress_solver
            rec.append((dt, dict(s.last) if s is not None else {}))
            return out

        def init(self, *a, **k):
            init0(self, *a, **dict(k, reuse=False))

        DropletObjective.__call__ = call
        if not reuse:
            _stress.StressSolver.__init__ = init
        try:
            t0 = time.perf_counter()
            res = relax_droplet(v, f, d, dv, params, RelaxOptions(max_iter=max_iter))
            total = time.perf_counter() - t0
        finally:
            DropletObjective.__call__ = call0
            _stress.StressSolver.__init__ = init0
        fact = sum(bool(r[1].get("factorized")) for r in rec)
        sweeps = [sum(r[1]["applications"]) for r in rec if r[1] and not r[1]["factorized"]]
        info = {"evaluations": len(rec), "factorizations": fact,
                "factorizations_per_100_evaluations": 100.0 * fact / len(rec),
                "sweeps_per_reuse_evaluation": statistics.fmean(sweeps) if sweeps else 0.0,
                "relaxation_s": total, "status": res.status, "iterations": res.nit, "E": res.fun}
        return [r[0] for r in rec], info

    def timed(reuse):
        """Repeated identical relaxations (deterministic: same evaluations, checked); per evaluation
        the best of the runs, so that a load spike on the machine does not enter a single sample."""
        runs = [run(150, reuse) for _ in range(reps)]
        info = runs[0][1]
        same = all(len(t) == len(runs[0][0]) and i["E"] == info["E"] for t, i in runs)
        if not same:
            raise RuntimeError("repeated relaxations differ: the run is not deterministic")
        best = [min(ts) for ts in zip(*(t for t, _ in runs))]
        stats = {"median_s": statistics.median(best), "mean_s": statistics.fmean(best), "min_s": min(best),
                 "max_s": max(best), "runs": len(best), "repeats": reps,
                 "first_run": {"median_s": statistics.median(runs[0][0]), "mean_s": statistics.fmean(runs[0][0])}}
        info["relaxation_s"] = min(i["relaxation_s"] for _, i in runs)
        return stats, info

    reps = max(1, min(3, repeat // 2))
    run(3)                       # compile every kernel of the relaxer outside the timings
    run(3, reuse=False)
    t_ours, i_ours = timed(True)
    t_base, i_base = timed(False)
    return {"case": "relax10k",
            "what": (f"DropletObjective evaluations of relax_droplet (icosahedron, {len(v)} vertices, "
                     f"r = 10, Gamma = 0.33, Upsilon = 4, Pi = 0, 150 iterations: {i_ours['evaluations']} "
                     f"evaluations, {i_ours['factorizations']} factorisations, "
                     f"{i_ours['sweeps_per_reuse_evaluation']:.2f} sweeps of the factor per reuse call); "
                     f"median per evaluation (best of {reps} identical runs each), mean "
                     f"{t_ours['mean_s'] * 1e3:.2f} ms (baseline mean {t_base['mean_s'] * 1e3:.2f} ms)"),
            "ours": t_ours, "baseline": t_base, "ratio": t_base["median_s"] / t_ours["median_s"],
            "baseline_what": "the same relaxation with the stress solver's reuse path off (factorises every call)",
            "target_s": 20e-3, "check": {"ours": i_ours, "baseline": i_base}}


_IMPORT_SNIPPET = (
    "import time; t=time.perf_counter(); import numpy as np; "
    "from shapes.templates import sphere; from relax.tables.table1 import table_row; "
    "from relax.optimize import DropletObjective; from relax.energy.total import Parameters; "
    "s=sphere(n_vertices=642); table_row(s.mesh.vertices, s.mesh.faces, s.defects, s.defect_vertices); "
    "o=DropletObjective(s.mesh.vertices, s.mesh.faces, s.defects, s.defect_vertices, "
    "Parameters(1.0, 1.0, 1.0, 0.0), 4*np.pi/3, None); o(o.initial_u()); print(time.perf_counter()-t)"
)


def case_import(repeat):
    def once(cache_dir):
        env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", _IMPORT_SNIPPET], check=True, env=env, capture_output=True)
        return time.perf_counter() - t0

    with tempfile.TemporaryDirectory() as d:
        cold = once(d)
        warm = [once(d) for _ in range(max(3, repeat // 2))]
    return {"case": "import", "what": "fresh interpreter: import, first Table 1 row and first relaxer evaluation",
            "ours": {"median_s": statistics.median(warm), "min_s": min(warm), "max_s": max(warm), "runs": len(warm)},
            "target_s": 3.0, "cold": {"seconds": cold, "target_s": 30.0}}


def _env():
    """The environment of the timed subprocesses: this checkout first on the path."""
    root = str(HERE.parent)
    pp = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONPATH=root + (os.pathsep + pp if pp else ""),
                MPLBACKEND=os.environ.get("MPLBACKEND", "Agg"))


@functools.cache
def _warm_bytecode():
    """Compile the checkout's modules to byte code once (``compileall``), untimed: what Python does on
    the first import of each anywhere PYTHONDONTWRITEBYTECODE is unset.  Where it is set (this machine's
    environment sets it), every process would otherwise compile the package's ~100 modules from source
    again (0.06-0.08 s of a 3 s process); the numba caches are warmed the same way (an untimed run)."""
    import compileall

    for d in ("relax", "shapes"):
        compileall.compile_dir(str(HERE.parent / d), quiet=1, workers=1)


def _wall(argv, env=None):
    """Run ``argv`` to its end: ``(wall seconds, CompletedProcess)``, the latter with ``peak_MB``, the
    process's own peak resident memory (``ru_maxrss`` from ``os.wait4``: the scripts end by ``os._exit``,
    so nothing inside them can report it at exit).  A failing process raises with its stderr.  The
    checkout's byte code is compiled first (:func:`_warm_bytecode`)."""
    _warm_bytecode()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, env=env or _env(), stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        dt = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        p = subprocess.CompletedProcess(argv, proc.returncode, out.read().decode(errors="replace"),
                                        err.read().decode(errors="replace"))
    p.peak_MB = usage.ru_maxrss / 1024.0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, argv))} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return dt, p


def _summary_stats(ts):
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "runs": len(ts)}


def _process_case(n, repeat):
    """Whole relax_shape.py processes at n vertices against Evolver's coarse-to-fine run."""
    from relax.workflows.evolver import evolver_available, run_evolver
    from shapes.templates import make_template

    script = HERE / "relax_shape.py"
    reps = max(3, repeat // 2)
    args = ["--shape", "icosahedron", "--vertices", str(n), "--r", "0.5", "--gamma", "3", "--quiet"]
    with tempfile.TemporaryDirectory(prefix="bench_process_") as tmp:
        def run(k, render=True):
            out = Path(tmp) / f"run{k}{'' if render else '_nr'}"
            dt, _ = _wall([sys.executable, str(script), *args, "--out", str(out)]
                          + ([] if render else ["--no-render"]))
            summ = json.loads((out / "summary.json").read_text())
            if render and summ["outputs"]["png"] != "final.png":
                raise RuntimeError("final.png was not written")
            return dt, summ["seconds"], summ

        have_evo = evolver_available()
        if have_evo:
            refinements = _refinements_to(n)
            t = make_template("icosahedron", n_vertices=642)
            v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
        run("warm")                                  # numba and template caches warm, not timed
        # ours and Evolver alternate, so that each pair sees the same state of the machine (its
        # speed drifts by tens of per cent over minutes); the pairwise ratios are reported beside
        # the ratio of the medians
        with_png, evo = [], []
        for k in range(reps):
            with_png.append(run(k))
            if have_evo:
                evo.append(run_evolver(v, f, 0.5, 3.0, refinements=refinements))
        no_png = [run(k, render=False) for k in range(reps)]
    whole = [w for w, _, _ in with_png]
    rest = [w - s for w, s, _ in with_png]
    rest_nr = [w - s for w, s, _ in no_png]
    summ = with_png[0][2]
    row = {"case": f"process{n}",
           "what": f"whole process of scripts/relax_shape.py (icosahedron -> sphere, r = 0.5, Gamma = 3, {n} "
                   f"vertices, final.png), warm caches, median of {reps}",
           "ours": _summary_stats(whole), "target_s": None,
           "minus_relaxation": {"with_render": _summary_stats(rest), "without_render": _summary_stats(rest_nr),
                                "relaxation_s": statistics.median(s for _, s, _ in with_png),
                                "targets_s": {"with_render": 2.0, "without_render": 1.0}},
           "check": {"E": summ["final"]["E"], "status": summ["status"], "iterations": summ["iterations"]}}
    notes = [f"process minus relaxation: {statistics.median(rest):.2f} s with the render (target <= 2 s), "
             f"{statistics.median(rest_nr):.2f} s without (target <= 1 s); relaxation itself "
             f"{row['minus_relaxation']['relaxation_s']:.2f} s"]
    if have_evo:
        t_evo = _summary_stats([e["seconds"] for e in evo])
        paired = [w / e["seconds"] for (w, _, _), e in zip(with_png, evo)]
        paired_compute = [s_ / e["seconds"] for (_, s_, _), e in zip(with_png, evo)]
        row["paired"] = {"time_ratio_vs_evolver": statistics.median(paired),
                         "compute_ratio_vs_evolver": statistics.median(paired_compute),
                         "time_ratios": paired, "compute_ratios": paired_compute}
        target = {2562: 0.5, 10242: 0.25}.get(n)
        ratio = row["ours"]["median_s"] / t_evo["median_s"]
        row.update(baseline=t_evo, ratio=t_evo["median_s"] / row["ours"]["median_s"],
                   time_ratio_vs_evolver=ratio, target_time_ratio=target,
                   baseline_what=(f"Surface Evolver coarse-to-fine, whole process: the 642-vertex template, "
                                  f"{refinements} refinement(s) to {n} vertices, 5 g + hessian_seek to "
                                  f"convergence (tol 1e-8) on every level"))
        row["check"].update(E_evolver=evo[0]["energy"], evolver_converged=evo[0]["converged"])
        compute = row["minus_relaxation"]["relaxation_s"] / t_evo["median_s"]
        row.update(compute_ratio_vs_evolver=compute, target_compute_ratio=0.25 if n == 10242 else None)
        notes.insert(0, f"time ratio ours / Evolver = {ratio:.2f}" + (f" (target <= {target})" if target else "")
                     + f"; the relaxation alone (certified minimum) / Evolver = {compute:.2f}"
                     + (" (target <= 0.25)" if n == 10242 else "")
                     + f"; medians of the {reps} interleaved pairs: {row['paired']['time_ratio_vs_evolver']:.2f} and "
                       f"{row['paired']['compute_ratio_vs_evolver']:.2f}")
    else:
        row["baseline_what"] = "Surface Evolver not installed (apt-get install evolver-nox)"
    row["notes"] = notes
    return row


def case_process2562(repeat):
    return _process_case(2562, repeat)


def case_process10242(repeat):
    return _process_case(10242, repeat)


def case_startup(repeat):
    reps = max(5, repeat)
    script = HERE / "relax_shape.py"
    py = sys.executable

    def med(argv):
        _wall(argv)
        return _summary_stats([_wall(argv)[0] for _ in range(reps)])

    bare = med([py, "-c", "pass"])
    helpt = med([py, str(script), "--help"])
    imp_relax = med([py, "-c", "import relax"])
    imp_shapes = med([py, "-c", "import shapes.templates"])
    _, p = _wall([py, "-c", "import sys, relax, shapes.templates, relax.cli, relax.cli.relax_shape; "
                  "print(sorted({m.split('.')[0] for m in sys.modules} & "
                  "{'pyvista', 'vtk', 'vtkmodules', 'matplotlib', 'numba', 'scipy'}))"])
    heavy = p.stdout.strip()
    return {"case": "startup", "what": f"warm scripts/relax_shape.py --help, fresh process, median of {reps}",
            "ours": helpt, "target_s": 0.3, "baseline": bare, "baseline_what": "python -c pass",
            "imports": {"relax": imp_relax, "shapes.templates": imp_shapes, "heavy_modules_loaded": heavy},
            "notes": [f"python -c pass {bare['median_s']:.3f} s; import relax {imp_relax['median_s']:.3f} s; "
                      f"import shapes.templates {imp_shapes['median_s']:.3f} s; heavy modules after importing "
                      f"relax, shapes.templates and the CLI: {heavy}"]}


def case_templates(repeat):
    from shapes import cache
    from shapes.templates import make_template

    make_template("icosahedron", n_vertices=642, cache=False)      # compile the meshing kernels
    rows, notes = {}, []
    with tempfile.TemporaryDirectory(prefix="bench_cache_") as tmp:
        old = os.environ.get(cache.ENV_CACHE)
        os.environ[cache.ENV_CACHE] = tmp
        try:
            for n in (2562, 10242, 40962):
                t0 = time.perf_counter()
                make_template("icosahedron", n_vertices=n, cache=False)
                build = time.perf_counter() - t0
                make_template("icosahedron", n_vertices=n)            # store
                load = _times(lambda: make_template("icosahedron", n_vertices=n), max(3, repeat), warmup=0)
                rows[n] = {"build_s": build, "cached": load}
                notes.append(f"{n:6d} vertices: built {build:.2f} s, loaded {load['median_s'] * 1e3:.1f} ms")
        finally:
            if old is None:
                os.environ.pop(cache.ENV_CACHE, None)
            else:
                os.environ[cache.ENV_CACHE] = old
    b = rows[2562]
    return {"case": "templates", "what": "icosahedron template at 2562 vertices loaded from the template cache",
            "ours": b["cached"], "baseline": {"median_s": b["build_s"], "min_s": b["build_s"],
                                              "max_s": b["build_s"], "runs": 1},
            "baseline_what": "the same template built afresh (cache=False)",
            "ratio": b["build_s"] / b["cached"]["median_s"], "target_s": None, "by_vertices": rows, "notes": notes}


_RENDER_PROBE = r"""
import json, sys, time
import numpy as np
from relax.mesh import geometry as geo
from shapes.templates import make_template
t = make_template("icosahedron", n_vertices=2562)
v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
H = geo.mean_curvature(v, f)
out = sys.argv[1]
t0 = time.perf_counter()
from relax.viz.render import render_field
render_field(out + "/first.png", v, f, H, label="H (1/R)", title="first", cmap="coolwarm")
first = time.perf_counter() - t0
later = []
for k in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    render_field(out + f"/p{k}.png", v, f, H * (1 + 0.01 * k), label="H (1/R)", title="again", cmap="coolwarm")
    later.append(time.perf_counter() - t0)
print(json.dumps({"first": first, "later": later}))
"""


def case_render(repeat):
    """First picture of a fresh process (pyvista import, plotter, GL context) and the later ones."""
    reps = max(3, repeat // 2)
    firsts, later, stderr = [], [], ""
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        for k in range(reps + 1):                                   # the first process warms the disk caches
            d = Path(tmp) / str(k)
            d.mkdir()
            p = subprocess.run([sys.executable, "-c", _RENDER_PROBE, str(d), str(max(5, repeat))],
                               capture_output=True, text=True, env=dict(os.environ), check=True)
            stderr += p.stderr
            if k:
                got = json.loads(p.stdout.strip().splitlines()[-1])
                firsts.append(got["first"])
                later += got["later"]
    warn = [ln for ln in stderr.splitlines() if "WARN" in ln or "X server" in ln]
    return {"case": "render", "what": "render_field of H on the 2,562-vertex icosahedron (900 x 800), plotter reused",
            "ours": _summary_stats(later), "target_s": 0.4, "first": _summary_stats(firsts), "target_first_s": 2.0,
            "warnings": warn,
            "notes": [f"first picture of a process (pyvista import, plotter, GL context): median "
                      f"{statistics.median(firsts):.2f} s of {reps} processes (target <= 2 s); later ones "
                      f"{statistics.median(later):.3f} s (target <= 0.4 s); VTK warnings printed: {len(warn)}"]}


def case_descriptors(repeat):
    """The shape analysis at 10,242 and 163,842 vertices: ours against trimesh's implementation of each piece."""
    import trimesh
    from scipy.spatial import ConvexHull

    from relax.mesh import geometry as geo
    from relax.mesh.descriptors import facet_groups, hull_deficit, principal_inertia, shape_descriptors
    from shapes.templates import make_template

    reps = max(3, repeat // 2)
    rows, notes = {}, []
    for name, n in (("icosahedron", 10242), ("sphere", 10242), ("icosahedron", 163842), ("sphere", 163842)):
        t = make_template(name, n_vertices=n)
        v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)

        def tm():
            return trimesh.Trimesh(v, f, process=False)

        parts = {
            "descriptors_cheap": lambda: shape_descriptors(v, f, analysis=False),
            "descriptors_full": lambda: shape_descriptors(v, f),
            "facets_ours": lambda: facet_groups(v, f),
            "facets_trimesh": lambda: tm().facets,
            "inertia_ours": lambda: principal_inertia(v, f),
            "inertia_trimesh": lambda: tm().principal_inertia_components,
            "hull_ours": lambda: hull_deficit(v, f),
            "hull_qhull": lambda: 1 - geo.enclosed_volume(v, f) / ConvexHull(v).volume,
            "hull_trimesh": lambda: 1 - tm().volume / tm().convex_hull.volume,
        }
        got = {k: _times(fn, reps)["median_s"] for k, fn in parts.items()}
        rows[f"{name}{n}"] = got
        notes.append(f"{name} {n:6d} v: descriptors {got['descriptors_cheap'] * 1e3:.0f} ms cheap, "
                     f"{got['descriptors_full'] * 1e3:.0f} ms with the analysis; facets {got['facets_ours'] * 1e3:.0f} "
                     f"ms (trimesh {got['facets_trimesh'] * 1e3:.0f}); moments {got['inertia_ours'] * 1e3:.0f} ms "
                     f"(trimesh {got['inertia_trimesh'] * 1e3:.0f}); hull deficit {got['hull_ours'] * 1e3:.0f} ms "
                     f"(qhull {got['hull_qhull'] * 1e3:.0f}, trimesh {got['hull_trimesh'] * 1e3:.0f})")
    r = rows["icosahedron10242"]
    base = r["facets_trimesh"] + r["inertia_trimesh"] + r["hull_trimesh"]
    ours = r["facets_ours"] + r["inertia_ours"] + r["hull_ours"]
    return {"case": "descriptors", "what": "shape analysis (facets, moments, hull deficit), icosahedron 10,242 v",
            "ours": {"median_s": ours, "min_s": ours, "max_s": ours, "runs": reps},
            "baseline": {"median_s": base, "min_s": base, "max_s": base, "runs": reps},
            "baseline_what": "trimesh: Trimesh.facets, principal_inertia_components, convex_hull.volume",
            "ratio": base / ours, "target_s": None, "by_mesh": rows, "notes": notes}


def case_vtu(repeat):
    """Writing a 10,242-vertex .vtu with the final.vtu fields: meshio zlib (final, sweep meshes) and raw (snapshots)."""
    from relax.io import write_vtu
    from relax.stress import solve_stress
    from relax.viz.fields import surface_fields
    from shapes.templates import make_template

    v, f, d, dv = make_template("icosahedron", n_vertices=10242).arrays()
    data = surface_fields(v, f, solve_stress(v, f, d, dv), dv, d)
    k = [0]
    with tempfile.TemporaryDirectory(prefix="bench_vtu_") as tmp:
        def write(compress):
            k[0] += 1
            return write_vtu(Path(tmp) / f"m{k[0]}.vtu", v, f, data, compress=compress)

        zlib = _times(lambda: write(True), max(5, repeat))
        raw = _times(lambda: write(False), max(5, repeat))
        sizes = (write(True).stat().st_size, write(False).stat().st_size)
    return {"case": "vtu", "what": "write_vtu, 10,242 vertices, 6 point-data fields, raw binary (snapshots)",
            "ours": raw, "baseline": zlib, "baseline_what": "the same through meshio's zlib compression (final.vtu)",
            "ratio": zlib["median_s"] / raw["median_s"], "target_s": None, "bytes": {"zlib": sizes[0], "raw": sizes[1]},
            "notes": [f"zlib {zlib['median_s'] * 1e3:.1f} ms, {sizes[0] / 1e6:.2f} MB; raw {raw['median_s'] * 1e3:.1f} "
                      f"ms, {sizes[1] / 1e6:.2f} MB"]}


def _linalg_bench():
    """scripts/linalg_bench.py, the factorisation worker (each measurement in its own process)."""
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    import linalg_bench

    return linalg_bench


def _factor_rows(sizes, backends, repeat):
    """One worker row per (N, matrix, backend), with each library's ratios to ours at the same N and matrix."""
    lb = _linalg_bench()
    env, rows = _env(), []
    for n in sizes:
        for matrix in ("stress", "metric"):
            reps = min(5, repeat) if n <= 50000 else min(3, repeat) if n <= 200000 else 1
            got = lb.run_worker(n, matrix, backends, reps, env)
            ours = got[0]
            for r in got[1:]:
                if "error" not in r and "error" not in ours:
                    r["vs_ours"] = {k: r[k] / ours[k] for k in ("factor_s", "solve1_s", "solve12_s", "peak_MB")}
            rows += got
    return rows


def _factor_lines(rows):
    lines = [f"{'N':>7s} {'matrix':6s} {'backend':8s} {'factor':>8s} {'solve 1':>9s} {'solve 12':>9s} "
             f"{'peak MB':>8s} {'kept MB':>8s} {'resid':>7s}   / ours: factor, solve 1, solve 12, peak"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['n']:7d} {r['matrix']:6s} {r['backend']:8s} failed: {r['error']}")
            continue
        ratio = r.get("vs_ours")
        tail = ("   " + ", ".join(f"{ratio[k]:.2f}" for k in ("factor_s", "solve1_s", "solve12_s", "peak_MB"))
                if ratio else "")
        lines.append(f"{r['n']:7d} {r['matrix']:6s} {r['backend']:8s} {r['factor_s']:7.3f}s "
                     f"{r['solve1_s'] * 1e3:7.2f}ms {r['solve12_s'] * 1e3:7.1f}ms {r['peak_MB']:8.1f} "
                     f"{r['kept_MB']:8.1f} {r['residual']:7.0e}{tail}")
    return lines


def _factor_headline(case, what, rows, n, lib):
    """The table row of a factorisation case: our stress factorisation at ``n`` against ``lib``'s."""
    def timing(r):
        return {"median_s": r["factor_s"], "min_s": r["factor_s"], "max_s": r["factor_s"], "runs": 1}

    pick = {(r["n"], r["matrix"], r["backend"]): r for r in rows if "error" not in r}
    ours, base = pick.get((n, "stress", "ours")), pick.get((n, "stress", lib))
    row = {"case": case, "what": what, "ours": timing(ours), "rows": rows, "notes": _factor_lines(rows)}
    if base and lib != "ours":
        row.update(baseline=timing(base), ratio=base["factor_s"] / ours["factor_s"],
                   baseline_what=f"{lib}: the same stress factorisation at {n} vertices, same run")
    return row


def _libraries():
    lb = _linalg_bench()
    return ["ours"] + [b for b in lb.BACKENDS[1:] if lb.available(b)]


def case_factorisations(repeat):
    """Our LDL^T factorisations (SuperLU, nested dissection, compiled sweeps) against the libraries."""
    backends = _libraries()
    rows = _factor_rows((10242, 40962), backends, repeat)
    return _factor_headline("factorisations", "stress factorisation, 40962 vertices (the table: both "
                            "matrices, 1 and 12 right-hand sides, every library installed)", rows, 40962,
                            "cholespy" if "cholespy" in backends else backends[-1])


def case_linalg_scaling(repeat):
    """Time and peak memory of both factorisations against N up to 655,362 vertices, with log-log slopes."""
    lb = _linalg_bench()
    backends = [b for b in _libraries() if b != "pyamg"]
    sizes = (10242, 40962, 163842, 655362)
    rows = _factor_rows(sizes, backends, repeat)
    slopes, lines = {}, []
    for matrix in ("stress", "metric"):
        for b in backends:
            rs = [r for r in rows if r["matrix"] == matrix and r["backend"] == b and "error" not in r]
            if len(rs) < 2:
                continue
            ns = [r["n"] for r in rs]
            sl = {k: lb.slope(ns, [max(r[k], 1e-9) for r in rs]) for k in ("factor_s", "solve1_s", "solve12_s",
                                                                            "peak_MB")}
            slopes[f"{matrix}/{b}"] = sl
            lines.append(f"log-log slope against N, {matrix}/{b}: factor {sl['factor_s']:.2f}, solve 1 "
                         f"{sl['solve1_s']:.2f}, solve 12 {sl['solve12_s']:.2f}, peak memory {sl['peak_MB']:.2f}")
    row = _factor_headline("linalg_scaling", "stress factorisation, 655362 vertices (the table: time and "
                           "memory against N, both matrices)", rows, 655362,
                           "cholespy" if "cholespy" in backends else backends[-1])
    row["slopes"] = slopes
    row["notes"] += lines
    return row


def case_metric_backends(repeat):
    """The relaxer with the bending metric on cholespy instead of ours: does the faster solve pay?"""
    lb = _linalg_bench()
    if not lb.available("cholespy"):
        nan = float("nan")
        return {"case": "metric_backends", "what": "skipped: cholespy is not installed (pip install -e '.[bench]')",
                "ours": {"median_s": nan, "min_s": nan, "max_s": nan, "runs": 0}}
    rounds = max(3, repeat // 2)
    r = lb._worker(["relax", 40962, rounds], _env())
    if "error" in r:
        raise RuntimeError(f"metric_backends worker failed: {r['error']}")

    def stats(b):
        return _summary_stats([x["seconds"] for x in r["runs"][b]])

    o, c = r["runs"]["ours"][0], r["runs"]["cholespy"][0]
    return {"case": "metric_backends", "what": "icosahedron -> sphere, 40962 vertices, r 0.5, Gamma 3: the "
            "whole relaxation, bending metric on ours", "ours": stats("ours"), "baseline": stats("cholespy"),
            "baseline_what": "the same relaxation with the metric's SPDFactor replaced by cholespy's CHOLMOD, "
            "interleaved in one process", "ratio": r["median_s"]["cholespy"] / r["median_s"]["ours"],
            "detail": r,
            "notes": [f"median of the pairwise ratios cholespy / ours {r['pairwise_ratio_median']:.2f}; "
                      f"both {o['status']} in {o['iterations']} / {c['iterations']} iterations; E relative "
                      f"difference {r['rel_diff_E']:.1e}, lambda_min {r['rel_diff_lambda_min']:.1e}"]}


def _scaling_run(out, n, upsilon, render=False, start=0):
    """One relax_shape.py process (icosahedron -> sphere, r 0.5, Gamma 3): wall time, peak RSS, summary.
    ``start``: coarse to fine from that template (``--start-vertices``)."""
    script = HERE / "relax_shape.py"
    argv = [sys.executable, str(script), "--shape", "icosahedron", "--vertices", str(n), "--r", "0.5", "--gamma", "3",
            "--upsilon", str(upsilon), "--out", str(out), "--quiet"] + ([] if render else ["--no-render"]) \
        + (["--start-vertices", str(start)] if start else [])
    wall, p = _wall(argv)
    return wall, p.peak_MB, json.loads((out / "summary.json").read_text())


def case_scaling(repeat):
    """Icosahedron -> sphere (r 0.5, Gamma 3) to a certified minimum at 10,242 ... 655,362 vertices."""
    from relax.workflows.evolver import evolver_available, run_evolver
    from shapes.templates import make_template

    sizes = (10242, 40962, 163842, 655362)
    rows, notes = [], []
    with tempfile.TemporaryDirectory(prefix="bench_scaling_") as tmp:
        _scaling_run(Path(tmp) / "warm", 2562, 0.0)              # compile caches warm, not timed
        _scaling_run(Path(tmp) / "warm_c2f", 2562, 0.0, start=642)
        for ups, ns, start in ((0.0, sizes, 0), (4.0, (40962, 163842), 0), (0.0, sizes[1:], 642)):
            for n in ns:
                wall, rss, summ = _scaling_run(Path(tmp) / f"u{ups:g}_{n}_{start}", n, ups, start=start)
                lv_rec = (summ.get("source") or {}).get("coarse_to_fine") or {}
                rows.append({"vertices": n, "upsilon": ups, "start": start, "wall_s": wall,
                             "relaxation_s": summ["seconds"], "coarse_s": lv_rec.get("seconds", 0.0),
                             "peak_MB": rss, "iterations": summ["iterations"],
                             "coarse_iterations": [lv["iterations"] for lv in lv_rec.get("levels", [])],
                             "status": summ["status"],
                             "lambda_min": (summ.get("stability") or {}).get("lambda_min")})
        evo = {}
        if evolver_available():
            t = make_template("icosahedron", n_vertices=642)
            v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
            for n in (40962, 163842):
                k = _refinements_to(n)
                t0 = time.perf_counter()
                try:
                    e = run_evolver(v, f, 0.5, 3.0, refinements=k, timeout=600.0)
                    evo[n] = e["seconds"]
                except Exception as exc:      # the cap: Evolver did not finish within 600 s
                    evo[n] = None
                    notes.append(f"Evolver at {n}: {type(exc).__name__} after {time.perf_counter() - t0:.0f} s "
                                 f"(reported as > 600 s)")
    base = [r for r in rows if r["upsilon"] == 0.0 and not r["start"]]
    n0 = base[0]["iterations"]
    slope = float(np.polyfit(np.log([r["vertices"] for r in base]), np.log([r["wall_s"] for r in base]), 1)[0])
    c2f = [r for r in rows if r["start"]]
    slope_c2f = float(np.polyfit(np.log([r["vertices"] for r in c2f]), np.log([r["wall_s"] for r in c2f]), 1)[0])
    for r in rows:
        if r["upsilon"] == 0.0 and r["vertices"] in evo:
            e = evo[r["vertices"]]
            r["evolver_s"] = e
            r["ratio_vs_evolver"] = None if e is None else r["wall_s"] / e
    table = ["vertices  Upsilon  start  wall(s)  relax(s)  coarse(s)  peak(MB)  its  status    lambda_min  "
             "Evolver(s)  ours/Evolver"]
    for r in rows:
        e = r.get("evolver_s", "")
        table.append(f"{r['vertices']:8d}  {r['upsilon']:5g}  {r['start'] or '-':>5}  {r['wall_s']:8.1f}  "
                     f"{r['relaxation_s']:8.1f}  {r['coarse_s']:8.1f}  "
                     f"{r['peak_MB']:8.0f}  {r['iterations']:3d}  {r['status']:9s} {r['lambda_min'] or float('nan'):10.4g}"
                     f"  {('> 600' if e is None else f'{e:.1f}') if 'evolver_s' in r else '':>10s}"
                     f"  {'' if r.get('ratio_vs_evolver') is None else format(r['ratio_vs_evolver'], '.3f'):>12s}")
    notes = [f"log-log slope of wall time against N (Upsilon 0, from the template at N): {slope:.2f} (target <= "
             f"1.25); iterations {[r['iterations'] for r in base]} (<= 1.5 x the 10,242 count {n0}: "
             f"{all(r['iterations'] <= 1.5 * n0 for r in base)})",
             f"coarse to fine from 642 (--start-vertices 642): slope {slope_c2f:.2f}, fine-level iterations "
             f"{[r['iterations'] for r in c2f]}, coarse levels' {[r['coarse_iterations'] for r in c2f]}"] \
        + notes + table
    big = base[-1]
    return {"case": "scaling", "what": "icosahedron -> sphere (r 0.5, Gamma 3) to a certified minimum, whole "
            "relax_shape.py processes without the picture, 10,242 to 655,362 vertices (and Upsilon 4 at 40,962, "
            "163,842) against Surface Evolver's coarse-to-fine + hessian_seek (capped at 600 s)",
            "ours": {"median_s": big["wall_s"], "min_s": big["wall_s"], "n": 1}, "target_s": None,
            "rows": rows, "slope": slope, "slope_coarse_to_fine": slope_c2f, "notes": notes}


def _refinements_to(n, start=642):
    """Surface Evolver's refinements of the ``start``-vertex template that give exactly ``n`` vertices."""
    from relax.workflows.evolver import refined_vertex_count

    k = 0
    while refined_vertex_count(start, k) < n:
        k += 1
    if refined_vertex_count(start, k) != n:
        raise ValueError(f"{n} vertices is not {start} refined k times")
    return k


def case_c2f_vs_evolver(repeat):
    """Coarse to fine from 642 (icosahedron -> sphere, r 0.5, Gamma 3) against Surface Evolver's
    coarse-to-fine + hessian_seek at 40,962 and 163,842 vertices, in alternating pairs."""
    from relax.workflows.evolver import evolver_available, run_evolver
    from shapes.templates import make_template

    if not evolver_available():
        raise SystemExit("c2f_vs_evolver needs Surface Evolver (apt-get install evolver-nox)")
    # five pairs where a pair takes seconds, three where Evolver's run takes minutes
    pairs_at = {40962: max(1, min(repeat, 5)), 163842: max(1, min(repeat, 3))}
    t = make_template("icosahedron", n_vertices=642)
    v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
    out = {}
    with tempfile.TemporaryDirectory(prefix="bench_c2f_evo_") as tmp:
        _scaling_run(Path(tmp) / "warm", 2562, 0.0, start=642)     # compile caches warm, not timed
        for n in (40962, 163842):
            k = _refinements_to(n)
            ours, evo, peak, status = [], [], [], []
            for i in range(pairs_at[n]):
                wall, rss, summ = _scaling_run(Path(tmp) / f"c2f_{n}_{i}", n, 0.0, start=642)
                ours.append(wall)
                peak.append(rss)
                status.append(summ["status"])
                evo.append(run_evolver(v, f, 0.5, 3.0, refinements=k, timeout=600.0)["seconds"])
            out[n] = {"ours": _summary_stats(ours), "evolver": _summary_stats(evo), "ours_s": ours, "evolver_s": evo,
                      "pairwise_ratio_median": statistics.median(a / b for a, b in zip(ours, evo)),
                      "peak_MB": max(peak), "statuses": status}
    big = out[163842]
    notes = [f"{n}: ours {r['ours']['median_s']:.1f} s (runs {', '.join(f'{x:.1f}' for x in r['ours_s'])}), Evolver "
             f"{r['evolver']['median_s']:.1f} s (runs {', '.join(f'{x:.1f}' for x in r['evolver_s'])}); ratio of the "
             f"medians {r['ours']['median_s'] / r['evolver']['median_s']:.3f}, median of the pairwise ratios "
             f"{r['pairwise_ratio_median']:.3f} (target 0.15); peak {r['peak_MB']:.0f} MB; {', '.join(r['statuses'])}"
             for n, r in out.items()]
    return {"case": "c2f_vs_evolver", "what": "whole relax_shape.py process, coarse to fine from 642 (no picture), "
            "against Surface Evolver's coarse-to-fine + hessian_seek, alternating pairs, at 40,962 and 163,842",
            "ours": big["ours"], "baseline": big["evolver"], "baseline_what": "Surface Evolver, same problem, same run",
            "ratio": big["evolver"]["median_s"] / big["ours"]["median_s"], "target_ratio_vs_evolver": 0.15,
            "detail": {str(n): r for n, r in out.items()}, "notes": notes}


def case_continuation(repeat):
    """A continuation step at 10,242 vertices on the Upsilon 4 sphere branch at r 10 (corrector + certificate)
    against a cold relaxation of the icosahedron template at the same point; a 40-step branch."""
    from relax.energy.total import Parameters
    from relax.optimize import RelaxOptions, relax_droplet
    from relax.options.continuation import ContinuationOptions
    from relax.workflows.continuation import run_continuation
    from shapes.templates import make_template

    n = 10242
    p = Parameters(10.0, 0.33, 4.0, 0.0)
    v, f, d, dv = make_template("icosahedron", n_vertices=n).arrays()
    relax_droplet(*make_template("icosahedron", n_vertices=642).arrays(), p)       # compiled, not timed
    t = time.perf_counter()
    cold = relax_droplet(v, f, d, dv, p)
    t_cold = time.perf_counter() - t
    with tempfile.TemporaryDirectory(prefix="bench_cont_") as tmp:
        o = ContinuationOptions(start=0.6, stop=0.2, step=0.01, max_step=0.01, grow=1.0, vertices=n, jumps=False,
                                max_steps=40)
        t = time.perf_counter()
        info = run_continuation(Path(tmp) / "b", o, p, RelaxOptions(), shape="sphere")
        t_branch = time.perf_counter() - t
    steps = [r for r in info["rows"] if r["kind"] == "step"]
    per_step = t_branch / max(len(steps), 1)
    notes = [f"cold relaxation from the icosahedron at r 10, Gamma 0.33, Upsilon 4 ({n} v): {t_cold:.1f} s "
             f"({cold.status}, {cold.nit} its); a branch of {len(steps)} steps (Gamma 0.6 -> 0.2, dGamma 0.01) in "
             f"{t_branch:.1f} s including its first relaxation (target <= 120 s for 40 steps): {per_step:.2f} s a "
             f"step = {per_step / t_cold:.2f} x the cold relaxation (target <= 0.3)",
             f"corrector iterations per step: median {statistics.median(r['iterations'] for r in steps)}"]
    return {"case": "continuation", "what": "one continuation step (corrector + certificate) at 10,242 v, sphere "
            "branch, r 10, Upsilon 4, against a cold relaxation of the icosahedron template at the same point",
            "ours": {"median_s": per_step, "min_s": per_step, "n": len(steps)}, "target_s": 0.3 * t_cold,
            "baseline": {"median_s": t_cold, "min_s": t_cold, "n": 1}, "ratio": t_cold / per_step,
            "branch_s": t_branch, "steps": len(steps), "notes": notes}


CASES = {"stress22k": case_stress22k, "geometric10k": case_geometric10k, "stretching10k": case_stretching10k,
         "relax10k": case_relax10k, "relax2562": case_relax2562, "import": case_import,
         "startup": case_startup, "templates": case_templates, "render": case_render,
         "descriptors": case_descriptors, "vtu": case_vtu,
         "process2562": case_process2562, "process10242": case_process10242,
         "factorisations": case_factorisations, "linalg_scaling": case_linalg_scaling,
         "metric_backends": case_metric_backends, "scaling": case_scaling, "c2f_vs_evolver": case_c2f_vs_evolver,
         "continuation": case_continuation}


def format_table(rows):
    lines = [f"{'case':15s} {'median':>10s} {'min':>10s} {'target':>10s} {'baseline':>10s} {'speed-up':>9s}  what"]
    for r in rows:
        o, b = r["ours"], r.get("baseline")
        fmt = lambda s: f"{s * 1e3:8.2f}ms" if s < 1 else f"{s:8.2f} s"
        tgt = fmt(r["target_s"]) if r.get("target_s") else ""
        base = fmt(b["median_s"]) if b else ""
        ratio = f"{r['ratio']:8.2f}x" if r.get("ratio") else ""
        lines.append(f"{r['case']:15s} {fmt(o['median_s']):>10s} {fmt(o['min_s']):>10s} {tgt:>10s} {base:>10s} "
                     f"{ratio:>9s}  {r['what']}")
        if r.get("baseline_what"):
            lines.append(f"{'':15s} baseline: {r['baseline_what']}")
        for note in r.get("notes", ()):
            lines.append(f"{'':15s} {note}")
        if "cold" in r:
            lines.append(f"{'':15s} cold numba cache: {r['cold']['seconds']:.1f} s (target < 30 s); "
                         f"the median above is with a warm cache (target < 3 s)")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description="Speed of the hot paths (medians; ratios against same-run baselines)")
    p.add_argument("--case", action="append", choices=sorted(CASES), help="run only these cases (repeatable)")
    p.add_argument("--repeat", type=int, default=7, help="timed runs per case (default 7)")
    p.add_argument("--json", type=Path, help="also write the results to this JSON file")
    args = p.parse_args(argv)
    if args.repeat < 1:
        raise SystemExit("error: --repeat must be >= 1")
    rows = []
    for name in args.case or list(CASES):
        print(f"running {name} ...", file=sys.stderr, flush=True)
        rows.append(CASES[name](args.repeat))
    meta = {"python": sys.version.split()[0], "numpy": np.__version__, "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    print(format_table(rows))
    doc = {"meta": meta, "results": rows}
    text = json.dumps(doc, indent=2, default=float)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
