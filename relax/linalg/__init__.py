"""Layer 0: generic sparse linear algebra (nothing here knows about meshes or physics).

- :mod:`.sparse` — compiled kernels on blocks of right-hand sides: ``L D L^T`` sweeps
  (:func:`ldl_solve`), symmetric SpMV (:func:`spmv`), CG preconditioned by a nearby factor
  (:func:`pcg`)
- :mod:`.ordering` — :func:`nested_dissection_order`, a geometric fill-reducing order (two leaf sizes
  from one dissection: :func:`nested_dissection_orders`)
- :mod:`.factor` — :class:`SPDFactor`, the ``L D L^T`` factor of an SPD matrix in a given order
  (SuperLU without pivoting) with compiled solves; :func:`spd_factor_pair` (two, side by side on two
  threads); :func:`natural_superlu`, :func:`ldl_arrays`
"""
from .factor import SPDFactor, ldl_arrays, natural_superlu, spd_factor_pair
from .ordering import nested_dissection_order, nested_dissection_orders
from .sparse import ldl_solve, pcg, sorted_diagonal_first, spmv

__all__ = ["SPDFactor", "spd_factor_pair", "natural_superlu", "ldl_arrays", "nested_dissection_order",
           "nested_dissection_orders", "ldl_solve", "spmv", "pcg", "sorted_diagonal_first"]
