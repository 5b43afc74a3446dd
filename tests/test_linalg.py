"""relax.linalg: the generic sparse layer (orderings, the SPD factor, the compiled LDL^T/SpMV/PCG kernels).

References: scipy's sparse direct solve (spsolve) and dense numpy algebra; the fill of reverse
Cuthill-McKee for the ordering.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from scipy.sparse.csgraph import reverse_cuthill_mckee

from relax.linalg import (SPDFactor, ldl_arrays, ldl_solve, natural_superlu, nested_dissection_order, pcg,
                          nested_dissection_orders,
                          sorted_diagonal_first, spd_factor_pair, spmv)
from relax.mesh import geometry as geo
from relax.mesh.topology import Topology
from shapes.polyhedra import geodesic_sphere


def _screened_laplacian(frequency, alpha=1.0, seed=0):
    """``L + alpha M`` (SPD) of a jittered geodesic sphere, with its vertices and edges."""
    v, f = geodesic_sphere(frequency)
    rng = np.random.default_rng(seed)
    v = v * (1.0 + 0.02 * rng.standard_normal(len(v)))[:, None]
    A = (geo.cotan_laplacian(v, f) + alpha * sp.diags(geo.mixed_voronoi_areas(v, f))).tocsc()
    return A, v, Topology(f, len(v)).edges


def _fill(A, order):
    return natural_superlu(sp.csc_matrix(A)[order][:, order].tocsc()).L.nnz


def test_nested_dissection_is_a_permutation_with_less_fill_than_rcm():
    A, v, e = _screened_laplacian(32)                        # 10,242 vertices
    p = nested_dissection_order(v, e, leaf=16)
    assert np.array_equal(np.sort(p), np.arange(len(v)))
    rcm = reverse_cuthill_mckee(sp.csr_matrix(A), symmetric_mode=True).astype(np.int64)
    # on a surface, separators of O(sqrt n): O(n log n) fill against the band's O(n^1.5)
    assert _fill(A, p) < 0.5 * _fill(A, rcm)


@pytest.mark.parametrize("frequency, leaf", [(8, 16), (32, 64), (32, 16)])
def test_compiled_dissection_is_the_numpy_dissection(frequency, leaf):
    """The compiled kernel takes the steps of the numpy reference part by part: on jittered spheres (where
    no vertex lies within rounding of a median) the same order, hence the same fill; on a random graph
    whose parts may have no edges, a permutation with the same fill to 5 %."""
    from reference import nested_dissection

    A, v, e = _screened_laplacian(frequency, seed=5)
    p = nested_dissection_order(v, e, leaf=leaf)
    ref = nested_dissection(v, e, leaf)
    assert np.array_equal(p, ref)
    rng = np.random.default_rng(6)
    w = rng.standard_normal((3000, 3))
    g = np.unique(np.sort(rng.integers(0, 3000, (4000, 2)), axis=1), axis=0)
    g = g[g[:, 0] != g[:, 1]]
    p, ref = nested_dissection_order(w, g, leaf=leaf), nested_dissection(w, g, leaf)
    assert np.array_equal(np.sort(p), np.arange(3000))
    G = sp.csr_matrix((np.ones(len(g)), (g[:, 0], g[:, 1])), shape=(3000, 3000))
    G = (G + G.T + sp.diags(np.full(3000, 20.0))).tocsc()       # diagonally dominant: SPD
    assert abs(_fill(G, p) - _fill(G, ref)) <= 0.05 * _fill(G, ref)


@pytest.mark.parametrize("frequency, leaves", [(8, (16, 64)), (32, (16, 64)), (32, (8, 200)), (8, (64, 64))])
def test_two_leaf_dissection_is_the_two_dissections(frequency, leaves):
    """nested_dissection_orders gives exactly the orders of two separate dissections (a jittered sphere, and a
    random graph whose parts may have no edges); leaf > coarse_leaf is refused."""
    _, v, e = _screened_laplacian(frequency, seed=3)
    a, b = nested_dissection_orders(v, e, *leaves)
    assert np.array_equal(a, nested_dissection_order(v, e, leaf=leaves[0]))
    assert np.array_equal(b, nested_dissection_order(v, e, leaf=leaves[1]))
    rng = np.random.default_rng(4)
    w = rng.standard_normal((3000, 3))
    g = np.unique(np.sort(rng.integers(0, 3000, (4000, 2)), axis=1), axis=0)
    g = g[g[:, 0] != g[:, 1]]
    a, b = nested_dissection_orders(w, g, *leaves)
    assert np.array_equal(a, nested_dissection_order(w, g, leaf=leaves[0]))
    assert np.array_equal(b, nested_dissection_order(w, g, leaf=leaves[1]))
    with pytest.raises(ValueError, match="leaf"):
        nested_dissection_orders(v, e, 64, 16)


@pytest.mark.parametrize("width", [1, 4, 7, 13])
def test_spd_factor_solves_like_spsolve(width):
    A, v, e = _screened_laplacian(8, seed=1)
    F = SPDFactor(A, nested_dissection_order(v, e))
    assert F._ldl is not None                                   # the compiled sweep, not SuperLU's solve
    b = np.random.default_rng(2).standard_normal((A.shape[0], width))
    ref = spl.spsolve(A, b).reshape(b.shape)
    x = F.solve(b)
    assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)
    x1 = F.solve(b[:, 0])
    assert x1.shape == (A.shape[0],) and np.array_equal(x1, x[:, 0])   # a column's result: its own
    # whatever group of eight, four or one a column is swept in, its digits are the same
    assert np.array_equal(np.column_stack([F.solve(b[:, j]) for j in range(width)]), x)


@pytest.mark.parametrize("threads", [1, 2])
def test_spd_factor_pair_is_two_factors_digit_for_digit(threads):
    """The pair factorised side by side (or one after the other) is the two factors computed alone."""
    A, v, e = _screened_laplacian(8, seed=6)
    B = (A + 2.0 * sp.identity(A.shape[0])).tocsc()
    order = nested_dissection_order(v, e)
    f1, f2 = spd_factor_pair(A, B, order, threads=threads)
    for f, M in ((f1, A), (f2, B)):
        alone = SPDFactor(M, order)
        assert all(np.array_equal(x, y) for x, y in zip(f._ldl, alone._ldl))
    b = np.random.default_rng(7).standard_normal(A.shape[0])
    assert np.linalg.norm(B @ f2.solve(b) - b) <= 1e-12 * np.linalg.norm(b)


def test_a_split_block_solve_keeps_each_columns_digits(monkeypatch):
    """A block big enough is swept by two threads (its columns split), and every column's result is the
    one it has alone."""
    import threading

    import numba

    import relax.linalg.factor as factor

    A, v, e = _screened_laplacian(32, seed=8)                 # 10,242 rows x 13 columns: split
    F = SPDFactor(A, nested_dissection_order(v, e))
    b = np.random.default_rng(9).standard_normal((A.shape[0], 13))
    assert b.size >= factor.SPLIT_MIN
    names = []
    sweep = factor._sweep

    def spy(ldl, B, lo, hi):
        names.append((lo, hi, threading.current_thread().name))
        return sweep(ldl, B, lo, hi)

    monkeypatch.setattr(factor, "_sweep", spy)
    x = F.solve(b)
    if numba.get_num_threads() >= 2:
        assert sorted(names)[0][:2] == (0, 8) and sorted(names)[1][:2] == (8, 13)
        assert {n.startswith("relax-side") for _, _, n in names} == {False, True}
    names.clear()
    assert np.array_equal(np.column_stack([F.solve(b[:, j]) for j in range(13)]), x)
    assert all(n == threading.main_thread().name for _, _, n in names)
    ref = spl.spsolve(A, b)
    assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)


def test_ldl_arrays_are_the_factor():
    A, v, e = _screened_laplacian(4, seed=3)
    order = nested_dissection_order(v, e, leaf=8)
    Ap = sp.csc_matrix(A)[order][:, order].tocsc()
    Lp, Li, Lx, Dinv = ldl_arrays(natural_superlu(Ap))
    assert sorted_diagonal_first(Lp, Li) and np.all(Lx[Lp[:-1]] == 1.0)
    L = sp.csc_matrix((Lx, Li, Lp), shape=Ap.shape).toarray()
    assert np.allclose(L @ np.diag(1.0 / Dinv) @ L.T, Ap.toarray(), rtol=0, atol=1e-13 * abs(Ap).max())


def test_ldl_solve_and_spmv_touch_only_their_columns():
    A, v, e = _screened_laplacian(4, seed=4)
    order = nested_dissection_order(v, e, leaf=8)
    Ap = sp.csc_matrix(A)[order][:, order].tocsc()
    Lp, Li, Lx, Dinv = ldl_arrays(natural_superlu(Ap))
    B = np.random.default_rng(5).standard_normal((Ap.shape[0], 4))
    X = B.copy()
    ldl_solve(Lp, Li, Lx, Dinv, X, (1, 3))
    assert np.array_equal(X[:, [0, 2]], B[:, [0, 2]])
    assert np.allclose(X[:, [1, 3]], np.linalg.solve(Ap.toarray(), B[:, [1, 3]]), rtol=1e-12, atol=0)
    Y = np.zeros_like(B)
    spmv(Ap.indptr, Ap.indices, Ap.data, B, Y, (0, 2))
    assert np.allclose(Y[:, [0, 2]], Ap @ B[:, [0, 2]], rtol=1e-14, atol=1e-14) and not Y[:, [1, 3]].any()


def test_pcg_with_a_nearby_factor_reaches_the_direct_solution():
    A, v, e = _screened_laplacian(8, seed=6)
    order = nested_dissection_order(v, e)
    Ap = sp.csc_matrix(A)[order][:, order].tocsc()
    rng = np.random.default_rng(7)
    # the diagonal moved by up to 1e-4 relative: the old factor preconditions the new matrix
    Mp = (Ap + sp.diags(1e-4 * Ap.diagonal() * rng.random(Ap.shape[0]))).tocsc()
    Lp, Li, Lx, Dinv = ldl_arrays(natural_superlu(Ap))
    B = rng.standard_normal((Ap.shape[0], 2))
    X = np.zeros_like(B)
    napply, rho, ok = pcg(Mp.indptr, Mp.indices, Mp.data, Lp, Li, Lx, Dinv, B, X, (0, 1), 1e-13, 25)
    ref = spl.spsolve(Mp, B)
    assert ok and 2 <= napply <= 8 and 0 < rho < 0.02, (napply, rho)
    assert np.linalg.norm(X - ref) <= 1e-12 * np.linalg.norm(ref)


def test_side_after_runs_once_the_first_is_done_and_carries_its_outcome():
    """``side_after`` starts its work only when the first future is done (here: held until released),
    whatever that future's outcome, and its own result or error is the returned future's."""
    import threading
    from concurrent.futures import Future

    from relax.linalg.factor import side_after

    first, gate, ran = Future(), threading.Event(), []

    def work(x):
        ran.append(x)
        return 2 * x

    out = side_after(first, work, 21)
    assert not gate.wait(0.2) and ran == [] and not out.done()     # nothing before the first is done
    first.set_exception(RuntimeError("the first failed"))            # its failure does not stop the second
    assert out.result(timeout=10) == 42 and ran == [21]

    def fails():
        raise ValueError("the second failed")

    with pytest.raises(ValueError, match="the second failed"):
        side_after(None, fails).result(timeout=10)
    done = Future()
    done.set_result(None)
    assert side_after(done, work, 1).result(timeout=10) == 2


def test_metric_factorised_future_is_done_with_both_factors():
    """A background metric's ``factorised`` is done once its order and both factors are made (two
    distinct shifts: the second factor on the other side thread), and its solves are the in-place
    metric's, digit for digit."""
    import threading

    from relax.energy.total import Parameters
    from relax.mesh import geometry as geo
    from relax.optimize.metric import BendingMetric
    from shapes.templates import make_template

    t = make_template("sphere", n_vertices=2562)
    X, F = np.asarray(t.mesh.vertices), np.asarray(t.mesh.faces)
    N = geo.vertex_normals(X, F)
    p = Parameters(10.0, 1.0)                # tau > 2: two distinct alphas, two factors
    done = []
    box = {}

    def build():
        box["m"] = BendingMetric(X, F, N, p, background=True)

    th = threading.main_thread()
    assert threading.current_thread() is th
    build()
    m = box["m"]
    assert m.alphas[0] != m.alphas[1] and m.factorised is not None
    m.factorised.add_done_callback(lambda f: done.append(f.result()))
    m.factorised.result(timeout=60)
    assert done == [None] and m._pending.done()
    ref = BendingMetric(X, F, N, p)
    assert ref.factorised is None
    g = np.random.default_rng(4).standard_normal(len(X))
    assert np.array_equal(m.solve(g), ref.solve(g))
