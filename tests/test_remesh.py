"""Mesh upkeep: flips, splits, collapses, tangential smoothing, and the combined step."""
import numpy as np
import pytest
import trimesh

from relax.mesh.geometry import vertex_normals, face_normals
from relax.mesh import validate_closed_surface, unique_edges, signed_volume
from relax.mesh import remesh as rm
from relax.mesh.quality import mesh_quality


# ----------------------------------------------------------------------------
# fixtures and independent helpers (plain numpy, not the module's kernels)
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(3)
    v = np.array(s.vertices, dtype=np.float64)
    f = np.array(s.faces, dtype=np.int64)
    e = unique_edges(f)[0]
    L = float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    return v, f, L


@pytest.fixture(scope="module")
def noisy(sphere):
    """Unit sphere with strong random tangential noise, projected back onto the sphere."""
    v, f, L = sphere
    rng = np.random.default_rng(12)
    n = vertex_normals(v, f)
    d = rng.normal(size=v.shape) * 0.25 * L
    d -= np.einsum("ij,ij->i", d, n)[:, None] * n
    w = v + d
    return w / np.linalg.norm(w, axis=1)[:, None], f, L


def assert_valid(v, f):
    """Closed, manifold, consistently oriented, one component, outward, Euler characteristic 2."""
    validate_closed_surface(v, f)
    e = unique_edges(f)[0]
    assert len(v) - len(e) + len(f) == 2
    assert signed_volume(v, f) > 0


def edge_lengths(v, f):
    e = unique_edges(f)[0]
    return e, np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1)


def min_angle(v, f):
    return mesh_quality(v, f)["min_angle_deg"]


