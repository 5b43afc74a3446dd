#!/usr/bin/env python
"""The factorisation measurements of scripts/benchmark.py (cases ``factorisations``, ``linalg_scaling``).

Measurements run in fresh single-threaded processes (OMP/OpenBLAS/MKL/numba threads 1: the
relaxer's sweeps run on one thread), one JSON line out each:

- ``linalg_bench.py time N MATRIX REPEAT BACKEND...``: the backends' factorisations and solves
  interleaved round by round in one process (each sees the same machine load), medians;
- ``linalg_bench.py relax N ROUNDS``: the icosahedron -> sphere relaxation with the bending
  metric factorised by ours and by cholespy, interleaved (:func:`measure_relaxation`);
- ``linalg_bench.py memory N MATRIX BACKEND``: one factorisation alone in its process:
  ``peak_MB`` is the growth of the resident set's high-water mark (VmHWM) over the resident set
  just before it (the factor plus the factorisation's work space), ``kept_MB`` the growth of the
  resident set while the factor is held (what a solver keeps between solves).

Matrices, built from the sphere template with N vertices:

- ``stress``: the pinned cotangent stiffness matrix of the stress problem, (N - 1) square, in the
  nested-dissection order the relaxer's stress solver uses (leaf 16, relax.energy.stretching.LEAF);
- ``metric``: ``L + alpha M`` of the bending metric (relax.optimize.metric.BendingMetric; alpha 1.0,
  one of its two factors), with the metric's nested-dissection order (leaf 64).

Backends:

- ``ours``: SuperLU without pivoting in that order and our compiled LDL^T sweeps
  (relax.linalg: natural_superlu + ldl_arrays for the stress matrix, as StressSolver._set_factor;
  SPDFactor for the metric, as BendingMetric);
- ``cholespy``: CHOLMOD through cholespy (its own ordering and analysis in every factorisation);
- ``cholmod``: CHOLMOD's supernodal Cholesky through scikit-sparse, in our order (the matrix
  passed already permuted, ``ordering_method="natural"``), when scikit-sparse is importable;
- ``pyamg``: smoothed-aggregation AMG (setup as the "factorisation") and AMG-preconditioned CG to
  a relative residual of 1e-12 per right-hand side as the "solve".

Times are medians over ``REPEAT`` factorisations and ``max(3, REPEAT)`` solves of 1 and 12
right-hand sides; ``residual`` is the worst relative residual ``|A x - b| / |b|`` of the 12-column
solve.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                 "NUMBA_NUM_THREADS": "1"}
BACKENDS = ("ours", "cholespy", "cholmod", "pyamg")


def _status_kb(field):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def _matrix(n, which):
    """(A scipy CSC, order or None): the stress matrix already in its order, the metric's with its order."""
    import scipy.sparse as sp

    from relax.energy.stretching import LEAF
    from relax.mesh import geometry as geo
    from relax.optimize.metric import _graph_order
    from relax.stress import StressSolver
    from shapes.templates import make_template

    v, f, d, dv = make_template("sphere", n_vertices=n).arrays()
    if which == "stress":
        s = StressSolver(v, f, d, dv, leaf=LEAF)
        return s.laplacian.matrix(s._assemble(s._geometry(v)[0])).tocsc(), None
    A = (geo.cotan_laplacian(v, f) + sp.diags(geo.mixed_voronoi_areas(v, f))).tocsc()
    return A, _graph_order(v, f)


