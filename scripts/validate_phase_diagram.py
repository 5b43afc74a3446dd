#!/usr/bin/env python
"""Relax all three templates on an (r, Gamma) grid and compare with the fixed-template diagram:
``droplet-relax sweep``.

The options and the code are in :mod:`relax.cli.sweep`; ``--help`` lists them.
"""
from relax.cli.sweep import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
