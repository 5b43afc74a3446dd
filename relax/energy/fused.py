"""All geometric terms and their gradients in two passes over the faces.

This module holds the compiled passes shared by the curvature terms
(:mod:`~relax.energy.willmore`, :mod:`~relax.energy.spontaneous`) and the
fused driver :func:`geometric_energies_and_gradients`, which returns the
values of every geometric term, the gradient of a weighted sum of them and the
volume gradient from

1. one forward pass over faces (:func:`_forward`): cotangents, mixed areas,
   mean-curvature vectors ``Y``, area-weighted normals, total area, and, if
   asked, volume and buoyancy moments;
2. one pass over vertices (:func:`_vertex_pass`): values of E_W and signed
   E_H, the adjoints ``dE/dY_i``, ``dE/dA_i`` and ``dE/dN_i`` (the signed
   E_H projects ``Y_i`` on the unit normal ``N_i / |N_i|``), and the (purely
   local) buoyancy gradient;
3. one backward pass over faces (:func:`_backward`) through the cotangents,
   the edge vectors of ``Y``, the mixed areas, the face areas (which also
   carries the capillary gradient) and the face cross products ``c_t`` that
   make up ``N``.

Definitions and conventions are those of the per-term modules, whose
docstrings give the maths.  Volume and buoyancy are computed here by surface
integrals rather than by the tetrahedra of :mod:`~relax.energy.volume` and
:mod:`~relax.energy.buoyancy` (identical for a closed polyhedron, up to
rounding), with ``c_t = (x1 - x0) x (x2 - x0)`` and ``N_i = sum_{t ∋ i} c_t``:

- ``V = sum_t c_t . (x0 + x1 + x2) / 18`` and ``dV/dx_i = N_i / 6``;
- with ``phi = z_wall - z`` (linear on each face),
  ``E_G = -1/2 oint phi^2 n_z dA = -sum_t c_tz (sum_k phi_k^2 + sum_{j<k} phi_j phi_k) / 24``
  and, at fixed wall, ``dE_G/dx_i = sum_t int_t phi lambda_i n dA
  = (phi_i N_i + M_i) / 24`` with ``M_i = sum_{t ∋ i} (phi_0 + phi_1 + phi_2) c_t``.

Memory layout (for speed; the kernels are compute- and scatter-bound):
``fc (m, 4)`` holds ``cot_0, cot_1, cot_2, 1/C`` per face (``C`` twice the
area); ``acc (n, 10)`` holds ``Y (3), N (3), M (3), A`` per vertex;
``adj (n, 8)`` holds ``dE/dY (3), dE/dA, dE/dN (3)`` and one pad per vertex
(a 64-byte row).

Threads: :func:`geometric_energies_and_gradients` runs on
``numba.get_num_threads()`` threads (set it to 1, e.g. in the workers of a
process pool, for the one-thread kernels).  With ``nt > 1`` the vertices are
cut into ``nt`` slabs and each thread does the faces touching its slab and
accumulates its own vertices only ("owner computes", :func:`_fused_parallel`):
no atomics, no reduction of vertex buffers, and every per-vertex sum is made
from the same terms in the same order as on one thread.  The gradient and
``dV/dx`` are therefore bit for bit the one-thread ones, except that with a
free wall (``z_wall=None``) the top vertex also carries ``w_buoyancy * V``,
where ``V``, like the five values, is added up from per-thread partial sums
(equal to rounding, ~1e-14 relative).  All results are deterministic for a
given thread count.  On a loaded machine a parallel call waits for its
slowest thread; one thread is the robust choice there.
"""
from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from ..mesh.geometry import as_arrays

__all__ = ["FUSED_OUTPUTS", "FusedWorkspace", "geometric_energies_and_gradients", "kernel_faces"]

#: Order of the entries of ``values`` returned by
#: :func:`geometric_energies_and_gradients`.
FUSED_OUTPUTS = ("willmore", "spontaneous", "capillary", "buoyancy", "volume")


