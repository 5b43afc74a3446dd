"""Slow, obvious numpy versions of the geometry kernels, for checking them.

Written loop-by-loop from the textbook formulas (Meyer, Desbrun, Schröder,
Barr 2003), independently of relax.mesh.geometry.
"""
import numpy as np


def angles(v, f):
    """Interior angle at each corner, (m, 3)."""
    out = np.zeros(f.shape)
    for t, (a, b, c) in enumerate(f):
        P = v[[a, b, c]]
        for k in range(3):
            u = P[(k + 1) % 3] - P[k]
            w = P[(k + 2) % 3] - P[k]
            out[t, k] = np.arccos(np.dot(u, w) / np.linalg.norm(u) / np.linalg.norm(w))
    return out


def mixed_areas(v, f, branch=None):
    """Meyer's mixed areas; ``branch`` (m,): each face's formula given (its obtuse corner, or -1)."""
    A = np.zeros(len(v))
    ang = angles(v, f)
    for t, tri in enumerate(f):
        P = v[tri]
        area = 0.5 * np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0]))
        obtuse = np.flatnonzero(ang[t] > np.pi / 2)
        b = branch[t] if branch is not None else (obtuse[0] if len(obtuse) else -1)
        for k in range(3):
            j, l = (k + 1) % 3, (k + 2) % 3
            if b < 0:
                A[tri[k]] += (np.sum((P[j] - P[k]) ** 2) / np.tan(ang[t, l])
                              + np.sum((P[l] - P[k]) ** 2) / np.tan(ang[t, j])) / 8
            else:
                A[tri[k]] += area / 2 if k == b else area / 4
    return A


def laplacian_dense(v, f):
    n = len(v)
    L = np.zeros((n, n))
    ang = angles(v, f)
    for t, tri in enumerate(f):
        for k in range(3):
            i, j = tri[(k + 1) % 3], tri[(k + 2) % 3]
            w = 0.5 / np.tan(ang[t, k])
            L[i, j] -= w
            L[j, i] -= w
            L[i, i] += w
            L[j, j] += w
    return L


def mean_curvature(v, f):
    """Signed H: Y projected on the unit area-weighted normal, over 4 A.

    Y from the dense Laplacian; the normal from the sum of the (unit normal *
    area) of the faces around each vertex, normalised.
    """
    L = laplacian_dense(v, f)
    A = mixed_areas(v, f)
    Y = 2 * (L @ v)  # sum_j (cot a + cot b)(x_i - x_j)
    N = np.zeros_like(v)
    for tri in f:
        P = v[tri]
        c = np.cross(P[1] - P[0], P[2] - P[0])
        area = 0.5 * np.linalg.norm(c)
        N[tri] += area * c / np.linalg.norm(c)
    H = np.zeros(len(v))
    for i in range(len(v)):
        norm = np.linalg.norm(N[i])
        if norm > 0:
            H[i] = np.dot(Y[i], N[i] / norm) / (4 * A[i])
    return H


def angle_deficit(v, f):
    d = np.full(len(v), 2 * np.pi)
    ang = angles(v, f)
    for t, tri in enumerate(f):
        for k in range(3):
            d[tri[k]] -= ang[t, k]
    return d


def dihedral_sum(v, f):
    """1/2 sum over edges of length * exterior dihedral angle (convex > 0)."""
    nrm = {}
    edge_faces = {}
    for t, tri in enumerate(f):
        P = v[tri]
        n = np.cross(P[1] - P[0], P[2] - P[0])
        nrm[t] = n / np.linalg.norm(n)
        for k in range(3):
            edge_faces.setdefault(tuple(sorted((tri[k], tri[(k + 1) % 3]))), []).append(t)
    total = 0.0
    for (i, j), (t1, t2) in edge_faces.items():
        th = np.arccos(np.clip(np.dot(nrm[t1], nrm[t2]), -1, 1))
        # sign: convex if the opposite vertex of t2 lies below the plane of t1
        opp = [x for x in f[t2] if x not in (i, j)][0]
        if np.dot(v[opp] - v[i], nrm[t1]) > 0:
            th = -th
        total += 0.5 * np.linalg.norm(v[i] - v[j]) * th
    return total


def volume_and_wall(v, f):
    """Volume and int (z_top - z) dV by the divergence theorem on each face.

    int z dV = 1/2 oint z^2 N_z dA, exact per triangle with the quadratic
    rule (edge midpoints) since z is linear on the face.
    """
    vol = 0.0
    mz = 0.0
    for tri in f:
        P = v[tri]
        cr = np.cross(P[1] - P[0], P[2] - P[0])  # = 2 A N
        vol += np.dot(P.mean(axis=0), cr) / 6.0
        mids = [(P[0] + P[1]) / 2, (P[1] + P[2]) / 2, (P[2] + P[0]) / 2]
        z2 = np.mean([m[2] ** 2 for m in mids])
        mz += 0.5 * z2 * cr[2] / 2.0
    return vol, v[:, 2].max() * vol - mz


def nested_dissection(vertices, edges, leaf):
    """Geometric nested dissection with numpy steps, part by part (the relaxer's order until the compiled
    kernel): split at the median of the projections on the principal axis, the lower side's vertices
    with an edge to the upper side are the separator, numbered after both sides."""
    v = np.asarray(vertices, dtype=np.float64)
    label = np.zeros(len(v), np.int8)
    out = []
    stack = [(np.arange(len(v)), np.asarray(edges, dtype=np.int64), False)]
    while stack:
        idx, e, done = stack.pop()
        if done or len(idx) <= leaf or len(e) == 0:
            out.append(idx)
            continue
        c0 = v[idx] - v[idx].mean(axis=0)
        proj = c0 @ np.linalg.eigh(c0.T @ c0)[1][:, -1]
        low = proj < np.median(proj)
        if not low.any() or low.all():
            out.append(idx)
            continue
        A, B = idx[low], idx[~low]
        label[A], label[B] = 1, 2
        cross = e[label[e[:, 0]] != label[e[:, 1]]]
        label[np.where(label[cross[:, 0]] == 1, cross[:, 0], cross[:, 1])] = 3
        la, lb = label[e[:, 0]], label[e[:, 1]]
        sep, A2 = A[label[A] == 3], A[label[A] == 1]
        eA, eB = e[(la == 1) & (lb == 1)], e[(la == 2) & (lb == 2)]
        label[idx] = 0
        stack += [(sep, None, True), (B, eB, False), (A2, eA, False)]
    return np.concatenate(out).astype(np.int64)
