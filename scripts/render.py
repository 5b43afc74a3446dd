#!/usr/bin/env python
"""Off-screen pictures of sigma^2 on the three templates (Fig. 2a-c): ``droplet-relax render``.

The options and the code are in :mod:`relax.cli.render`; ``--help`` lists them.
"""
from relax.cli.render import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
