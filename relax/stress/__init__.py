"""Layer 1: the in-plane stress sigma of the crystalline interface.

- :mod:`.poisson` — the problem (``lap sigma = eta - K``, Phi*, E_S, the adjoint gradient),
  :class:`StressSolver` (factorisation reuse, checkpoint state) and :func:`solve_stress`
- :mod:`.laplacian` — the pinned cotangent stiffness matrix in its fixed sparsity pattern
- :mod:`.charges` — the defect charges per vertex (point and Gaussian cores), input checks
- :mod:`.adjoint` — the derivatives of the geometric quantities for the gradient of E_S
- :mod:`.joint` — sigma and its adjoint in one preconditioned CG iteration (the reuse path)
- :mod:`.result` — :class:`StressResult`, :class:`StressError`

The generic sparse linear algebra it runs on (LDL^T solves, SpMV, PCG, the nested-dissection
order, the SPD factor) is :mod:`relax.linalg`.
"""
from .charges import charge_density
from .poisson import StressSolver, solve_stress
from .result import StressError, StressResult

__all__ = ["StressResult", "StressSolver", "StressError", "charge_density", "solve_stress"]
