"""droplet-relax: faceting and flattening of emulsion droplets with a frozen crystalline interface.

Subpackages, in layers (each imports only the layers below it; ``tests/test_layers.py`` checks):

0. relax.mesh (Mesh, Topology, geometry kernels, quality, Defects, remesh, descriptors)
1. relax.io (meshio, VTU/PVD/JSON, atomic writes), relax.stress (sigma, Phi*, adjoint; generic sparse kernels), shapes (templates)
2. relax.energy (one module per term, fused kernel, total), relax.options (the options schema, every options class, provenance)
3. relax.optimize (L-BFGS, the relaxer), relax.tables (energy tables, Table 1)
4. relax.phase (phase algebra, units, the Delta-gamma fit)
5. relax.viz (figures, renders, fields)
6. relax.workflows (one run, the sweep and its report, the main job, Evolver, CLI options)
7. relax.cli (the ``droplet-relax`` command and the mains of ``scripts/``)

This module imports none of them.
"""
__version__ = "0.1.0"
