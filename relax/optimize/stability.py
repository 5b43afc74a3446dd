"""Stability of a stationary shape: the lowest eigenvalues of the constrained Hessian.

At a stationary point the lowest eigenpairs of

    H v = λ M v,   v ∈ S

(H the Hessian of the volume-constrained energy with respect to normal
displacements, M the vertex areas — the *area metric*, in which the sphere's
spectrum is SPEC section 6's ``λ_l = (l−1)(l+2)[l(l+1) − 4r + Γr²]``; S the
M-orthogonal complement of the volume change and the rigid motions, without
the vertices held on a wall) decide what it is: all positive, a local minimum;
one negative, a saddle, and its eigenvector is the way down.

The eigenpairs come from block LOBPCG (Knyazev's locally optimal block preconditioned
conjugate gradient, written out in :func:`lowest_eigenpairs`) on the Hessian–vector product:
iterates kept in S by the M-orthogonal projection, the operator compressed to S
(``projT ∘ H ∘ proj``, so residuals measure only what S can see) and the H² metric ``P_S⁻¹``
as preconditioner, which keeps the iteration count independent of the mesh.  The block
carries a few more vectors than are wanted, so that a degenerate cluster (the 2l + 1 copies
of a sphere's eigenvalue) is never split at the block's edge; only the wanted ones are
judged converged.  The start block is seeded (and may begin with a nearby state's modes: a
continuation's previous step), so a certificate is a deterministic function of the state
and its start.  The residual of every iteration is a by-product, so the stopping tests
cost no Hessian products (:func:`scipy.sparse.linalg.lobpcg`, restarted between tests,
spends a block more at each start and finish: a cold 10,242-vertex certificate at r 10,
Γ 0.6, Υ 4 took 96 products there and takes 85 here, one of them the fresh product that
checks the lowest pair; from the previous step's block, 25).

Each eigenvector's dominant spherical-harmonic degree about the centroid
(real harmonics up to ``lmax``, fitted in the area metric) names the mode:
``l = 2`` is the prolate/oblate instability of SPEC section 6.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..linalg.factor import side_executor, side_threads_here

__all__ = ["lowest_eigenpairs", "real_harmonics", "harmonic_basis", "harmonic_degrees", "certificate"]


def _gram(U, V):
    """``Uᵀ V`` for tall blocks (BLAS, on the one thread :func:`one_blas_thread` leaves it)."""
    return U.T @ V


def _combine(V, C):
    """``V C`` for a tall block and a small matrix (see :func:`_gram`)."""
    return V @ C


def one_blas_thread():
    """A context in which BLAS runs on one thread: OpenBLAS's threaded sums of a tall block's Gram
    matrix differ in the last bits with the thread count, and a sweep's single-threaded workers must
    reproduce a serial run's digits.  The eigensolver's dense work is small beside its Hessian
    products, so one thread costs it little (and is 3-6x faster than a fixed-order einsum)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _orthonormal(V, AV, mass, drop=1e-10):
    """``V`` (and its image ``AV``) made M-orthonormal (Cholesky QR, twice when the first pass leaves
    the Gram matrix off the identity); columns in the null space of the Gram matrix are dropped.
    ``(V, AV)``; ``AV`` may be None."""
    n2 = np.einsum("ij,ij->j", V, mass[:, None] * V)
    live = n2 > 1e-300
    scale = np.where(live, 1.0 / np.sqrt(np.where(live, n2, 1.0)), 0.0)
    V = V[:, live] * scale[live]          # unit columns first: a small residual is not a null direction
    AV = None if AV is None else AV[:, live] * scale[live]
    for _ in range(2):
        G = _gram(V, mass[:, None] * V)
        G = 0.5 * (G + G.T)
        if V.shape[1] == 0 or np.max(np.abs(G - np.eye(len(G)))) < 1e-12:
            break
        T = None
        try:
            L = np.linalg.cholesky(G)
            d = np.abs(np.diag(L))
            if d.min() > np.sqrt(drop) * d.max():
                T = sla.solve_triangular(L, np.eye(len(G)), lower=True).T
        except np.linalg.LinAlgError:
            pass
        if T is None:
            w, U = np.linalg.eigh(G)
            keep = w > drop * max(float(w.max()), 1e-300)
            T = U[:, keep] / np.sqrt(w[keep])
        V, AV = _combine(V, T), None if AV is None else _combine(AV, T)
    return V, AV