# ----------------------------------------------------------------------------
# kernels (one thread)
# ----------------------------------------------------------------------------
@njit(cache=True)
def _forward_faces(v, f, owner, c, wall, z_wall, fc, acc):
    """Forward pass (see :func:`_forward`); with ``c >= 0`` for one task.

    ``acc`` is zeroed first.  With ``c >= 0`` (``f`` is then the task's
    faces, from :func:`_task_faces`) only the faces whose first vertex has
    ``owner == c`` count in the sums (``owner`` is unused when ``c < 0``).

    Returns
    -------
    area, buoyancy * 24, volume * 18 : float
        Partial sums (unscaled, for exact chunk reductions).
    """
    acc[:, :] = 0.0
    area = 0.0
    buoy = 0.0
    vol = 0.0
    for t in range(f.shape[0]):
        # unsigned indices: no negative-index wraparound code in the loop
        i0 = np.uint64(f[t, 0]); i1 = np.uint64(f[t, 1]); i2 = np.uint64(f[t, 2])
        # the task owning the face's first vertex counts it in the sums
        o0 = c < 0 or owner[i0] == c
        # E_k = x_{k+1} - x_{k+2}: the edge opposite corner k
        e0x = v[i1, 0] - v[i2, 0]; e0y = v[i1, 1] - v[i2, 1]; e0z = v[i1, 2] - v[i2, 2]
        e1x = v[i2, 0] - v[i0, 0]; e1y = v[i2, 1] - v[i0, 1]; e1z = v[i2, 2] - v[i0, 2]
        e2x = v[i0, 0] - v[i1, 0]; e2y = v[i0, 1] - v[i1, 1]; e2z = v[i0, 2] - v[i1, 2]
        # c = (x1 - x0) x (x2 - x0) = E_1 x E_2
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        C = np.sqrt(cx * cx + cy * cy + cz * cz)
        if C == 0.0:
            # explicit, for the prange bodies (compiled with numpy's error model)
            raise ZeroDivisionError("division by zero")
        q = 1.0 / C
        # cot at corner k = (x_{k+1} - x_k) . (x_{k+2} - x_k) / C = -E_{k+2} . E_{k+1} / C
        c0 = -(e1x * e2x + e1y * e2y + e1z * e2z) * q
        c1 = -(e2x * e0x + e2y * e0y + e2z * e0z) * q
        c2 = -(e0x * e1x + e0y * e1y + e0z * e1z) * q
        fc[t, 0] = c0; fc[t, 1] = c1; fc[t, 2] = c2; fc[t, 3] = q
        if o0:
            area += 0.5 * C
        if c0 < 0.0 or c1 < 0.0 or c2 < 0.0:
            # obtuse face: area/2 at the obtuse corner, area/4 at the others (area = C/2)
            a0 = (0.25 if c0 < 0.0 else 0.125) * C
            a1 = (0.25 if c1 < 0.0 else 0.125) * C
            a2 = (0.25 if c2 < 0.0 else 0.125) * C
        else:
            # Voronoi: |E_k|^2 cot_k / 8 to both ends of edge k
            s0 = 0.125 * (e0x * e0x + e0y * e0y + e0z * e0z) * c0
            s1 = 0.125 * (e1x * e1x + e1y * e1y + e1z * e1z) * c1
            s2 = 0.125 * (e2x * e2x + e2y * e2y + e2z * e2z) * c2
            a0 = s1 + s2; a1 = s2 + s0; a2 = s0 + s1
        Sx = 0.0; Sy = 0.0; Sz = 0.0
        if wall:
            z0 = v[i0, 2]; z1 = v[i1, 2]; z2 = v[i2, 2]
            f0 = z_wall - z0; f1 = z_wall - z1; f2 = z_wall - z2
            if o0:
                vol += (cx * (v[i0, 0] + v[i1, 0] + v[i2, 0]) + cy * (v[i0, 1] + v[i1, 1] + v[i2, 1])
                        + cz * (z0 + z1 + z2))
                buoy -= cz * (f0 * f0 + f1 * f1 + f2 * f2 + f0 * f1 + f1 * f2 + f2 * f0)
            S = f0 + f1 + f2
            Sx = S * cx; Sy = S * cy; Sz = S * cz
        # Y_a += cot_k E_k, Y_b -= cot_k E_k for the edge (a, b) = (k+1, k+2)
        # (a task's acc is its own: the rows of other tasks' vertices are junk)
        acc[i0, 0] += c2 * e2x - c1 * e1x; acc[i0, 1] += c2 * e2y - c1 * e1y; acc[i0, 2] += c2 * e2z - c1 * e1z
        acc[i0, 3] += cx; acc[i0, 4] += cy; acc[i0, 5] += cz
        acc[i0, 6] += Sx; acc[i0, 7] += Sy; acc[i0, 8] += Sz
        acc[i0, 9] += a0
        acc[i1, 0] += c0 * e0x - c2 * e2x; acc[i1, 1] += c0 * e0y - c2 * e2y; acc[i1, 2] += c0 * e0z - c2 * e2z
        acc[i1, 3] += cx; acc[i1, 4] += cy; acc[i1, 5] += cz
        acc[i1, 6] += Sx; acc[i1, 7] += Sy; acc[i1, 8] += Sz
        acc[i1, 9] += a1
        acc[i2, 0] += c1 * e1x - c0 * e0x; acc[i2, 1] += c1 * e1y - c0 * e0y; acc[i2, 2] += c1 * e1z - c0 * e0z
        acc[i2, 3] += cx; acc[i2, 4] += cy; acc[i2, 5] += cz
        acc[i2, 6] += Sx; acc[i2, 7] += Sy; acc[i2, 8] += Sz
        acc[i2, 9] += a2
    return area, buoy, vol


