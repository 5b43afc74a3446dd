"""Table 1 of the paper, computed from our templates or from any mesh.

Rows are plain dicts in the format of ``scripts/table1.py --json``::

    {"E_W": ..., "E_H": ..., "E_C": ..., "E_S": ..., "E_G": ..., "Phi": ..., "vertices": ...,
     "E_H_signed": ..., "E_H_paper": ..., "stats": {...}}

``E_H`` follows the requested convention; both conventions are always given
too.  Energy tables (:mod:`relax.tables`) read this format directly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh import geometry as geo
from ..mesh.base import Mesh
from ..mesh.defects import Defects, read_defects, snap_to_vertices
from ..mesh.quality import mesh_quality
from ..energy.spontaneous import spontaneous_curvature_energy
from ..energy.terms import CONVENTIONS, TERMS
from ..energy.total import energy_terms, normalise_to_unit_radius
from ..io.meshio_io import read_mesh
from shapes.defects import DEFAULT_CORE, icosahedral_defects
from shapes.names import TEMPLATE_NAMES

__all__ = ["table_row", "compute_table", "read_droplet", "MeshDroplet", "mesh_row", "DEFAULT_VERTICES"]

#: Finest default template resolution (Table 1 calibration), see shapes.templates.
DEFAULT_VERTICES = 40962


def table_row(vertices, faces, defects=None, defect_vertices=None, *, convention="signed", phi=None,
              keep_stress=False):
    """All Table 1 numbers of one mesh (scaled to R = 1), both E_H conventions.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    defects : Defects, optional
    defect_vertices : (k,) int64, optional
    convention : {"signed", "paper"}
        Which E_H goes into the ``E_H`` key.
    phi : float, optional
        Screening flux (default optimal).
    keep_stress : bool
        Add the stress solution on the R = 1 mesh under ``stress`` (not JSON-able).

    Returns
    -------
    dict
        ``E_W, E_H, E_C, E_S, E_G`` (dimensionless, R = 1; ``E_S`` NaN without defects), ``E_H`` in
        the requested convention and also as ``E_H_signed``, ``E_H_paper`` and ``E_H_edges`` (4 × the
        exact edge formula ``1/2 sum l theta``); ``Phi`` (the flux used), ``vertices``, ``R_input``
        (the input's equivalent radius) and ``stats`` (:func:`relax.mesh.quality.mesh_quality`).

    Examples
    --------
    The five numbers of the 642-vertex sphere template, in units of π: the continuum sphere has
    E_W = 8π, E_H = 16π, E_C = 4π and E_G = 4π/3 (SPEC section 1); the input's scale does not
    matter (every row is at R = 1):

    >>> import numpy as np
    >>> from shapes.templates import make_template
    >>> v, f, defects, dv = make_template("sphere", n_vertices=642).arrays()
    >>> row = table_row(3.0 * v, f, defects, dv)
    >>> {k: round(row[k] / np.pi, 1) for k in ("E_W", "E_H", "E_C", "E_G")}
    {'E_W': 8.0, 'E_H': 16.0, 'E_C': 4.0, 'E_G': 1.3}
    >>> round(row["R_input"], 6), row["vertices"]
    (3.0, 642)

    Its stretching energy at the optimal screening flux, with the default Gaussian cores: positive
    and small, above Table 1's 0.0028 on this coarse mesh (it converges slowly with the mesh size):

    >>> 0.0 < row["E_S"] < 0.02, round(row["Phi"], 1)
    (True, 0.5)
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown E_H convention {convention!r}; use one of {CONVENTIONS}")
    v1, R = normalise_to_unit_radius(vertices, faces)
    terms = energy_terms(v1, faces, defects, defect_vertices, convention="signed", phi=phi, normalise=False)
    terms["R"] = R
    paper = spontaneous_curvature_energy(v1, faces, convention="paper")
    row = {k: float(terms[k]) for k in TERMS}
    row["E_H_signed"] = row["E_H"]
    row["E_H_paper"] = float(paper)
    row["E_H_edges"] = 4.0 * geo.integrated_mean_curvature_edges(v1, faces)
    if convention == "paper":
        row["E_H"] = row["E_H_paper"]
    row["Phi"] = float(terms["Phi"])
    row["vertices"] = int(len(vertices))
    row["R_input"] = float(terms["R"])
    row["stats"] = mesh_quality(v1, faces)
    if keep_stress:
        row["stress"] = terms["stress"]
    return row


def compute_table(vertices=DEFAULT_VERTICES, convention="signed", core=DEFAULT_CORE, phi=None, keep=False):
    """Table 1 from the three templates at one resolution.

    Parameters
    ----------
    vertices : int
        Template vertex count (see :func:`shapes.templates.make_template`).
    convention : {"signed", "paper"}
    core : float
        Gaussian core size of every defect, units of R (0: point charges).
    keep : bool
        Also keep each template under ``row["template_object"]`` and its stress
        solution under ``row["stress"]`` (for writing fields; not JSON-able).

    Returns
    -------
    dict
        ``{"sphere": row, "icosahedron": row, "platelet": row, "convention": ..., "core": ...}``
        with each row as in :func:`table_row` plus ``template`` (its metadata).
    """
    from shapes.templates import make_template

    out = {}
    for name in TEMPLATE_NAMES:
        t = make_template(name, n_vertices=vertices, core=core)
        row = table_row(*t.arrays(), convention=convention, phi=phi, keep_stress=keep)
        row["template"] = dict(t.meta)
        if keep:
            row["template_object"] = t
        out[name] = row
    out["convention"] = convention
    out["core"] = float(core)
    return out


@dataclass(frozen=True, eq=False)
class MeshDroplet:
    """A droplet read from files (:func:`read_droplet`).

    Attributes
    ----------
    mesh : relax.mesh.Mesh
        As read and validated (``mesh.flipped`` tells whether it was re-oriented).
    vertices : (n, 3) float64
        ``mesh.vertices`` centred at their centroid and scaled to R = 1.
    defects : Defects
    defect_vertices : (k,) int64
        The vertex nearest in direction (from the centre) to each defect, on ``vertices``.
    defects_source : str
        The defect file, or ``"icosahedral layout (default)"``.
    """

    mesh: Mesh
    vertices: np.ndarray
    defects: Defects
    defect_vertices: np.ndarray
    defects_source: str


def read_droplet(mesh_path, defects_path=None, *, core=None) -> MeshDroplet:
    """Read a closed mesh and its defects, scale it to R = 1 and snap the defects to its vertices.

    Parameters
    ----------
    mesh_path : path
        Any closed triangle surface meshio reads.
    defects_path : path, optional
        Defect file (authors' or ours).  Default: the icosahedral layout of
        SPEC.md (12 disclinations + 20 sinks), snapped by direction.
    core : float, optional
        Override every defect's core size (units of R).

    Raises
    ------
    relax.mesh.MeshError, relax.mesh.defects.DefectError, ValueError (a bad ``core``)
    """
    mesh = read_mesh(mesh_path)
    if defects_path is not None:
        defects = read_defects(defects_path)
        source = str(defects_path)
    else:
        defects = icosahedral_defects()
        source = "icosahedral layout (default)"
    if core is not None:
        if not np.isfinite(core) or core < 0:
            raise ValueError(f"core size must be finite and >= 0, got {core}")
        defects = defects.with_core(core)
    v1, _ = normalise_to_unit_radius(mesh.vertices, mesh.faces)
    dv = snap_to_vertices(defects.positions, v1, center=np.zeros(3))
    return MeshDroplet(mesh, v1, defects, dv, source)


def mesh_row(mesh_path, defects_path=None, *, convention="signed", core=None, phi=None):
    """Table 1 numbers of one external mesh.

    Parameters
    ----------
    mesh_path, defects_path, core
        As :func:`read_droplet`.

    Returns
    -------
    row : dict
        As :func:`table_row`, plus ``mesh``, ``defects``, ``flipped``.
    mesh : relax.mesh.Mesh
    defects : Defects
    defect_vertices : (k,) int64
    """
    d = read_droplet(mesh_path, defects_path, core=core)
    row = table_row(np.array(d.mesh.vertices), np.array(d.mesh.faces), d.defects, d.defect_vertices,
                    convention=convention, phi=phi, keep_stress=True)   # writable copies: one numba specialisation
    row.update(mesh=str(mesh_path), defects=d.defects_source, flipped=bool(d.mesh.flipped))
    return row, d.mesh, d.defects, d.defect_vertices
