#!/usr/bin/env python
"""The sphere's first critical tension over sizes, and the relaxed Fig. 3: ``droplet-relax cooling``.

The options and the code are in :mod:`relax.cli.cooling`; ``--help`` lists them.
"""
from relax.cli.cooling import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