def _factoriser(backend, A, order):
    """``factor() -> solve(B) -> X`` for one backend (B (N,) or (N, r) float64)."""
    N = A.shape[0]
    if backend == "ours":
        from relax.linalg import SPDFactor, ldl_arrays, ldl_solve, natural_superlu

        if order is not None:
            return lambda: SPDFactor(A, order).solve

        def factor():
            lu = natural_superlu(A)                # kept, as StressSolver keeps it (direct solves)
            Lp, Li, Lx, Dinv = ldl_arrays(lu)

            def solve(B):
                X = np.array(B.reshape(N, -1), order="C")   # a copy: the sweeps work in place
                for j in range(0, X.shape[1], 4):
                    ldl_solve(Lp, Li, Lx, Dinv, X, tuple(range(j, min(j + 4, X.shape[1]))))
                return X.reshape(B.shape)
            solve.superlu = lu
            return solve
        return factor
    if backend == "cholespy":
        import cholespy

        ip, ix = A.indptr.astype(np.int32), A.indices.astype(np.int32)

        def factor():
            F = cholespy.CholeskySolverD(N, ip, ix, A.data.copy(), cholespy.MatrixType.CSC)

            def solve(B):
                X = np.zeros_like(B)
                F.solve(np.ascontiguousarray(B), X)
                return X
            return solve
        return factor
    if backend == "cholmod":
        from sksparse.cholmod import cholesky

        Ap = A if order is None else A[order][:, order].tocsc()
        inv = None if order is None else np.argsort(order)

        def factor():
            F = cholesky(Ap, ordering_method="natural", mode="supernodal")
            return (lambda B: F(B)) if inv is None else (lambda B: F(B[order])[inv])
        return factor
    if backend == "pyamg":
        import pyamg

        def factor():
            ml = pyamg.smoothed_aggregation_solver(A.tocsr(), symmetry="symmetric")

            def solve(B):
                cols = B.reshape(N, -1)
                X = np.column_stack([ml.solve(cols[:, j], tol=1e-12, accel="cg", maxiter=500)
                                     for j in range(cols.shape[1])])
                return X.reshape(B.shape)
            return solve
        return factor
    raise SystemExit(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _warm_up_ours():
    """Load our compiled sweeps (1- and 4-column specialisations) outside the timings."""
    import scipy.sparse as sp

    from relax.linalg import SPDFactor

    F = SPDFactor(sp.diags(np.full(8, 2.0)).tocsc(), np.arange(8))
    F.solve(np.ones(8))
    F.solve(np.ones((8, 4)))


def measure_times(n, which, backends, repeat):
    """Factor and solve times of ``backends`` on one matrix, interleaved round by round (medians).

    Interleaving (ours, library, ours, library, ...) lets each backend see the same machine load;
    the ratios of the medians are then the comparison.
    """
    A, order = _matrix(n, which)
    facts = {b: _factoriser(b, A, order) for b in backends}
    if "ours" in backends:
        _warm_up_ours()
    rng = np.random.default_rng(0)
    B1 = rng.standard_normal(A.shape[0])
    B12 = rng.standard_normal((A.shape[0], 12))
    t = {b: {"factor_s": [], "solve1_s": [], "solve12_s": []} for b in backends}
    solves, out = {}, {}
    for _ in range(repeat):
        for b in backends:
            solves.pop(b, None)                     # the previous factor is freed before the next
            dt, solves[b] = _timed(facts[b])
            t[b]["factor_s"].append(dt)
    for _ in range(max(3, repeat)):
        for b in backends:
            t[b]["solve1_s"].append(_timed(lambda: solves[b](B1))[0])
            dt, out[b] = _timed(lambda: solves[b](B12))
            t[b]["solve12_s"].append(dt)
    rows = []
    for b in backends:
        res = float(np.max(np.linalg.norm(A @ out[b] - B12, axis=0) / np.linalg.norm(B12, axis=0)))
        rows.append({"n": n, "matrix": which, "backend": b, "rows": int(A.shape[0]), "nnz": int(A.nnz),
                     **{k: statistics.median(v) for k, v in t[b].items()}, "residual": res,
                     "factor_runs": repeat})
    return rows


def measure_memory(n, which, backend):
    """Peak and kept memory (MB) of one factorisation, alone in this process."""
    A, order = _matrix(n, which)
    factor = _factoriser(backend, A, order)
    if backend == "ours":
        _warm_up_ours()
    rss0 = _status_kb("VmRSS")
    solve = factor()
    peak = (_status_kb("VmHWM") - rss0) / 1024.0
    kept = (_status_kb("VmRSS") - rss0) / 1024.0
    del solve
    return {"n": n, "matrix": which, "backend": backend, "peak_MB": peak, "kept_MB": kept}


class CholespyFactor:
    """cholespy's CHOLMOD behind :class:`relax.linalg.SPDFactor`'s interface (``order``, ``n``, ``solve_ordered``).

    For the what-if of ``relax`` below only: the matrix is passed in the given order (CHOLMOD then
    orders it again itself).
    """

    def __init__(self, A, order):
        import cholespy
        import scipy.sparse as sp

        self.order = np.asarray(order, np.int64)
        Ap = sp.csc_matrix(A)[self.order][:, self.order].tocsc()
        self.n = A.shape[0]
        self._F = cholespy.CholeskySolverD(self.n, Ap.indptr.astype(np.int32), Ap.indices.astype(np.int32),
                                           Ap.data.copy(), cholespy.MatrixType.CSC)

    def solve_ordered(self, B):
        X = np.zeros_like(B)
        self._F.solve(B, X)
        B[...] = X
        return B


def measure_relaxation(n, rounds):
    """The icosahedron -> sphere relaxation (r 0.5, Gamma 3) with the bending metric factorised by ours
    and by cholespy (:class:`CholespyFactor` in place of ``relax.optimize.metric.SPDFactor``), the two
    runs interleaved ``rounds`` times in this process.  The stress solver is ours in both."""
    import relax.optimize.metric as metric
    from relax.energy.total import Parameters
    from relax.linalg import SPDFactor
    from relax.optimize import RelaxOptions, relax_droplet
    from shapes.templates import make_template

    params = Parameters(0.5, 3.0, 0.0, 0.0)
    relax_droplet(*make_template("icosahedron", n_vertices=642).arrays(), params, RelaxOptions(max_iter=5))
    t = make_template("icosahedron", n_vertices=n)
    runs = {"ours": [], "cholespy": []}
    try:
        for _ in range(rounds):
            for b, cls in (("ours", SPDFactor), ("cholespy", CholespyFactor)):
                metric.SPDFactor = cls
                t0 = time.perf_counter()
                res = relax_droplet(*t.arrays(), params, RelaxOptions())
                runs[b].append({"seconds": time.perf_counter() - t0, "status": res.status, "iterations": res.nit,
                                "E": float(res.fun), "lambda_min": float(res.stability["lambda_min"])})
    finally:
        metric.SPDFactor = SPDFactor
    o, c = runs["ours"][0], runs["cholespy"][0]
    return {"n": n, "runs": runs,
            "median_s": {b: statistics.median(r["seconds"] for r in rs) for b, rs in runs.items()},
            "pairwise_ratio_median": statistics.median(c["seconds"] / o["seconds"]
                                                      for o, c in zip(runs["ours"], runs["cholespy"])),
            "rel_diff_E": abs(c["E"] - o["E"]) / abs(o["E"]),
            "rel_diff_lambda_min": abs(c["lambda_min"] - o["lambda_min"]) / abs(o["lambda_min"])}


def available(backend):
    """Whether a backend's library imports here (ours always does)."""
    mod = {"ours": "relax.linalg", "cholespy": "cholespy", "cholmod": "sksparse.cholmod", "pyamg": "pyamg"}[backend]
    try:
        __import__(mod)
    except ImportError:
        return False
    return True


def _worker(argv, env):
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), *map(str, argv)],
                       env=dict(env, **SINGLE_THREAD), capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": " ".join(p.stderr.strip().splitlines()[-1:])}
    return json.loads(p.stdout.strip().splitlines()[-1])


