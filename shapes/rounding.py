"""Rounded convex polyhedra: closest points, Steiner closed forms and meshing.

A rounded template is the Minkowski sum ``S = P (+) B_rho`` of a sharp convex
*core* polyhedron ``P`` with a ball of radius ``rho``: the surface at distance
``rho`` from ``P``.  Equivalently it is the *opening* of the bounding
polyhedron whose face planes are those of ``P`` pushed out by ``rho`` (the
sharp shape "before rounding", whose edges and corners are rounded off with
radius ``rho`` without changing its faces' planes).

Everything here works on plain arrays:

- :func:`closest_point_convex` -- closest point on ``P`` (given as a triangle
  list, convex) of each query point, signed distance and outward direction;
- :func:`offset_project` -- closest point on the offset surface ``S``:
  ``q + rho (x - q) / |x - q|`` with ``q`` the closest point on ``P``;
- :func:`steiner` -- exact integrals of ``S`` from Steiner's formula;
- :func:`icosahedron_core`, :func:`prism_core` -- the core polyhedra of the two
  rounded templates, sized so that ``S`` encloses ``4 pi / 3`` (R = 1);
- :func:`sphere_points` -- a triangulated unit sphere (geodesic subdivision
  of the icosahedron, aligned with :func:`shapes.polyhedra.icosahedron`, or a
  Fibonacci point set for other vertex counts);
- :func:`mesh_offset_surface` -- map a sphere triangulation onto ``S`` and
  relax it tangentially (with reprojection) into well-shaped, smoothly graded
  triangles.

Compiled kernels (leading underscore) are ``numba.njit(cache=True)`` without
fastmath and take raw contiguous arrays only.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from relax.mesh.geometry import equivalent_radius
from relax.mesh.topology import Topology

from .polyhedra import UNIT_VOLUME, hexagonal_prism, icosahedron, steiner_quantities

__all__ = [
    "closest_point_convex",
    "offset_project",
    "steiner",
    "icosahedron_core",
    "prism_core",
    "sphere_points",
    "subdivision_level",
    "mesh_offset_surface",
    "delaunay_flip",
    "remesh_on_surface",
]


# ----------------------------------------------------------------------------
# closest point on a convex polyhedron
# ----------------------------------------------------------------------------
@njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p (Voronoi-region case analysis)."""
    abx = bx - ax; aby = by - ay; abz = bz - az
    acx = cx - ax; acy = cy - ay; acz = cz - az
    apx = px - ax; apy = py - ay; apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx = px - bx; bpy = py - by; bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return ax + t * abx, ay + t * aby, az + t * abz
    cpx = px - cx; cpy = py - cy; cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return ax + t * acx, ay + t * acy, az + t * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit(cache=True)
def _closest_point_convex(p, cv, cf, normals, offsets):
    """Closest point on the triangles ``cf`` of each point, signed distance, direction.

    ``normals (m, 3)``/``offsets (m,)`` are the outward face planes
    ``n . x = d``; a point with ``n . x <= d`` for every face is inside (negative
    distance, direction the normal of the nearest face).
    """
    n = p.shape[0]
    m = cf.shape[0]
    q = np.empty((n, 3))
    dist = np.empty(n)
    dirn = np.empty((n, 3))
    for i in range(n):
        px = p[i, 0]; py = p[i, 1]; pz = p[i, 2]
        best = np.inf
        bx = 0.0; by = 0.0; bz = 0.0
        bt = 0
        for t in range(m):
            a = cf[t, 0]; b = cf[t, 1]; c = cf[t, 2]
            x, y, z = _closest_on_triangle(px, py, pz,
                                           cv[a, 0], cv[a, 1], cv[a, 2],
                                           cv[b, 0], cv[b, 1], cv[b, 2],
                                           cv[c, 0], cv[c, 1], cv[c, 2])
            d2 = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
            if d2 < best:
                best = d2
                bx = x; by = y; bz = z
                bt = t
        inside = True
        for t in range(m):
            if normals[t, 0] * px + normals[t, 1] * py + normals[t, 2] * pz > offsets[t]:
                inside = False
                break
        d = np.sqrt(best)
        q[i, 0] = bx; q[i, 1] = by; q[i, 2] = bz
        if inside or d <= 1e-300:
            dist[i] = -d
            dirn[i, 0] = normals[bt, 0]; dirn[i, 1] = normals[bt, 1]; dirn[i, 2] = normals[bt, 2]
        else:
            dist[i] = d
            dirn[i, 0] = (px - bx) / d; dirn[i, 1] = (py - by) / d; dirn[i, 2] = (pz - bz) / d
    return q, dist, dirn


