"""Names shared by the energy, its tables and the phase algebra (no imports: cheap to load).

``relax.energy.total`` and ``relax.tables`` take them from here, so the phase scripts, which
need the names but none of the kernels, do not load numba.
"""
from __future__ import annotations

__all__ = ["TERMS", "CONVENTIONS"]

#: Term names, in the order of the columns of :attr:`relax.tables.EnergyTable.values`.
TERMS: tuple[str, ...] = ("E_W", "E_H", "E_C", "E_S", "E_G")

#: Accepted E_H conventions: ``"signed"`` (4 sum H A, consistent with the gradient; the default)
#: and ``"paper"`` (4 sum |H| A, the unsigned sum that reproduces Table 1's E_H row).
CONVENTIONS: tuple[str, ...] = ("signed", "paper")
