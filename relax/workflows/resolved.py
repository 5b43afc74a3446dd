"""Resolved, certified minima: a resolution study of one template at one material point.

One template at one material point (r, Γ, Υ, Π) becomes one row of numbers that can be
trusted, or a named reason why not:

1. **coarse level**: the template at ``vertices`` relaxed (:func:`relax.optimize.relax_droplet`)
   with the relaxer's resolution kept within a quarter of the vertex budget: the relaxer refines
   its mesh where the per-edge ``|H| × edge`` exceeds its ``target`` or a defect core is coarser
   than ``core_edge`` (from the start on), re-snaps the sinks after each refinement, follows a
   change of the shape's class, and decides no status on a mesh that does not resolve the shape;
2. **fine level**: the coarse minimum subdivided once (1 → 4 triangles, every edge halves,
   :func:`relax.mesh.refine.uniform_refine`; defects keep their vertices, sinks re-snapped) and
   relaxed again within the budget (continuation: Surface Evolver's practice);
3. **the resolution study**: the energy is extrapolated from the two levels with the convergence
   order of the shape family (:data:`ORDERS`), ``E_ext = E_f + (E_f − E_c) / ((h_c/h_f)^p − 1)``,
   and ``E_error = |E_ext − E_f|`` is its error bar (the correction itself: the fine value's error
   estimate, larger than the extrapolated value's).  The fine level is a uniform subdivision of
   the adaptive coarse one, so ``h_c / h_f = 2`` everywhere; when the fine level had to refine
   again (its shape moved on), the ratio no longer holds: ``E_error = |E_f − E_c|`` and the flag
   ``fine_level_refined``.

Statuses of a row: the relaxer's (:data:`relax.optimize.STATUSES`) of the level that ended the
study (``under_resolved``: the shape needs more than the level's budget; a coarse minimum whose
fine level would exceed the budget is ``under_resolved`` too).  A ``minimum`` row has
``λ_min > 0`` and ``H_edge ≤ target`` at both levels; ``flags`` names a class that differs between
the levels (``class_changed``); a row whose fine level is not a minimum while the coarse one was
takes the fine status and the flag ``lambda_sign_changed`` (a saddle) or ``fine_level_<status>``.
``class`` is the class of the last level's shape, ``transitions`` the changes of class the
relaxation went through (from the template's).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import replace

from ..energy.total import TERMS, Parameters
from ..mesh.defects import resnap_sinks
from ..optimize import RelaxOptions, relax_droplet, subdivide_result, subdivided_modes
from ..options.resolve import ResolveOptions

__all__ = ["ResolveOptions", "ORDERS", "resolved_minimum", "extrapolate", "resnap_sinks", "ROW_KEYS"]

log = logging.getLogger(__name__)

#: convergence order of the relaxed energy per shape family: 2 for the sphere-like family
#: (tests/test_resolved.py), assumed the same for the others (every term converges at second order on
#: the sphere, tests/test_energy_terms.py); a row whose two levels disagree in class or in the sign of
#: lambda_min is flagged.
ORDERS = {"sphere-like": 2.0, "icosahedral": 2.0, "platelet": 2.0, "other": 2.0}

#: the keys of a row (besides the five terms, fine level)
ROW_KEYS = ("status", "lambda_min", "E_relaxed", "E_relaxed_fine", "E_extrapolated", "E_error", "vertices",
            "vertices_fine", "H_edge", "class", "flags", "order", "iterations", "iterations_fine", "seconds",
            "message", "transitions")


def extrapolate(E_coarse, E_fine, h_coarse, h_fine, order):
    """Richardson: ``(E_ext, |E_ext − E_fine|)`` from two levels of mesh size ``h``."""
    ratio = (h_coarse / h_fine) ** order
    if not ratio > 1.0 + 1e-9:
        return float(E_fine), float("nan")
    ext = E_fine + (E_fine - E_coarse) / (ratio - 1.0)
    return float(ext), float(abs(ext - E_fine))


def _mean_edge(V, F):
    import numpy as np

    return float(np.mean(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1)))


def _terms(res):
    out = {k: float(res.final[k]) for k in TERMS}
    out["E"] = float(res.final["E"])
    return out


def _transitions(*results):
    return [dict(t, level=i) for i, r in enumerate(results) if r is not None for t in r.transitions]


def _level_row(rc, template_record):
    """The row of a study that ends at its coarse level."""
    return {"status": rc.status, "lambda_min": _lmin(rc), "E_relaxed": float(rc.fun), "E_relaxed_fine": math.nan,
            "E_extrapolated": math.nan, "E_error": math.nan, "vertices": len(rc.x), "vertices_fine": 0,
            "H_edge": float(rc.resolution.get("H_edge", math.nan)), "class": rc.final["family"], "flags": "",
            "order": math.nan, "iterations": rc.nit, "iterations_fine": 0, "message": rc.message,
            "terms": _terms(rc), "descriptors": rc.final["descriptors"], "stability": rc.stability,
            "saddles": len(rc.saddles), "fixed": template_record, "result": rc, "transitions": _transitions(rc)}


def resolved_minimum(template, params: Parameters, options: ResolveOptions | None = None,
                     relax_options: RelaxOptions | None = None):
    """The resolved, certified minimum of a template at one material point (module docstring).

    Parameters
    ----------
    template : {"sphere", "icosahedron", "platelet"}
    params : Parameters
    options : ResolveOptions
    relax_options : RelaxOptions
        Its ``max_vertices`` is replaced by the level's budget (a quarter of ``options.max_vertices``
        at the coarse level, all of it at the fine one; a coarse level that runs away may refine up to
        all of it, ``runaway_vertices``).

    Returns
    -------
    row : dict
        :data:`ROW_KEYS`, plus ``terms`` (fine level, or coarse when there is no fine level),
        ``descriptors`` and ``stability`` of the last level, ``fixed`` (the template unrelaxed, at
        the resolution the relaxer started from: every term, ``E``, ``Phi``, ``descriptors``,
        ``family``) and ``result`` (the last :class:`relax.optimize.RelaxResult`, for writing its mesh).

    Examples
    --------
    The sphere at r = 0.5, Γ = 3 (no stretching): both levels are certified minima and the
    extrapolated energy is the continuum sphere's 3π ≈ 9.4248 to a few parts in 10⁵:

    >>> from relax.energy.total import Parameters
    >>> row = resolved_minimum("sphere", Parameters(0.5, 3.0, 0.0, 0.0),
    ...                        ResolveOptions(vertices=642, max_vertices=2562))
    >>> row["status"], row["class"], row["vertices"], row["vertices_fine"]
    ('minimum', 'sphere-like', 642, 2562)
    >>> round(row["E_extrapolated"], 3), row["E_error"] < 0.05
    (9.425, True)
    """
    from shapes.templates import make_template

    o = options or ResolveOptions()
    ro = relax_options or RelaxOptions()
    t0 = time.perf_counter()
    tpl = make_template(template, n_vertices=o.vertices, core=o.core)
    defects = tpl.defects
    wall = params.pi > 0
    budget_c = o.max_vertices // 4 if o.fine else o.max_vertices
    # a runaway needs no fine level: the coarse level may resolve it with the whole budget
    rc = relax_droplet(tpl.mesh.vertices, tpl.mesh.faces, defects, tpl.defect_vertices, params,
                       replace(ro, max_vertices=max(budget_c, o.vertices),
                               runaway_vertices=o.max_vertices if o.fine else 0, regrade=ro.regrade or o.fine))
    row = _level_row(rc, rc.initial)
    if rc.status == "minimum" and o.fine and 4 * len(rc.x) - 6 > o.max_vertices:
        row["status"] = "under_resolved"
        row["message"] = (f"a minimum at {len(rc.x)} vertices: its fine level, {4 * len(rc.x) - 6} vertices, "
                          f"exceeds the budget of {o.max_vertices}")
    if row["status"] != "minimum" or not o.fine:
        row["seconds"] = time.perf_counter() - t0
        return row
    V, F, dv_fine = subdivide_result(rc, defects, ro, wall=wall)
    # a uniform subdivision stays one; with fine_modes the eigensolver starts from the coarse modes carried over
    rf = relax_droplet(V, F, defects, dv_fine, params, replace(ro, max_vertices=o.max_vertices, regrade=False),
                       modes=subdivided_modes(rc) if o.fine_modes else None)
    _fine_row(row, rc, rf)
    row["seconds"] = time.perf_counter() - t0
    return row


def _fine_row(row, rc, rf):
    """Complete a coarse row with its fine level and the extrapolation."""
    flags = []
    if rf.final["family"] != rc.final["family"]:
        flags.append("class_changed")
    refined = rf.work.get("refinements", 0) > 0
    if refined:
        flags.append("fine_level_refined")
    row.update(status=rf.status, lambda_min=_lmin(rf), E_relaxed_fine=float(rf.fun), vertices_fine=len(rf.x),
               H_edge=float(rf.resolution.get("H_edge", math.nan)), iterations_fine=rf.nit, message=rf.message,
               terms=_terms(rf), descriptors=rf.final["descriptors"], stability=rf.stability,
               saddles=row["saddles"] + len(rf.saddles), result=rf, transitions=_transitions(rc, rf))
    row["class"] = rf.final["family"]
    if rf.status != "minimum":
        flags.append("lambda_sign_changed" if rf.status in ("saddle", "left_family", "unbounded") and rf.saddles
                     else "fine_level_" + rf.status)
    else:
        p = ORDERS.get(rf.final["family"], 2.0)
        ext, err = extrapolate(rc.fun, rf.fun, _mean_edge(rc.x, rc.faces), _mean_edge(rf.x, rf.faces), p)
        if refined:
            ext, err = float(rf.fun), float(abs(rf.fun - rc.fun))
        row.update(E_extrapolated=ext, E_error=err, order=p)
    row["flags"] = ";".join(flags)


def _lmin(res):
    return float(res.stability["lambda_min"]) if res.stability else math.nan
