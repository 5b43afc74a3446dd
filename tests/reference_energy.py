"""Slow, obvious numpy versions of the geometric energy terms, for checking the kernels.

Values are written from the textbook definitions, independently of
relax.mesh.geometry and relax.energy: cotangents from dot and cross products, the
Voronoi part of the mixed area from the circumcentre (the quadrilateral
vertex / edge midpoint / circumcentre / edge midpoint), and the buoyancy
integral by the divergence theorem with an edge-midpoint quadrature (exact for
the quadratic integrand) instead of tetrahedra.

Every value function is complex-safe (branches are taken on real parts, no
``abs`` or ``conj``), so gradients come from the complex step
``dE/dx = Im E(x + i h e) / h``, exact to rounding and independent of any
hand-derived adjoint.
"""
import numpy as np


def _norm(a):
    """Euclidean norm along the last axis, complex-analytic (no conjugate)."""
    return np.sqrt(np.sum(a * a, axis=-1))


def _corners(v, f):
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def cotangents(v, f):
    """cot of the interior angle at each corner, (m, 3)."""
    P = _corners(v, f)
    out = []
    for k in range(3):
        u = P[(k + 1) % 3] - P[k]
        w = P[(k + 2) % 3] - P[k]
        out.append(np.sum(u * w, axis=1) / _norm(np.cross(u, w)))
    return np.stack(out, axis=1)


def _tri_area(a, b, c):
    return 0.5 * _norm(np.cross(b - a, c - a))


def mixed_areas(v, f):
    """Mixed Voronoi areas (Meyer et al. 2003) via circumcentres, (n,)."""
    A = np.zeros(len(v), dtype=v.dtype)
    cot = cotangents(v, f)
    obtuse = (cot.real < 0).any(axis=1)
    P = _corners(v, f)
    area = _tri_area(*P)
    # circumcentre of (a, b, c): a + (|w|^2 (c x u) ... ) written with u = b - a, w = c - a
    a, b, c = P
    u = b - a
    w = c - a
    uxw = np.cross(u, w)
    num = (np.sum(w * w, axis=1)[:, None] * np.cross(uxw, u)
           + np.sum(u * u, axis=1)[:, None] * np.cross(w, uxw))
    O = a + num / (2.0 * np.sum(uxw * uxw, axis=1))[:, None]
    for k in range(3):
        p = P[k]
        q = P[(k + 1) % 3]
        r = P[(k + 2) % 3]
        vor = _tri_area(p, 0.5 * (p + q), O) + _tri_area(p, O, 0.5 * (p + r))
        obt = np.where(cot[:, k].real < 0, 0.5 * area, 0.25 * area)
        np.add.at(A, f[:, k], np.where(obtuse, obt, vor))
    return A


def mean_curvature_vectors(v, f):
    """Y_i = sum_j (cot a_ij + cot b_ij)(x_i - x_j), (n, 3)."""
    Y = np.zeros(v.shape, dtype=v.dtype)
    cot = cotangents(v, f)
    for k in range(3):
        i = f[:, (k + 1) % 3]
        j = f[:, (k + 2) % 3]
        e = cot[:, k, None] * (v[i] - v[j])
        np.add.at(Y, i, e)
        np.add.at(Y, j, -e)
    return Y


def vertex_normals(v, f):
    """Area-weighted vertex normals (un-normalised), (n, 3)."""
    a, b, c = _corners(v, f)
    cr = np.cross(b - a, c - a)
    N = np.zeros(v.shape, dtype=v.dtype)
    for k in range(3):
        np.add.at(N, f[:, k], cr)
    return N


def willmore(v, f):
    Y = mean_curvature_vectors(v, f)
    return np.sum(np.sum(Y * Y, axis=1) / (8.0 * mixed_areas(v, f)))


def spontaneous(v, f, signed=True):
    """sum_i Y_i . N_i / |N_i| (signed) or sum_i |Y_i| (unsigned)."""
    Y = mean_curvature_vectors(v, f)
    if not signed:
        return np.sum(_norm(Y))
    # Y projected on the unit area-weighted normal (analytic: complex-step safe)
    N = vertex_normals(v, f)
    return np.sum(np.sum(Y * N, axis=1) / _norm(N))


def capillary(v, f):
    return np.sum(_tri_area(*_corners(v, f)))


def volume(v, f):
    a, b, c = _corners(v, f)
    return np.sum(np.sum(a * np.cross(b, c), axis=1)) / 6.0


def buoyancy(v, f, z_wall=None):
    """int (z_wall - z) dV = -1/2 oint (z_wall - z)^2 n_z dA (divergence theorem).

    With ``z_wall=None`` the wall is the highest vertex (chosen on real parts;
    its complex coordinate is used, so the complex step sees ``dz_wall``).
    """
    if z_wall is None:
        z_wall = v[np.argmax(v[:, 2].real), 2]
    a, b, c = _corners(v, f)
    cr = np.cross(b - a, c - a)          # 2 area n
    phi = [z_wall - 0.5 * (p[:, 2] + q[:, 2]) for p, q in ((a, b), (b, c), (c, a))]
    int_phi2 = 0.5 * _norm(cr) / 3.0 * (phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    nz = cr[:, 2] / _norm(cr)
    return -0.5 * np.sum(int_phi2 * nz)


def complex_step_gradient(energy, v, f, h=1e-30, **kw):
    """Gradient of ``energy(v, f, **kw)`` by the complex step, (n, 3) float64."""
    v = np.asarray(v, dtype=np.float64)
    g = np.empty(v.shape)
    for i in range(v.shape[0]):
        for d in range(3):
            vc = v.astype(np.complex128)
            vc[i, d] += 1j * h
            g[i, d] = np.imag(energy(vc, f, **kw)) / h
    return g
