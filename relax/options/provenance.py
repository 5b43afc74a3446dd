"""What a result was computed with: code version, library versions, thread counts.

Run folders (``config.json``), sweep folders (``sweep.json`` and every row's record)
and the main job record :func:`provenance` beside the full options, so a number can
be traced to the code and the machine settings that made it.
"""
from __future__ import annotations

import functools
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["provenance", "code_version", "thread_counts", "LIBRARIES", "THREAD_ENV"]

#: the libraries whose versions are recorded (distribution names)
LIBRARIES = ("numpy", "scipy", "numba", "llvmlite", "trimesh", "meshio", "pyvista", "vtk", "matplotlib")

#: environment variables that set the BLAS / OpenMP / numba thread counts
THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_ROOT = Path(__file__).resolve().parents[2]


@functools.lru_cache(maxsize=1)
def code_version():
    """``{"package": version, "git": commit or None, "dirty": bool or None}`` of this checkout."""
    try:
        pkg = metadata.version("droplet-relax")
    except metadata.PackageNotFoundError:
        pkg = None
    git = dirty = None
    if (_ROOT / ".git").exists():
        try:
            git = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                 timeout=5).stdout.strip() or None
            st = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=5)
            dirty = bool(st.stdout.strip()) if st.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            pass
    return {"package": pkg, "git": git, "dirty": dirty}


def _library_versions():
    out = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def thread_counts():
    """Threads in use: numba's (when numba is loaded), the environment's settings, the cores."""
    out = {"cpu_count": os.cpu_count()}
    nb = sys.modules.get("numba")
    out["numba"] = int(nb.get_num_threads()) if nb is not None else None
    for k in THREAD_ENV:
        out[k] = os.environ.get(k)
    return out


def provenance():
    """Code version, Python, platform, library versions and thread counts, as a JSON-able dict."""
    return {"code": code_version(), "python": platform.python_version(), "platform": platform.platform(),
            "libraries": _library_versions(), "threads": thread_counts()}
