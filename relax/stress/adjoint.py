"""The adjoint gradient of the stretching energy: the derivative of every geometric quantity.

With ``p`` the adjoint (``L p = A sigma``, pinned like sigma and shifted to zero mean),

    dE = sum_i (sigma_i^2 / 2) dA_i + p . (dK - d eta) - p . (dL) sigma,

exactly (see :mod:`relax.stress.poisson`).  :func:`_geometry_adjoint` differentiates the
cotangent weights, the mixed areas (both branches), the angle deficits and the enclosed volume;
:func:`_gaussian_adjoint` the Gaussian core weights (distances to the carrying vertex, the area
normalisation and the core size through ``R``).  Both add into one (n, 3) gradient.
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = []


@njit(cache=True)
def _geometry_adjoint(v, f, sigma, p, wA, cvol, g, branch):
    """Add to ``g`` the gradient of ``-p.(L sigma) + p.K + wA.A + cvol V``.

    ``branch`` (m,) int64: the mixed areas' branch of every face, held
    (:func:`relax.mesh.geometry._mixed_area_branches`), or empty: decided from the angles.

    Here the stiffness ``L``, the angle deficit ``K``, the mixed areas ``A``
    and the enclosed volume ``V`` are functions of ``v``; ``sigma``, ``p``,
    ``wA`` and ``cvol`` are held fixed.  Per corner ``k`` with edges
    ``u = x_b - x_a``, ``w = x_c - x_a``, ``s = |u x w|`` (twice the area),
    ``cot = u.w / s`` and ``angle = atan2(s, u.w)``, a coefficient ``C`` of
    ``d cot`` and ``G`` of ``d angle`` (and ``S`` of ``d s``) give
    ``d/du = alpha w + beta ds/du`` and ``d/dw = alpha u + beta ds/dw`` with
    ``alpha = C / s - G s / (s^2 + (u.w)^2)`` and
    ``beta = -C cot / s + G u.w / (s^2 + (u.w)^2) + S``.
    """
    cotv = np.empty(3)
    dotv = np.empty(3)
    for t in range(f.shape[0]):
        i0 = f[t, 0]; i1 = f[t, 1]; i2 = f[t, 2]
        # u, w of corner 0; the unit normal and s are shared by the corners
        ux = v[i1, 0] - v[i0, 0]; uy = v[i1, 1] - v[i0, 1]; uz = v[i1, 2] - v[i0, 2]
        wx = v[i2, 0] - v[i0, 0]; wy = v[i2, 1] - v[i0, 1]; wz = v[i2, 2] - v[i0, 2]
        nx = uy * wz - uz * wy; ny = uz * wx - ux * wz; nz = ux * wy - uy * wx
        s = np.sqrt(nx * nx + ny * ny + nz * nz)
        nx /= s; ny /= s; nz /= s
        obtuse = -1
        for k in range(3):
            a = f[t, k]; b = f[t, (k + 1) % 3]; c = f[t, (k + 2) % 3]
            dotv[k] = ((v[b, 0] - v[a, 0]) * (v[c, 0] - v[a, 0]) + (v[b, 1] - v[a, 1]) * (v[c, 1] - v[a, 1])
                       + (v[b, 2] - v[a, 2]) * (v[c, 2] - v[a, 2]))
            cotv[k] = dotv[k] / s
            if cotv[k] < 0.0:
                obtuse = k
        if branch.shape[0] > 0:
            obtuse = branch[t]
        sarea = 0.0
        if obtuse >= 0:
            # obtuse triangle: area split 1/2 (obtuse corner), 1/4, 1/4; area = s / 2
            wsum = 0.0
            for m in range(3):
                if m == obtuse:
                    wsum += 0.5 * wA[f[t, m]]
                else:
                    wsum += 0.25 * wA[f[t, m]]
            sarea = 0.5 * wsum
        for k in range(3):
            a = f[t, k]; b = f[t, (k + 1) % 3]; c = f[t, (k + 2) % 3]
            ux = v[b, 0] - v[a, 0]; uy = v[b, 1] - v[a, 1]; uz = v[b, 2] - v[a, 2]
            wx = v[c, 0] - v[a, 0]; wy = v[c, 1] - v[a, 1]; wz = v[c, 2] - v[a, 2]
            dot = dotv[k]
            cot = cotv[k]
            # Laplacian term -1/2 (p_b - p_c)(sigma_b - sigma_c) per unit cot; K_a = 2 pi - sum angles
            C = -0.5 * (p[b] - p[c]) * (sigma[b] - sigma[c])
            G = -p[a]
            if obtuse < 0:
                # Voronoi: A_b, A_c += |x_b - x_c|^2 cot_k / 8
                ex = wx - ux; ey = wy - uy; ez = wz - uz
                wbc = (wA[b] + wA[c]) * 0.125
                C += wbc * (ex * ex + ey * ey + ez * ez)
                ce = 2.0 * wbc * cot
                g[c, 0] += ce * ex; g[c, 1] += ce * ey; g[c, 2] += ce * ez
                g[b, 0] -= ce * ex; g[b, 1] -= ce * ey; g[b, 2] -= ce * ez
            den = s * s + dot * dot
            alpha = C / s - G * s / den
            beta = -C * cot / s + G * dot / den
            if k == 0:
                beta += sarea
            # ds/du = w x nh, ds/dw = nh x u
            dux = wy * nz - wz * ny; duy = wz * nx - wx * nz; duz = wx * ny - wy * nx
            dwx = ny * uz - nz * uy; dwy = nz * ux - nx * uz; dwz = nx * uy - ny * ux
            gbx = alpha * wx + beta * dux; gby = alpha * wy + beta * duy; gbz = alpha * wz + beta * duz
            gcx = alpha * ux + beta * dwx; gcy = alpha * uy + beta * dwy; gcz = alpha * uz + beta * dwz
            g[b, 0] += gbx; g[b, 1] += gby; g[b, 2] += gbz
            g[c, 0] += gcx; g[c, 1] += gcy; g[c, 2] += gcz
            g[a, 0] -= gbx + gcx; g[a, 1] -= gby + gcy; g[a, 2] -= gbz + gcz
            if cvol != 0.0:
                q = cvol / 6.0
                g[a, 0] += q * (v[b, 1] * v[c, 2] - v[b, 2] * v[c, 1])
                g[a, 1] += q * (v[b, 2] * v[c, 0] - v[b, 0] * v[c, 2])
                g[a, 2] += q * (v[b, 0] * v[c, 1] - v[b, 1] * v[c, 0])


@njit(cache=True)
def _gaussian_adjoint(v, A, dv, core, R, s, Z, p, start, idx, wt, wA, g):
    """Add the Gaussian-core part of ``-p . d eta`` to ``wA`` and ``g``.

    ``s`` are the charges at the current flux; ``start, idx, wt`` the weights
    of :func:`relax.stress.charges._charge_kernel`.  Returns the coefficient of ``dR`` (the core
    sizes are ``core * R``).
    """
    cR = 0.0
    for a in range(dv.shape[0]):
        if core[a] <= 0.0:
            continue
        r0 = core[a] * R
        c = dv[a]
        cx = v[c, 0]; cy = v[c, 1]; cz = v[c, 2]
        # pbar = sum_j p_j w_j A_j / Z
        pbar = 0.0
        for q in range(start[a], start[a + 1]):
            j = idx[q]
            pbar += p[j] * wt[q] * A[j]
        pbar /= Z[a]
        fac = -s[a] / Z[a]
        for q in range(start[a], start[a + 1]):
            j = idx[q]
            w = wt[q]
            dx = v[j, 0] - cx; dy = v[j, 1] - cy; dz = v[j, 2] - cz
            d2 = dx * dx + dy * dy + dz * dz
            h = fac * (p[j] - pbar)
            wA[j] += h * w
            G = h * w * A[j]          # coefficient of d ln w_j
            qq = -G / (r0 * r0)       # d ln w / d x_j = -(x_j - x_c) / r0^2
            g[j, 0] += qq * dx; g[j, 1] += qq * dy; g[j, 2] += qq * dz
            g[c, 0] -= qq * dx; g[c, 1] -= qq * dy; g[c, 2] -= qq * dz
            cR += G * d2 / (r0 * r0 * r0) * core[a]
    return cR
