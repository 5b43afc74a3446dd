"""Checkpoints of a relaxation: ``.npz`` files written atomically, read back exactly, two kept.

A relaxation state (:meth:`relax.optimize.relaxation.Relaxation.state`) is
``{"arrays": {name: ndarray}, "meta": {JSON-able}, "stretching": {name: ndarray} or None}``.
The file holds the arrays as they are (bit for bit), the stretching solver's
arrays under ``stretch_``, and the metadata with a fingerprint of the run as
JSON bytes.  It is written to a temporary file in the same folder, flushed,
fsynced and renamed over the old checkpoint, so a crash leaves either the
old or the new file, never a torn one.  The checkpoint it replaces is kept
beside it (``checkpoint.prev.npz`` for ``checkpoint.npz``):
:func:`load_latest_checkpoint` falls back to it, with a warning, when the
newest one cannot be read (a disk that lost the file's tail, a copy cut short).
"""
from __future__ import annotations

import json
import logging
import os
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .meshio_io import to_json

__all__ = ["CheckpointError", "DamagedCheckpoint", "save_checkpoint", "load_checkpoint", "load_latest_checkpoint",
           "previous_path"]

log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A checkpoint that does not belong to this run."""


class DamagedCheckpoint(CheckpointError):
    """No checkpoint of the run can be read (torn, truncated or corrupt files)."""


def previous_path(path):
    """Where the checkpoint replaced by the newest one is kept: ``name.prev.npz`` beside ``name.npz``."""
    path = Path(path)
    return path.with_name(path.stem + ".prev" + path.suffix)


def save_checkpoint(path, state, fingerprint, keep_previous=True):
    """Write ``state`` to ``path`` atomically, tagged with ``fingerprint``; the file it replaces is kept
    as :func:`previous_path` (``keep_previous``)."""
    path = Path(path)
    arrays = {"a_" + k: np.asarray(v) for k, v in state["arrays"].items()}
    for k, v in (state.get("stretching") or {}).items():
        arrays["stretch_" + k] = np.asarray(v)
    meta = dict(state["meta"])
    meta["fingerprint"] = fingerprint
    arrays["meta_json"] = np.frombuffer(to_json(meta, indent=None).encode(), dtype=np.uint8)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".checkpoint-", suffix=".npz")
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        if keep_previous and path.exists():
            os.replace(path, previous_path(path))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path, fingerprint):
    """Read a checkpoint; refuse one made for a different run (fingerprint).

    Raises
    ------
    CheckpointError
        Another run's checkpoint.
    DamagedCheckpoint
        The file cannot be read (torn, truncated, corrupt).
    """
    path = Path(path)
    try:
        return _read(path, fingerprint)
    except CheckpointError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise DamagedCheckpoint(f"{path}: cannot be read ({type(exc).__name__}: {' '.join(str(exc).split())})") \
            from None


def load_latest_checkpoint(path, fingerprint):
    """The newest readable checkpoint: ``path``, else (one warning logged) :func:`previous_path`.

    Returns
    -------
    state : dict
    used : pathlib.Path
        The file the state came from.

    Raises
    ------
    CheckpointError
        The newest readable checkpoint belongs to another run.
    DamagedCheckpoint
        Neither file can be read (the message names both).
    """
    path = Path(path)
    prev = previous_path(path)
    problems = []
    for p in (path, prev):
        if not p.exists():
            problems.append(f"{p.name}: missing")
            continue
        try:
            state = load_checkpoint(p, fingerprint)
        except DamagedCheckpoint as exc:
            problems.append(str(exc))
            continue
        if problems and p == prev:
            log.warning("%s; resuming from the previous checkpoint %s", problems[0], p.name)
        return state, p
    raise DamagedCheckpoint("no usable checkpoint: " + "; ".join(problems))


def _read(path, fingerprint):
    with np.load(path) as z:
        meta = json.loads(bytes(z["meta_json"]).decode())
        if meta.pop("fingerprint", None) != fingerprint:
            raise CheckpointError(f"checkpoint {path} is from a different mesh or parameters; refusing to resume")
        arrays = {k[2:]: z[k] for k in z.files if k.startswith("a_")}
        stretch = {k[8:]: z[k] for k in z.files if k.startswith("stretch_")}
    return {"arrays": arrays, "meta": meta, "stretching": stretch or None}
