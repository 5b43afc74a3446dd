"""Layer 0: the triangle mesh and everything computed from it alone.

- :mod:`.base` — :class:`Mesh` (validated ``vertices (n, 3) float64``, ``faces (m, 3) int64``),
  orientation, signed volume
- :mod:`.topology` — :class:`~.topology.Topology`: edges, edge-face wings, face adjacency and
  vertex rings of a face array, each computed once
- :mod:`.geometry` — numba kernels: normals, areas, cotangents, curvatures; the volume
  (``enclosed_volume``, compiled; :mod:`.measures` has its plain-numpy twin), ``equivalent_radius`` R = (3V / 4 pi)^(1/3), ``normalise_to_unit_radius``
  and ``as_arrays``, the one coercion of the kernels' inputs
- :mod:`.defects` — :class:`Defects` (disclination positions and charges) and their files
- :mod:`.quality` — triangle-quality statistics (one function, one set of keys)
- :mod:`.remesh` — mesh upkeep during a relaxation (flips, splits, collapses, smoothing)
- :mod:`.descriptors` — shape descriptors and the shape classes of a relaxed mesh
"""
from .base import Mesh, MeshError, orient_outward, signed_volume, unique_edges, validate_closed_surface

__all__ = ["Mesh", "MeshError", "validate_closed_surface", "orient_outward", "unique_edges", "signed_volume"]