def _orthogonal_to(V, AV, blocks, mass, drop=1e-8):
    """``V`` (and ``AV``) with the span of the M-orthonormal ``blocks`` ``[(Q, AQ), ...]`` taken out
    (classical Gram-Schmidt, twice), then M-orthonormalised; a column that lay (nearly) in that span
    is dropped instead of being blown up to a unit vector of rounding."""
    n0 = np.sqrt(np.einsum("ij,ij->j", V, mass[:, None] * V))
    for _ in range(2):
        for Q, AQ in blocks:
            if Q is None or Q.shape[1] == 0:
                continue
            c = _gram(Q, mass[:, None] * V)
            V = V - _combine(Q, c)
            if AV is not None:
                AV = AV - _combine(AQ, c)
    n1 = np.sqrt(np.einsum("ij,ij->j", V, mass[:, None] * V))
    live = n1 > drop * np.maximum(n0, 1e-300)
    return _orthonormal(V[:, live], None if AV is None else AV[:, live], mass)


def _rayleigh_ritz(S, AS, mass, b):
    """The lowest ``b`` Ritz pairs of the M-orthonormal basis ``S`` (image ``AS``): ``(λ, C)``, or None
    when ``S`` is not orthonormal to 1e-8 (then a block must be dropped: rounding there makes
    spurious Ritz values)."""
    GA = _gram(S, AS)
    GA = 0.5 * (GA + GA.T)
    GB = _gram(S, mass[:, None] * S)
    GB = 0.5 * (GB + GB.T)
    if not (np.all(np.isfinite(GA)) and np.max(np.abs(GB - np.eye(len(GB)))) < 1e-8):
        return None
    try:
        lam, C = sla.eigh(GA, GB)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return lam[:b], C[:, :b]


def lowest_eigenpairs(hessop, metric, k, extra=4, tol=1e-4, maxiter=60, seed=0, decide=0.0, first_check=5,
                      start=None, start_check=1, block=False):
    """Lowest ``k`` eigenpairs of ``H v = λ M v`` on the constraint space.

    Block LOBPCG (Knyazev 2001) written out here so that every iteration's residuals are a
    by-product: ``b`` Hessian products a step and none for checks or restarts (a library call
    spends two more blocks on each start and finish).  The basis ``[X, W, P]`` (iterate,
    preconditioned residual, previous direction) is M-orthonormalised block by block, the
    direction block dropped when the basis' Gram matrix is ill-conditioned.

    Parameters
    ----------
    hessop : callable
        ``V -> H V`` for (N, b) blocks.
    metric : BendingMetric
        ``M``, ``Y`` (constraints), ``proj``, ``projT``, ``solve`` (preconditioner).
    k : int
        Wanted eigenpairs.
    extra : int
        Additional block vectors (guard against splitting a degenerate cluster).
    tol : float
        Converged when every wanted pair's residual ``‖H v − λ M v‖_{M⁻¹}`` is below
        ``tol · max(|λ|, 1)``.
    maxiter : int
        Iterations in all.
    seed : int
        Of the random start columns.
    decide : float or None
        If not None, also stop as soon as the *sign* of the lowest eigenvalue is decided:
        ``|λ_1| > 10 · residual_1 + decide`` (the eigenvalue is then known to a few per cent
        or better, its vector is a good descent direction).
    first_check : int
        Iterations before the stopping tests are first applied (then after every one).
    start : (N, j) float64, optional
        Vectors to start the block from (e.g. the modes of a nearby state on the same mesh, as a
        continuation's previous step); the block's other ``b − j`` columns are seeded random
        vectors, so a mode absent from ``start`` can still be found.  The tests then apply from
        iteration ``start_check``.
    start_check : int
    block : bool
        Return the whole block's vectors (``b ≥ k`` columns, the start of a next solve) instead
        of the wanted ``k``.

    Returns
    -------
    lam : (k,) float64
        Ascending eigenvalues.
    vec : (N, k) float64
        M-orthonormal eigenvectors ((N, b) with ``block``).
    residual : (k,) float64
        Their residual norms ``‖H v − λ M v‖_{M⁻¹}`` (v M-normalised): each λ is within
        this distance of an eigenvalue (Krylov–Weinstein).
    iterations : int
    """
    with one_blas_thread():
        return _eigenpairs(hessop, metric, k, extra, tol, maxiter, seed, decide, first_check, start, start_check,
                           block)