def run_worker(n, which, backends, repeat, env):
    """Times (one process, interleaved) and memory (one process per backend) of ``backends`` on one matrix.

    Returns one dict per backend (``{"n", "matrix", "backend", "error"}`` where a process failed).
    """
    timed = _worker(["time", n, which, repeat, *backends], env)
    rows = ([{"n": n, "matrix": which, "backend": b, "error": timed["error"]} for b in backends]
            if isinstance(timed, dict) else timed)
    for r in rows:
        if "error" not in r:
            mem = _worker(["memory", n, which, r["backend"]], env)
            r.update(mem if "error" not in mem else {"peak_MB": float("nan"), "kept_MB": float("nan")})
    return rows


def slope(xs, ys):
    """Least-squares slope of log y against log x."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) >= 5 and args[0] == "time":
        print(json.dumps(measure_times(int(args[1]), args[2], args[4:], int(args[3]))))
    elif len(args) == 4 and args[0] == "memory":
        print(json.dumps(measure_memory(int(args[1]), args[2], args[3])))
    elif len(args) == 3 and args[0] == "relax":
        print(json.dumps(measure_relaxation(int(args[1]), int(args[2]))))
    else:
        raise SystemExit("usage: linalg_bench.py time N stress|metric REPEAT BACKEND... | memory N stress|metric "
                         "BACKEND | relax N ROUNDS")