@njit(cache=True)
def _forward(v, f, wall, z_wall, fc, acc):
    """Forward pass over faces.

    Parameters
    ----------
    v : (n, 3) float64
    f : (m, 3) int64
    wall : bool
        Also accumulate volume, buoyancy and ``M`` (otherwise they are 0).
    z_wall : float
    fc : (m, 4) float64
        Output: ``cot_0, cot_1, cot_2`` (corner ``k``) and ``1 / C``.
    acc : (n, 10) float64
        Output (zeroed here): ``Y``, ``N``, ``M`` and the mixed area ``A``.

    Returns
    -------
    area, buoyancy, volume : float
    """
    area, buoy, vol = _forward_faces(v, f, np.empty(0, dtype=np.int32), -1, wall, z_wall, fc, acc)
    return area, buoy / 24.0, vol / 18.0


@njit(cache=True)
def _vertex_range(v, acc, owner, c, vlist, wW, wH, wG, z_wall, adj, g, gV, with_gv):
    """:func:`_vertex_pass` on every vertex (``c < 0``) or those of ``owner == c``.

    With ``c >= 0`` the vertices done are listed in ``vlist[:count]`` (for
    ``c < 0``, ``owner`` and ``vlist`` are unused).  If ``with_gv``, also
    sets ``gV = N / 6``.  A zero mixed area raises ZeroDivisionError
    explicitly, as the prange bodies are compiled with numpy's error model.

    Returns
    -------
    e_willmore, e_spontaneous : float
        Partial sums.
    count : int
    """
    eW = 0.0
    eH = 0.0
    n = acc.shape[0]
    if c >= 0:
        n = 0
        for i in range(acc.shape[0]):
            vlist[n] = i
            n += owner[i] == c
    for r in range(n):
        i = r if c < 0 else vlist[r]
        y0 = acc[i, 0]; y1 = acc[i, 1]; y2 = acc[i, 2]
        nx = acc[i, 3]; ny = acc[i, 4]; nz = acc[i, 5]
        yy = y0 * y0 + y1 * y1 + y2 * y2
        nn = nx * nx + ny * ny + nz * nz
        if acc[i, 9] == 0.0:
            raise ZeroDivisionError("division by zero")
        qa = 1.0 / acc[i, 9]
        eW += 0.125 * yy * qa
        k = 0.25 * wW * qa
        # 1/|N|, and 0 where N = 0 (then u = 0 and the E_H terms vanish)
        qn = 1.0 / np.sqrt(nn) if nn > 0.0 else 0.0
        ux = nx * qn; uy = ny * qn; uz = nz * qn
        yn = y0 * ux + y1 * uy + y2 * uz
        eH += yn
        hn = wH * qn
        adj[i, 0] = k * y0 + wH * ux
        adj[i, 1] = k * y1 + wH * uy
        adj[i, 2] = k * y2 + wH * uz
        adj[i, 3] = -0.125 * wW * yy * qa * qa
        adj[i, 4] = hn * (y0 - yn * ux)
        adj[i, 5] = hn * (y1 - yn * uy)
        adj[i, 6] = hn * (y2 - yn * uz)
        if wG != 0.0:
            h = wG / 24.0
            phi = h * (z_wall - v[i, 2])
            g[i, 0] = phi * nx + h * acc[i, 6]
            g[i, 1] = phi * ny + h * acc[i, 7]
            g[i, 2] = phi * nz + h * acc[i, 8]
        else:
            g[i, 0] = 0.0
            g[i, 1] = 0.0
            g[i, 2] = 0.0
        if with_gv:
            gV[i, 0] = nx / 6.0
            gV[i, 1] = ny / 6.0
            gV[i, 2] = nz / 6.0
    return eW, eH, n


