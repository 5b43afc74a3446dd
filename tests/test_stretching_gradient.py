"""Analytic gradient of the stretching energy E_S (issue 4)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from relax.mesh.defects import Defects, snap_to_vertices
from relax.mesh.geometry import cotangents
from relax.stress import StressSolver
from shapes.polyhedra import icosahedron


def ico_defects(core_disclination, core_sink):
    v, _, cen = icosahedron()
    pos = np.vstack([v, cen])
    q = np.r_[np.ones(12), np.zeros(20)]
    q_off = np.r_[-np.ones(12), np.full(20, 0.6)]
    core = np.r_[np.full(12, core_disclination), np.full(20, core_sink)]
    return Defects(pos, q, q_off, core)


def _sphere(k):
    m = trimesh.creation.icosphere(k)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def perturbed_sphere(k=3, amp=0.02, seed=0):
    v, f = _sphere(k)
    rng = np.random.default_rng(seed)
    return v + amp * rng.standard_normal(v.shape), f


def rounded_icosahedron(k=3, t=0.7, amp=0.015, seed=1):
    """Icosphere with each vertex moved a fraction t of the way to the icosahedron along its ray."""
    v, f = _sphere(k)
    iv, ifc, _ = icosahedron()
    a, b, c = iv[ifc[:, 0]], iv[ifc[:, 1]], iv[ifc[:, 2]]
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    off = np.einsum("ij,ij->i", nrm, a)
    u = v / np.linalg.norm(v, axis=1)[:, None]
    proj = u @ nrm.T
    s = np.where(proj > 1e-12, off[None, :] / np.where(proj > 1e-12, proj, 1.0), np.inf).min(axis=1)
    w = (1 - t) * u + t * s[:, None] * u
    rng = np.random.default_rng(seed)
    return w + amp * rng.standard_normal(w.shape), f


MESHES = {"perturbed_sphere": perturbed_sphere, "rounded_icosahedron": rounded_icosahedron}
CORES = {"point": (0.0, 0.0), "gauss": (0.04, 0.04), "mixed": (0.2, 0.0)}


def _setup(mesh, cores):
    v, f = MESHES[mesh]()
    d = ico_defects(*CORES[cores])
    dv = snap_to_vertices(d.positions, v)
    return v, f, d, dv, StressSolver(v, f, d, dv)


def test_meshes_exercise_both_area_branches():
    for name, make in MESHES.items():
        v, f = make()
        cot = cotangents(v, f)
        obtuse = (cot < 0).any(axis=1).sum()
        assert 0 < obtuse < len(f), (name, obtuse)


@pytest.mark.parametrize("mesh", list(MESHES))
@pytest.mark.parametrize("cores", list(CORES))
@pytest.mark.parametrize("phi", [None, 0.3])
def test_gradient_matches_central_differences(mesh, cores, phi):
    v, f, d, dv, S = _setup(mesh, cores)
    e, g, res = S.energy_and_gradient(v, phi)
    assert e == pytest.approx(S.solve(v, phi).energy, rel=1e-14)
    rng = np.random.default_rng(42)
    h = 1e-6
    worst = 0.0
    for _ in range(3):
        dirn = rng.standard_normal(v.shape)
        # at phi=None each side is evaluated at its own optimal flux
        ep = S.solve(v + h * dirn, phi).energy
        em = S.solve(v - h * dirn, phi).energy
        fd = (ep - em) / (2 * h)
        an = float(np.sum(g * dirn))
        worst = max(worst, abs(an - fd) / abs(fd))
    assert worst < 1e-6, worst


@pytest.mark.parametrize("cores", ["point", "gauss"])
def test_gradient_at_defect_vertex(cores):
    """Single-coordinate derivatives at a vertex carrying a disclination and at its neighbour."""
    v, f, d, dv, S = _setup("rounded_icosahedron", cores)
    _, g, _ = S.energy_and_gradient(v)
    c = int(dv[0])
    face = f[np.flatnonzero((f == c).any(axis=1))[0]]
    nb = int(face[face != c][0])
    h = 1e-6
    for i in (c, nb):
        for k in range(3):
            dirn = np.zeros_like(v)
            dirn[i, k] = 1.0
            fd = (S.solve(v + h * dirn).energy - S.solve(v - h * dirn).energy) / (2 * h)
            assert g[i, k] == pytest.approx(fd, rel=1e-5, abs=1e-9 * np.abs(g).max())


@pytest.mark.parametrize("cores", list(CORES))
def test_gradient_rigid_motion_and_scaling(cores):
    v, f, d, dv, S = _setup("rounded_icosahedron", cores)
    e, g, _ = S.energy_and_gradient(v)
    scale = np.abs(g).sum()
    assert np.abs(g.sum(axis=0)).max() < 1e-12 * scale           # translation
    assert np.abs(np.cross(v, g).sum(axis=0)).max() < 1e-12 * scale   # rotation
    # E_S is homogeneous of degree 2 under uniform scaling (cores scale with R):
    # Euler's relation sum x . g = 2 E
    assert float(np.sum(v * g)) == pytest.approx(2 * e, rel=1e-9)


def test_gradient_is_rigidly_covariant():
    v, f, d, dv, S = _setup("perturbed_sphere", "gauss")
    _, g, _ = S.energy_and_gradient(v)
    rng = np.random.default_rng(3)
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    _, g2, _ = S.energy_and_gradient(v @ q.T + 1.5)
    assert np.allclose(g2, g @ q.T, atol=1e-10 * np.abs(g).max())


# ----------------------------------------------------------------------------
# reuse of a stale factorisation across calls (issue 4)
# ----------------------------------------------------------------------------
def _walk(v, f, rel, calls, seed):
    """Positions of a random walk: each call moves every vertex by rel * edge length (normal)."""
    edge = np.mean(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1))
    rng = np.random.default_rng(seed)
    out, x = [], v.copy()
    for _ in range(calls):
        x = x + rel * edge * rng.standard_normal(v.shape)
        out.append(x)
    return out


@pytest.mark.parametrize("cores", ["point", "gauss"])
@pytest.mark.parametrize("rel", [1e-4, 1e-3, 1e-2])
def test_reuse_path_agrees_with_direct(cores, rel):
    v, f, d, dv, _ = _setup("rounded_icosahedron", cores)
    S = StressSolver(v, f, d, dv)
    D = StressSolver(v, f, d, dv, reuse=False)
    reused = 0
    for i, x in enumerate(_walk(v, f, rel, 12, seed=5)):
        phi = None if i % 3 else 0.3
        e, g, r = S.energy_and_gradient(x, phi)
        reused += not S.last["factorized"]
        ed, gd, rd = D.energy_and_gradient(x, phi)
        assert abs(e - ed) <= 1e-11 * abs(ed)
        assert np.linalg.norm(g - gd) <= 1e-11 * np.linalg.norm(gd)
        assert np.abs(r.sigma - rd.sigma).max() <= 1e-11 * np.abs(rd.sigma).max()
        assert r.phi == pytest.approx(rd.phi, rel=1e-11, abs=1e-14)
    assert reused >= 6, (reused, S.stats)
    assert S.stats["applications"] > 0


def test_first_call_is_the_direct_solve_bit_for_bit():
    v, f, d, dv, S = _setup("perturbed_sphere", "gauss")
    D = StressSolver(v, f, d, dv, reuse=False)
    e, g, r = S.energy_and_gradient(v)
    ed, gd, rd = D.energy_and_gradient(v)
    assert S.last["factorized"] and e == ed and np.array_equal(g, gd) and np.array_equal(r.sigma, rd.sigma)
    S.reset()
    x = _walk(v, f, 1e-3, 1, seed=2)[0]
    assert S.solve(x).energy == D.solve(x).energy and S.last["factorized"]


@pytest.mark.parametrize("cores", ["point", "mixed"])
@pytest.mark.parametrize("phi", [None, 0.3])
def test_gradient_matches_central_differences_on_reuse_path(cores, phi):
    v, f, d, dv, S = _setup("perturbed_sphere", cores)
    S.energy_and_gradient(v)                         # factor at v
    x = _walk(v, f, 3e-3, 1, seed=9)[0]
    e, g, _ = S.energy_and_gradient(x, phi)
    assert not S.last["factorized"], S.last
    rng = np.random.default_rng(4)
    h = 1e-6
    worst = 0.0
    for _ in range(3):
        dirn = rng.standard_normal(v.shape)
        ep = S.solve(x + h * dirn, phi).energy
        em = S.solve(x - h * dirn, phi).energy
        assert not S.last["factorized"]
        fd = (ep - em) / (2 * h)
        worst = max(worst, abs(float(np.sum(g * dirn)) - fd) / abs(fd))
    assert worst < 1e-6, worst


def test_refactor_policy():
    v, f, d, dv, _ = _setup("rounded_icosahedron", "gauss")
    D = StressSolver(v, f, d, dv, reuse=False)
    # small steps: the factor is kept
    S = StressSolver(v, f, d, dv)
    for x in _walk(v, f, 1e-4, 6, seed=1):
        S.energy_and_gradient(x)
    assert S.stats["factorizations"] == 1 and S.stats["calls"] == 6, S.stats
    # contraction above the threshold marks the factor stale; the next call factorises
    S = StressSolver(v, f, d, dv, refactor_contraction=1e-6)
    xs = _walk(v, f, 1e-3, 3, seed=1)
    S.energy_and_gradient(xs[0])
    S.energy_and_gradient(xs[1])
    assert not S.last["factorized"] and S.last["stale"] and S.last["contraction"] > 1e-6
    S.energy_and_gradient(xs[2])
    assert S.last["factorized"] and not S.last["fallback"] and S.stats["factorizations"] == 2
    # too many preconditioner applications: stale as well
    S = StressSolver(v, f, d, dv, refactor_apply=1)
    S.energy_and_gradient(xs[0])
    S.energy_and_gradient(xs[1])
    assert S.last["stale"] and max(S.last["applications"]) > 1
    # a jump CG cannot follow within max_apply: refactorised and solved directly at once,
    # bit-identical to a fresh factorisation
    S = StressSolver(v, f, d, dv, refactor_apply=2, max_apply=2)
    S.energy_and_gradient(v)
    far = _walk(v, f, 5e-2, 1, seed=3)[0]
    e, g, r = S.energy_and_gradient(far)
    assert S.last["fallback"] and S.last["factorized"] and S.stats["factorizations"] == 2
    assert e == D.solve(far).energy
    # reset: the next call factorises
    S.reset()
    S.energy_and_gradient(far)
    assert S.last["factorized"] and S.stats["factorizations"] == 3


def test_reuse_is_a_deterministic_function_of_the_call_sequence():
    v, f, d, dv, _ = _setup("perturbed_sphere", "gauss")
    xs = _walk(v, f, 1e-3, 14, seed=8)
    S1 = StressSolver(v, f, d, dv, refactor_contraction=0.01)
    S2 = StressSolver(v, f, d, dv, refactor_contraction=0.01)
    for i, x in enumerate(xs):
        if i % 4 == 1:
            a, b = S1.solve(x).energy, S2.solve(x).energy
            assert a == b
        else:
            a, b = S1.energy_and_gradient(x), S2.energy_and_gradient(x)
            assert a[0] == b[0] and np.array_equal(a[1], b[1])
    assert S1.stats["factorizations"] > 1 and S1.stats == S2.stats


def test_state_restore_is_bit_identical():
    import io

    v, f, d, dv, _ = _setup("rounded_icosahedron", "gauss")
    xs = _walk(v, f, 1e-3, 12, seed=6)
    S = StressSolver(v, f, d, dv, refactor_contraction=0.01)
    out, state = [], None
    for i, x in enumerate(xs):
        if i == 5:
            buf = io.BytesIO()                      # through np.savez, as a checkpoint would
            np.savez(buf, **S.get_state())
            buf.seek(0)
            with np.load(buf) as z:
                state = {k: z[k] for k in z.files}
        out.append(S.energy_and_gradient(x, None if i % 2 else 0.2))
    assert S.stats["factorizations"] > 1
    R = StressSolver.from_state(f, d, dv, state, refactor_contraction=0.01)
    for i, x in enumerate(xs[5:], start=5):
        e, g, r = R.energy_and_gradient(x, None if i % 2 else 0.2)
        assert e == out[i][0] and np.array_equal(g, out[i][1]) and np.array_equal(r.sigma, out[i][2].sigma), i
    # a solver with another elimination order refuses the state
    other = StressSolver(v[::-1].copy(), f, d, dv)
    if not np.array_equal(other.perm, S.perm):
        with pytest.raises(Exception):
            other.set_state(state)


def test_wrapper_cache_state_and_reset():
    from relax.energy.stretching import (reset_stretching_cache, restore_stretching_cache,
                                         stretching_cache_state, stretching_energy_and_gradient)

    v, f, d, dv, _ = _setup("perturbed_sphere", "point")
    xs = _walk(v, f, 1e-3, 8, seed=2)

    def run(states=None, start=0, restore=None):
        res = []
        if restore is not None:
            restore_stretching_cache(restore, f, d, dv)
        else:
            reset_stretching_cache()
        for i, x in enumerate(xs[start:], start=start):
            if states is not None:
                states[i] = stretching_cache_state()
            res.append(stretching_energy_and_gradient(x, f, d, dv))
        return res

    states = {}
    full = run(states)
    resumed = run(start=4, restore=states[4])
    for a, b in zip(full[4:], resumed):
        assert a[0] == b[0] and np.array_equal(a[1], b[1])
    reset_stretching_cache()
    assert stretching_cache_state() is None
    restore_stretching_cache(None, f, d, dv)
    assert stretching_cache_state() is None


# ----------------------------------------------------------------------------
# joint iteration: sigma0, sigma1 and the adjoint pieces in one PCG (issue 4)
# ----------------------------------------------------------------------------
def _pieces_direct(S, x, phi):
    """sigma pieces, adjoint pieces and adjoint of ``S`` at ``x`` by sparse direct solves (pinned)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    from relax.stress.charges import GAUSS_CUTOFF, _charge_kernel, _radius

    cot, A, K = S._geometry(x)
    R, _ = _radius(x, S.faces)
    eta0, eta1 = _charge_kernel(x, A, S.dv, S.core * R, S.s0, S.s1, GAUSS_CUTOFF)[:2]
    M = sp.csc_matrix((S._assemble(cot), S.indices, S.indptr), shape=(S.N, S.N))
    lu = spl.splu(M)
    b = np.column_stack([K - eta0, -eta1])[S.keep]
    Xd = lu.solve(b)
    full = np.zeros((S.n, 2))
    full[S.keep] = Xd
    sig = full - (A @ full) / A.sum()                  # the zero-mean shifted sigma0, sigma1
    Yd = lu.solve(np.ascontiguousarray((A[:, None] * sig)[S.keep]))
    if phi is None:
        phi = -(A @ (sig[:, 0] * sig[:, 1])) / (A @ (sig[:, 1] * sig[:, 1]))
    sigma = sig[:, 0] + phi * sig[:, 1]
    p = lu.solve(np.ascontiguousarray((A * sigma)[S.keep]))
    return b, A, Xd, Yd, p, phi