def _planes(core_vertices, core_faces):
    cv = np.ascontiguousarray(core_vertices, dtype=np.float64)
    cf = np.ascontiguousarray(core_faces, dtype=np.int64)
    cr = np.cross(cv[cf[:, 1]] - cv[cf[:, 0]], cv[cf[:, 2]] - cv[cf[:, 0]])
    nrm = np.ascontiguousarray(cr / np.linalg.norm(cr, axis=1)[:, None])
    off = np.ascontiguousarray(np.einsum("ij,ij->i", nrm, cv[cf[:, 0]]))
    return cv, cf, nrm, off


def closest_point_convex(points, core_vertices, core_faces):
    """Closest point on a convex polyhedron, signed distance and outward direction.

    Parameters
    ----------
    points : (n, 3) float64
    core_vertices : (k, 3) float64
    core_faces : (m, 3) int64
        Outward-oriented triangles of a convex polyhedron.  A flat polygon
        (zero volume) may be given as one fan of triangles; then no point
        counts as inside.

    Returns
    -------
    q : (n, 3) float64
        Closest point of the polyhedron's surface.
    dist : (n,) float64
        Signed distance, negative inside.
    direction : (n, 3) float64
        ``(x - q) / |x - q|`` outside (the outward normal of every parallel
        surface through ``x``); inside, the normal of the nearest face.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    cv, cf, nrm, off = _planes(core_vertices, core_faces)
    return _closest_point_convex(p, cv, cf, nrm, off)


def offset_project(points, core_vertices, core_faces, rho):
    """Closest point on the ``rho``-offset surface of a convex polyhedron.

    Parameters
    ----------
    points : (n, 3) float64
    core_vertices : (k, 3) float64
    core_faces : (m, 3) int64
    rho : float
        Offset (rounding) radius, > 0.

    Returns
    -------
    x : (n, 3) float64
        ``q + rho * direction`` (see :func:`closest_point_convex`).
    normals : (n, 3) float64
        Unit outward normal of the offset surface at ``x``.
    """
    q, _, dirn = closest_point_convex(points, core_vertices, core_faces)
    return q + float(rho) * dirn, dirn


# ----------------------------------------------------------------------------
# closed forms
# ----------------------------------------------------------------------------
def steiner(area_p, m_p, volume_p, rho, half_height):
    """Exact integrals of the offset surface ``P (+) B_rho`` (Steiner's formula).

    Parameters
    ----------
    area_p, m_p, volume_p : float
        Area ``A_P``, mean-width integral ``M_P = 1/2 sum_edges l theta`` and
        volume ``V_P`` of the core polyhedron.
    rho : float
        Offset radius (> 0).
    half_height : float
        Half the core's extent along z; the core must be symmetric under
        ``z -> -z`` (or centrally symmetric), so that the centroid is at z = 0.

    Returns
    -------
    dict
        ``V``, ``A``, ``int_H`` (``M_P + 4 pi rho``), ``int_H2``
        (``M_P / (2 rho) + 4 pi``), ``z_top`` and the Table 1 terms
        ``E_W = 2 int H^2``, ``E_H = 4 int H``, ``E_C = A`` and
        ``E_G = int (z_top - z) dV = V z_top``.
    """
    rho = float(rho)
    V = volume_p + area_p * rho + m_p * rho ** 2 + 4.0 * np.pi / 3.0 * rho ** 3
    A = area_p + 2.0 * m_p * rho + 4.0 * np.pi * rho ** 2
    iH = m_p + 4.0 * np.pi * rho
    iH2 = m_p / (2.0 * rho) + 4.0 * np.pi
    z_top = half_height + rho
    return {"V": V, "A": A, "int_H": iH, "int_H2": iH2, "z_top": z_top,
            "E_W": 2.0 * iH2, "E_H": 4.0 * iH, "E_C": A, "E_G": V * z_top}


def _check_rho(rho, upper, what):
    try:
        r = float(rho)
    except (TypeError, ValueError):
        raise ValueError(f"rounding must be a number, got {rho!r}") from None
    if not np.isfinite(r) or r <= 0.0 or r >= upper:
        raise ValueError(f"rounding must be a finite number in (0, {upper:.6g}) for {what}, got {rho!r}")
    return r


def icosahedron_core(rho, volume=UNIT_VOLUME):
    """Core icosahedron whose ``rho``-offset encloses ``volume``.

    Parameters
    ----------
    rho : float
        Rounding radius of the final surface, ``0 < rho < (3 volume / 4 pi)^(1/3)``.
    volume : float

    Returns
    -------
    dict
        ``vertices (12, 3) float64``, ``faces (20, 3) int64`` of the core (a face
        normal to +z), ``scale`` = core size relative to the sharp icosahedron
        of the same ``volume``, ``edge`` = core edge length, ``half_height``
        (core inradius), ``bounding_edge`` = edge of the sharp icosahedron whose
        rounding-off by ``rho`` gives the surface, and the Steiner closed forms
        under ``steiner`` (see :func:`steiner`).
    """
    R = equivalent_radius(volume)
    rho = _check_rho(rho, R, "the icosahedron")
    v0, f0, _ = icosahedron(volume)
    s0 = steiner_quantities(v0, f0)
    # a^3 V0 + a^2 A0 rho + a M0 rho^2 + 4 pi rho^3 / 3 = volume, a in (0, 1)
    coef = [s0["volume"], s0["area"] * rho, s0["M"] * rho ** 2, 4.0 * np.pi / 3.0 * rho ** 3 - volume]
    roots = np.roots(coef)
    roots = roots[(np.abs(roots.imag) < 1e-12) & (roots.real > 0)].real
    a = float(roots.min())
    v = v0 * a
    edge0 = float(np.linalg.norm(v0[f0[0, 0]] - v0[f0[0, 1]]))
    inr0 = float(np.max(v0[f0].mean(axis=1)[:, 2]))
    hh = a * inr0
    st = steiner(a * a * s0["area"], a * s0["M"], a ** 3 * s0["volume"], rho, hh)
    return {"vertices": v, "faces": f0, "scale": a, "edge": a * edge0, "half_height": hh,
            "bounding_edge": a * edge0 * (hh + rho) / hh, "steiner": st}


def _prism_volume(s, h, rho):
    sp_ = s - 2.0 * rho / np.sqrt(3.0)
    hp = h - 2.0 * rho
    AP = 3.0 * np.sqrt(3.0) * sp_ ** 2 + 6.0 * sp_ * hp
    MP = 3.0 * np.pi * sp_ + np.pi * hp
    VP = 1.5 * np.sqrt(3.0) * sp_ ** 2 * hp
    return VP + AP * rho + MP * rho ** 2 + 4.0 * np.pi / 3.0 * rho ** 3, sp_, hp, AP, MP, VP


def prism_core(rho, aspect, volume=UNIT_VOLUME):
    """Core prism of the rounded hexagonal platelet.

    The platelet is the sharp regular hexagonal prism of side ``s`` and height
    ``h = aspect * s`` (hexagons normal to z, a corner along +x) with all edges
    and corners rounded off at radius ``rho``: the offset ``P' (+) B_rho`` of
    the inset prism ``P'`` of side ``s - 2 rho / sqrt(3)`` and height
    ``h - 2 rho``.  ``s`` is chosen so that the surface encloses ``volume``.
    ``rho = h / 2`` (fully rounded rim) makes ``P'`` a flat hexagon.

    Parameters
    ----------
    rho : float
        Rounding radius of the final surface, ``0 < rho <= h / 2``.
    aspect : float
        ``h / s`` of the sharp prism before rounding, in (0, 2].
    volume : float

    Returns
    -------
    dict
        ``vertices``, ``faces`` of the core (a fan of 4 triangles if flat),
        ``side``/``height`` of the sharp prism, ``core_side``/``core_height``,
        ``half_height`` (of the core), ``flat`` flag and ``steiner`` closed forms.
    """
    try:
        aspect = float(aspect)
    except (TypeError, ValueError):
        raise ValueError(f"aspect must be a number, got {aspect!r}") from None
    if not np.isfinite(aspect) or aspect <= 0.0 or aspect > 2.0:
        raise ValueError(f"aspect (h / s of the sharp prism) must be in (0, 2], got {aspect!r}")
    rho = _check_rho(rho, np.inf, "the platelet")
    # smallest admissible side: h - 2 rho >= 0 and s - 2 rho/sqrt(3) >= 0
    s_min = max(2.0 * rho / aspect, 2.0 * rho / np.sqrt(3.0))
    if _prism_volume(s_min, aspect * s_min, rho)[0] > volume * (1 + 1e-12):
        rmax = _max_prism_rho(aspect, volume)
        raise ValueError(
            f"rounding {rho!r} is too large for aspect {aspect:g}: at most h/2 = {rmax:.6g} "
            "after scaling to the target volume"
        )
    lo, hi = s_min, s_min + 1.0
    while _prism_volume(hi, aspect * hi, rho)[0] < volume:
        hi *= 2.0
    from scipy.optimize import brentq
    s = brentq(lambda x: _prism_volume(x, aspect * x, rho)[0] - volume, lo, hi, xtol=1e-15, rtol=1e-15)
    V, sp_, hp, AP, MP, VP = _prism_volume(s, aspect * s, rho)
    hp = max(hp, 0.0)
    flat = hp <= 1e-12 * s
    if flat:
        ang = np.arange(6) * np.pi / 3
        v = np.column_stack([sp_ * np.cos(ang), sp_ * np.sin(ang), np.zeros(6)])
        f = np.array([(0, k, k + 1) for k in range(1, 5)], dtype=np.int64)
        hp = 0.0
        AP = 3.0 * np.sqrt(3.0) * sp_ ** 2
        MP = 3.0 * np.pi * sp_
        VP = 0.0
    else:
        v, f = hexagonal_prism(sp_, hp)
    st = steiner(AP, MP, VP, rho, 0.5 * hp)
    return {"vertices": v, "faces": f, "side": s, "height": aspect * s, "core_side": sp_,
            "core_height": hp, "half_height": 0.5 * hp, "flat": bool(flat), "steiner": st}


def _max_prism_rho(aspect, volume):
    """Largest rounding at which the platelet of ``aspect`` encloses ``volume``.

    With ``rho`` at its bound (``h / 2``, or ``s / sqrt 3`` for ``aspect > sqrt 3``)
    the shape is similar for every ``s``, so its volume scales as ``s^3``.
    """
    r1 = 0.5 * aspect if aspect <= np.sqrt(3.0) else 1.0 / np.sqrt(3.0)
    V1 = _prism_volume(1.0, aspect, r1)[0]
    return float(np.cbrt(volume / V1) * r1)


# ----------------------------------------------------------------------------
# sphere triangulations
# ----------------------------------------------------------------------------
def subdivision_level(n_vertices):
    """``k`` with ``n_vertices == 10 * 4**k + 2``, or None."""
    n = int(n_vertices)
    if n < 12 or (n - 2) % 10:
        return None
    m = (n - 2) // 10
    k = 0
    while m > 1 and m % 4 == 0:
        m //= 4
        k += 1
    return k if m == 1 else None


def midpoint_subdivide(x, f):
    """One 4-to-1 midpoint subdivision of a triangle mesh (straight midpoints).

    The new vertex of edge ``e`` of :class:`relax.mesh.topology.Topology` is vertex
    ``len(x) + e``; each face ``(i, j, k)`` becomes ``(i, a, c)``, ``(j, b, a)``, ``(k, c, b)``
    and ``(a, b, c)`` with ``a, b, c`` the midpoints of its edges ``ij``, ``jk``, ``ki``.
    """
    t = Topology(f, len(x))
    e = t.edges
    mid = 0.5 * (x[e[:, 0]] + x[e[:, 1]])
    a, b, c = (t.face_edge + len(x)).T
    nf = np.concatenate([
        np.stack([f[:, 0], a, c], 1),
        np.stack([f[:, 1], b, a], 1),
        np.stack([f[:, 2], c, b], 1),
        np.stack([a, b, c], 1),
    ])
    return np.vstack([x, mid]), np.ascontiguousarray(nf, dtype=np.int64)


def _subdivide(v, f):
    """One 4-to-1 midpoint subdivision, new vertices pushed to the unit sphere."""
    n = len(v)
    v, f = midpoint_subdivide(v, f)
    v[n:] /= np.linalg.norm(v[n:], axis=1)[:, None]
    return v, f


def _fibonacci(n):
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    v = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    f = ConvexHull(v).simplices.astype(np.int64)
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", cr, v[f].mean(axis=1)) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def sphere_points(n_vertices):
    """Triangulated unit sphere with ``n_vertices`` vertices.

    For ``n_vertices = 10 * 4**k + 2`` the geodesic subdivision of the
    icosahedron of :func:`shapes.polyhedra.icosahedron` (a face normal to +z),
    whose 12 fivefold vertices sit on that icosahedron's vertex directions;
    otherwise the convex hull of a Fibonacci spiral (poles on z).

    Returns
    -------
    vertices : (n, 3) float64
        Unit vectors.
    faces : (2n - 4, 3) int64
        Outward oriented.
    level : int or None
        Subdivision level ``k``, None for the Fibonacci set.
    """
    n = int(n_vertices)
    k = subdivision_level(n)
    if k is None:
        v, f = _fibonacci(n)
        return np.ascontiguousarray(v), np.ascontiguousarray(f), None
    v, f, _ = icosahedron()
    v = v / np.linalg.norm(v, axis=1)[:, None]
    for _ in range(k):
        v, f = _subdivide(v, f)
    return np.ascontiguousarray(v), np.ascontiguousarray(f, dtype=np.int64), k


# ----------------------------------------------------------------------------
# meshing
# ----------------------------------------------------------------------------
@njit(cache=True)
def _has_edge(F, T, c, d, f0):
    """True if vertex ``c`` (a corner of face ``f0``) is joined to ``d``."""
    t = f0
    for _ in range(64):
        s = 0
        while F[t, s] != c:
            s += 1
        if F[t, (s + 1) % 3] == d or F[t, (s + 2) % 3] == d:
            return True
        t = T[t, (s + 2) % 3]
        if t == f0:
            return False
    return True


@njit(cache=True)
def _corner_cot(p, q, r):
    """Cotangent of the angle at p in triangle (p, q, r)."""
    ux = q[0] - p[0]; uy = q[1] - p[1]; uz = q[2] - p[2]
    wx = r[0] - p[0]; wy = r[1] - p[1]; wz = r[2] - p[2]
    cx = uy * wz - uz * wy; cy = uz * wx - ux * wz; cz = ux * wy - uy * wx
    return (ux * wx + uy * wy + uz * wz) / np.sqrt(cx * cx + cy * cy + cz * cz)


@njit(cache=True)
def _tri_normal(p, q, r):
    ux = q[0] - p[0]; uy = q[1] - p[1]; uz = q[2] - p[2]
    wx = r[0] - p[0]; wy = r[1] - p[1]; wz = r[2] - p[2]
    return np.array([uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx])


@njit(cache=True)
def _delaunay_flips(x, F, T, valence, max_sweeps):
    """Flip edges until the triangulation is intrinsically Delaunay.

    ``F (m, 3)`` faces, ``T (m, 3)`` the face across edge ``(F[f,k], F[f,k+1])``,
    ``valence (n,)``; all updated in place.  An edge is flipped when its two
    opposite angles sum to more than pi, unless the flip would fold the
    surface, duplicate an edge or leave a vertex of valence 3.
    Returns the number of flips.
    """
    m = F.shape[0]
    total = 0
    for _ in range(max_sweeps):
        flips = 0
        for f in range(m):
            for k in range(3):
                g = T[f, k]
                if g < f:
                    continue
                k1 = (k + 1) % 3
                k2 = (k + 2) % 3
                a = F[f, k]; b = F[f, k1]; c = F[f, k2]
                l = 0
                while F[g, l] != b:
                    l += 1
                l1 = (l + 1) % 3
                l2 = (l + 2) % 3
                d = F[g, l2]
                if _corner_cot(x[c], x[a], x[b]) + _corner_cot(x[d], x[b], x[a]) >= -1e-12:
                    continue
                if valence[a] <= 4 or valence[b] <= 4:
                    continue
                n0 = _tri_normal(x[a], x[b], x[c]) + _tri_normal(x[b], x[a], x[d])
                n1 = _tri_normal(x[c], x[a], x[d])
                n2 = _tri_normal(x[d], x[b], x[c])
                if (n1[0] * n0[0] + n1[1] * n0[1] + n1[2] * n0[2] <= 0.0
                        or n2[0] * n0[0] + n2[1] * n0[1] + n2[2] * n0[2] <= 0.0):
                    continue
                if _has_edge(F, T, c, d, f):
                    continue
                fa = T[f, k2]; fb = T[f, k1]
                ga = T[g, l1]; gb = T[g, l2]
                F[f, 0] = c; F[f, 1] = a; F[f, 2] = d
                T[f, 0] = fa; T[f, 1] = ga; T[f, 2] = g
                F[g, 0] = d; F[g, 1] = b; F[g, 2] = c
                T[g, 0] = gb; T[g, 1] = fb; T[g, 2] = f
                for s in range(3):
                    if T[ga, s] == g:
                        T[ga, s] = f
                    if T[fb, s] == f:
                        T[fb, s] = g
                valence[a] -= 1; valence[b] -= 1; valence[c] += 1; valence[d] += 1
                flips += 1
                break  # face f changed: move on
        total += flips
        if flips == 0:
            break
    return total


def delaunay_flip(vertices, faces, max_sweeps=50):
    """Intrinsic Delaunay edge flips of a closed oriented triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    max_sweeps : int

    Returns
    -------
    faces : (m, 3) int64
        New connectivity (same vertices).
    n_flips : int
    """
    x = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.array(faces, dtype=np.int64, order="C")
    T = np.array(Topology(F, len(x)).face_adjacency)
    val = np.bincount(F.ravel(), minlength=len(x)).astype(np.int64)
    nf = _delaunay_flips(x, F, T, val, int(max_sweeps))
    return F, int(nf)


def remesh_on_surface(vertices, faces, project, size=None, iterations=30, flip_every=1, exponent=4.0):
    """Relax a triangulation on a surface: weighted centroidal smoothing plus flips.

    Each iteration moves every vertex to the density-weighted mean of the
    centroids of its incident triangles (weights ``area * size(centroid)^-exponent``,
    a discrete Lloyd step, so that edge lengths follow ``size``), keeps only
    the tangential part of the move, projects back onto the surface and
    (every ``flip_every`` iterations) restores the intrinsic Delaunay
    property by edge flips.  The vertex count never changes.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    project : callable
        ``project(points (n, 3)) -> (points on the surface, unit normals)``.
    size : callable, optional
        ``size(points on the surface (k, 3), closest-point data) -> (k,)`` relative target edge
        length; uniform when omitted.
    iterations : int
    flip_every : int
    exponent : float

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    x, nrm = project(np.asarray(vertices, dtype=np.float64))
    F = np.array(faces, dtype=np.int64, order="C")
    n = len(x)
    F, _ = delaunay_flip(x, F)
    for it in range(int(iterations)):
        a, b, c = x[F[:, 0]], x[F[:, 1]], x[F[:, 2]]
        cen = (a + b + c) / 3.0
        w = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        if size is not None:
            w = w * size(cen) ** (-exponent)
        idx = F.ravel()
        ww = np.repeat(w, 3)
        den = np.bincount(idx, ww, n)
        tgt = np.empty_like(x)
        for d in range(3):
            tgt[:, d] = np.bincount(idx, ww * np.repeat(cen[:, d], 3), n) / den
        dx = tgt - x
        dx -= np.einsum("ij,ij->i", dx, nrm)[:, None] * nrm
        x, nrm = project(x + dx)
        if flip_every and (it + 1) % int(flip_every) == 0:
            F, _ = delaunay_flip(x, F)
    return x, F


def _sharp_edges(core_vertices, core_faces, tol=1e-9):
    """Segments of the core's edges with a nonzero dihedral angle, (e, 2, 3) float64."""
    cv = np.asarray(core_vertices, dtype=np.float64)
    cf = np.asarray(core_faces, dtype=np.int64)
    cr = np.cross(cv[cf[:, 1]] - cv[cf[:, 0]], cv[cf[:, 2]] - cv[cf[:, 0]])
    nr = cr / np.linalg.norm(cr, axis=1)[:, None]
    t = Topology(cf, len(cv))
    # the faces of each edge (a flat core is an open fan: its rim edges have one face)
    by_edge = np.argsort(t.face_edge.ravel(), kind="stable") // 3
    first = np.concatenate([[0], np.cumsum(t.counts)[:-1]])
    keep = [e for e in range(len(t.edges)) if t.counts[e] == 1
            or np.dot(nr[by_edge[first[e]]], nr[by_edge[first[e] + 1]]) < 1.0 - tol]
    return np.ascontiguousarray(cv[t.edges[keep]], dtype=np.float64)


@njit(cache=True)
def _distance_to_segments(p, segs):
    n = p.shape[0]
    out = np.empty(n)
    for i in range(n):
        best = np.inf
        for s in range(segs.shape[0]):
            ax = segs[s, 0, 0]; ay = segs[s, 0, 1]; az = segs[s, 0, 2]
            ex = segs[s, 1, 0] - ax; ey = segs[s, 1, 1] - ay; ez = segs[s, 1, 2] - az
            wx = p[i, 0] - ax; wy = p[i, 1] - ay; wz = p[i, 2] - az
            ee = ex * ex + ey * ey + ez * ez
            t = (wx * ex + wy * ey + wz * ez) / ee
            t = min(1.0, max(0.0, t))
            dx = wx - t * ex; dy = wy - t * ey; dz = wz - t * ez
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
        out[i] = np.sqrt(best)
    return out


def mesh_offset_surface(core_vertices, core_faces, rho, n_vertices, premap=(1.0, 1.0, 1.0),
                        iterations=30, grading=0.0, max_size_ratio=1.0, exponent=4.0,
                        base_level=None, refine_iterations=10, rotate_z=0.0):
    """Triangulate the ``rho``-offset surface of a convex polyhedron.

    The unit-sphere triangulation of :func:`sphere_points` is stretched by
    ``premap`` (the semi-axes of an ellipsoid; the larger the stretch relative
    to the surface, the closer the closest-point map gets to the Gauss map and
    the more vertices land on the rounded parts), mapped onto the surface by
    closest point, then relaxed by :func:`remesh_on_surface`, which keeps every
    vertex on the exact surface.  The target edge length is ``1`` on the
    rounded parts and grows with the distance ``d`` from them on the flat
    faces as ``min(max_size_ratio, 1 + grading * d / rho)``.

    With ``base_level`` set and ``n_vertices = 10 * 4**k + 2``, ``k >
    base_level``, the premap and ``iterations`` relaxation steps are done at
    ``10 * 4**base_level + 2`` vertices only; the relaxed mesh is then refined
    ``k - base_level`` times by midpoint subdivision (the count stays
    ``10 * 4**k + 2``), each time reprojected and relaxed for
    ``refine_iterations`` steps.  Lloyd relaxation removes long-wavelength
    density errors slowly (the number of steps grows with the resolution), so
    this coarse-to-fine scheme gives better triangles at high resolution in a
    fraction of the time of relaxing the finest mesh from the premap.

    Parameters
    ----------
    core_vertices : (k, 3) float64
    core_faces : (m, 3) int64
    rho : float
    n_vertices : int
    premap : (3,) float64
    iterations : int
    grading, max_size_ratio, exponent : float
    base_level : int, optional
        Coarse-to-fine meshing from this subdivision level (see above).
    refine_iterations : int
        Relaxation steps after each refinement.
    rotate_z : float
        Rotation of the sphere triangulation about z before the premap,
        degrees (30 puts the icosphere's six near-equatorial fivefold
        vertices over the corners of a hexagonal core instead of its edge
        midpoints, which at 642 vertices avoids slivers on the rim).

    Returns
    -------
    vertices : (n, 3) float64
        On the offset surface (to rounding).
    faces : (2n - 4, 3) int64
    level : int or None
    """
    level = subdivision_level(n_vertices)
    n_base = n_vertices
    if base_level is not None and level is not None and level > int(base_level):
        n_base = 10 * 4 ** int(base_level) + 2
    u, f, _ = sphere_points(n_base)
    cv, cf, nrm, off = _planes(core_vertices, core_faces)
    rho = float(rho)
    segs = _sharp_edges(cv, cf)

    def project(p):
        q, _, dirn = _closest_point_convex(np.ascontiguousarray(p), cv, cf, nrm, off)
        return q + rho * dirn, dirn

    size = None
    if grading > 0.0 and max_size_ratio > 1.0:
        def size(p):
            q = _closest_point_convex(np.ascontiguousarray(p), cv, cf, nrm, off)[0]
            d = _distance_to_segments(q, segs)
            return np.minimum(max_size_ratio, 1.0 + grading * d / rho)

    if rotate_z:
        t = np.radians(float(rotate_z))
        u = u @ np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]]).T
    y = u * np.asarray(premap, dtype=np.float64)[None, :]
    x, f = remesh_on_surface(y, f, project, size=size, iterations=iterations, exponent=exponent)
    while len(x) < int(n_vertices):
        x, f = midpoint_subdivide(x, f)
        x, f = remesh_on_surface(x, f, project, size=size, iterations=refine_iterations, exponent=exponent)
    return x, f, level
