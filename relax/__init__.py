"""droplet-relax: faceting and flattening of emulsion droplets with a frozen crystalline interface.

Subpackages and modules (data flows one way):
shapes (templates, defect layouts) -> relax.mesh / relax.defects -> relax.energy (terms) and
relax.stress -> relax.minimize (relaxation) -> relax.io / relax.render;
energy tables (relax.tables, relax.table1) -> relax.phase / relax.fit -> relax.plots.
"""
__version__ = "0.1.0"