def _eigenpairs(hessop, metric, k, extra, tol, maxiter, seed, decide, first_check, start, start_check, block):
    """The body of :func:`lowest_eigenpairs` (same arguments)."""
    N = len(metric.M)
    nfree = int(metric.free.sum()) - metric.Y.shape[1]
    k = int(min(k, max(nfree - 1, 1)))
    b = int(min(k + extra, max(nfree // 3, k)))
    Mi = np.where(metric.free, 1.0 / metric.M, 0.0)
    # held vertices get a unit mass (outside S anyway: every iterate vanishes there)
    mass = np.where(metric.free, metric.M, 1.0)

    def A(X):
        return metric.projT(np.asarray(hessop(metric.proj(X))).reshape(X.shape))

    X = np.random.default_rng(seed).standard_normal((N, b))
    first = first_check
    if start is not None:
        S0 = np.asarray(start, dtype=np.float64).reshape(N, -1)[:, :b]
        if S0.shape[1] and np.all(np.isfinite(S0)):
            X[:, :S0.shape[1]] = S0
            first = start_check
    X, _ = _orthonormal(metric.proj(X), None, mass)
    AX = A(X)
    lam, C = _rayleigh_ritz(X, AX, mass, b)
    X, AX = _combine(X, C), _combine(AX, C)
    P = AP = None
    it = 0
    while True:
        R = AX - (mass[:, None] * X) * lam
        res = np.sqrt(np.einsum("ij,ij->j", R, Mi[:, None] * R))
        if it >= first:
            if np.all(res[:k] < tol * np.maximum(np.abs(lam[:k]), 1.0)):
                break
            if decide is not None and abs(lam[0]) > 10.0 * res[0] + decide:
                break
        if it >= maxiter:
            break
        # the basis [X, W, P] kept M-orthonormal: W off X and P, P off X (after the Ritz step)
        W, _ = _orthogonal_to(metric.solve(R), None, [(X, AX), (P, AP)], mass)
        AW = A(W)
        rr = None
        if P is not None and P.shape[1]:
            S, AS = np.hstack([X, W, P]), np.hstack([AX, AW, AP])
            rr = _rayleigh_ritz(S, AS, mass, b)
        if rr is None:
            S, AS = np.hstack([X, W]), np.hstack([AX, AW])
            rr = _rayleigh_ritz(S, AS, mass, b)
            if rr is None:
                break
        lam, C = rr
        nx = X.shape[1]
        X, AX = _combine(S, C), _combine(AS, C)
        P, AP = _orthogonal_to(_combine(S[:, nx:], C[nx:]), _combine(AS[:, nx:], C[nx:]), [(X, AX)], mass)
        it += 1
    # the lowest pair once more from a fresh product: its Rayleigh quotient and residual are what the
    # certificate decides on, so they must not carry the rounding of the recurrences' images
    x = X[:, :1]
    ax = A(x)
    q = float(_gram(x, mass[:, None] * x)[0, 0])
    lam = np.array(lam, dtype=np.float64)
    res = np.array(res, dtype=np.float64)
    lam[0] = float(_gram(x, ax)[0, 0]) / q
    r = ax[:, 0] - lam[0] * mass * x[:, 0]
    res[0] = float(np.sqrt(np.sum(r * Mi * r) / q))
    return lam[:k], (X if block else X[:, :k]), res[:k], it


def real_harmonics(directions, lmax):
    """Real orthonormal spherical harmonics of every degree ``l <= lmax`` at unit directions.

    ``Y_l0 = N_l0 P_l^0(cos θ)``, ``Y_lm = √2 N_lm P_l^m(cos θ) cos mφ`` and ``Y_l,−m = √2 N_lm
    P_l^m(cos θ) sin mφ`` (m > 0), ``N_lm² = (2l+1)/4π · (l−m)!/(l+m)!``, with the associated
    Legendre functions from the standard three-term recurrences (no Condon–Shortley phase:
    the degree powers do not depend on it).  Plain numpy, so the certificate needs no
    ``scipy.special`` (a third of a second to import).

    Parameters
    ----------
    directions : (N, 3) float64
        Unit vectors.
    lmax : int

    Returns
    -------
    Y : (N, (lmax + 1)²) float64
        Columns ordered by degree, then order ``m = −l … l``.
    degree : ((lmax + 1)²,) int64
    """
    d = np.asarray(directions, dtype=np.float64)
    x = np.clip(d[:, 2], -1.0, 1.0)
    s = np.sqrt(np.maximum(1.0 - x * x, 0.0))
    phi = np.arctan2(d[:, 1], d[:, 0])
    # normalised associated Legendre functions Pbar_l^m = N_lm P_l^m, by the stable recurrences in m, l
    Pb = {}
    pmm = np.full_like(x, np.sqrt(1.0 / (4.0 * np.pi)))
    for m in range(lmax + 1):
        if m > 0:
            pmm = pmm * s * np.sqrt((2.0 * m + 1.0) / (2.0 * m))
        Pb[m, m] = pmm
        if m + 1 <= lmax:
            Pb[m + 1, m] = np.sqrt(2.0 * m + 3.0) * x * pmm
        for l in range(m + 2, lmax + 1):
            a = np.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
            b = np.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
            Pb[l, m] = a * (x * Pb[l - 1, m] - b * Pb[l - 2, m])
    cols, degree = [], []
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            if m == 0:
                cols.append(Pb[l, 0])
            elif m > 0:
                cols.append(np.sqrt(2.0) * Pb[l, m] * np.cos(m * phi))
            else:
                cols.append(np.sqrt(2.0) * Pb[l, -m] * np.sin(-m * phi))
            degree.append(l)
    return np.stack(cols, axis=1), np.array(degree, dtype=np.int64)


def harmonic_basis(vertices, areas, lmax=8):
    """The shape's part of :func:`harmonic_degrees`, which depends on no vector: the area-weighted real
    harmonics about the centroid, their Gram matrix and its Cholesky factor.

    Parameters
    ----------
    vertices : (N, 3) float64
    areas : (N,) float64
    lmax : int

    Returns
    -------
    dict
        ``degree ((lmax+1)²,) int64, w (N,) float64`` (√areas), ``wB (N, (lmax+1)²) float64``,
        ``G`` (the Gram matrix ``wBᵀ wB``), ``L`` (its lower Cholesky factor, or None when the fit is
        badly conditioned: then a least-squares solve).
    """
    X = np.asarray(vertices, dtype=np.float64)
    c = X.mean(axis=0)
    d = X - c
    d /= np.linalg.norm(d, axis=1)[:, None]
    B, deg = real_harmonics(d, lmax)
    w = np.sqrt(areas)
    # least squares by the normal equations: the area-weighted harmonics are nearly orthonormal on
    # any roughly round shape (Gram matrix close to I), so one Cholesky of the small Gram matrix is
    # accurate and several times cheaper than a QR of the tall one; an SVD solve where the fit is
    # badly conditioned (directions bunched on a strange shape)
    wB = w[:, None] * B
    G = wB.T @ wB
    try:
        Lc = np.linalg.cholesky(G)
        dL = np.abs(np.diag(Lc))
        ok = dL.min() > 1e-4 * dL.max()
    except np.linalg.LinAlgError:
        ok = False
    return {"degree": deg, "w": w, "wB": wB, "G": G, "L": Lc if ok else None}


def harmonic_degrees(vertices, vectors, areas, lmax=8, basis=None):
    """Power of each vector in each spherical-harmonic degree about the centroid.

    Parameters
    ----------
    vertices : (N, 3) float64
    vectors : (N, k) float64
        Normal displacements.
    areas : (N,) float64
        Vertex areas (the fit's weights).
    lmax : int
    basis : dict, optional
        :func:`harmonic_basis` of ``vertices``, ``areas`` and ``lmax``, if already made.

    Returns
    -------
    power : (k, lmax + 1) float64
        Fraction of each vector's M-norm² carried by degree l (rows sum to at
        most 1; the rest is above lmax or not harmonic about the centroid).
    """
    hb = harmonic_basis(vertices, areas, lmax) if basis is None else basis
    deg, G, Lc = hb["degree"], hb["G"], hb["L"]
    V = np.asarray(vectors, dtype=np.float64).reshape(len(hb["w"]), -1)
    wV = hb["w"][:, None] * V
    if Lc is not None:
        coef = sla.cho_solve((Lc, True), hb["wB"].T @ wV)
    else:
        coef, *_ = np.linalg.lstsq(hb["wB"], wV, rcond=None)
    out = np.zeros((V.shape[1], lmax + 1))
    tot = np.einsum("ij,ij->j", V, areas[:, None] * V)
    for l in range(lmax + 1):
        # the M-norm² of the degree-l part B_l c_l is c_lᵀ (B_lᵀ M B_l) c_l: a block of the Gram matrix
        sel = deg == l
        c = coef[sel]
        out[:, l] = np.einsum("ij,ij->j", c, G[np.ix_(sel, sel)] @ c) / np.where(tot > 0, tot, 1.0)
    return out


def certificate(vertices, hessop, metric, k=8, margin=1e-6, tol=1e-4, maxiter=60, seed=0, lmax=8, decide=True,
                start=None):
    """The stability record of a stationary point.

    Parameters
    ----------
    vertices : (N, 3) float64
        The shape (for the harmonic analysis of the modes).
    hessop, metric
        As in :func:`lowest_eigenpairs`.
    k : int
        Eigenvalues reported.
    margin : float
        ``certified`` needs ``λ_min − residual > margin`` (units κ/R⁴ in the area metric),
        with the residual bound of :func:`lowest_eigenpairs`.
    tol, maxiter, seed, lmax
        As in :func:`lowest_eigenpairs` and :func:`harmonic_degrees`.
    decide : bool
        Stop the eigensolver once the lowest eigenvalue's sign is decided (default; the
        full ``tol`` otherwise).
    start : (N, j) float64, optional
        Start vectors for the eigensolver's block (:func:`lowest_eigenpairs`).

    Returns
    -------
    record : dict
        ``lambda_min, eigenvalues, residuals (error bounds), metric ("area"), certified,
        converged (relative residuals below 1e3 tol), mode {"l", "power", "degrees"}``.
    vectors : (N, k') float64
        The computed modes, lowest first (M-normalised; ``k' >= k``: the whole block, whose
        columns past ``k`` are the eigensolver's guard vectors, a next solve's start).
    """
    # BLAS on one thread throughout, the harmonic fit's sums too (on a side thread or here), so that the
    # record does not depend on the thread count
    with one_blas_thread():
        ahead = None
        if side_threads_here():
            # the fit's basis (0.05-0.1 s at 40,962 vertices, mostly outside the GIL) beside the eigensolver,
            # whose sweeps are one thread's
            ahead = side_executor().submit(harmonic_basis, np.array(vertices, dtype=np.float64),
                                           np.array(metric.M, dtype=np.float64), lmax)
        try:
            lam, vec, res, its = lowest_eigenpairs(hessop, metric, k, tol=tol, maxiter=maxiter, seed=seed,
                                                   decide=margin if decide else None, start=start, block=True)
        finally:
            basis = None if ahead is None else ahead.result()
        power = harmonic_degrees(vertices, vec[:, :len(lam)], metric.M, lmax=lmax, basis=basis)
    converged = bool(np.all(res / np.maximum(np.abs(lam), 1.0) < 1e3 * tol))
    lmin = float(lam[0])
    record = {
        "lambda_min": lmin,
        "eigenvalues": [float(x) for x in lam],
        "residuals": [float(x) for x in res],
        "metric": "area",
        "certified": bool(lmin - res[0] > margin),
        "converged": converged,
        "iterations": int(its),
        "margin": float(margin),
        "mode": {"l": int(np.argmax(power[0])), "power": [float(x) for x in power[0]],
                 "degrees": [int(np.argmax(p)) for p in power]},
    }
    return record, np.array(vec)
