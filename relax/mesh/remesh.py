"""Mesh upkeep for free-shape relaxation: flips, splits, collapses, smoothing.

Between minimiser segments the relaxer calls :func:`upkeep` to keep the
triangles of a closed droplet surface well shaped.  Upkeep is a separate step
acting on the mesh; it adds nothing to any energy.  Every operation works on
plain arrays ``vertices (n, 3) float64`` and ``faces (m, 3) int64`` and returns
new arrays plus what the caller needs to remap per-vertex data.

Protected vertices (defect sites) are never deleted and never merged away: a
short edge touching one is collapsed *onto* it (its coordinates unchanged), an
edge joining two protected vertices is never collapsed, and splits and flips
never move any existing vertex.  Only :func:`tangential_smoothing` moves
protected vertices (tangentially), unless ``fixed_mask`` pins them.

Guarantees (for a valid closed, consistently oriented, edge-manifold input):

- the output is again closed, edge-manifold, consistently oriented and
  connected, with Euler characteristic unchanged;
- flips and collapses keep every vertex valence >= 3 (flips by default >= 4);
- no unused vertices; surviving old vertices keep their relative order, and
  vertices created by splits are appended after them.

Internally the kernels use a corner table: half-edge ``h = 3 t + k`` of face
``t`` runs from ``F[t, k]`` to ``F[t, (k + 1) % 3]``, ``T[h]`` is its twin in
the neighbouring face, and ``VH[v]`` is one half-edge leaving ``v``.  The ring
of ``v`` is walked as ``h -> next(T[h])``.  All kernels are sequential numba
loops over raw arrays; the public wrappers build the table (vectorised numpy),
run passes until nothing changes, and compact the result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .geometry import enclosed_volume, face_areas, vertex_normals
from .base import unique_edges

__all__ = [
    "flip_edges",
    "split_long_edges",
    "collapse_short_edges",
    "tangential_smoothing",
    "upkeep",
    "UpkeepResult",
]

_RING_GUARD = 100000  # bound on ring walks (a corrupted table must not hang)


# ----------------------------------------------------------------------------
# corner-table helpers (compiled)
# ----------------------------------------------------------------------------
@njit(cache=True)
def _nxt(h):
    return h - h % 3 + (h % 3 + 1) % 3


@njit(cache=True)
def _prv(h):
    return h - h % 3 + (h % 3 + 2) % 3


@njit(cache=True)
def _org(F, h):
    return F[h // 3, h % 3]


@njit(cache=True)
def _dst(F, h):
    return F[h // 3, (h % 3 + 1) % 3]


@njit(cache=True)
def _angle(V, p, q, r):
    """Interior angle at ``p`` of triangle (p, q, r), in [0, pi]."""
    ux = V[q, 0] - V[p, 0]; uy = V[q, 1] - V[p, 1]; uz = V[q, 2] - V[p, 2]
    wx = V[r, 0] - V[p, 0]; wy = V[r, 1] - V[p, 1]; wz = V[r, 2] - V[p, 2]
    cx = uy * wz - uz * wy
    cy = uz * wx - ux * wz
    cz = ux * wy - uy * wx
    return np.arctan2(np.sqrt(cx * cx + cy * cy + cz * cz), ux * wx + uy * wy + uz * wz)


@njit(cache=True)
def _cross_at(V, p, q, r, out):
    """out = (q - p) x (r - p) for vertex indices p, q, r."""
    ux = V[q, 0] - V[p, 0]; uy = V[q, 1] - V[p, 1]; uz = V[q, 2] - V[p, 2]
    wx = V[r, 0] - V[p, 0]; wy = V[r, 1] - V[p, 1]; wz = V[r, 2] - V[p, 2]
    out[0] = uy * wz - uz * wy
    out[1] = uz * wx - ux * wz
    out[2] = ux * wy - uy * wx


@njit(cache=True)
def _hermite_offset(V, N, a, b, out):
    """Offset from the chord midpoint of (a, b) to a smooth-surface estimate.

    Cubic Hermite curve with end tangents ``e = b - a`` projected on the
    tangent planes (unit normals ``N``): ``((e.nb) nb - (e.na) na) / 8``,
    capped at ``|e| / 4``.  On a sphere of radius R this is the chord's
    sagitta ``|e|^2 / 8R`` (outward) to leading order.
    """
    ex = V[b, 0] - V[a, 0]; ey = V[b, 1] - V[a, 1]; ez = V[b, 2] - V[a, 2]
    dna = ex * N[a, 0] + ey * N[a, 1] + ez * N[a, 2]
    dnb = ex * N[b, 0] + ey * N[b, 1] + ez * N[b, 2]
    for k in range(3):
        out[k] = (dnb * N[b, k] - dna * N[a, k]) / 8.0
    on2 = out[0] * out[0] + out[1] * out[1] + out[2] * out[2]
    cap2 = (ex * ex + ey * ey + ez * ez) / 16.0
    if on2 > cap2:
        s = np.sqrt(cap2 / on2)
        for k in range(3):
            out[k] *= s


@njit(cache=True)
def _mean_normal(N, a, b, m):
    """N[m] = normalised N[a] + N[b] (N[a] if they cancel)."""
    nx = N[a, 0] + N[b, 0]; ny = N[a, 1] + N[b, 1]; nz = N[a, 2] + N[b, 2]
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        N[m, 0] = nx / nn; N[m, 1] = ny / nn; N[m, 2] = nz / nn
    else:
        N[m, 0] = N[a, 0]; N[m, 1] = N[a, 1]; N[m, 2] = N[a, 2]


@njit(cache=True)
def _find_halfedge(F, T, VH, u, w, guard):
    """The half-edge from ``u`` to ``w``; -1 if there is none, -2 if ``u``'s ring is corrupted."""
    h0 = VH[u]
    h = h0
    for _ in range(guard):
        if _dst(F, h) == w:
            return h
        h = _nxt(T[h])
        if h == h0:
            return -1
    return -2


