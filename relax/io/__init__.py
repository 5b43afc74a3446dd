"""Layer 1: reading and writing meshes and results (:mod:`.meshio_io`), series of shapes (:mod:`.series`),
checkpoints (:mod:`.checkpoint`), frozen dataclasses as strict JSON (:mod:`.records`)."""
from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .meshio_io import (MeshError, atomic_write_text, read_mesh, read_pvd, read_vtu, to_json, write_json, write_pvd,
                        write_vtu)

__all__ = ["save_checkpoint", "load_checkpoint", "CheckpointError", "read_mesh", "write_vtu", "read_vtu", "write_pvd", "read_pvd", "atomic_write_text", "write_json", "to_json", "MeshError"]
