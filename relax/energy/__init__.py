"""One module per energy term, each with its value and its gradient; ``total`` sums them.

- :mod:`.willmore` — E_W = 2 int H^2 dA
- :mod:`.spontaneous` — E_H = 4 int H dA (signed, or the paper's unsigned sum)
- :mod:`.capillary` — E_C = area
- :mod:`.stretching` — E_S = 1/2 int sigma^2 dA (through :mod:`relax.stress`)
- :mod:`.buoyancy` — E_G = int (z_wall - z) dV
- :mod:`.volume` — the enclosed volume (the constraint)
- :mod:`.fused` — all geometric terms in one pass (speed; tested against the above)
- :mod:`.total` — E(r; Gamma, Upsilon, Pi) and the five numbers of a mesh at R = 1
- :mod:`.terms` — the names TERMS and CONVENTIONS (light: the tables and phase algebra use them)
"""
