#!/usr/bin/env python
"""Critical droplet sizes for faceting and flattening versus Υ (paper Fig. 3): ``droplet-relax critical-sizes``.

The options and the code are in :mod:`relax.cli.critical_sizes`; ``--help`` lists them.
"""
from relax.cli.critical_sizes import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
