"""Layer 5: pictures.

- :mod:`.plots` — matplotlib figures (phase diagram, critical sizes, Delta-gamma)
- :mod:`.diagrams` — the relaxed phase diagram's figures, from a :class:`relax.phase.relaxed.RelaxedAnalysis`
- :mod:`.render` — off-screen renders of fields on surfaces (VTK, one window reused per process)
- :mod:`.colormaps` — the renders' colour maps as tables (no matplotlib needed)
- :mod:`.fields` — per-vertex fields (H, K, sigma, ...) for renders and VTU files
"""
