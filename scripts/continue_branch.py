#!/usr/bin/env python
"""Follow a branch of certified minima in one parameter (the cooling path): ``droplet-relax continue``.

The options and the code are in :mod:`relax.cli.continuation`; ``--help`` lists them.
"""
from relax.cli.continuation import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
