"""Stability of a stationary shape: the lowest eigenvalues of the constrained Hessian.

At a stationary point the lowest eigenpairs of

    H v = λ M v,   v ∈ S

(H the Hessian of the volume-constrained energy with respect to normal
displacements, M the vertex areas — the *area metric*, in which the sphere's
spectrum is SPEC section 6's ``λ_l = (l−1)(l+2)[l(l+1) − 4r + Γr²]``; S the
M-orthogonal complement of the volume change and the rigid motions, without
the vertices held on a wall) decide what it is: all positive, a local minimum;
one negative, a saddle, and its eigenvector is the way down.

The eigenpairs come from LOBPCG (:func:`scipy.sparse.linalg.lobpcg`) on the
Hessian–vector product, with the constraint space imposed through its ``Y``
argument (iterates M-orthogonal to Y), the operator compressed to S
(``projT ∘ H ∘ proj``, so residuals measure only what S can see) and the H²
metric ``P_S⁻¹`` as preconditioner, which keeps the iteration count
independent of the mesh.  The block carries a few more vectors than are
wanted, so that a degenerate cluster (the 2l + 1 copies of a sphere's
eigenvalue) is never split at the block's edge; only the wanted ones are
judged converged.  The start block is seeded, so a certificate is a
deterministic function of the state.

Each eigenvector's dominant spherical-harmonic degree about the centroid
(real harmonics up to ``lmax``, fitted in the area metric) names the mode:
``l = 2`` is the prolate/oblate instability of SPEC section 6.
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spl

__all__ = ["lowest_eigenpairs", "real_harmonics", "harmonic_degrees", "certificate"]


def lowest_eigenpairs(hessop, metric, k, extra=4, tol=1e-4, maxiter=60, seed=0, decide=0.0, chunk=5):
    """Lowest ``k`` eigenpairs of ``H v = λ M v`` on the constraint space.

    Parameters
    ----------
    hessop : callable
        ``V -> H V`` for (N, b) blocks (and (N,) vectors).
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
        LOBPCG iterations in all.
    seed : int
    decide : float or None
        If not None, also stop as soon as the *sign* of the lowest eigenvalue is decided:
        ``|λ_1| > 10 · residual_1 + decide`` (the eigenvalue is then known to a few per cent
        or better, its vector is a good descent direction).
    chunk : int
        Iterations between convergence checks (LOBPCG is restarted from its block).

    Returns
    -------
    lam : (k,) float64
        Ascending eigenvalues.
    vec : (N, k) float64
        M-orthonormal eigenvectors.
    residual : (k,) float64
        Their residual norms ``‖H v − λ M v‖_{M⁻¹}`` (v M-normalised): each λ is within
        this distance of an eigenvalue (Krylov–Weinstein).
    iterations : int
    """
    N = len(metric.M)
    nfree = int(metric.free.sum()) - metric.Y.shape[1]
    k = int(min(k, max(nfree - 1, 1)))
    b = int(min(k + extra, max(nfree // 3, k)))
    Mi = np.where(metric.free, 1.0 / metric.M, 0.0)

    last = {}

    def A(X):
        X = np.asarray(X)
        one = X.ndim == 1
        X2 = X[:, None] if one else X
        Z = metric.projT(np.asarray(hessop(metric.proj(X2))).reshape(X2.shape))
        last["in"], last["out"] = np.array(X2), np.array(Z)
        return Z[:, 0] if one else Z

    def A_of_result(X):
        """``A X`` for LOBPCG's returned block: its last product was of a block spanning X
        (the final Rayleigh-Ritz), so combine that product instead of applying A again."""
        Xin = last.get("in")
        if Xin is not None and Xin.shape[1] >= X.shape[1]:
            # coefficients by the normal equations (a small Gram matrix instead of an SVD of the
            # tall block); the check below falls back to a fresh product if they are not exact
            G = Xin.T @ Xin
            try:
                C = sla.solve(G, Xin.T @ X, assume_a="pos")
            except (np.linalg.LinAlgError, ValueError):
                return A(X)
            if np.all(np.isfinite(C)) and np.max(np.abs(Xin @ C - X)) <= 1e-10 * np.max(np.abs(X)):
                return last["out"] @ C
        return A(X)

    def Pinv(X):
        return metric.solve(np.asarray(X))

    Aop = spl.LinearOperator((N, N), matvec=A, matmat=A, dtype=np.float64)
    Pop = spl.LinearOperator((N, N), matvec=Pinv, matmat=Pinv, dtype=np.float64)
    # B: the area metric; held vertices get a unit mass so that B stays positive definite (they are
    # outside S anyway: the start block and every iterate vanish there)
    mass = sp.diags(np.where(metric.free, metric.M, 1.0))
    X = metric.proj(np.random.default_rng(seed).standard_normal((N, b)))
    Yc = metric.Y if metric.Y.shape[1] else None
    held = np.flatnonzero(~metric.free)
    if held.size:
        E = np.zeros((N, held.size))
        E[held, np.arange(held.size)] = 1.0
        Yc = E if Yc is None else np.hstack([Yc, E])
    done = 0
    while True:
        it = min(chunk, maxiter - done)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lam, X = spl.lobpcg(Aop, X, B=mass, M=Pop, Y=Yc, tol=1e-300, maxiter=it, largest=False)
        done += it
        o = np.argsort(lam)
        lam, X = np.asarray(lam[o], dtype=np.float64), np.asarray(X[:, o], dtype=np.float64)
        R = A_of_result(X[:, :k]) - (metric.M[:, None] * X[:, :k]) * lam[:k]
        res = np.sqrt(np.einsum("ij,ij->j", R, Mi[:, None] * R))
        if np.all(res < tol * np.maximum(np.abs(lam[:k]), 1.0)):
            break
        if decide is not None and abs(lam[0]) > 10.0 * res[0] + decide:
            break
        if done >= maxiter:
            break
    return lam[:k], X[:, :k], res, done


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


def harmonic_degrees(vertices, vectors, areas, lmax=8):
    """Power of each vector in each spherical-harmonic degree about the centroid.

    Parameters
    ----------
    vertices : (N, 3) float64
    vectors : (N, k) float64
        Normal displacements.
    areas : (N,) float64
        Vertex areas (the fit's weights).
    lmax : int

    Returns
    -------
    power : (k, lmax + 1) float64
        Fraction of each vector's M-norm² carried by degree l (rows sum to at
        most 1; the rest is above lmax or not harmonic about the centroid).
    """
    X = np.asarray(vertices, dtype=np.float64)
    c = X.mean(axis=0)
    d = X - c
    d /= np.linalg.norm(d, axis=1)[:, None]
    B, deg = real_harmonics(d, lmax)
    w = np.sqrt(areas)
    V = np.asarray(vectors, dtype=np.float64).reshape(len(X), -1)
    # least squares by the normal equations: the area-weighted harmonics are nearly orthonormal on
    # any roughly round shape (Gram matrix close to I), so one Cholesky of the small Gram matrix is
    # accurate and several times cheaper than a QR of the tall one; an SVD solve where the fit is
    # badly conditioned (directions bunched on a strange shape)
    wB, wV = w[:, None] * B, w[:, None] * V
    G = wB.T @ wB
    try:
        Lc = np.linalg.cholesky(G)
        dL = np.abs(np.diag(Lc))
        ok = dL.min() > 1e-4 * dL.max()
    except np.linalg.LinAlgError:
        ok = False
    if ok:
        coef = sla.cho_solve((Lc, True), wB.T @ wV)
    else:
        coef, *_ = np.linalg.lstsq(wB, wV, rcond=None)
    out = np.zeros((V.shape[1], lmax + 1))
    tot = np.einsum("ij,ij->j", V, areas[:, None] * V)
    for l in range(lmax + 1):
        sel = deg == l
        Bl = B[:, sel] @ coef[sel]
        out[:, l] = np.einsum("ij,ij->j", Bl, areas[:, None] * Bl) / np.where(tot > 0, tot, 1.0)
    return out


def certificate(vertices, hessop, metric, k=8, margin=1e-6, tol=1e-4, maxiter=60, seed=0, lmax=8, decide=True):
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

    Returns
    -------
    record : dict
        ``lambda_min, eigenvalues, residuals (error bounds), metric ("area"), certified,
        converged (relative residuals below 1e3 tol), mode {"l", "power", "degrees"}``.
    vectors : (N, k') float64
        The computed modes, lowest first (M-normalised; ``k' >= k``).
    """
    lam, vec, res, its = lowest_eigenpairs(hessop, metric, k, tol=tol, maxiter=maxiter, seed=seed,
                                           decide=margin if decide else None)
    power = harmonic_degrees(vertices, vec, metric.M, lmax=lmax)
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
