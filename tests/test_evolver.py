"""Surface Evolver reference (relax.workflows.evolver): datafile, energy mapping, short runs.

The tests that run ``evolver`` skip when it is not installed (Debian package
``evolver-nox``).
"""
import math

import numpy as np
import pytest

from relax.workflows import evolver as ev

THREE_PI = 3.0 * math.pi
R_, GAMMA = 0.5, 3.0

needs_evolver = pytest.mark.skipif(not ev.evolver_available(), reason="Surface Evolver (evolver) not installed")


def _volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _unit_sphere(subdivisions=3):
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    v /= np.linalg.norm(v, axis=1)[:, None]
    f = np.asarray(m.faces, dtype=np.int64)
    return v * (ev.UNIT_VOLUME / _volume(v, f)) ** (1.0 / 3.0), f


def _icosahedron_start(n_vertices=642):
    """The rounded-icosahedron template, or the stand-in if it is not available."""
    try:
        from shapes.templates import icosahedron
    except ImportError:
        icosahedron = None
    if icosahedron is not None:
        t = icosahedron(n_vertices=n_vertices)
        return np.asarray(t.mesh.vertices, dtype=np.float64), np.asarray(t.mesh.faces, dtype=np.int64)
    from shapes.polyhedra import icosahedron as sharp
    level = {642: 3, 2562: 4}[n_vertices]
    v, f = _unit_sphere(level)
    pv, pf, _ = sharp()
    n = np.cross(pv[pf[:, 1]] - pv[pf[:, 0]], pv[pf[:, 2]] - pv[pf[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    d = np.einsum("ij,ij->i", n, pv[pf[:, 0]])  # plane offsets
    u = v / np.linalg.norm(v, axis=1)[:, None]
    t = np.min(d[None, :] / np.clip(u @ n.T, 1e-12, None), axis=1)  # ray to the polyhedron
    w = 0.5 * (u + u * t[:, None])
    return w * (ev.UNIT_VOLUME / _volume(w, f)) ** (1.0 / 3.0), f


def _read_fe(path):
    sections, cur = {}, None
    for line in open(path, encoding="ascii"):
        s = line.split("//")[0].strip()
        if s.lower() in ("vertices", "edges", "faces", "bodies"):
            cur = s.lower()
            sections[cur] = []
        elif s and cur:
            sections[cur].append(s.split())
    return sections


def test_energy_parameters_reproduce_sphere_energy():
    p = ev.evolver_energy_parameters(R_, GAMMA)
    assert p == {"modulus": 2.0, "h_zero": 0.5, "tension": 0.25}
    # unit sphere, H = 1: modulus (1 - h_zero)^2 4 pi + tension 4 pi
    e = p["modulus"] * (1.0 - p["h_zero"]) ** 2 * 4 * math.pi + p["tension"] * 4 * math.pi
    assert e == pytest.approx(THREE_PI, rel=1e-14)
    with pytest.raises(ValueError):
        ev.evolver_energy_parameters(0.0, GAMMA)


def test_write_fe_topology(tmp_path):
    v, f = _unit_sphere(2)
    info = ev.write_fe(tmp_path / "s.fe", v, f, R_, GAMMA)
    sec = _read_fe(tmp_path / "s.fe")
    assert info["n_vertices"] == len(sec["vertices"]) == len(v)
    assert info["n_edges"] == len(sec["edges"]) == 3 * len(f) // 2
    assert info["n_faces"] == len(sec["faces"]) == len(f)
    xyz = np.array([[float(t) for t in row[1:4]] for row in sec["vertices"]])
    np.testing.assert_array_equal(xyz, v)  # repr round-trips exactly
    edges = np.array([[int(row[1]), int(row[2])] for row in sec["edges"]]) - 1
    for k, row in enumerate(sec["faces"]):
        loop = [int(t) for t in row[1:4]]
        assert row[4:] == ["tension", "0.25"]
        tails = [edges[abs(e) - 1][0 if e > 0 else 1] for e in loop]
        heads = [edges[abs(e) - 1][1 if e > 0 else 0] for e in loop]
        assert heads == tails[1:] + tails[:1]  # closed loop
        assert tails == list(f[k])  # same orientation as the input triangle
    body = sec["bodies"][0]
    assert body[-2] == "volume" and float(body[-1]) == ev.UNIT_VOLUME
    assert sorted(int(t) for t in body[1:-2]) == list(range(1, len(f) + 1))


def test_write_fe_rejects_bad_meshes(tmp_path):
    v, f = _unit_sphere(1)
    with pytest.raises(ValueError, match="outward"):
        ev.write_fe(tmp_path / "a.fe", v, f[:, ::-1], R_, GAMMA)
    with pytest.raises(ValueError, match="closed"):
        ev.write_fe(tmp_path / "b.fe", v, f[1:], R_, GAMMA)
    g = f.copy()
    g[0] = g[0, ::-1]
    with pytest.raises(ValueError):
        ev.write_fe(tmp_path / "c.fe", v, g, R_, GAMMA)


def test_missing_executable(monkeypatch):
    monkeypatch.setenv("EVOLVER", "no-such-evolver-binary-xyz")
    assert not ev.evolver_available()
    v, f = _unit_sphere(1)
    with pytest.raises(ev.EvolverError, match="not installed"):
        ev.run_evolver(v, f, R_, GAMMA, max_steps=1)


@needs_evolver
def test_sphere_energy_matches_continuum_and_ours():
    from relax.energy.total import Parameters, combine, energy_terms

    v, f = _unit_sphere(3)
    assert len(v) == 642
    out = ev.evaluate_evolver_energy(v, f, R_, GAMMA)
    terms = dict(energy_terms(v, f, normalise=False), E_S=0.0)
    ours = combine(terms, Parameters(r=R_, gamma=GAMMA))
    assert out["volume"] == pytest.approx(ev.UNIT_VOLUME, rel=1e-12)
    assert out["area"] == pytest.approx(terms["E_C"], rel=1e-12)
    assert out["energy"] == pytest.approx(out["bend"] + 0.25 * out["area"], rel=1e-12)
    assert out["bend"] == pytest.approx(2 * math.pi, rel=0.01)  # 2 int (H - 1/2)^2 dA, H = 1
    assert out["energy"] == pytest.approx(THREE_PI, rel=0.01)
    assert ours == pytest.approx(THREE_PI, rel=0.01)
    # two different discretisations of the same continuum energy (errors +0.4 % and -0.7 %)
    assert out["energy"] == pytest.approx(ours, rel=0.02)
    # the error is discretisation error: second order, ~4x smaller per icosphere subdivision
    coarse = ev.evaluate_evolver_energy(*_unit_sphere(2), R_, GAMMA)
    ratio = (coarse["energy"] - THREE_PI) / (out["energy"] - THREE_PI)
    assert 3.0 < ratio < 5.0


@needs_evolver
def test_short_run_lowers_energy_towards_sphere():
    v, f = _icosahedron_start(642)
    res = ev.run_evolver(v, f, R_, GAMMA, max_steps=3, gradient_steps=2, timeout=60)
    assert res["vertices"].shape == v.shape
    assert res["steps"] == len([h for h in res["history"] if h["kind"] == "h"]) >= 1
    assert res["start_energy"] > THREE_PI + 5.0  # the icosahedron is far from the sphere
    assert res["energy"] < res["start_energy"]
    assert abs(res["energy"] - THREE_PI) < 0.05 * abs(res["start_energy"] - THREE_PI)
    assert res["energy"] == pytest.approx(THREE_PI, rel=0.02)
    assert res["volume"] == pytest.approx(ev.UNIT_VOLUME, rel=1e-6)
    assert _volume(res["vertices"], f) == pytest.approx(res["volume"], rel=1e-12)
    rad = np.linalg.norm(res["vertices"] - res["vertices"].mean(axis=0), axis=1)
    assert np.ptp(rad) < 0.02  # round
    assert res["seconds"] > 0
    # the dumped surface is the one Evolver reported
    again = ev.evaluate_evolver_energy(res["vertices"], f, R_, GAMMA)
    assert again["energy"] == pytest.approx(res["energy"], rel=1e-10)


def test_coarse_to_fine_script():
    flat = ev.command_script()
    assert "\nr\n" not in flat and "EVO_REFINE" not in flat
    assert ev.command_script(refinements=0) == flat
    two = ev.command_script(refinements=2, coarse_max_steps=7)
    assert two.count("\nr\n") == 2 and two.count("hessian_seek;") == 3 and two.count("evo_k < 7") == 2
    assert two.index("EVO_REFINE 1") < two.index("EVO_REFINE 2") < two.index("EVO_CONVERGED")
    assert [ev.refined_vertex_count(642, k) for k in range(3)] == [642, 2562, 10242]
    with pytest.raises(ValueError):
        ev.command_script(refinements=-1)


@needs_evolver
def test_coarse_to_fine_run_refines_to_the_vertex_count():
    v, f = _icosahedron_start(642)
    res = ev.run_evolver(v, f, R_, GAMMA, max_steps=3, coarse_max_steps=3, gradient_steps=2, refinements=1,
                         timeout=120)
    assert res["vertices"].shape == (2562, 3) and res["faces"] is None
    assert res["levels"] == [{"level": 1, "vertices": 2562}]
    assert {h["level"] for h in res["history"]} == {0, 1}
    assert res["steps"] == len([h for h in res["history"] if h["kind"] == "h" and h["level"] == 1]) >= 1
    assert res["energy"] == pytest.approx(THREE_PI, rel=0.01)
    assert res["volume"] == pytest.approx(ev.UNIT_VOLUME, rel=1e-6)