@njit(cache=True)
def _is_neighbour(F, T, VH, u, w, guard):
    """Whether ``u`` and ``w`` share an edge; a corrupted ring reports "yes" so that nothing is done."""
    return _find_halfedge(F, T, VH, u, w, guard) != -1
    return -1


@njit(cache=True)
def _set_twin(T, h, g):
    T[h] = g
    T[g] = h


# ----------------------------------------------------------------------------
# flips
# ----------------------------------------------------------------------------
@njit(cache=True)
def _flip_ok(V, F, T, VH, val, falive, h, thr, cos_fold, min_val, guard):
    """Whether edge ``h`` should and may be flipped; see :func:`flip_edges`."""
    if not falive[h // 3]:
        return False
    g = T[h]
    a = _org(F, h)
    b = _dst(F, h)
    c = _org(F, _prv(h))
    d = _org(F, _prv(g))
    if c == d:
        return False
    if val[a] - 1 < min_val or val[b] - 1 < min_val:
        return False
    s_old = _angle(V, c, a, b) + _angle(V, d, a, b)
    if s_old <= thr:
        return False
    s_new = _angle(V, a, c, d) + _angle(V, b, c, d)
    if s_new >= s_old:
        return False
    n1 = np.empty(3); n2 = np.empty(3); o1 = np.empty(3); o2 = np.empty(3)
    _cross_at(V, a, d, c, n1)   # new face (a, d, c)
    _cross_at(V, d, b, c, n2)   # new face (d, b, c)
    _cross_at(V, a, b, c, o1)   # old face (a, b, c)
    _cross_at(V, b, a, d, o2)   # old face (b, a, d)
    l1 = np.sqrt(n1[0] ** 2 + n1[1] ** 2 + n1[2] ** 2)
    l2 = np.sqrt(n2[0] ** 2 + n2[1] ** 2 + n2[2] ** 2)
    if l1 <= 0.0 or l2 <= 0.0:
        return False
    if n1[0] * n2[0] + n1[1] * n2[1] + n1[2] * n2[2] < cos_fold * l1 * l2:
        return False
    sx = o1[0] + o2[0]; sy = o1[1] + o2[1]; sz = o1[2] + o2[2]
    if n1[0] * sx + n1[1] * sy + n1[2] * sz <= 0.0 or n2[0] * sx + n2[1] * sy + n2[2] * sz <= 0.0:
        return False
    if _is_neighbour(F, T, VH, c, d, guard):
        return False
    return True


@njit(cache=True)
def _do_flip(F, T, VH, val, h):
    g = T[h]
    t1 = h // 3
    t2 = g // 3
    a = _org(F, h)
    b = _dst(F, h)
    c = _org(F, _prv(h))
    d = _org(F, _prv(g))
    Tbc = T[_nxt(h)]
    Tca = T[_prv(h)]
    Tad = T[_nxt(g)]
    Tdb = T[_prv(g)]
    F[t1, 0] = a; F[t1, 1] = d; F[t1, 2] = c
    F[t2, 0] = d; F[t2, 1] = b; F[t2, 2] = c
    _set_twin(T, 3 * t1 + 0, Tad)
    _set_twin(T, 3 * t1 + 2, Tca)
    _set_twin(T, 3 * t2 + 0, Tdb)
    _set_twin(T, 3 * t2 + 1, Tbc)
    _set_twin(T, 3 * t1 + 1, 3 * t2 + 2)
    VH[a] = 3 * t1 + 0
    VH[b] = 3 * t2 + 1
    VH[c] = 3 * t1 + 2
    VH[d] = 3 * t2 + 0
    val[a] -= 1
    val[b] -= 1
    val[c] += 1
    val[d] += 1


@njit(cache=True)
def _flip_passes(V, F, T, VH, val, falive, nF, thr, cos_fold, min_val, max_passes, guard):
    total = 0
    for _ in range(max_passes):
        n = 0
        for h in range(3 * nF):
            if T[h] < h:
                continue
            if _flip_ok(V, F, T, VH, val, falive, h, thr, cos_fold, min_val, guard):
                _do_flip(F, T, VH, val, h)
                n += 1
        total += n
        if n == 0:
            break
    return total


# ----------------------------------------------------------------------------
# splits
# ----------------------------------------------------------------------------
@njit(cache=True)
def _split_pass(V, N, F, T, VH, val, falive, valive, nV, nF, pairs, l2max, smooth, use_wall,
                wall_z, wall_lo, guard):
    """Split the candidate edges ``pairs`` (longest first) that still exist and are long.

    The caller provides capacity for one split per candidate.
    Returns ``(nV, nF, n_split)``.
    """
    nsplit = 0
    for e in range(pairs.shape[0]):
        h = _find_halfedge(F, T, VH, pairs[e, 0], pairs[e, 1], guard)
        if h < 0:
            continue
        g = T[h]
        a = _org(F, h)
        b = _dst(F, h)
        ex = V[b, 0] - V[a, 0]; ey = V[b, 1] - V[a, 1]; ez = V[b, 2] - V[a, 2]
        l2 = ex * ex + ey * ey + ez * ez
        if l2 <= l2max:
            continue
        c = _org(F, _prv(h))
        d = _org(F, _prv(g))
        m = nV
        nV += 1
        valive[m] = True
        for k in range(3):
            V[m, k] = 0.5 * (V[a, k] + V[b, k])
        plain = not smooth
        if use_wall and (V[a, 2] >= wall_lo or V[b, 2] >= wall_lo):
            plain = True
        if not plain:
            off = np.empty(3)
            _hermite_offset(V, N, a, b, off)
            V[m, 0] += off[0]; V[m, 1] += off[1]; V[m, 2] += off[2]
            if use_wall and V[m, 2] > wall_z:
                V[m, 2] = wall_z
        if smooth:   # N is only allocated (n, 3) when smoothing
            _mean_normal(N, a, b, m)
        t1 = h // 3
        t2 = g // 3
        t3 = nF
        t4 = nF + 1
        nF += 2
        Tbc = T[_nxt(h)]
        Tca = T[_prv(h)]
        Tad = T[_nxt(g)]
        Tdb = T[_prv(g)]
        F[t1, 0] = a; F[t1, 1] = m; F[t1, 2] = c
        F[t3, 0] = m; F[t3, 1] = b; F[t3, 2] = c
        F[t2, 0] = b; F[t2, 1] = m; F[t2, 2] = d
        F[t4, 0] = m; F[t4, 1] = a; F[t4, 2] = d
        falive[t3] = True
        falive[t4] = True
        _set_twin(T, 3 * t1 + 0, 3 * t4 + 0)
        _set_twin(T, 3 * t1 + 1, 3 * t3 + 2)
        _set_twin(T, 3 * t1 + 2, Tca)
        _set_twin(T, 3 * t3 + 0, 3 * t2 + 0)
        _set_twin(T, 3 * t3 + 1, Tbc)
        _set_twin(T, 3 * t2 + 1, 3 * t4 + 2)
        _set_twin(T, 3 * t2 + 2, Tdb)
        _set_twin(T, 3 * t4 + 1, Tad)
        VH[a] = 3 * t1 + 0
        VH[b] = 3 * t3 + 1
        VH[c] = 3 * t1 + 2
        VH[d] = 3 * t2 + 2
        VH[m] = 3 * t1 + 1
        val[m] = 4
        val[c] += 1
        val[d] += 1
        nsplit += 1
    return nV, nF, nsplit


# ----------------------------------------------------------------------------
# collapses
# ----------------------------------------------------------------------------
@njit(cache=True)
def _ring_geometry_ok(V, F, T, VH, u, t1, t2, px, py, pz, min_cos, l2max, guard):
    """Faces around ``u`` (except t1, t2) with ``u`` moved to p: normals and edge lengths."""
    h0 = VH[u]
    h = h0
    for _ in range(guard):
        t = h // 3
        x = _dst(F, h)
        if t != t1 and t != t2:
            y = _org(F, _prv(h))
            # old normal
            ux = V[x, 0] - V[u, 0]; uy = V[x, 1] - V[u, 1]; uz = V[x, 2] - V[u, 2]
            wx = V[y, 0] - V[u, 0]; wy = V[y, 1] - V[u, 1]; wz = V[y, 2] - V[u, 2]
            ox = uy * wz - uz * wy; oy = uz * wx - ux * wz; oz = ux * wy - uy * wx
            # new normal
            ux = V[x, 0] - px; uy = V[x, 1] - py; uz = V[x, 2] - pz
            wx = V[y, 0] - px; wy = V[y, 1] - py; wz = V[y, 2] - pz
            nx = uy * wz - uz * wy; ny = uz * wx - ux * wz; nz = ux * wy - uy * wx
            lo = np.sqrt(ox * ox + oy * oy + oz * oz)
            ln = np.sqrt(nx * nx + ny * ny + nz * nz)
            if ln <= 0.0:
                return False
            if ox * nx + oy * ny + oz * nz < min_cos * lo * ln:
                return False
            if ux * ux + uy * uy + uz * uz > l2max:
                return False
        h = _nxt(T[h])
        if h == h0:
            return True
    return False


@njit(cache=True)
def _collapse_pass(V, N, F, T, VH, val, falive, valive, rank, stamp, pairs, l2min, l2max,
                   min_cos, min_val, smooth, use_wall, wall_z, guard):
    """Collapse the candidate edges ``pairs`` (shortest first) that still exist and are short.

    ``rank`` is 2 for protected vertices, 1 on the wall, 0 otherwise.
    """
    ncol = 0
    token = stamp.max()
    for e in range(pairs.shape[0]):
        if not (valive[pairs[e, 0]] and valive[pairs[e, 1]]):
            continue
        h0 = _find_halfedge(F, T, VH, pairs[e, 0], pairs[e, 1], guard)
        if h0 < 0:
            continue
        g0 = T[h0]
        a = _org(F, h0)
        b = _dst(F, h0)
        ex = V[b, 0] - V[a, 0]; ey = V[b, 1] - V[a, 1]; ez = V[b, 2] - V[a, 2]
        if ex * ex + ey * ey + ez * ez >= l2min:
            continue
        ra = rank[a]
        rb = rank[b]
        if ra == 2 and rb == 2:
            continue
        # keep k = origin of hh, remove r = its destination
        if rb > ra:
            hh = g0
        else:
            hh = h0
        gg = T[hh]
        k = _org(F, hh)
        r = _dst(F, hh)
        c = _org(F, _prv(hh))
        d = _org(F, _prv(gg))
        if c == d:
            continue
        if val[c] - 1 < min_val or val[d] - 1 < min_val or val[k] + val[r] - 4 < min_val:
            continue
        # link condition: common neighbours of k and r are exactly c and d
        token += 1
        hk = VH[k]
        h = hk
        for _ in range(guard):
            stamp[_dst(F, h)] = token
            h = _nxt(T[h])
            if h == hk:
                break
        common = 0
        hr = VH[r]
        h = hr
        for _ in range(guard):
            if stamp[_dst(F, h)] == token:
                common += 1
            h = _nxt(T[h])
            if h == hr:
                break
        if common != 2:
            continue
        if ra == rb and ra < 2:
            px = 0.5 * (V[k, 0] + V[r, 0]); py = 0.5 * (V[k, 1] + V[r, 1]); pz = 0.5 * (V[k, 2] + V[r, 2])
            if smooth and ra == 0:
                off = np.empty(3)
                _hermite_offset(V, N, k, r, off)
                px += off[0]; py += off[1]; pz += off[2]
                if use_wall and pz > wall_z:
                    pz = wall_z
        else:
            px = V[k, 0]; py = V[k, 1]; pz = V[k, 2]
        t1 = hh // 3
        t2 = gg // 3
        if not _ring_geometry_ok(V, F, T, VH, k, t1, t2, px, py, pz, min_cos, l2max, guard):
            continue
        if not _ring_geometry_ok(V, F, T, VH, r, t1, t2, px, py, pz, min_cos, l2max, guard):
            continue
        # --- collapse r onto k ---
        X = T[_nxt(hh)]   # c -> r
        Y = T[_prv(hh)]   # k -> c
        P = T[_nxt(gg)]   # d -> k
        Q = T[_prv(gg)]   # r -> d
        h = hr
        for _ in range(guard):
            F[h // 3, h % 3] = k
            h = _nxt(T[h])
            if h == hr:
                break
        _set_twin(T, X, Y)
        _set_twin(T, P, Q)
        falive[t1] = False
        falive[t2] = False
        valive[r] = False
        VH[k] = Y
        VH[c] = X
        VH[d] = P
        val[k] = val[k] + val[r] - 4
        val[c] -= 1
        val[d] -= 1
        V[k, 0] = px; V[k, 1] = py; V[k, 2] = pz
        if smooth:
            _mean_normal(N, k, r, k)
        ncol += 1
    return ncol


# ----------------------------------------------------------------------------
# state: build, grow, compact (numpy)
# ----------------------------------------------------------------------------
class _State:
    """Corner table with spare capacity; vertices ``< nV`` and faces ``< nF`` are in use."""

    def __init__(self, vertices, faces, extra_v=0, extra_f=0, normals=False):
        V = np.ascontiguousarray(vertices, dtype=np.float64)
        F = np.ascontiguousarray(faces, dtype=np.int64)
        n, m = len(V), len(F)
        self.n0 = n
        self.nV, self.nF = n, m
        org = F.ravel()
        dst = np.roll(F, -1, axis=1).ravel()
        lo = np.minimum(org, dst)
        hi = np.maximum(org, dst)
        key = lo * n + hi
        order = np.argsort(key, kind="stable")
        ks = key[order]
        if (len(ks) % 2 or np.any(ks[0::2] != ks[1::2]) or np.any(ks[1:-1:2] == ks[2::2])):
            raise ValueError("remesh needs a closed edge-manifold triangle mesh")
        p, q = order[0::2], order[1::2]
        if np.any(org[p] != dst[q]):
            raise ValueError("remesh needs consistently oriented faces")
        T = np.empty(3 * m, np.int64)
        T[p] = q
        T[q] = p
        VH = np.full(n, -1, np.int64)
        VH[org] = np.arange(3 * m, dtype=np.int64)
        if np.any(VH < 0):
            raise ValueError("remesh needs a mesh without unused vertices")
        val = np.bincount(org, minlength=n).astype(np.int64)
        self.V = self._pad(V, extra_v)
        self.F = self._pad(F, extra_f)
        self.T = self._pad(T, 3 * extra_f)
        self.VH = self._pad(VH, extra_v)
        self.val = self._pad(val, extra_v)
        self.falive = self._pad(np.ones(m, bool), extra_f)
        self.valive = self._pad(np.ones(n, bool), extra_v)
        self.N = self._pad(vertex_normals(V, F), extra_v) if normals else np.zeros((1, 3))

    @staticmethod
    def _pad(a, extra):
        out = np.zeros((a.shape[0] + extra,) + a.shape[1:], a.dtype)
        out[: a.shape[0]] = a
        return out

    def grow(self, extra_v, extra_f):
        for name in ("V", "VH", "val", "valive"):
            setattr(self, name, self._pad(getattr(self, name), extra_v))
        if self.N.shape[0] > 1:
            self.N = self._pad(self.N, extra_v)
        for name in ("F", "falive"):
            setattr(self, name, self._pad(getattr(self, name), extra_f))
        self.T = self._pad(self.T, 3 * extra_f)

    def candidates(self, l2, longer):
        """Edges ``(a, b)`` longer (or shorter) than ``sqrt(l2)``, longest (shortest) first."""
        F = self.F[: self.nF][self.falive[: self.nF]]
        org = F.ravel()
        dst = np.roll(F, -1, axis=1).ravel()
        keep = org < dst          # each edge once (closed, consistently oriented)
        org, dst = org[keep], dst[keep]
        d = self.V[dst] - self.V[org]
        l2e = np.einsum("ij,ij->i", d, d)
        sel = np.flatnonzero(l2e > l2) if longer else np.flatnonzero(l2e < l2)
        order = sel[np.argsort(-l2e[sel] if longer else l2e[sel], kind="stable")]
        return np.ascontiguousarray(np.stack([org[order], dst[order]], axis=1))

    def compact(self):
        """Return ``(vertices, faces, old_to_new (n0,), index map for all nV slots)``."""
        alive = self.valive[: self.nV]
        new_index = np.full(self.nV, -1, np.int64)
        new_index[alive] = np.arange(int(alive.sum()), dtype=np.int64)
        F = self.F[: self.nF][self.falive[: self.nF]]
        faces = np.ascontiguousarray(new_index[F])
        vertices = np.ascontiguousarray(self.V[: self.nV][alive])
        return vertices, faces, new_index[: self.n0].copy(), new_index


def _split_state(st, max_length, smooth, wall_z, wall_tol):
    smooth = bool(smooth) and st.N.shape[0] == st.V.shape[0]
    use_wall = wall_z is not None
    wall_zf = float(wall_z) if use_wall else 0.0
    wall_lo = wall_zf - wall_tol
    l2max = float(max_length) ** 2
    total = 0
    while True:
        pairs = st.candidates(l2max, longer=True)
        if len(pairs) == 0:
            return total
        need_v = st.nV + len(pairs) - st.V.shape[0]
        need_f = st.nF + 2 * len(pairs) - st.F.shape[0]
        if need_v > 0 or need_f > 0:
            st.grow(max(need_v, 0), max(need_f, 0))
        nV, nF, ns = _split_pass(st.V, st.N, st.F, st.T, st.VH, st.val, st.falive, st.valive,
                                 st.nV, st.nF, pairs, l2max, smooth, use_wall, wall_zf, wall_lo,
                                 _RING_GUARD)
        st.nV, st.nF = int(nV), int(nF)
        total += int(ns)
        if ns == 0:
            return total


def _ranks(st, protected, wall_z, wall_tol):
    rank = np.zeros(st.V.shape[0], np.int64)
    if wall_z is not None:
        rank[: st.nV][st.V[: st.nV, 2] >= float(wall_z) - wall_tol] = 1
    if protected is not None and len(protected):
        rank[np.asarray(protected, np.int64)] = 2
    return rank


def _collapse_state(st, min_length, protected, max_length, min_normal_dot, min_valence,
                    wall_z, wall_tol, smooth):
    rank = _ranks(st, protected, wall_z, wall_tol)
    stamp = np.zeros(st.V.shape[0], np.int64)
    l2min = float(min_length) ** 2
    l2max = np.inf if max_length is None else float(max_length) ** 2
    total = 0
    while True:
        pairs = st.candidates(l2min, longer=False)
        if len(pairs) == 0:
            return total
        nc = _collapse_pass(st.V, st.N, st.F, st.T, st.VH, st.val, st.falive, st.valive, rank,
                            stamp, pairs, l2min, l2max, float(min_normal_dot), int(min_valence),
                            bool(smooth) and st.N.shape[0] == st.V.shape[0],
                            wall_z is not None, 0.0 if wall_z is None else float(wall_z), _RING_GUARD)
        total += int(nc)
        if nc == 0:
            return total


def _flip_state(st, max_passes, margin, max_fold_deg, min_valence):
    return int(_flip_passes(st.V, st.F, st.T, st.VH, st.val, st.falive, st.nF,
                            np.pi + float(margin), float(np.cos(np.deg2rad(max_fold_deg))),
                            int(min_valence), int(max_passes), _RING_GUARD))


def _check_protected(protected, n):
    p = np.zeros(0, np.int64) if protected is None else np.asarray(protected, dtype=np.int64).ravel()
    if p.size and (p.min() < 0 or p.max() >= n):
        raise ValueError("protected vertex index out of range")
    return p


# ----------------------------------------------------------------------------
# public operations
# ----------------------------------------------------------------------------
def flip_edges(vertices, faces, max_passes=20, *, margin=1e-3, max_fold_deg=60.0, min_valence=4):
    """Delaunay-style edge flips.

    Edge ``(a, b)`` with apexes ``c`` (face ``a b c``) and ``d`` (face ``b a d``)
    is flipped to ``(c, d)`` when all of these hold:

    - quality: the opposite angles satisfy ``angle_c + angle_d > pi + margin``
      and the flip lowers that sum (``angle_a + angle_b`` of the new edge is
      smaller), so a flip never undoes itself;
    - topology: ``c`` and ``d`` are not already joined (stays manifold) and
      ``a`` and ``b`` keep valence ``>= min_valence`` afterwards;
    - no fold: the two new faces' normals differ by at most ``max_fold_deg``
      and each new normal has a positive component along the summed normal of
      the two old faces (no inverted face).

    Passes over all edges repeat until one makes no flip, at most
    ``max_passes`` times.  Vertex positions are not touched.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, consistently oriented, edge-manifold.
    max_passes : int
    margin : float
        Radians; a flip needs the opposite angle sum to exceed ``pi + margin``.
    max_fold_deg : float
        Largest allowed angle (degrees) between the normals of the new faces.
    min_valence : int
        Smallest valence allowed at an endpoint after a flip (>= 3).

    Returns
    -------
    faces : (m, 3) int64
    n_flipped : int
    """
    if min_valence < 3:
        raise ValueError("min_valence must be at least 3")
    st = _State(vertices, faces)
    nf = _flip_state(st, max_passes, margin, max_fold_deg, min_valence)
    return st.F[: st.nF].copy(), nf


def split_long_edges(vertices, faces, max_length, *, smooth=True, wall_z=None, wall_tol=1e-9):
    """Split every edge longer than ``max_length`` (repeated until none is).

    Each pass splits the current long edges longest first; the two faces of a
    split edge become four.  With ``smooth=False`` the new vertex is the plain
    midpoint, which leaves the polyhedron (and its volume) exactly unchanged.
    With ``smooth=True`` it is offset onto a smooth-surface estimate, the
    midpoint of the cubic Hermite curve whose end tangents are the edge vector
    projected on the endpoints' tangent planes,
    ``(a + b)/2 + ((e.n_b) n_b - (e.n_a) n_a)/8`` with ``e = b - a`` and
    area-weighted vertex normals (a new vertex gets the normalised mean of its
    endpoints' normals).  On a sphere this is the chord's sagitta ``|e|^2/8R``
    to leading order, so the new vertex lies on the sphere to second order and
    the volume grows toward the continuum one.  The offset is capped at
    ``|e|/4``; an edge touching a wall vertex (``z >= wall_z - wall_tol``) is
    split at its plain midpoint, and no new vertex is placed above ``wall_z``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    max_length : float
    smooth : bool
    wall_z : float, optional
    wall_tol : float

    Returns
    -------
    vertices : (n + n_split, 3) float64
        Old vertices unchanged and in place; new ones appended.
    faces : (m + 2 n_split, 3) int64
    n_split : int
    """
    if not max_length > 0:
        raise ValueError("max_length must be positive")
    st = _State(vertices, faces, normals=bool(smooth))
    ns = _split_state(st, max_length, smooth, wall_z, wall_tol)
    v, f, _, _ = st.compact()
    return v, f, ns


def collapse_short_edges(vertices, faces, min_length, protected=None, *, max_length=None,
                         min_normal_dot=0.5, min_valence=3, smooth=True, wall_z=None,
                         wall_tol=1e-9):
    """Collapse edges shorter than ``min_length`` (repeated until none can be).

    Each pass tries the current short edges shortest first.

    An edge ``(k, r)`` with apexes ``c, d`` collapses (``r`` removed, ``k``
    kept) only when:

    - not both endpoints are protected; if one is, it is the one kept and its
      coordinates are unchanged; likewise a wall vertex (``z >= wall_z -
      wall_tol``) is kept in place when the other endpoint is off the wall;
      otherwise ``k`` moves to the edge midpoint -- for two free vertices
      with ``smooth=True`` offset onto the same smooth-surface estimate as in
      :func:`split_long_edges` (never above ``wall_z``), which reduces, but
      does not remove, the volume lost when a curved region is coarsened;
    - link condition: the common neighbours of ``k`` and ``r`` are exactly
      ``c`` and ``d`` (the result stays a manifold);
    - ``k``, ``c`` and ``d`` keep valence ``>= min_valence``;
    - no face around ``k`` or ``r`` degenerates or turns its normal by more
      than ``arccos(min_normal_dot)``, and (if ``max_length`` is given) no
      new edge is longer than ``max_length``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    min_length : float
    protected : (k,) int64, optional
        Vertices never removed.
    max_length : float, optional
    min_normal_dot : float
        Smallest allowed cosine between a face's normals before and after.
    min_valence : int
    smooth : bool
    wall_z, wall_tol : float, optional

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64
        Compacted: every vertex is used.
    old_to_new : (n,) int64
        New index of each old vertex, -1 for removed ones.
    n_collapsed : int
    """
    if min_valence < 3:
        raise ValueError("min_valence must be at least 3")
    prot = _check_protected(protected, len(vertices))
    st = _State(vertices, faces, normals=bool(smooth))
    nc = _collapse_state(st, min_length, prot, max_length, min_normal_dot, min_valence,
                         wall_z, wall_tol, smooth)
    v, f, o2n, _ = st.compact()
    return v, f, o2n, nc


def tangential_smoothing(vertices, faces, iterations=3, step=0.5, protected=None, fixed_mask=None,
                         *, wall_z=None, wall_tol=1e-9, weighting="area"):
    """Move vertices toward their neighbours' centroid within the tangent plane.

    Each iteration computes the centroid ``g_i`` of the neighbours of ``i``
    (weighted by the neighbours' barycentric areas, ``weighting="area"``, which
    evens out vertex areas; or uniform) and moves
    ``x_i += step * (I - n_i n_i^T)(g_i - x_i)`` with ``n_i`` the unit
    area-weighted vertex normal.  The normal displacement is zero to first
    order, so the shape and volume change only at second order (a tangent step
    ``s`` on a sphere of radius ``R`` leaves it by ``s^2 / 2R``).

    On a wall (vertices with ``z >= wall_z - wall_tol``) the motion keeps
    ``z``: interior wall vertices move in x, y; rim vertices (a neighbour off
    the wall) move only along ``z_hat x n_i``, i.e. along the contact line.
    Any vertex the step would carry above ``wall_z`` is clipped onto it.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    iterations : int
    step : float
        Fraction of the tangential offset applied per iteration, in (0, 1].
    protected : (k,) int64, optional
        Accepted for a uniform API; protected vertices move like the others.
    fixed_mask : (n,) bool, optional
        Vertices that do not move at all.
    wall_z, wall_tol : float, optional
    weighting : {"area", "uniform"}

    Returns
    -------
    vertices : (n, 3) float64
        New array; faces unchanged.
    """
    V = np.array(vertices, dtype=np.float64, copy=True)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    n = len(V)
    _check_protected(protected, n)
    if weighting not in ("area", "uniform"):
        raise ValueError("weighting must be 'area' or 'uniform'")
    edges = unique_edges(F)[0]
    i, j = edges[:, 0], edges[:, 1]
    move = np.ones(n, bool)
    if fixed_mask is not None:
        fm = np.asarray(fixed_mask, bool).ravel()
        if fm.shape != (n,):
            raise ValueError("fixed_mask must have shape (n,)")
        move &= ~fm
    on_wall = rim = None
    if wall_z is not None:
        on_wall = V[:, 2] >= float(wall_z) - wall_tol
        off_nb = np.zeros(n, bool)
        off_nb[i[~on_wall[j]]] = True
        off_nb[j[~on_wall[i]]] = True
        rim = on_wall & off_nb
    zhat = np.array([0.0, 0.0, 1.0])
    for _ in range(int(iterations)):
        if weighting == "area":
            w = np.bincount(F.ravel(), weights=np.repeat(face_areas(V, F) / 3.0, 3), minlength=n)
        else:
            w = np.ones(n)
        num = np.zeros((n, 3))
        for d in range(3):
            num[:, d] = (np.bincount(i, weights=w[j] * V[j, d], minlength=n)
                         + np.bincount(j, weights=w[i] * V[i, d], minlength=n))
        den = np.bincount(i, weights=w[j], minlength=n) + np.bincount(j, weights=w[i], minlength=n)
        g = num / den[:, None]
        N = vertex_normals(V, F)
        D = g - V
        D -= np.einsum("ij,ij->i", D, N)[:, None] * N
        if on_wall is not None:
            D[on_wall, 2] = 0.0
            if rim.any():
                t = np.cross(zhat, N[rim])
                tn = np.linalg.norm(t, axis=1)
                ok = tn > 1e-6
                t[ok] /= tn[ok, None]
                Dr = D[rim]
                Dr[ok] = np.einsum("ij,ij->i", Dr[ok], t[ok])[:, None] * t[ok]
                D[rim] = Dr
        D[~move] = 0.0
        V += step * D
        if wall_z is not None:
            # off-wall vertices near the rim may step up through the plane; the
            # wall is impenetrable, so clip them onto it (as the driver does)
            np.minimum(V[:, 2], float(wall_z), out=V[:, 2])
    return V


@dataclass(frozen=True, eq=False)
class UpkeepResult:
    """Outcome of :func:`upkeep`.

    Attributes
    ----------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    old_to_new : (n,) int64
        New index of each input vertex, -1 if removed by a collapse.  Vertices
        created by splits follow the surviving old ones.
    protected : (k,) int64
        New indices of the protected vertices, in the input order.
    n_flipped, n_split, n_collapsed : int
    changed_connectivity : bool
        True if any flip, split or collapse happened (restart L-BFGS).
    relative_volume_change : float
        ``V_after / V_before - 1``; upkeep does not restore the volume.
    """

    vertices: np.ndarray
    faces: np.ndarray
    old_to_new: np.ndarray
    protected: np.ndarray
    n_flipped: int
    n_split: int
    n_collapsed: int
    changed_connectivity: bool
    relative_volume_change: float


def upkeep(vertices, faces, protected, target_length, *, min_factor=0.5, max_factor=1.6,
           smoothing_iterations=3, wall_z=None, wall_tol=1e-9, smooth_points=True,
           flip_passes=20, flip_margin=1e-3, max_fold_deg=60.0, min_normal_dot=0.5, weighting="area"):
    """One round of mesh upkeep: split, collapse, flip, smooth, flip.

    1. split edges longer than ``max_factor * target_length``;
    2. collapse edges shorter than ``min_factor * target_length`` (never
       creating one longer than ``max_factor * target_length``);
    3. Delaunay flips (:func:`flip_edges`);
    4. ``smoothing_iterations`` of :func:`tangential_smoothing` (protected
       vertices move tangentially; wall vertices keep ``z``);
    5. flips again, since smoothing changes angles.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    protected : (k,) int64
        Defect vertices: never removed, unchanged by steps 1-3.
    target_length : float
    min_factor, max_factor : float
        Bounds as fractions of ``target_length``; need ``max_factor > 2 *
        min_factor`` so that split halves are not collapsed again.
    smoothing_iterations : int
    wall_z, wall_tol : float, optional
        Flat wall: vertices with ``z >= wall_z - wall_tol`` stay on it.
    smooth_points : bool
        Place split and collapse points on the smooth-surface estimate
        (``smooth`` of :func:`split_long_edges`, :func:`collapse_short_edges`).
    flip_passes, flip_margin, max_fold_deg, min_normal_dot
        Passed to the individual operations.
    weighting : {"area", "uniform"}
        Of the smoothing (:func:`tangential_smoothing`): ``"uniform"`` keeps a graded mesh graded.

    Returns
    -------
    UpkeepResult
    """
    if not target_length > 0:
        raise ValueError("target_length must be positive")
    if not max_factor > 2.0 * min_factor:
        raise ValueError("need max_factor > 2 * min_factor")
    V0 = np.ascontiguousarray(vertices, dtype=np.float64)
    F0 = np.ascontiguousarray(faces, dtype=np.int64)
    prot = _check_protected(protected, len(V0))
    vol0 = enclosed_volume(V0, F0)
    lmax = max_factor * target_length
    lmin = min_factor * target_length
    st = _State(V0, F0, normals=bool(smooth_points))
    ns = _split_state(st, lmax, smooth_points, wall_z, wall_tol)
    nc = _collapse_state(st, lmin, prot, lmax, min_normal_dot, 3, wall_z, wall_tol, smooth_points)
    nf = _flip_state(st, flip_passes, flip_margin, max_fold_deg, 4)
    V, F, o2n, _ = st.compact()
    new_prot = o2n[prot]
    if smoothing_iterations > 0:
        V = tangential_smoothing(V, F, smoothing_iterations, protected=new_prot,
                                 wall_z=wall_z, wall_tol=wall_tol, weighting=weighting)
        F, nf2 = flip_edges(V, F, flip_passes, margin=flip_margin, max_fold_deg=max_fold_deg)
        nf += nf2
    vol1 = enclosed_volume(V, F)
    return UpkeepResult(
        vertices=V, faces=F, old_to_new=o2n, protected=new_prot,
        n_flipped=int(nf), n_split=int(ns), n_collapsed=int(nc),
        changed_connectivity=bool(nf + ns + nc),
        relative_volume_change=float(vol1 / vol0 - 1.0),
    )
