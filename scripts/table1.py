#!/usr/bin/env python
"""Table 1 of the paper from our templates (or one external mesh): ``droplet-relax table1``.

The options and the code are in :mod:`relax.cli.table1`; ``--help`` lists them.
"""
from relax.cli.table1 import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
