"""Resolved, certified minima: coarse-to-fine continuation, adaptive refinement, a resolution study.

One template at one material point (r, Γ, Υ, Π) becomes one row of numbers
that can be trusted, or a named reason why not:

1. **coarse level**: the template at ``vertices`` relaxed to a certified
   minimum (:func:`relax.optimize.relax_droplet`); while the minimum has a
   feature narrower than two edges (``H_edge`` > ``target``, per edge:
   ``max(|H_i|, |H_j|) × |x_i − x_j|``, :func:`relax.mesh.refine.resolution_metric`)
   the mesh is refined where it is (:func:`relax.mesh.refine.refine_adaptive`)
   and relaxed again, within a quarter of the vertex budget;
2. **fine level**: the coarse minimum subdivided once (1 → 4 triangles, h
   halves, :func:`relax.mesh.refine.uniform_refine`; defects keep their
   vertices) and relaxed again (continuation: Surface Evolver's practice),
   adaptively refined within the budget when needed;
3. **the resolution study**: the energy is extrapolated from the two levels
   with the convergence order measured for the shape family
   (:data:`ORDERS`), ``E_ext = E_f + (E_f − E_c) / ((h_c/h_f)^p − 1)``, and
   ``E_error = |E_ext − E_f|`` is its error bar (the correction itself: the
   fine value's error estimate, larger than the extrapolated value's).

Sinks.  The screening sinks (charge-free points at the faces' centres,
``q = 0`` in :class:`relax.mesh.defects.Defects`) are snapped to the nearest
template vertex at the coarse level, up to about half an edge (0.08 R at
642 vertices) from where the model puts them.  Carried to the finer levels
on that vertex, the error stays and the resolution study converges to
another problem: on the sphere at r = 1, Γ = 0.02, Υ = 4 the chain 642 ->
2562 -> 10242 gives E_S = 0.0098, 0.0072, 0.0068 against 0.0100, 0.0044,
0.0031 (0.0028 at 40,962) for templates built at each resolution, and the
relaxed energy rises with refinement, above the fixed template.  So after
every refinement each sink is re-snapped to the vertex nearest its nominal
direction from the volume centroid (``ResolveOptions.resnap_sinks``; the
disclinations stay on their vertices): the same chain then gives E_S =
0.0098, 0.0037, 0.0029.

Statuses of a row: the relaxer's (:data:`relax.optimize.STATUSES`) of the
level that ended the study, or ``under_resolved`` (a minimum whose H_edge
stays above the target within the vertex budget: never reported as a
minimum).  A ``minimum`` row has ``λ_min > 0`` and ``H_edge ≤ target`` at
both levels; ``flags`` names a class that differs between the levels
(``class_changed``) — a row whose fine level is not a minimum while the
coarse one was (the sign of ``λ_min`` changed) takes the fine status and the
flag ``lambda_sign_changed``.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..energy.total import TERMS, Parameters
from ..mesh.refine import refine_adaptive, resolution_metric, uniform_refine
from ..optimize import RelaxOptions, relax_droplet
from ..options.resolve import ResolveOptions

__all__ = ["ResolveOptions", "ORDERS", "resolved_minimum", "extrapolate", "resnap_sinks", "ROW_KEYS"]

log = logging.getLogger(__name__)

#: convergence order of the relaxed energy per shape family.  Measured for the sphere-like family
#: (tests/test_resolved.py: errors against 3 pi of the relaxed sphere and icosahedron at r 0.5,
#: Gamma 3 fall with order 1.99 from 642 to 2,562 vertices, 2.0 to 40,962).  The icosahedral and
#: platelet families have no minimum with a known energy; their order is assumed to be the same 2
#: (every term converges at second order on the sphere, tests/test_energy_terms.py), and a row whose two levels disagree in class or in the sign of lambda_min is flagged.
ORDERS = {"sphere-like": 2.0, "icosahedral": 2.0, "platelet": 2.0, "other": 2.0}

#: the keys of a row (besides the five terms, fine level)
ROW_KEYS = ("status", "lambda_min", "E_relaxed", "E_relaxed_fine", "E_extrapolated", "E_error", "vertices",
            "vertices_fine", "H_edge", "class", "flags", "order", "iterations", "iterations_fine", "seconds",
            "message")


def extrapolate(E_coarse, E_fine, h_coarse, h_fine, order):
    """Richardson: ``(E_ext, |E_ext − E_fine|)`` from two levels of mesh size ``h``."""
    ratio = (h_coarse / h_fine) ** order
    if not ratio > 1.0 + 1e-9:
        return float(E_fine), float("nan")
    ext = E_fine + (E_fine - E_coarse) / (ratio - 1.0)
    return float(ext), float(abs(ext - E_fine))


def resnap_sinks(defects, vertices, faces, defect_vertices):
    """Defect vertices with every sink (``q == 0``) moved to the vertex nearest its nominal direction.

    Directions are taken from the volume centroid of the mesh.  Disclinations keep their vertices;
    if a sink would land on a vertex that another defect holds, the input is returned unchanged.
    """
    from ..mesh.defects import snap_to_vertices

    dv = np.asarray(defect_vertices, dtype=np.int64)
    sinks = np.flatnonzero(np.asarray(defects.q) == 0)
    if sinks.size == 0:
        return dv
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    tv = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    centre = (tv @ (a + b + c)) / (4.0 * tv.sum())
    out = dv.copy()
    out[sinks] = snap_to_vertices(np.asarray(defects.positions)[sinks], V, center=centre)
    if len(np.unique(out)) < len(out):
        log.warning("re-snapping the sinks would put two defects on one vertex; sinks left where they were")
        return dv
    return out


def _mean_edge(V, F):
    return float(np.mean(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1)))


@dataclass
class _Level:
    res: object
    h_edge: float
    n_vertices: int
    refinements: int = 0
    iterations: int = 0
    seconds: float = 0.0
    messages: list = field(default_factory=list)
    initial: dict | None = None     # the record of the level's starting mesh, unrelaxed


def _relax_level(V, F, dv, defects, params, ropts, budget, target, passes, wall, resnap=False):
    """Relax, and refine-and-relax while a minimum is under-resolved (within ``budget`` vertices)."""
    res = relax_droplet(V, F, defects, dv, params, ropts)
    lv = _Level(res, resolution_metric(res.x, res.faces).H_edge_local, len(res.x), initial=res.initial)
    lv.iterations, lv.seconds = res.nit, res.seconds
    for _ in range(passes):
        if res.status != "minimum" or lv.h_edge <= target:
            break
        if len(res.x) >= budget:
            break
        rr = refine_adaptive(res.x, res.faces, res.defect_vertices, target=target, max_vertices=budget,
                             wall_z=float(res.x[:, 2].max()) if wall else None)
        if rr.n_split == 0:
            lv.messages.append(rr.message)
            break
        lv.refinements += 1
        dv_new = resnap_sinks(defects, rr.vertices, rr.faces, rr.protected) if resnap else rr.protected
        res = relax_droplet(rr.vertices, rr.faces, defects, dv_new, params, ropts)
        lv.res, lv.h_edge, lv.n_vertices = res, resolution_metric(res.x, res.faces).H_edge_local, len(res.x)
        lv.iterations += res.nit
        lv.seconds += res.seconds
    return lv


def _terms(res):
    out = {k: float(res.final[k]) for k in TERMS}
    out["E"] = float(res.final["E"])
    return out


def resolved_minimum(template, params: Parameters, options: ResolveOptions | None = None,
                     relax_options: RelaxOptions | None = None):
    """The resolved, certified minimum of a template at one material point (module docstring).

    Parameters
    ----------
    template : {"sphere", "icosahedron", "platelet"}
    params : Parameters
    options : ResolveOptions
    relax_options : RelaxOptions

    Returns
    -------
    row : dict
        :data:`ROW_KEYS`, plus ``terms`` (fine level, or coarse when there is no fine level),
        ``descriptors`` and ``stability`` of the last level, ``fixed`` (the template at the
        coarse resolution, unrelaxed: every term, ``E``, ``Phi``, ``descriptors``, ``family``)
        and ``result`` (the last :class:`relax.optimize.RelaxResult`, for writing its mesh).
    """
    from shapes.templates import make_template

    o = options or ResolveOptions()
    ro = relax_options or RelaxOptions()
    t0 = time.perf_counter()
    tpl = make_template(template, n_vertices=o.vertices, core=o.core)
    defects = tpl.defects
    wall = params.pi > 0
    budget_c = o.max_vertices // 4 if o.fine else o.max_vertices
    c = _relax_level(np.array(tpl.mesh.vertices), np.array(tpl.mesh.faces), np.array(tpl.defect_vertices),
                     defects, params, ro, budget_c, o.target, o.refine_passes, wall, o.resnap_sinks)
    rc = c.res
    row = {"status": rc.status, "lambda_min": _lmin(rc), "E_relaxed": float(rc.fun), "E_relaxed_fine": math.nan,
           "E_extrapolated": math.nan, "E_error": math.nan, "vertices": c.n_vertices, "vertices_fine": 0,
           "H_edge": c.h_edge, "class": rc.final["family"], "flags": "", "order": math.nan,
           "iterations": c.iterations, "iterations_fine": 0, "message": rc.message,
           "terms": _terms(rc), "descriptors": rc.final["descriptors"], "stability": rc.stability,
           "saddles": len(rc.saddles), "fixed": c.initial, "result": rc}
    if rc.status == "minimum" and c.h_edge > o.target:
        row["status"] = "under_resolved"
        row["message"] = (f"a minimum with H_edge {c.h_edge:.3g} > {o.target:g} at {c.n_vertices} vertices: a feature "
                          f"is narrower than two edges within the coarse budget of {budget_c} vertices")
    elif rc.status == "minimum" and o.fine and 4 * c.n_vertices - 6 > o.max_vertices:
        # mesh upkeep (splits) grew the coarse level: its resolution study would not fit in the budget
        row["status"] = "under_resolved"
        row["message"] = (f"a minimum at {c.n_vertices} vertices (mesh upkeep grew the coarse level past its "
                          f"budget of {budget_c}): its fine level, {4 * c.n_vertices - 6} vertices, exceeds the "
                          f"budget of {o.max_vertices}")
    if row["status"] != "minimum" or not o.fine:
        row["seconds"] = time.perf_counter() - t0
        return row
    ur = uniform_refine(rc.x, rc.faces, rc.defect_vertices, wall_z=float(rc.x[:, 2].max()) if wall else None)
    dv_fine = resnap_sinks(defects, ur.vertices, ur.faces, ur.protected) if o.resnap_sinks else ur.protected
    f = _relax_level(ur.vertices, ur.faces, dv_fine, defects, params, ro, o.max_vertices, o.target,
                     o.refine_passes, wall, o.resnap_sinks)
    rf = f.res
    flags = []
    if rf.final["family"] != rc.final["family"]:
        flags.append("class_changed")
    row.update(status=rf.status, lambda_min=_lmin(rf), E_relaxed_fine=float(rf.fun), vertices_fine=f.n_vertices,
               H_edge=f.h_edge, iterations_fine=f.iterations, message=rf.message, terms=_terms(rf),
               descriptors=rf.final["descriptors"], stability=rf.stability, saddles=row["saddles"] + len(rf.saddles),
               result=rf)
    row["class"] = rf.final["family"]
    if rf.status == "minimum" and f.h_edge > o.target:
        row["status"] = "under_resolved"
        row["message"] = (f"a minimum with H_edge {f.h_edge:.3g} > {o.target:g} at {f.n_vertices} vertices "
                          f"(budget {o.max_vertices})")
    elif rf.status != "minimum":
        flags.append("lambda_sign_changed" if rf.status in ("saddle", "left_family", "unbounded") and rf.saddles
                     else "fine_level_" + rf.status)
    if row["status"] == "minimum":
        p = ORDERS.get(rf.final["family"], 2.0)
        ext, err = extrapolate(rc.fun, rf.fun, _mean_edge(rc.x, rc.faces), _mean_edge(rf.x, rf.faces), p)
        row.update(E_extrapolated=ext, E_error=err, order=p)
    row["flags"] = ";".join(flags)
    row["seconds"] = time.perf_counter() - t0
    return row


def _lmin(res):
    return float(res.stability["lambda_min"]) if res.stability else math.nan
