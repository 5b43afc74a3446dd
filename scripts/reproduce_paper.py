#!/usr/bin/env python
"""Reproduce the paper and test it by free relaxation, every figure and one report.md:
``droplet-relax reproduce``.

    python scripts/reproduce_paper.py --quick --out out/quick     # coarse meshes, small grid: about a minute
    python scripts/reproduce_paper.py --out out/full              # the documented default

The options and the code are in :mod:`relax.cli.reproduce`; ``--help`` lists them.
"""
from relax.cli.reproduce import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
