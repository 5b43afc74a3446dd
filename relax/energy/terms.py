"""The names of the five energy terms and of the two E_H conventions (no numerics, nothing to import).

Kept apart from :mod:`relax.energy.total` so that the energy tables and the phase algebra can
name the terms without loading the compiled kernels.
"""
from __future__ import annotations

__all__ = ["TERMS", "CONVENTIONS"]

#: Term names, in the order of the columns of :attr:`relax.tables.EnergyTable.values`.
TERMS: tuple[str, ...] = ("E_W", "E_H", "E_C", "E_S", "E_G")

#: E_H as the signed sum 4 sum H A (the energy's own) or the paper's unsigned 4 sum |H| A.
CONVENTIONS = ("signed", "paper")