@njit(cache=True)
def _vertex_pass(v, acc, wW, wH, wG, z_wall, adj, g):
    """Values of E_W and signed E_H, their weighted adjoints, buoyancy gradient.

    With ``u_i = N_i / |N_i|`` the signed E_H is ``sum_i Y_i . u_i``.  Fills
    ``adj[:, :3] = wW Y/(4A) + wH u``, ``adj[:, 3] = -wW |Y|^2/(8 A^2)``,
    ``adj[:, 4:7] = wH (Y - (Y . u) u) / |N|`` (the E_H terms are 0 where
    ``N = 0``), and sets ``g = wG dE_G/dx`` at fixed wall (``g = 0`` when
    ``wG == 0``).

    Returns
    -------
    e_willmore, e_spontaneous : float
    """
    eW, eH, _ = _vertex_range(v, acc, np.empty(0, dtype=np.int32), -1, np.empty(0, dtype=np.int64),
                              wW, wH, wG, z_wall, adj, g, g, False)
    return eW, eH


@njit(cache=True)
def _backward(v, f, fc, adj, with_areas, with_normals, garea0, g):
    """Back-propagate vertex adjoints through every face; add into ``g``.

    Everything a face contributes (its cotangents, its area, its Voronoi
    terms) is a function of its squared edge lengths ``L_k = |E_k|^2``, except
    the edge vectors multiplying the cotangents in ``Y``.  With ``C`` twice the
    area, ``cot_k = (L_{k+1} + L_{k+2} - L_k) / (2 C)`` and ``dC/dL_j = cot_j / 2``,
    so ``d cot_k / d L_j = (s_kj - cot_k cot_j) / (2 C)`` (``s_kj = -1`` if
    ``j == k``, else ``+1``) and ``d area / d L_j = cot_j / 4``.  A face's
    adjoints are gathered into one scalar ``lam_j = dE/dL_j`` per edge, then
    ``dL_j/dx = +-2 E_j`` at the edge's two ends.  On obtuse faces the mixed
    areas are ``area/2`` and ``area/4`` (the branch in force is differentiated).

    The normal adjoints enter through ``c = (x1 - x0) x (x2 - x0) = E_1 x E_2``:
    with ``G = sum_k dE/dN_{i_k}``, ``dE/dx1 += E_1 x G``, ``dE/dx2 += E_2 x G``
    and ``dE/dx0`` minus their sum, which is ``Q_1 += E_2 x G`` and
    ``Q_2 += G x E_1`` in the scatter below.

    Parameters
    ----------
    v : (n, 3) float64
    f : (m, 3) int64
    fc : (m, 4) float64
        From :func:`_forward`.
    adj : (n, 8) float64
        ``dE/dY_i``, ``dE/dA_i`` and ``dE/dN_i``.
    with_areas : bool
        False skips the mixed-area adjoints (treated as zero).
    with_normals : bool
        False skips the normal adjoints (treated as zero).
    garea0 : float
        ``dE/d(area_t)`` applied to every face (the capillary weight).
    g : (n, 3) float64
        Gradient accumulator, modified in place.
    """
    for t in range(f.shape[0]):
        i0 = np.uint64(f[t, 0]); i1 = np.uint64(f[t, 1]); i2 = np.uint64(f[t, 2])
        e0x = v[i1, 0] - v[i2, 0]; e0y = v[i1, 1] - v[i2, 1]; e0z = v[i1, 2] - v[i2, 2]
        e1x = v[i2, 0] - v[i0, 0]; e1y = v[i2, 1] - v[i0, 1]; e1z = v[i2, 2] - v[i0, 2]
        e2x = v[i0, 0] - v[i1, 0]; e2y = v[i0, 1] - v[i1, 1]; e2z = v[i0, 2] - v[i1, 2]
        c0 = fc[t, 0]; c1 = fc[t, 1]; c2 = fc[t, 2]; q = fc[t, 3]
        # d_k = dE/dY_a - dE/dY_b for the edge (a, b) = (k+1, k+2) opposite corner k
        y0x = adj[i0, 0]; y0y = adj[i0, 1]; y0z = adj[i0, 2]
        y1x = adj[i1, 0]; y1y = adj[i1, 1]; y1z = adj[i1, 2]
        y2x = adj[i2, 0]; y2y = adj[i2, 1]; y2z = adj[i2, 2]
        d0x = y1x - y2x; d0y = y1y - y2y; d0z = y1z - y2z
        d1x = y2x - y0x; d1y = y2y - y0y; d1z = y2z - y0z
        d2x = y0x - y1x; d2y = y0y - y1y; d2z = y0z - y1z
        # adjoints of the three cotangents through Y
        g0 = d0x * e0x + d0y * e0y + d0z * e0z
        g1 = d1x * e1x + d1y * e1y + d1z * e1z
        g2 = d2x * e2x + d2y * e2y + d2z * e2z
        garea = garea0
        l0 = 0.0; l1 = 0.0; l2 = 0.0
        if with_areas:
            a0 = adj[i0, 3]; a1 = adj[i1, 3]; a2 = adj[i2, 3]
            if c0 < 0.0 or c1 < 0.0 or c2 < 0.0:
                garea += ((0.5 if c0 < 0.0 else 0.25) * a0
                          + (0.5 if c1 < 0.0 else 0.25) * a1
                          + (0.5 if c2 < 0.0 else 0.25) * a2)
            else:
                # A_a, A_b += L_k cot_k / 8
                s0 = 0.125 * (a1 + a2)
                s1 = 0.125 * (a2 + a0)
                s2 = 0.125 * (a0 + a1)
                g0 += s0 * (e0x * e0x + e0y * e0y + e0z * e0z)
                g1 += s1 * (e1x * e1x + e1y * e1y + e1z * e1z)
                g2 += s2 * (e2x * e2x + e2y * e2y + e2z * e2z)
                l0 = s0 * c0; l1 = s1 * c1; l2 = s2 * c2
        gsum = g0 + g1 + g2
        gcot = g0 * c0 + g1 * c1 + g2 * c2
        h = 0.5 * q
        ga = 0.25 * garea
        # 2 dE/dL_k
        l0 = 2.0 * (l0 + h * (gsum - 2.0 * g0 - c0 * gcot) + ga * c0)
        l1 = 2.0 * (l1 + h * (gsum - 2.0 * g1 - c1 * gcot) + ga * c1)
        l2 = 2.0 * (l2 + h * (gsum - 2.0 * g2 - c2 * gcot) + ga * c2)
        # Q_k = 2 lam_k E_k + cot_k d_k goes to x_{k+1}, -Q_k to x_{k+2}
        q0x = l0 * e0x + c0 * d0x; q0y = l0 * e0y + c0 * d0y; q0z = l0 * e0z + c0 * d0z
        q1x = l1 * e1x + c1 * d1x; q1y = l1 * e1y + c1 * d1y; q1z = l1 * e1z + c1 * d1z
        q2x = l2 * e2x + c2 * d2x; q2y = l2 * e2y + c2 * d2y; q2z = l2 * e2z + c2 * d2z
        if with_normals:
            Gx = adj[i0, 4] + adj[i1, 4] + adj[i2, 4]
            Gy = adj[i0, 5] + adj[i1, 5] + adj[i2, 5]
            Gz = adj[i0, 6] + adj[i1, 6] + adj[i2, 6]
            q1x += e2y * Gz - e2z * Gy; q1y += e2z * Gx - e2x * Gz; q1z += e2x * Gy - e2y * Gx
            q2x += Gy * e1z - Gz * e1y; q2y += Gz * e1x - Gx * e1z; q2z += Gx * e1y - Gy * e1x
        g[i0, 0] += q2x - q1x; g[i0, 1] += q2y - q1y; g[i0, 2] += q2z - q1z
        g[i1, 0] += q0x - q2x; g[i1, 1] += q0y - q2y; g[i1, 2] += q0z - q2z
        g[i2, 0] += q1x - q0x; g[i2, 1] += q1y - q0y; g[i2, 2] += q1z - q0z


