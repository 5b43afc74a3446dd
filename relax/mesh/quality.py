"""Triangle-quality statistics of a mesh: one function, one set of keys.

The templates' ``meta["quality"]`` (and so ``summary.json``), ``scripts/table1.py --json``'s
``stats`` and the remeshing tests all report these numbers.
"""
from __future__ import annotations

import numpy as np

from .topology import Topology

__all__ = ["mesh_quality"]


def mesh_quality(vertices, faces, reference_face_normals=None, topology=None):
    """Triangle-quality statistics.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    reference_face_normals : (m, 3) float64, optional
        A face counts as inverted when its normal has a non-positive component along the
        reference (adds ``n_inverted``).
    topology : relax.mesh.topology.Topology, optional
        Of ``faces``, if already built.

    Returns
    -------
    dict
        ``vertices``, ``faces`` (counts); ``obtuse_fraction`` (faces with an angle above 90 deg),
        ``min_angle_deg``, ``max_angle_deg``; over the unique edges ``edge_min``, ``edge_max``,
        ``edge_mean``, ``edge_cv`` (std / mean) and ``edge_ratio`` (max / min); ``grading``
        (largest ratio of the mean incident edge lengths at the two ends of an edge: 1 for a
        uniform mesh, near 1 for smoothly graded ones); ``aspect_max`` (largest longest/shortest
        edge ratio within a triangle); ``min_valence``, ``max_valence``; and ``n_inverted`` (only
        with a reference).  Lengths at the mesh's own scale; angles are
        ``atan2(|u x w|, u . w)`` of the two edges at each corner.
    """
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    t = topology if topology is not None else Topology(F, len(V))
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cr = np.cross(b - a, c - a)
    crn = np.linalg.norm(cr, axis=1)
    ang = np.empty((len(F), 3))
    for k, (p, q, r) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
        ang[:, k] = np.arctan2(crn, np.einsum("ij,ij->i", q - p, r - p))
    side = np.stack([np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)], 1)
    e = t.edges
    le = np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)
    n = len(V)
    h = (np.bincount(e[:, 0], le, n) + np.bincount(e[:, 1], le, n)) / t.valence
    g = np.maximum(h[e[:, 0]], h[e[:, 1]]) / np.minimum(h[e[:, 0]], h[e[:, 1]])
    out = {
        "vertices": int(n),
        "faces": int(len(F)),
        "obtuse_fraction": float(np.mean(ang.max(axis=1) > np.pi / 2)),
        "min_angle_deg": float(np.degrees(ang.min())),
        "max_angle_deg": float(np.degrees(ang.max())),
        "edge_min": float(le.min()),
        "edge_max": float(le.max()),
        "edge_mean": float(le.mean()),
        "edge_cv": float(le.std() / le.mean()),
        "edge_ratio": float(le.max() / le.min()) if le.min() > 0 else float("inf"),
        "grading": float(g.max()),
        "aspect_max": float((side.max(axis=1) / side.min(axis=1)).max()),
        "min_valence": int(t.valence.min()),
        "max_valence": int(t.valence.max()),
    }
    if reference_face_normals is not None:
        ref = np.asarray(reference_face_normals, dtype=np.float64)
        if ref.shape != F.shape:
            raise ValueError("reference_face_normals must have shape (m, 3)")
        out["n_inverted"] = int(np.sum(np.einsum("ij,ij->i", cr, ref) <= 0))
    return out
