#!/usr/bin/env python
"""Δγ(R) = γ_sph-ico − γ_ico-pla in mN/m versus R in µm (paper Fig. 1f): predict, or fit Y and 1/H0: ``droplet-relax delta-gamma``.

The options and the code are in :mod:`relax.cli.delta_gamma`; ``--help`` lists them.
"""
from relax.cli.delta_gamma import main

if __name__ == "__main__":
    from relax.cli import finish

    finish(main(), __file__)
