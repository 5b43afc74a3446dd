"""Layer 1: the in-plane stress sigma of the crystalline interface (:mod:`.poisson`).

The Poisson problem on the surface, the defect charges and their cores, Phi*, and the adjoint
that gives the gradient of E_S; the generic sparse kernels it runs on (LDL solve, SpMV and
preconditioned CG on blocks of columns) are in :mod:`.sparse`.
"""
from .poisson import StressError, StressResult, StressSolver, charge_density, nested_dissection_order, solve_stress

__all__ = ["StressResult", "StressSolver", "StressError", "charge_density", "solve_stress", "nested_dissection_order"]