@njit(cache=True)
def _curvature_value_grad(v, f, wW, wH, wC):
    """``wW E_W + wH E_H + wC E_C`` gradient, with the three raw values."""
    n = v.shape[0]
    fc = np.empty((f.shape[0], 4))
    acc = np.empty((n, 10))
    area, buoy, vol = _forward(v, f, False, 0.0, fc, acc)
    adj = np.empty((n, 8))
    g = np.empty((n, 3))
    eW, eH = _vertex_pass(v, acc, wW, wH, 0.0, 0.0, adj, g)
    _backward(v, f, fc, adj, wW != 0.0, wH != 0.0, wC, g)
    return eW, eH, area, g


@njit(cache=True)
def _curvature_values(v, f):
    """``(E_W, signed E_H = sum Y.N/|N|, unsigned E_H = sum |Y|)`` without gradients."""
    fc = np.empty((f.shape[0], 4))
    acc = np.empty((v.shape[0], 10))
    _forward(v, f, False, 0.0, fc, acc)
    eW = 0.0
    eH = 0.0
    eU = 0.0
    for i in range(acc.shape[0]):
        r = acc[i]
        yy = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        eW += 0.125 * yy / r[9]
        nn = r[3] * r[3] + r[4] * r[4] + r[5] * r[5]
        if nn > 0.0:
            eH += (r[0] * r[3] + r[1] * r[4] + r[2] * r[5]) / np.sqrt(nn)
        eU += np.sqrt(yy)
    return eW, eH, eU


