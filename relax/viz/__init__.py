"""Layer 5: pictures.

- :mod:`.plots` — matplotlib figures (phase diagram, critical sizes, Delta-gamma)
- :mod:`.render` — pyvista off-screen renders of fields on surfaces
- :mod:`.fields` — per-vertex fields (H, K, sigma, ...) for renders and VTU files
"""
