"""Layer 5: pictures.

- :mod:`.plots` — matplotlib figures (phase diagram, critical sizes, Delta-gamma)
- :mod:`.diagrams` — the relaxed phase diagram's figures, from a :class:`relax.phase.relaxed.RelaxedAnalysis`
- :mod:`.render` — off-screen pictures and movies of fields on surfaces (pyvista, one plotter per process)
- :mod:`.folders` — what ``droplet-relax render PATH`` draws of a run, branch, sweep or mesh file
- :mod:`.gallery` — the relaxed phase diagram drawn with its shapes
- :mod:`.fields` — per-vertex fields (H, K, sigma, ...) for renders and VTU files
"""