@pytest.mark.parametrize("cores", ["point", "gauss"])
@pytest.mark.parametrize("phi", [None, 0.3])
def test_joint_iteration_agrees_with_direct_solves(cores, phi):
    """The four-column kernel against direct solves: the pieces, and p = y0 + phi y1 is the adjoint
    of the shifted sigma (mean shift and pinning included)."""
    from relax.stress.joint import _pcg_joint

    v, f, d, dv, S = _setup("rounded_icosahedron", cores)
    S.energy_and_gradient(v)                        # factor (and initial guesses) at v
    x = _walk(v, f, 2e-3, 1, seed=11)[0]
    b, A, Xd, Yd, pd, phid = _pieces_direct(S, x, phi)
    # the adjoint is linear in the pieces: A sigma = G x0 + phi G x1 on the pinned rows
    assert np.linalg.norm(Yd[:, 0] + phid * Yd[:, 1] - pd) <= 1e-12 * np.linalg.norm(pd)
    Lp, Li, Lx, Dinv = S._ldl
    data = S._assemble(S._geometry(x)[0])
    for guess in ("warm", "zero adjoint", "zero"):
        X = np.array(S._warm)
        if guess != "warm":
            X[:, 2:] = 0.0
        if guess == "zero":
            X[:, :2] = 0.0
        n, rho, ok = _pcg_joint(S.indptr, S.indices, data, Lp, Li, Lx, Dinv, np.ascontiguousarray(b),
                                np.ascontiguousarray(A[S.keep]), float(A.sum()),
                                np.nan if phi is None else float(phi), X, 1e-13, 1e-13, 40)
        assert ok and 1 < n < 40 and 0 < rho < 0.1, (guess, n, rho)
        for c in range(2):
            assert np.linalg.norm(X[:, c] - Xd[:, c]) <= 1e-11 * np.linalg.norm(Xd[:, c]), (guess, c)
        p = X[:, 2] + phid * X[:, 3]
        assert np.linalg.norm(p - pd) <= 1e-11 * np.linalg.norm(pd), guess