def mean_min_angle(v, f):
    """Mean over faces of the smallest angle, degrees."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.degrees(np.minimum(np.minimum(_angle(a, b, c), _angle(b, c, a)), _angle(c, a, b))).mean())


def _angle(p, q, r):
    u, w = q - p, r - p
    return np.arctan2(np.linalg.norm(np.cross(u, w), axis=-1), np.einsum("...i,...i->...", u, w))


def edge_table(f):
    """For each undirected edge: (a, b, c, d) with faces (a, b, c) and (b, a, d)."""
    org = f.ravel()
    dst = np.roll(f, -1, axis=1).ravel()
    apex = np.roll(f, -2, axis=1).ravel()
    fwd = {(int(a), int(b)): int(c) for a, b, c in zip(org, dst, apex)}
    rows = [(a, b, c, fwd[(b, a)]) for (a, b), c in fwd.items() if a < b]
    return np.array(rows, dtype=np.int64)


def neighbour_sets(n, f):
    e = unique_edges(f)[0]
    nb = [set() for _ in range(n)]
    for a, b in e:
        nb[a].add(int(b))
        nb[b].add(int(a))
    return nb


# ----------------------------------------------------------------------------
# flips
# ----------------------------------------------------------------------------
def test_flips_leave_a_good_sphere_alone(sphere):
    v, f, _ = sphere
    f2, nf = rm.flip_edges(v, f)
    assert nf == 0
    assert np.array_equal(f2, f)


def test_flips_make_the_noisy_mesh_delaunay_where_allowed(noisy):
    v, f, _ = noisy
    margin, fold_deg, min_val = 1e-3, 60.0, 4
    f2, nf = rm.flip_edges(v, f, margin=margin, max_fold_deg=fold_deg, min_valence=min_val)
    assert nf > 50
    assert_valid(v, f2)
    assert min_angle(v, f2) >= min_angle(v, f)
    assert mean_min_angle(v, f2) > mean_min_angle(v, f) + 1.0
    assert mesh_quality(v, f2)["min_valence"] >= 3
    # converged: another call has nothing left to do
    assert rm.flip_edges(v, f2, margin=margin, max_fold_deg=fold_deg, min_valence=min_val)[1] == 0

    # every edge still violating the criterion must be blocked by a stated rule
    # (checked independently of the kernels)
    t = edge_table(f2)
    a, b, c, d = (v[t[:, k]] for k in range(4))
    s_old = _angle(c, a, b) + _angle(d, a, b)
    s_new = _angle(a, c, d) + _angle(b, c, d)
    bad = np.flatnonzero(s_old > np.pi + margin)
    t0 = edge_table(f)
    s0 = _angle(v[t0[:, 2]], v[t0[:, 0]], v[t0[:, 1]]) + _angle(v[t0[:, 3]], v[t0[:, 0]], v[t0[:, 1]])
    assert (s0 > np.pi + margin).sum() > 100
    nb = neighbour_sets(len(v), f2)
    valence = np.array([len(x) for x in nb])
    n_blocked = 0
    for k in bad:
        ia, ib, ic, id_ = t[k]
        n1 = np.cross(v[id_] - v[ia], v[ic] - v[ia])
        n2 = np.cross(v[ib] - v[id_], v[ic] - v[id_])
        s = np.cross(v[ib] - v[ia], v[ic] - v[ia]) + np.cross(v[ia] - v[ib], v[id_] - v[ib])
        cos_new = n1 @ n2 / (np.linalg.norm(n1) * np.linalg.norm(n2))
        blocked = (
            id_ in nb[ic]
            or min(valence[ia], valence[ib]) - 1 < min_val
            or s_new[k] >= s_old[k]
            or cos_new < np.cos(np.radians(fold_deg))
            or n1 @ s <= 0 or n2 @ s <= 0
        )
        assert blocked, f"edge {ia}-{ib} violates Delaunay by {s_old[k] - np.pi:.3g} and is flippable"
        n_blocked += 1
    assert n_blocked < 0.02 * len(t)   # the criterion holds almost everywhere


def test_flip_refuses_to_create_an_existing_edge():
    # a tetrahedron: every flip would duplicate an edge (and drop valence to 2)
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    f2, nf = rm.flip_edges(v, f, min_valence=3)
    assert nf == 0 and np.array_equal(f2, f)


# ----------------------------------------------------------------------------
# splits
# ----------------------------------------------------------------------------
def test_split_removes_all_long_edges_of_a_stretched_sphere(sphere):
    v, f, L = sphere
    vs = v * np.array([1.0, 1.0, 3.0])
    lmax = 1.6 * L
    assert edge_lengths(vs, f)[1].max() > 1.9 * lmax
    v2, f2, ns = rm.split_long_edges(vs, f, lmax)
    assert_valid(v2, f2)
    assert ns > 0 and len(v2) == len(vs) + ns and len(f2) == len(f) + 2 * ns
    assert np.array_equal(v2[: len(vs)], vs)          # old vertices in place, new appended
    assert edge_lengths(v2, f2)[1].max() <= lmax


def test_smooth_split_points_lie_near_the_sphere(sphere):
    v, f, L = sphere
    res = {}
    for smooth in (False, True):
        v2, f2, ns = rm.split_long_edges(v, f, 0.9 * L, smooth=smooth)
        assert ns > 0 and edge_lengths(v2, f2)[1].max() <= 0.9 * L
        assert_valid(v2, f2)
        dev = np.abs(np.linalg.norm(v2[len(v):], axis=1) - 1.0)
        res[smooth] = (dev.max(), dev.mean(), signed_volume(v2, f2) / signed_volume(v, f) - 1.0)
    # plain midpoints split faces in their own plane: the polyhedron is unchanged,
    # and the new points sit about a sagitta l^2 / 8R ~ 3e-3 inside the sphere
    assert abs(res[False][2]) < 1e-12
    assert res[False][1] > 2e-3
    # the Hermite estimate lands an order of magnitude closer to the sphere (outward)
    assert res[True][0] < 0.2 * res[False][0]
    assert res[True][1] < 0.1 * res[False][1]
    assert res[True][2] > 0


def test_split_never_pushes_through_the_wall(sphere):
    v, f, L = sphere
    zw = 0.8
    vw = v.copy()
    vw[:, 2] = np.minimum(vw[:, 2], zw)                # a flat contact patch at the top
    assert_valid(vw, f)
    v_free, _, _ = rm.split_long_edges(vw, f, 0.7 * L)
    assert v_free[:, 2].max() > zw                     # without the wall the offset overshoots
    v2, f2, ns = rm.split_long_edges(vw, f, 0.7 * L, wall_z=zw)
    assert ns > 0
    assert_valid(v2, f2)
    assert v2[:, 2].max() <= zw


# ----------------------------------------------------------------------------
# collapses
# ----------------------------------------------------------------------------
def _collapse_blocked(v, f, a, b, prot, min_val=3, min_dot=0.5):
    """Independent statement of the rules that may keep a short edge (a, b)."""
    if a in prot and b in prot:
        return True
    nb = neighbour_sets(len(v), f)
    common = nb[a] & nb[b]
    if len(common) != 2:
        return True
    if any(len(nb[c]) - 1 < min_val for c in common) or len(nb[a]) + len(nb[b]) - 4 < min_val:
        return True
    if b in prot:
        a, b = b, a
    p = v[a] if a in prot else 0.5 * (v[a] + v[b])
    for t in f:
        if (a in t) == (b in t):          # skip the two faces on the edge and unrelated ones
            continue
        k = int(np.flatnonzero((t == a) | (t == b))[0])
        x, y = v[t[(k + 1) % 3]], v[t[(k + 2) % 3]]
        n0 = np.cross(x - v[t[k]], y - v[t[k]])
        n1 = np.cross(x - p, y - p)
        if np.linalg.norm(n1) == 0 or n0 @ n1 < min_dot * np.linalg.norm(n0) * np.linalg.norm(n1):
            return True
    return False


def test_collapse_squashed_sphere_keeps_protected_vertices(sphere):
    v, f, L = sphere
    vq = v * np.array([1.0, 1.0, 0.3])
    lmin = 0.5 * L
    e, l = edge_lengths(vq, f)
    short = e[l < lmin]
    # protect both ends of one short edge (must survive) and one end of others
    prot = np.unique(np.concatenate([short[0], short[5:40:7, 1]]))
    v2, f2, o2n, nc = rm.collapse_short_edges(vq, f, lmin, prot, smooth=False)
    assert nc > 50
    assert_valid(v2, f2)
    assert o2n.shape == (len(vq),) and o2n.dtype == np.int64
    kept = o2n >= 0
    assert np.array_equal(o2n[kept], np.arange(len(v2)))      # compacted, order preserved
    assert len(v2) == len(vq) - nc
    assert np.all(o2n[prot] >= 0)
    assert np.array_equal(v2[o2n[prot]], vq[prot])            # protected coordinates untouched
    e2, l2 = edge_lengths(v2, f2)
    pair = np.sort(o2n[short[0]])
    assert np.any(np.all(e2 == pair, axis=1))                 # the doubly protected edge survives
    # everything still short is blocked by a stated rule, and few are
    prot2 = set(o2n[prot].tolist())
    left = e2[l2 < lmin]
    n_blocked = sum(_collapse_blocked(v2, f2, int(a), int(b), prot2) for a, b in left)
    assert n_blocked == len(left)
    assert len(left) < 0.1 * len(short)
    assert rm.collapse_short_edges(v2, f2, lmin, o2n[prot], smooth=False)[3] == 0


def test_smooth_collapse_points_keep_the_volume(sphere):
    v, f, L = sphere
    vq = v * np.array([1.0, 1.0, 0.3])
    dv = {}
    for smooth in (False, True):
        v2, f2, _, nc = rm.collapse_short_edges(vq, f, 0.5 * L, smooth=smooth)
        assert nc > 50
        assert_valid(v2, f2)
        dv[smooth] = signed_volume(v2, f2) / signed_volume(vq, f) - 1.0
    # coarsening a curved surface loses volume; the smooth estimate recovers part of it
    assert dv[False] < -2e-3
    assert dv[False] < dv[True] and abs(dv[True]) < 0.8 * abs(dv[False])


def test_collapse_onto_a_protected_vertex():
    # octahedron-like bipyramid with one vertex pulled close to a protected neighbour
    s = trimesh.creation.icosphere(1)
    v = np.array(s.vertices)
    f = np.array(s.faces, dtype=np.int64)
    a, b = f[0, 0], f[0, 1]
    v[b] = v[a] + 0.05 * (v[b] - v[a])
    v2, f2, o2n, nc = rm.collapse_short_edges(v, f, 0.1, np.array([b]))
    assert nc >= 1
    assert_valid(v2, f2)
    assert o2n[a] == -1 and o2n[b] >= 0
    assert np.array_equal(v2[o2n[b]], v[b])


# ----------------------------------------------------------------------------
# tangential smoothing
# ----------------------------------------------------------------------------
def test_smoothing_barely_changes_a_smooth_sphere(sphere):
    v, f, _ = sphere
    v2 = rm.tangential_smoothing(v, f, iterations=5)
    moved = np.linalg.norm(v2 - v, axis=1).max()
    assert moved > 1e-3                                           # it did something
    assert abs(signed_volume(v2, f) / signed_volume(v, f) - 1.0) < 1e-4
    assert np.abs(np.linalg.norm(v2, axis=1) - 1.0).max() < 0.05 * moved


def test_smoothing_repairs_a_noisy_mesh_tangentially(noisy):
    v, f, _ = noisy
    v2 = rm.tangential_smoothing(v, f, iterations=3)
    assert min_angle(v, f) < 5.0
    assert min_angle(v2, f) > 30.0
    assert abs(signed_volume(v2, f) / signed_volume(v, f) - 1.0) < 1e-3
    step = np.linalg.norm(v2 - v, axis=1)
    radial = np.abs(np.linalg.norm(v2, axis=1) - 1.0)
    assert radial.mean() < 0.1 * step.mean()


def test_smoothing_respects_fixed_vertices_and_the_wall(sphere):
    v, f, L = sphere
    zw = 0.8
    rng = np.random.default_rng(3)
    vw = v + 0.05 * L * rng.normal(size=v.shape)
    vw[:, 2] = np.minimum(vw[:, 2], zw)
    on_wall = vw[:, 2] >= zw
    fixed = np.zeros(len(v), bool)
    fixed[rng.choice(len(v), 20, replace=False)] = True
    v2 = rm.tangential_smoothing(vw, f, iterations=3, fixed_mask=fixed, wall_z=zw)
    assert np.array_equal(v2[fixed], vw[fixed])
    assert np.array_equal(v2[on_wall, 2], vw[on_wall, 2])
    free_wall = on_wall & ~fixed
    assert np.abs(v2[free_wall, :2] - vw[free_wall, :2]).max() > 1e-4   # they slide in-plane
    assert v2[:, 2].max() <= zw


# ----------------------------------------------------------------------------
# quality and upkeep
# ----------------------------------------------------------------------------
def test_mesh_quality_of_a_regular_octahedron():
    v = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    f = np.array(trimesh.convex.convex_hull(v).faces, dtype=np.int64)
    q = mesh_quality(v, f, reference_face_normals=face_normals(v, f))
    assert q["min_angle_deg"] == pytest.approx(60.0)
    assert q["obtuse_fraction"] == 0.0
    assert q["edge_ratio"] == pytest.approx(1.0)
    assert q["min_valence"] == q["max_valence"] == 4
    assert q["n_inverted"] == 0
    f_bad = f.copy()
    f_bad[:3] = f_bad[:3, ::-1]
    assert mesh_quality(v, f_bad, reference_face_normals=face_normals(v, f))["n_inverted"] == 3


def test_upkeep_is_a_no_op_on_a_good_mesh(sphere):
    v, f, L = sphere
    r = rm.upkeep(v, f, np.array([0, 7]), L, smoothing_iterations=0)
    assert not r.changed_connectivity
    assert r.n_split == r.n_collapsed == r.n_flipped == 0
    assert np.array_equal(r.faces, f) and np.array_equal(r.vertices, v)
    assert np.array_equal(r.old_to_new, np.arange(len(v)))


@pytest.mark.parametrize("case", ["stretch", "squash", "noise"])
def test_upkeep_repairs_distorted_spheres(sphere, noisy, case):
    v, f, L = sphere
    if case == "stretch":
        vd = v * np.array([1.0, 1.0, 3.0])
    elif case == "squash":
        vd = v * np.array([1.0, 1.0, 0.3])
    else:
        vd = noisy[0]
    rng = np.random.default_rng(5)
    prot = np.sort(rng.choice(len(v), 12, replace=False))
    q0 = mesh_quality(vd, f)
    r = rm.upkeep(vd, f, prot, L)
    assert_valid(r.vertices, r.faces)
    assert r.changed_connectivity and r.n_flipped + r.n_split + r.n_collapsed > 0
    assert np.array_equal(r.protected, r.old_to_new[prot]) and np.all(r.protected >= 0)
    kept = r.old_to_new >= 0
    assert np.array_equal(r.old_to_new[kept], np.arange(kept.sum()))
    assert len(r.vertices) == len(vd) + r.n_split - r.n_collapsed
    assert (~kept).sum() <= r.n_collapsed
    # protected vertices moved only by the (small, tangential) smoothing
    assert np.linalg.norm(r.vertices[r.protected] - vd[prot], axis=1).max() < 0.5 * L
    q = mesh_quality(r.vertices, r.faces)
    assert q["obtuse_fraction"] < 0.5 * q0["obtuse_fraction"]
    assert q["min_angle_deg"] >= min(q0["min_angle_deg"], 19.0)
    assert q["edge_max"] < 1.8 * L and q["edge_min"] > 0.4 * L
    assert abs(r.relative_volume_change) < 1e-2      # the squash loses ~0.7 % to coarsening
    assert r.relative_volume_change == pytest.approx(
        signed_volume(r.vertices, r.faces) / signed_volume(vd, f) - 1.0)


def test_upkeep_keeps_the_wall_contact(sphere):
    v, f, L = sphere
    zw = 0.8
    vw = v * np.array([1.0, 1.0, 1.5])
    vw[:, 2] = np.minimum(vw[:, 2], zw)
    on_wall = vw[:, 2] >= zw
    r = rm.upkeep(vw, f, np.array([0]), L, wall_z=zw)
    assert_valid(r.vertices, r.faces)
    assert r.n_split > 0
    assert r.vertices[:, 2].max() <= zw
    surv = r.old_to_new[on_wall]
    assert np.all(r.vertices[surv[surv >= 0], 2] == zw)


def test_bad_inputs_raise(sphere):
    v, f, L = sphere
    with pytest.raises(ValueError, match="max_factor"):
        rm.upkeep(v, f, np.array([0]), L, min_factor=0.9, max_factor=1.6)
    with pytest.raises(ValueError, match="closed"):
        rm.flip_edges(v, f[1:])
    with pytest.raises(ValueError, match="protected"):
        rm.collapse_short_edges(v, f, 0.1, np.array([len(v)]))
