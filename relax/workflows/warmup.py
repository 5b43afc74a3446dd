"""Compile the relaxer's kernels in a side process while the main job does something else.

On a fresh clone numba compiles every kernel on its first call (``cache=True`` keeps them
for later runs).  The main job computes Table 1 in one process — one core — and only then
starts the sweep, whose workers would compile the relaxer's kernels (the serial energy
pass, the stress solver's iterations, the sparse solves, refinement) before doing any
work.  :func:`start` launches two small sweep tasks (:func:`relax.workflows.sweep.run_task`:
the same code paths, one thread, as a worker) in a separate process at the start of the job,
so that those compilations run on the second core during Table 1; :func:`finish` waits for
it before the sweep starts, and the workers then load the kernels from the cache.  On a
warm cache the side process takes a few seconds of the otherwise idle core.

The warm-up only fills caches: its result is discarded, and a failure of it (logged) costs
nothing but the time it took — the workers compile whatever is missing themselves.

``python -m relax.workflows.warmup '<json list of tasks>'`` is the side process.
"""
from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time

__all__ = ["warmup_tasks", "start", "finish"]

log = logging.getLogger(__name__)


def warmup_tasks(upsilon, pi=0.0, max_vertices=2562, core=None, relax=None):
    """Small tasks that walk the sweep's code paths with the job's stretching and gravity: the
    sphere template at 642 vertices (r 1, Γ 2: a quick minimum, so relaxation, refinement,
    the fine level and the certificate all run) and the platelet (r 3.16, Γ 0.33: it needs
    mesh upkeep — flips, splits, collapses — before it leaves its family)."""
    from ..options import to_mapping
    from ..options.relaxer import RelaxOptions
    from ..options.resolve import ResolveOptions
    from shapes.names import DEFAULT_CORE

    resolve = ResolveOptions(vertices=642, max_vertices=int(min(max_vertices, 2562)),
                             core=float(DEFAULT_CORE if core is None else core))
    opts = to_mapping(relax if relax is not None else RelaxOptions())
    opts["max_iter"] = 300
    base = {"point": -1, "upsilon": float(upsilon), "pi": float(pi), "resolve": to_mapping(resolve), "relax": opts}
    return [dict(base, template="sphere", r=1.0, gamma=2.0), dict(base, template="platelet", r=3.16, gamma=0.33)]


def start(tasks, env=None):
    """Launch the side process on a list of tasks; returns its handle (or None when it cannot start)."""
    from .sweep import SINGLE_THREAD_ENV   # the workers' own settings (run_task sets numba's threads)

    e = dict(os.environ if env is None else env)
    for k in SINGLE_THREAD_ENV:
        e.setdefault(k, "1")
    try:
        proc = subprocess.Popen([sys.executable, "-m", "relax.workflows.warmup", json.dumps(list(tasks))], env=e,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    except OSError as exc:
        log.warning("kernel warm-up not started: %s", exc)
        return None
    return {"proc": proc, "t0": time.perf_counter()}


def finish(handle, timeout=600.0):
    """Wait for the side process; returns ``{"seconds", "waited", "ok"}`` (None if none was started)."""
    if handle is None:
        return None
    proc = handle["proc"]
    t = time.perf_counter()
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    ok = proc.returncode == 0
    if not ok:
        log.warning("kernel warm-up failed (exit %s); the sweep's workers compile instead: %s", proc.returncode,
                    (err or "").strip().splitlines()[-1:] or "")
    return {"seconds": time.perf_counter() - handle["t0"], "waited": time.perf_counter() - t, "ok": ok}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    from .sweep import run_task

    for task in json.loads(argv[0]):
        run_task(task)
    return 0


if __name__ == "__main__":
    sys.exit(main())
