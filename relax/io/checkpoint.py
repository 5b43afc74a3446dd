"""Checkpoints of a relaxation: one ``.npz`` written atomically, read back exactly.

A relaxation state (:meth:`relax.optimize.relaxation.Relaxation.state`) is
``{"arrays": {name: ndarray}, "meta": {JSON-able}, "stretching": {name: ndarray} or None}``.
The file holds the arrays as they are (bit for bit), the stretching solver's
arrays under ``stretch_``, and the metadata with a fingerprint of the run as
JSON bytes.  It is written to a temporary file in the same folder, flushed,
fsynced and renamed over the old checkpoint, so a crash leaves either the
old or the new file, never a torn one.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .meshio_io import to_json

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint"]


class CheckpointError(ValueError):
    """A checkpoint that does not belong to this run."""


def save_checkpoint(path, state, fingerprint):
    """Write ``state`` to ``path`` atomically, tagged with ``fingerprint``."""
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
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path, fingerprint):
    """Read a checkpoint; refuse one made for a different run (fingerprint)."""
    path = Path(path)
    with np.load(path) as z:
        meta = json.loads(bytes(z["meta_json"]).decode())
        if meta.pop("fingerprint", None) != fingerprint:
            raise CheckpointError(f"checkpoint {path} is from a different mesh or parameters; refusing to resume")
        arrays = {k[2:]: z[k] for k in z.files if k.startswith("a_")}
        stretch = {k[8:]: z[k] for k in z.files if k.startswith("stretch_")}
    return {"arrays": arrays, "meta": meta, "stretching": stretch or None}
