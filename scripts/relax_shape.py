#!/usr/bin/env python
"""Relax a droplet template (or any closed mesh with defects): ``droplet-relax relax``.

The options and the code are in :mod:`relax.cli.relax_shape`; ``--help`` lists them.
"""
from relax.cli.relax_shape import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