@njit(cache=True)
def _fused(v, f, wW, wH, wC, wG, z_wall, top, fc, acc, adj, g, gV, values):
    """Everything, into the given buffers (shapes as in :class:`FusedWorkspace`)."""
    area, buoy, vol = _forward(v, f, True, z_wall, fc, acc)
    eW, eH, _ = _vertex_range(v, acc, np.empty(0, dtype=np.int32), -1, np.empty(0, dtype=np.int64),
                              wW, wH, wG, z_wall, adj, g, gV, True)
    if top >= 0:
        g[top, 2] += wG * vol
    if wW != 0.0 or wH != 0.0 or wC != 0.0:
        _backward(v, f, fc, adj, wW != 0.0, wH != 0.0, wC, g)
    values[0] = eW
    values[1] = eH
    values[2] = area
    values[3] = buoy
    values[4] = vol


# ----------------------------------------------------------------------------
# the same on several threads
# ----------------------------------------------------------------------------
@njit(cache=True)
def _task_faces(f, owner, c, fl):
    """Copy the faces with a vertex of ``owner == c`` into ``fl``, in order; their count."""
    k = 0
    for t in range(f.shape[0]):
        i0 = f[t, 0]; i1 = f[t, 1]; i2 = f[t, 2]
        if owner[i0] == c or owner[i1] == c or owner[i2] == c:
            fl[k, 0] = i0; fl[k, 1] = i1; fl[k, 2] = i2
            k += 1
    return k


