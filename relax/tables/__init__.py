"""Layer 3: energy tables (:mod:`.energy_tables`) and Table 1 computed from meshes (:mod:`.table1`).

The paper's Table 1 is the package data file ``relax/tables/data/table1_paper.json``.
"""
from .energy_tables import SHAPES, TERMS, EnergyTable, TableUnavailableError, load_table, paper_table, table_from_mapping

__all__ = ["SHAPES", "TERMS", "EnergyTable", "TableUnavailableError", "load_table", "table_from_mapping", "paper_table"]
