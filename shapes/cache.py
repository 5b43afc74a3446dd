"""A disk cache for built templates: each (shape, resolution, parameters, code version) is built once.

:func:`get_or_build` returns a cached result when a valid one is on disk and otherwise builds it,
stores it and returns the fresh build.  It is generic (a result is packed into arrays plus a JSON
document); :func:`shapes.templates.make_template` uses it for :class:`~shapes.templates.Template`.

Where
    ``$DROPLET_RELAX_CACHE/templates/`` when that variable is set, else
    ``$XDG_CACHE_HOME/droplet-relax/templates/`` (default ``~/.cache/droplet-relax/templates/``).
    ``DROPLET_RELAX_CACHE=off`` (or ``0``, ``no``, ``none``, ``false``) turns the cache off; so does
    ``make_template(..., cache=False)`` for one call.  The folder can be deleted at any time.

Key
    The file name is a hash of everything that determines the result: the builder and every
    construction argument (defaults filled in, so ``core=0.04`` and the default are one entry),
    the *code version* (a hash of the source of ``shapes/`` and ``relax/mesh/``, the code that
    builds meshes), and the platform the numbers were computed on (Python version, the files of
    the installed numpy, scipy, numba and llvmlite, CPU model).  Change any of them and the old
    entry is simply no longer looked up.  The full key is also stored inside the file and compared
    on load.

Safety
    A file is written to a temporary file in the same folder and renamed into place
    (``os.replace``), so readers never see a partial file, and parallel workers building the same
    entry leave one complete file (the last rename wins; both are identical).  A lock file
    (``fcntl.flock``, where available) makes a second worker wait for the first one's build and
    load it instead of building it again.  Every file carries the SHA-256 of its contents (header
    and arrays), checked before anything in it is used: a torn, truncated, corrupted or foreign
    file is reported (a warning), rebuilt and overwritten, never trusted.  Nothing is unpickled.

File format (version 1)::

    droplet-relax cache 1\\n
    <sha256 hex of everything after the third line>\\n
    <length in bytes of the JSON header>\\n
    <JSON header: key, doc, arrays (name, dtype, shape, offset, nbytes)><raw array bytes>
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["ENV_CACHE", "cache_root", "cache_enabled", "code_version", "platform_tag", "entry_path",
           "get_or_build", "load_entry", "store_entry", "Unsupported", "STATS"]

log = logging.getLogger(__name__)

ENV_CACHE = "DROPLET_RELAX_CACHE"
_OFF = {"0", "off", "no", "none", "false", "disable", "disabled"}
_MAGIC = b"droplet-relax cache 1\n"
_LOCK_TIMEOUT_S = 900.0

#: counters of this process (for tests and diagnostics): hits, misses, corrupt, stored, store_failed
STATS = {"hits": 0, "misses": 0, "corrupt": 0, "stored": 0, "store_failed": 0}

_ROOT = Path(__file__).resolve().parents[1]
_CODE_DIRS = ("shapes", "relax/mesh")
_memo: dict = {}


class Unsupported(TypeError):
    """A value that this cache cannot store exactly (the result is then returned uncached)."""


# --------------------------------------------------------------------------- where and what

def cache_root() -> Path | None:
    """The cache folder (``$DROPLET_RELAX_CACHE`` or the user cache folder), or None when turned off."""
    v = os.environ.get(ENV_CACHE)
    if v is not None and v.strip():
        if v.strip().lower() in _OFF:
            return None
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or ""
    base = Path(base).expanduser() if base.strip() else Path.home() / ".cache"
    return base / "droplet-relax"


def cache_enabled() -> bool:
    return cache_root() is not None


def code_version() -> str:
    """SHA-256 (hex, 16 digits) of the source of the mesh-building code (``shapes/``, ``relax/mesh/``)."""
    if "code" not in _memo:
        h = hashlib.sha256()
        for d in _CODE_DIRS:
            for p in sorted((_ROOT / d).glob("*.py")):
                h.update(p.relative_to(_ROOT).as_posix().encode() + b"\0")
                h.update(p.read_bytes())
                h.update(b"\0")
        _memo["code"] = h.hexdigest()[:16]
    return _memo["code"]


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _package_stamp(name: str) -> str:
    """Path, size and mtime of a package's ``__init__.py``: changes on any reinstall, costs one stat
    (cheaper than reading the version through ``importlib.metadata``)."""
    import importlib.util

    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.origin:
        return f"{name}:absent"
    try:
        st = os.stat(spec.origin)
    except OSError:
        return f"{name}:{spec.origin}"
    return f"{name}:{spec.origin}:{st.st_size}:{st.st_mtime_ns}"


def platform_tag() -> str:
    """What the numbers of a build may depend on besides the code: interpreter, libraries, CPU."""
    if "platform" not in _memo:
        parts = [f"python{sys.version_info[0]}.{sys.version_info[1]}", f"numpy{np.__version__}",
                 platform.machine(), _cpu_model()]
        parts += [_package_stamp(n) for n in ("scipy", "numba", "llvmlite")]
        _memo["platform"] = " | ".join(parts)
    return _memo["platform"]


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def entry_path(label: str, key: dict, root: Path | None = None) -> tuple[Path, dict] | None:
    """``(file, full key)`` of a cache entry, or None when the cache is off.

    ``label`` names the file for people (``icosahedron-2562``); ``key`` is the JSON-able
    description of the result, completed here with the code version and the platform.
    """
    root = cache_root() if root is None else Path(root)
    if root is None:
        return None
    full = {"format": 1, **key, "code": code_version(), "platform": platform_tag()}
    digest = hashlib.sha256(_canonical(full).encode()).hexdigest()[:24]
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
    return root / "templates" / f"{safe}-{digest}.cache", full


# --------------------------------------------------------------------------- exact JSON for meta data

def encode(x):
    """JSON-able form of ``x`` that :func:`decode` turns back into an equal object of the same types
    (tuples, numpy scalars and non-finite floats included); :class:`Unsupported` otherwise."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, int) and type(x) is int:
        return x
    if type(x) is float:
        return x
    if isinstance(x, np.generic) and x.dtype.kind in "biuf":
        return {"__np__": x.dtype.str, "v": x.item()}
    if isinstance(x, tuple):
        return {"__tuple__": [encode(v) for v in x]}
    if isinstance(x, list):
        return [encode(v) for v in x]
    if isinstance(x, dict):
        if not all(type(k) is str for k in x) or "__np__" in x or "__tuple__" in x:
            raise Unsupported("dict keys must be plain strings (and not the cache's tags)")
        return {k: encode(v) for k, v in x.items()}
    raise Unsupported(f"cannot store a {type(x).__name__} exactly")


