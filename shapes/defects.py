"""Defect layouts of the three templates (SPEC.md section 2).

Positions are taken from the *sharp* polyhedron of the template's volume
(R = 1); only their directions from the centre matter, since they are snapped
to the mesh vertex nearest in direction (:func:`relax.mesh.defects.snap_to_vertices`).

| template | disclinations | sinks |
| --- | --- | --- |
| sphere, icosahedron | 12 x (q = 1, q_off = -1) at the icosahedron's vertices | 20 face centroids, q = 0, q_off = +12/20 |
| platelet | 6 x (q = 2, q_off = -1) at the rim corners, mid-plane | 2 hexagon centres, q = 0, q_off = +3 |
"""
from __future__ import annotations

import numpy as np

from relax.mesh.defects import Defects

from .names import DEFAULT_CORE
from .polyhedra import icosahedron, prism_side_for_unit_volume

__all__ = ["DEFAULT_CORE", "icosahedral_defects", "platelet_defects", "defects_for"]

"""Gaussian core size of every charge, in units of R (the authors' value)."""


def icosahedral_defects(core=DEFAULT_CORE):
    """12 fivefold disclinations and 20 screening sinks of the icosahedron.

    Parameters
    ----------
    core : float
        Gaussian core size (units of R), 0 for point charges.

    Returns
    -------
    Defects
        Rows 0-11: vertices of the sharp icosahedron of volume 4 pi / 3 with a
        face normal to +z (:func:`shapes.polyhedra.icosahedron`), ``q = 1``,
        ``q_off = -1``; rows 12-31: its face centroids, ``q = 0``,
        ``q_off = 12 / 20``.
    """
    v, _, cen = icosahedron()
    pos = np.vstack([v, cen])
    q = np.concatenate([np.ones(12), np.zeros(20)])
    q_off = np.concatenate([-np.ones(12), np.full(20, 12.0 / 20.0)])
    return Defects(pos, q, q_off, np.full(32, float(core)),
                   meta={"layout": "icosahedral", "n_disclinations": 12, "n_sinks": 20})


def platelet_defects(aspect=0.1, core=DEFAULT_CORE):
    """Six twofold-deficient disclinations on the rim and two sinks of the platelet.

    Parameters
    ----------
    aspect : float
        ``h / s`` of the sharp hexagonal prism of volume 4 pi / 3 whose
        corners and face centres give the directions.
    core : float

    Returns
    -------
    Defects
        Rows 0-5: rim corners ``(s cos(k pi / 3), s sin(k pi / 3), 0)`` in the
        mid-plane, ``q = 2``, ``q_off = -1``; rows 6-7: the hexagon centres
        ``(0, 0, +-h / 2)``, ``q = 0``, ``q_off = +3``.
    """
    s = prism_side_for_unit_volume(aspect)
    h = aspect * s
    ang = np.arange(6) * np.pi / 3.0
    rim = np.column_stack([s * np.cos(ang), s * np.sin(ang), np.zeros(6)])
    pos = np.vstack([rim, [[0.0, 0.0, h / 2.0], [0.0, 0.0, -h / 2.0]]])
    q = np.concatenate([np.full(6, 2.0), np.zeros(2)])
    q_off = np.concatenate([-np.ones(6), np.full(2, 3.0)])
    return Defects(pos, q, q_off, np.full(8, float(core)),
                   meta={"layout": "platelet", "n_disclinations": 6, "n_sinks": 2, "aspect": float(aspect)})


def defects_for(name, core=DEFAULT_CORE, aspect=0.1):
    """Defect layout of template ``name`` ("sphere", "icosahedron" or "platelet")."""
    if name in ("sphere", "icosahedron"):
        return icosahedral_defects(core)
    if name == "platelet":
        return platelet_defects(aspect, core)
    raise ValueError(f"no defect layout for template {name!r} (use 'sphere', 'icosahedron' or 'platelet')")
