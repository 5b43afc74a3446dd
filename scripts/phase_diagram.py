#!/usr/bin/env python
"""Fixed-template (r, Γ) phase diagram of paper Fig. 2d for any energy table: ``droplet-relax phase-diagram``.

The options and the code are in :mod:`relax.cli.phase_diagram`; ``--help`` lists them.
"""
from relax.cli.phase_diagram import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