@njit(cache=True)
def _partition(v, nt, owner):
    """Split the vertices into ``nt`` slabs of about equal counts.

    The slabs are cut across the longest side of the bounding box at
    approximate quantiles (a 256-bin histogram; box and histogram from a
    sample of the vertices), so that few faces straddle two slabs.  Sets
    ``owner[i]`` in ``0 .. nt - 1``; a deterministic function of ``v``.
    """
    n = v.shape[0]
    nb = 256
    step = 1 + n // 4096
    lo0 = hi0 = v[0, 0]
    lo1 = hi1 = v[0, 1]
    lo2 = hi2 = v[0, 2]
    for i in range(0, n, step):
        lo0 = min(lo0, v[i, 0]); hi0 = max(hi0, v[i, 0])
        lo1 = min(lo1, v[i, 1]); hi1 = max(hi1, v[i, 1])
        lo2 = min(lo2, v[i, 2]); hi2 = max(hi2, v[i, 2])
    ax = 0
    x0 = lo0
    ext = hi0 - lo0
    if hi1 - lo1 > ext:
        ax = 1
        x0 = lo1
        ext = hi1 - lo1
    if hi2 - lo2 > ext:
        ax = 2
        x0 = lo2
        ext = hi2 - lo2
    scale = nb / ext if ext > 0.0 else 0.0
    count = np.zeros(nb, dtype=np.int64)
    ns = 0
    for i in range(0, n, step):
        s = (v[i, ax] - x0) * scale
        b = min(int(s), nb - 1) if s > 0.0 else 0  # NaN -> bin 0
        count[b] += 1
        ns += 1
    # bin -> slab where the cumulative count at the bin's middle falls
    slab = np.empty(nb, dtype=np.int64)
    cum = 0
    for b in range(nb):
        slab[b] = min((2 * cum + count[b]) * nt // (2 * ns), nt - 1)
        cum += count[b]
    for i in range(n):
        s = (v[i, ax] - x0) * scale
        b = min(int(s), nb - 1) if s > 0.0 else 0
        owner[i] = slab[b]


@njit(cache=True, parallel=True)
def _fused_parallel(v, f, wW, wH, wC, wG, z_wall, top, adj, g, gV, values,
                    owner, accs, fcs, fls, vlists, gs, part):
    """:func:`_fused` on ``nt = part.shape[0]`` threads ("owner computes").

    The vertices are split into ``nt`` slabs (:func:`_partition`); task ``c``
    does every face that has a vertex in slab ``c`` (the faces across two
    slabs are done by both) and scatters only into its own vertices, so each
    vertex sum is accumulated by one task, from the same face terms and in the
    same face order as in :func:`_fused`: the per-vertex results (gradient,
    ``dV/dx``) are bit for bit those of :func:`_fused`, and only the global
    sums (the values) are added up from ``nt`` partial sums, in a fixed order.
    Everything a task writes is its own (``accs[c]``, ``fcs[c]``, ``fls[c]``,
    ``vlists[c]``, ``gs[c]``; rows of other tasks' vertices there are junk)
    except the rows of its own vertices in ``adj``, ``g`` and ``gV``.  Two
    parallel regions: the forward and vertex passes, then (once every task's
    adjoints are known) the backward pass.

    Parameters
    ----------
    owner : (n,) int32
        Scratch for the slab of each vertex.
    accs : (>= nt, n, 10) float64
    fcs : (>= nt, m, 4) float64
    fls : (>= nt, m, 3) int64
        Each task's faces (copied rows of ``f``, in order: reading them in
        place through an index list is markedly slower).
    vlists : (>= nt, n) int64
        Each task's vertices.
    gs : (>= nt, n, 3) float64
    part : (nt, 8) float64
        Per-task partial sums and counts (scratch).
    """
    nt = part.shape[0]
    _partition(v, nt, owner)
    # part[c, 7] marks the tasks that ran to the end: an exception raised in a
    # prange body (ZeroDivisionError at a zero face or mixed area, as in the
    # serial kernel) only ends that task, so it is raised again here
    part[:, 7] = 0.0
    # 1. forward over the task's faces, then its vertices
    for c in prange(nt):
        acc = accs[c]
        nf = _task_faces(f, owner, c, fls[c])
        fl = fls[c, :nf]
        a, b, w = _forward_faces(v, fl, owner, c, True, z_wall, fcs[c], acc)
        eWc, eHc, nv = _vertex_range(v, acc, owner, c, vlists[c], wW, wH, wG, z_wall, adj, gs[c], gV, True)
        part[c, 0] = a
        part[c, 1] = b
        part[c, 2] = w
        part[c, 3] = eWc
        part[c, 4] = eHc
        part[c, 5] = nf
        part[c, 6] = nv
        part[c, 7] = 1.0
    for c in range(nt):
        if part[c, 7] != 1.0:
            raise ZeroDivisionError("division by zero")
    s = part[0].copy()
    for c in range(1, nt):
        for k in range(5):
            s[k] += part[c, k]
    vol = s[2] / 18.0
    # 2. backward over the same faces (needs every task's adjoints), then g
    with_back = wW != 0.0 or wH != 0.0 or wC != 0.0
    for c in prange(nt):
        gc = gs[c]
        vl = vlists[c]
        if top >= 0 and owner[top] == c:
            gc[top, 2] += wG * vol
        if with_back:
            _backward(v, fls[c, :int(part[c, 5])], fcs[c], adj, wW != 0.0, wH != 0.0, wC, gc)
        for r in range(int(part[c, 6])):
            i = vl[r]
            g[i, 0] = gc[i, 0]
            g[i, 1] = gc[i, 1]
            g[i, 2] = gc[i, 2]
    values[0] = s[3]
    values[1] = s[4]
    values[2] = s[0]
    values[3] = s[1] / 24.0
    values[4] = vol


# ----------------------------------------------------------------------------
# public wrapper
# ----------------------------------------------------------------------------
class FusedWorkspace:
    """Reusable buffers for :func:`geometric_energies_and_gradients`.

    Repeated calls on meshes of the same size should share one workspace:
    besides saving allocations, it avoids the page faults of fresh memory
    (the buffers total about 280 bytes per vertex, plus about 230 per vertex
    and thread for the parallel kernel, made on the first call with more than
    one thread), which are comparable to the computation itself.

    Parameters
    ----------
    n_vertices, n_faces : int

    Attributes
    ----------
    values : (5,) float64
    gradient, volume_gradient : (n, 3) float64
        The arrays returned by the calls that use this workspace; each call
        overwrites them.
    """

    def __init__(self, n_vertices, n_faces):
        n = int(n_vertices)
        m = int(n_faces)
        self.shape = (n, m)
        self._faces = None          # (faces given, the same in kernel order): the last mesh's
        self.fc = np.empty((m, 4))
        self.acc = np.empty((n, 10))
        self.adj = np.empty((n, 8))
        self.gradient = np.empty((n, 3))
        self.volume_gradient = np.empty((n, 3))
        self.values = np.empty(5)
        # per-task buffers of the parallel kernel (made on first use)
        self._nt = 0

    def kernel_faces(self, f):
        """:func:`kernel_faces` of ``f``, kept for the next call on the same faces."""
        kept = self._faces
        if kept is not None and (kept[0] is f or (kept[0].shape == f.shape and np.array_equal(kept[0], f))):
            return kept[1]
        fs = kernel_faces(f)
        self._faces = (f, fs)
        return fs

    def _thread_buffers(self, nt):
        """Scratch for :func:`_fused_parallel` with ``nt`` tasks."""
        if self._nt < nt:
            n, m = self.shape
            self._owner = np.empty(n, dtype=np.int32)
            self._accs = np.empty((nt, n, 10))
            self._fcs = np.empty((nt, m, 4))
            self._fls = np.empty((nt, m, 3), dtype=np.int64)
            self._vlists = np.empty((nt, n), dtype=np.int64)
            self._gs = np.empty((nt, n, 3))
            self._nt = nt
            self._parts = {}
        part = self._parts.get(nt)
        if part is None:
            part = self._parts[nt] = np.empty((nt, 8))
        return self._owner, self._accs, self._fcs, self._fls, self._vlists, self._gs, part


def kernel_faces(faces):
    """The faces in the order the kernels visit them: by their lowest vertex (stable), (m, 3) int64.

    A mesh made by subdivision lists each face by its parent, so consecutive faces touch vertices
    thousands of rows apart; sorted, the scatters into the per-vertex rows stay in cache (the fused
    kernel 28 % faster at 40,962 vertices).  The rows are the given ones (same orientation): only the
    order of the per-vertex sums changes, so every result is the same up to rounding, and the same
    whatever the workspace.
    """
    f = np.ascontiguousarray(faces, dtype=np.int64)
    return np.ascontiguousarray(f[np.argsort(f.min(axis=1), kind="stable")])


def geometric_energies_and_gradients(vertices, faces, w_willmore=1.0, w_spontaneous=1.0,
                                     w_capillary=1.0, w_buoyancy=1.0, z_wall=None,
                                     workspace=None):
    """Values of all geometric terms, gradient of their weighted sum, and ``dV/dx``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, consistently oriented surface.
    w_willmore, w_spontaneous, w_capillary, w_buoyancy : float
        Weights of E_W, E_H (signed), E_C and E_G in the returned gradient.
        For the dimensionless energy of SPEC section 1 on a mesh at R = 1 pass
        ``1, -r, Gamma * r**2, Pi * r**4``.
    z_wall : float, optional
        As in :func:`relax.energy.buoyancy.buoyancy_energy_and_gradient`:
        None means the highest vertex, whose ``z`` then also carries
        ``w_buoyancy * V`` (a one-sided derivative at ties, given to the
        lowest-index top vertex); a float is a fixed wall.
    workspace : FusedWorkspace, optional
        Buffers to compute in (for repeated calls).  The returned arrays are
        then the workspace's own and are overwritten by its next use.

    Runs on ``numba.get_num_threads()`` threads (see the module docstring:
    the results agree with one thread's to rounding, and are deterministic
    for a given thread count).

    Returns
    -------
    values : (5,) float64
        Raw, unweighted ``(E_W, E_H, E_C, E_G, V)`` in the order of
        :data:`FUSED_OUTPUTS` (E_H in the signed convention).
    gradient : (n, 3) float64
        ``w_willmore dE_W + w_spontaneous dE_H + w_capillary dE_C + w_buoyancy dE_G``.
    volume_gradient : (n, 3) float64
        ``dV/dx``.
    """
    v, f = as_arrays(vertices, faces)
    if z_wall is None:
        top = int(np.argmax(v[:, 2]))
        zw = float(v[top, 2])
    else:
        top = -1
        zw = float(z_wall)
    ws = workspace
    if ws is None:
        ws = FusedWorkspace(len(v), len(f))
    elif ws.shape != (len(v), len(f)):
        raise ValueError(f"workspace is for {ws.shape} (vertices, faces), mesh has {(len(v), len(f))}")
    f = ws.kernel_faces(f)
    w = (float(w_willmore), float(w_spontaneous), float(w_capillary), float(w_buoyancy), zw, top)
    nt = min(numba.get_num_threads(), len(v))
    if nt > 1:
        _fused_parallel(v, f, *w, ws.adj, ws.gradient, ws.volume_gradient, ws.values, *ws._thread_buffers(nt))
    else:
        _fused(v, f, *w, ws.fc, ws.acc, ws.adj, ws.gradient, ws.volume_gradient, ws.values)
    return ws.values, ws.gradient, ws.volume_gradient