def decode(x):
    if isinstance(x, list):
        return [decode(v) for v in x]
    if isinstance(x, dict):
        if "__np__" in x:
            return np.dtype(x["__np__"]).type(x["v"])
        if "__tuple__" in x:
            return tuple(decode(v) for v in x["__tuple__"])
        return {k: decode(v) for k, v in x.items()}
    return x


# --------------------------------------------------------------------------- files

class _Corrupt(ValueError):
    pass


def _serialise(key: dict, arrays: dict, doc: dict) -> bytes:
    index, chunks, offset = [], [], 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        if a.dtype.kind not in "biuf" or a.dtype.hasobject:
            raise Unsupported(f"array {name!r} has dtype {a.dtype}")
        raw = a.tobytes()
        index.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "offset": offset,
                      "nbytes": len(raw)})
        chunks.append(raw)
        offset += len(raw)
    header = json.dumps({"key": key, "doc": encode(doc), "arrays": index}, allow_nan=True).encode()
    body = header + b"".join(chunks)
    digest = hashlib.sha256(body).hexdigest().encode()
    return _MAGIC + digest + b"\n" + str(len(header)).encode() + b"\n" + body


def _deserialise(data: bytes, key: dict):
    if not data.startswith(_MAGIC):
        raise _Corrupt("not a cache file of this format")
    rest = data[len(_MAGIC):]
    try:
        digest, hlen, body = rest.split(b"\n", 2)
        hlen = int(hlen)
    except ValueError:
        raise _Corrupt("truncated header") from None
    if hashlib.sha256(body).hexdigest().encode() != digest:
        raise _Corrupt("content hash mismatch (torn, truncated or corrupted file)")
    try:
        header = json.loads(body[:hlen].decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _Corrupt(f"unreadable header ({exc})") from None
    if header.get("key") != json.loads(_canonical(key)):
        raise _Corrupt("the file holds a different entry (key mismatch)")
    payload = memoryview(body)[hlen:]
    arrays = {}
    for e in header["arrays"]:
        dt = np.dtype(e["dtype"])
        n = int(np.prod(e["shape"], dtype=np.int64))
        if e["offset"] + e["nbytes"] > len(payload) or n * dt.itemsize != e["nbytes"]:
            raise _Corrupt(f"array {e['name']!r} does not fit the file")
        a = np.frombuffer(payload, dtype=dt, count=n, offset=e["offset"]).reshape(e["shape"]).copy()
        arrays[e["name"]] = a
    return arrays, decode(header["doc"])


def load_entry(path: Path, key: dict):
    """``(arrays, doc)`` from ``path`` when it is a valid entry for ``key``; None when absent.

    Raises
    ------
    ValueError
        The file exists but is not a valid entry (its reason in the message).
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return None
    try:
        return _deserialise(data, key)
    except _Corrupt:
        raise
    except Exception as exc:  # anything odd in a file we did not expect: not trusted
        raise _Corrupt(f"unreadable ({type(exc).__name__}: {exc})") from None


def store_entry(path: Path, key: dict, arrays: dict, doc: dict) -> Path:
    """Write an entry atomically: a temporary file in the same folder, then ``os.replace``."""
    data = _serialise(key, arrays, doc)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


@contextlib.contextmanager
def _locked(path: Path):
    """Hold an advisory lock on ``<path>.lock`` while building (best effort: no lock, no wait)."""
    try:
        import fcntl
    except ImportError:               # not POSIX: parallel builds just both build
        yield False
        return
    lock = path.parent / f".{path.name}.lock"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(lock, "a+b")
    except OSError:
        yield False
        return
    got = False
    try:
        deadline = time.monotonic() + _LOCK_TIMEOUT_S
        while True:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                got = True
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    log.warning("template cache: %s stayed locked for %.0f s; building without it",
                                lock, _LOCK_TIMEOUT_S)
                    break
                time.sleep(0.05)
            except OSError:           # file systems without locks
                break
        yield got
    finally:
        if got:
            with contextlib.suppress(OSError):
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()


def _stamp(path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _try_load(path, key, unpack):
    try:
        found = load_entry(path, key)
    except ValueError as exc:
        STATS["corrupt"] += 1
        log.warning("template cache: ignoring %s: %s; rebuilding it", path, exc)
        return None
    if found is None:
        return None
    try:
        obj = unpack(*found)
    except Exception as exc:
        STATS["corrupt"] += 1
        log.warning("template cache: ignoring %s: cannot rebuild the result from it (%s); rebuilding it",
                    path, exc)
        return None
    STATS["hits"] += 1
    log.debug("template cache: loaded %s", path)
    return obj


def get_or_build(label: str, key: dict, build, pack, unpack, enabled=None):
    """The result described by ``key``: from the cache when a valid entry exists, else ``build()``.

    Parameters
    ----------
    label : str
        Readable start of the file name.
    key : dict
        JSON-able description of everything the result depends on besides the code and platform.
    build : callable () -> obj
    pack : callable obj -> (arrays: dict of str -> ndarray, doc: dict)
        May raise :class:`Unsupported` (the result is then returned without being stored).
    unpack : callable (arrays, doc) -> obj
        Must give an object equal to the one packed.
    enabled : bool, optional
        False skips the cache; None (default) follows ``$DROPLET_RELAX_CACHE``.
    """
    where = None if enabled is False else entry_path(label, key)
    if where is None:
        return build()
    path, full = where
    seen = _stamp(path)
    obj = _try_load(path, full, unpack) if seen is not None else None
    if obj is not None:
        return obj
    with _locked(path):
        if _stamp(path) not in (None, seen):       # another process wrote it while we waited
            obj = _try_load(path, full, unpack)
            if obj is not None:
                return obj
        STATS["misses"] += 1
        t0 = time.perf_counter()
        obj = build()
        seconds = time.perf_counter() - t0
        try:
            arrays, doc = pack(obj)
            store_entry(path, full, arrays, doc)
            STATS["stored"] += 1
            log.info("template cache: built %s in %.1f s, stored in %s", label, seconds, path.parent)
        except (Unsupported, OSError) as exc:
            STATS["store_failed"] += 1
            log.warning("template cache: built %s but could not store it: %s", label, exc)
    return obj