def test_gradient_call_on_reuse_path_is_one_joint_iteration():
    v, f, d, dv, _ = _setup("perturbed_sphere", "gauss")
    S = StressSolver(v, f, d, dv)
    D = StressSolver(v, f, d, dv, reuse=False)
    xs = _walk(v, f, 1e-3, 6, seed=12)
    S.energy_and_gradient(xs[0])
    assert S.last["factorized"]
    # energy-only calls solve sigma alone and leave the adjoint guesses in place
    S.solve(xs[1])
    assert not S.last["factorized"] and len(S.last["applications"]) == 1
    for x in xs[2:]:
        e, g, _ = S.energy_and_gradient(x)
        ed, gd, _ = D.energy_and_gradient(x)
        assert not S.last["factorized"] and len(S.last["applications"]) == 1, S.last
        assert abs(e - ed) <= 1e-12 * abs(ed)
        assert np.linalg.norm(g - gd) <= 1e-11 * np.linalg.norm(gd)
    # fewer sweeps than the two separate iterations would need (~2 k): sigma's k plus ~1-2
    assert max(S.last["applications"]) <= 9, S.last


def test_state_without_adjoint_pieces_is_accepted():
    """A state saved before the joint iteration (warm (n - 1, 3): sigma0, sigma1, p) still restores."""
    v, f, d, dv, _ = _setup("perturbed_sphere", "point")
    xs = _walk(v, f, 1e-3, 4, seed=13)
    S = StressSolver(v, f, d, dv)
    for x in xs[:2]:
        S.energy_and_gradient(x)
    st = S.get_state()
    assert st["warm"].shape == (len(v) - 1, 4)
    old = dict(st, warm=np.column_stack([st["warm"][:, :2], st["warm"][:, 2] + 0.1 * st["warm"][:, 3]]))
    R = StressSolver.from_state(f, d, dv, old)
    D = StressSolver(v, f, d, dv, reuse=False)
    for x in xs[2:]:
        e, g, _ = R.energy_and_gradient(x)
        ed, gd, _ = D.energy_and_gradient(x)
        assert not R.last["factorized"]
        assert abs(e - ed) <= 1e-12 * abs(ed) and np.linalg.norm(g - gd) <= 1e-11 * np.linalg.norm(gd)
    with pytest.raises(Exception):
        StressSolver.from_state(f, d, dv, dict(st, warm=np.zeros((len(v) - 1, 2))))
