"""Layer 3: free-shape relaxation.

- :mod:`.lbfgs` — a small serialisable (projected) L-BFGS
- :mod:`.minimize` — the volume-exact objective, the relax loop and its statuses
"""
from .minimize import STATUSES, CoarseStart, RelaxOptions, RelaxResult, WarmStart, coarse_to_fine, relax_droplet, \
    relax_from, subdivide_result, subdivided_modes
from .objective import DropletObjective, evaluate_terms

__all__ = ["RelaxOptions", "DropletObjective", "RelaxResult", "WarmStart", "relax_droplet", "relax_from", "STATUSES",
           "evaluate_terms", "coarse_to_fine", "CoarseStart", "subdivide_result", "subdivided_modes"]
