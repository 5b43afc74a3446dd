"""The template names: the row order of every energy table.

Apart from :mod:`.energy_tables` so that :mod:`.table1` (which computes tables) and
:mod:`.energy_tables` (which holds them and calls :mod:`.table1` for ``"computed"``) share it
without importing each other in a circle.
"""
from __future__ import annotations

__all__ = ["SHAPES"]

#: Template names, in the order used for every shape-indexed array.
SHAPES: tuple[str, ...] = ("sphere", "icosahedron", "platelet")
