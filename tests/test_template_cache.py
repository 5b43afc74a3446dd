"""The template disk cache (shapes.cache): bit-identical results, keys, corruption, races, switches."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shapes import cache
from shapes import templates as tp

ROOT = Path(__file__).resolve().parents[1]
N = 642


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV_CACHE, str(d))
    return d


def entries(d):
    return sorted((d / "templates").glob("*.cache")) if (d / "templates").exists() else []


def same_types(a, b):
    """Equal and of the same types all the way down (tuples stay tuples, numpy scalars stay numpy)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_types(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_types(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and np.isnan(a):
        return np.isnan(b)
    return a == b


def assert_identical(t, u):
    assert t.name == u.name
    for a, b in ((t.mesh.vertices, u.mesh.vertices), (t.mesh.faces, u.mesh.faces),
                 (t.defect_vertices, u.defect_vertices), (t.defects.positions, u.defects.positions),
                 (t.defects.q, u.defects.q), (t.defects.q_off, u.defects.q_off), (t.defects.core, u.defects.core)):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        assert a.flags.c_contiguous and b.flags.c_contiguous
        assert a.flags.writeable == b.flags.writeable
    assert same_types(t.meta, u.meta)
    assert same_types(t.mesh.meta, u.mesh.meta)
    assert same_types(t.defects.meta, u.defects.meta)
    assert t.defects.check == u.defects.check and t.mesh.flipped == u.mesh.flipped


@pytest.mark.parametrize("name", ["sphere", "icosahedron", "platelet"])
def test_cached_template_is_bit_identical_to_a_fresh_build(name, cache_dir):
    fresh = tp.make_template(name, n_vertices=N, cache=False)
    assert entries(cache_dir) == []
    h0 = cache.STATS["hits"]
    first = tp.make_template(name, n_vertices=N)          # built and stored
    assert len(entries(cache_dir)) == 1 and cache.STATS["hits"] == h0
    again = tp.make_template(name, n_vertices=N)          # loaded
    assert cache.STATS["hits"] == h0 + 1
    assert_identical(fresh, first)
    assert_identical(fresh, again)
    assert again is not first and again.meta is not first.meta


def test_key_covers_every_argument_and_fills_defaults(cache_dir):
    tp.make_template("icosahedron", n_vertices=N)
    tp.make_template("icosahedron", n_vertices=N, rounding=tp.ICOSAHEDRON_ROUNDING, core=0.04)  # the same
    assert len(entries(cache_dir)) == 1
    tp.make_template("icosahedron", n_vertices=N, core=0.0)
    tp.make_template("icosahedron", n_vertices=N, rounding=0.3)
    tp.make_template("sphere", n_vertices=N)
    assert len(entries(cache_dir)) == 4
    t = tp.make_template("icosahedron", n_vertices=N, core=0.0)
    assert np.all(t.defects.core == 0.0)
    assert {p.name.split("-")[0] for p in entries(cache_dir)} == {"icosahedron", "sphere"}


def test_code_version_and_platform_are_in_the_key(cache_dir, monkeypatch):
    p1, key1 = cache.entry_path("x", {"a": 1})
    monkeypatch.setitem(cache._memo, "code", "0" * 16)
    p2, key2 = cache.entry_path("x", {"a": 1})
    assert p1 != p2 and key2["code"] == "0" * 16
    assert "numpy" in key1["platform"] and "numba" in key1["platform"]


@pytest.mark.parametrize("damage", ["flip_byte", "truncate", "empty", "garbage", "other_entry"])
def test_damaged_file_is_detected_and_rebuilt(damage, cache_dir, caplog):
    fresh = tp.make_template("icosahedron", n_vertices=N, cache=False)
    tp.make_template("icosahedron", n_vertices=N)
    (path,) = entries(cache_dir)
    data = path.read_bytes()
    if damage == "flip_byte":
        i = len(data) - 1000                              # inside the vertex/face arrays
        data = data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]
    elif damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "empty":
        data = b""
    elif damage == "garbage":
        data = os.urandom(4096)
    else:                                                 # a valid file of another entry under this name
        tp.make_template("sphere", n_vertices=N)
        other = [p for p in entries(cache_dir) if p != path][0]
        data = other.read_bytes()
    path.write_bytes(data)
    with pytest.raises(ValueError):
        cache.load_entry(path, cache.entry_path("icosahedron-642", tp._cache_key(
            "icosahedron", tp.icosahedron, {"n_vertices": N}))[1])
    c0 = cache.STATS["corrupt"]
    with caplog.at_level("WARNING", logger="shapes.cache"):
        t = tp.make_template("icosahedron", n_vertices=N)
    assert cache.STATS["corrupt"] == c0 + 1
    assert any("rebuilding" in r.getMessage() for r in caplog.records)
    assert_identical(fresh, t)
    h0 = cache.STATS["hits"]
    assert_identical(fresh, tp.make_template("icosahedron", n_vertices=N))   # the file was rewritten, valid
    assert cache.STATS["hits"] == h0 + 1


def test_cache_off(tmp_path, monkeypatch):
    d = tmp_path / "c"
    monkeypatch.setenv(cache.ENV_CACHE, "off")
    assert cache.cache_root() is None and not cache.cache_enabled()
    tp.make_template("sphere", n_vertices=N)
    monkeypatch.setenv(cache.ENV_CACHE, str(d))
    tp.make_template("sphere", n_vertices=N, cache=False)
    assert entries(d) == []
    tp.make_template("sphere", n_vertices=N)
    assert len(entries(d)) == 1


def test_default_location(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.ENV_CACHE, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_root() == tmp_path / "xdg" / "droplet-relax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache.cache_root() == Path.home() / ".cache" / "droplet-relax"


def test_bad_arguments_still_raise(cache_dir):
    with pytest.raises(tp.TemplateError):
        tp.make_template("icosahedron", n_vertices=N, rounding="big")
    with pytest.raises(ValueError):
        tp.make_template("icosahedron", n_vertices=N, rounding=1.0)
    with pytest.raises(tp.TemplateError):
        tp.make_template("sphere", n_vertices=10)
    assert entries(cache_dir) == []


def test_exact_encoding_of_meta():
    x = {"a": (1.0, 2), "b": np.float64(0.1), "c": [np.int64(3), np.bool_(True), None, "s"], "d": float("inf"),
         "e": {"f": (np.float32(1.5),)}}
    assert same_types(cache.decode(json.loads(json.dumps(cache.encode(x)))), x)
    with pytest.raises(cache.Unsupported):
        cache.encode({"a": np.zeros(2)})
    with pytest.raises(cache.Unsupported):
        cache.encode({1: 2})


_WORKER = """
import hashlib, sys, time
from shapes.templates import make_template
while time.time() < float(sys.argv[1]):
    time.sleep(0.005)
t = make_template("platelet", n_vertices=642)
h = hashlib.sha256(t.mesh.vertices.tobytes() + t.mesh.faces.tobytes() + t.defect_vertices.tobytes())
from shapes import cache
print(h.hexdigest(), cache.STATS["misses"], cache.STATS["hits"])
"""


def test_two_processes_building_at_once_leave_one_valid_file(tmp_path):
    import time

    d = tmp_path / "shared"
    env = dict(os.environ, DROPLET_RELAX_CACHE=str(d),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    start = time.time() + 3.0                 # both start building at the same moment
    procs = [subprocess.Popen([sys.executable, "-c", _WORKER, repr(start)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    digests = {o[0].split()[0] for o in outs}
    assert len(digests) == 1
    # the lock: one process built it, the other waited and loaded the file
    assert sorted(tuple(map(int, o[0].split()[1:])) for o in outs) == [(0, 1), (1, 0)]
    files = entries(d)
    assert len(files) == 1
    assert [p.name for p in (d / "templates").iterdir() if p.name.endswith(".tmp")] == []
    fresh = tp.make_template("platelet", n_vertices=642, cache=False)
    import hashlib

    h = hashlib.sha256(fresh.mesh.vertices.tobytes() + fresh.mesh.faces.tobytes() + fresh.defect_vertices.tobytes())
    assert digests == {h.hexdigest()}
    key = cache.entry_path("platelet-642", tp._cache_key("platelet", tp.platelet, {"n_vertices": 642}), root=d)
    assert key[0] == files[0]
    arrays, doc = cache.load_entry(files[0], key[1])            # valid: hash and key check out
    assert arrays["vertices"].tobytes() == fresh.mesh.vertices.tobytes()


def test_a_cached_template_loads_without_the_meshing_stack(cache_dir):
    tp.make_template("icosahedron", n_vertices=N)
    code = ("import sys; from shapes.templates import make_template; make_template('icosahedron', n_vertices=642); "
            "from shapes import cache; assert cache.STATS['hits'] == 1, cache.STATS; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'numba', 'matplotlib', 'pyvista', 'vtk'}))")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stderr


_WRITER = """
import sys, numpy as np
from shapes import cache
path, key = cache.entry_path("race", {"kind": "race"}, root=sys.argv[1])
rng = np.random.default_rng(int(sys.argv[2]))
for _ in range(40):
    n = int(rng.integers(1000, 200000))
    cache.store_entry(path, key, {"a": np.full(n, float(n))}, {"n": n})
"""


def test_readers_never_see_a_partial_file(tmp_path):
    """Writers replace the file atomically: a reader meanwhile gets either no file or a whole one."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    path, key = cache.entry_path("race", {"kind": "race"}, root=tmp_path)
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), str(k)], env=env,
                              stderr=subprocess.PIPE, text=True) for k in range(2)]
    seen = 0
    while any(p.poll() is None for p in procs):
        found = cache.load_entry(path, key)        # raises on a torn file
        if found is not None:
            arrays, doc = found
            assert arrays["a"].shape == (doc["n"],) and np.all(arrays["a"] == doc["n"])
            seen += 1
    assert all(p.wait() == 0 for p in procs), [p.stderr.read() for p in procs]
    assert seen > 0 and cache.load_entry(path, key) is not None
    assert [q.name for q in path.parent.iterdir() if q.name.endswith(".tmp")] == []


def test_arrays_are_writable_copies(cache_dir):
    t = tp.make_template("sphere", n_vertices=N)
    v, f, d, dv = t.arrays()
    assert v.flags.writeable and f.flags.writeable and dv.flags.writeable
    assert not t.mesh.vertices.flags.writeable
    assert np.array_equal(v, t.mesh.vertices) and np.array_equal(f, t.mesh.faces) and d is t.defects
    assert v.dtype == np.float64 and f.dtype == np.int64 and dv.dtype == np.int64
    assert not np.shares_memory(v, t.mesh.vertices)
