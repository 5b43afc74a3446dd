"""Free-shape relaxation of a droplet to a certified local minimum.

The droplet (a closed mesh at R = 1, with its defects on fixed vertices)
minimises

    E = E_W − r E_H + (Γ E_C + Υ E_S) r² + Π E_G r⁴

(E_H signed) at fixed volume, pressed against a flat top wall, over the
normal displacements ``u`` of a base mesh (:class:`~relax.optimize.objective.DropletObjective`).

The run
-------
1. **Preconditioned L-BFGS** on ``u``, with the H² metric
   (:class:`~relax.optimize.metric.BendingMetric`) as initial inverse Hessian:
   the iteration count does not grow with the resolution.  Steps stay in the
   constraint space S (linearised volume, no rigid motion; the exact volume
   is restored by the objective's scaling).
2. **Newton finish** once the force density is below ``newton_switch`` or
   the line search stops finding lower energies (near a minimum the energy
   change of a step is at rounding level while the gradient is not yet
   small): trust-region truncated Newton (:mod:`relax.optimize.newton`) on
   central-difference Hessian–vector products, preconditioned by the metric.
   A Newton step is accepted when the energy falls, or when it stays within
   rounding (``energy_noise``) and the force density falls.
3. **Certificate** at a stationary point (force density ≤ ``gtol``), after
   re-basing there so that the displacements are along the shape's own
   normals: the lowest eigenvalues of the volume-constrained Hessian in the
   area metric (:mod:`relax.optimize.stability`); the geometric part of the
   Hessian is assembled sparse (:mod:`relax.optimize.hessian`), stretching is
   applied matrix-free.
4. **Saddle escape**: when ``λ_min < −eig_margin`` the shape steps along that
   mode (both signs tried, the lower energy kept), the saddle is recorded
   and the relaxation goes on.

**Resolution** (``refine``, on by default).  The start mesh is refined until it
resolves the start shape; at every check (every ``check_every`` iterations and
at every stationary point, before it is certified) the largest per-edge
``|H| × edge`` (:func:`relax.mesh.refine.resolution_metric`) is held to
``target`` and the edges near the defect cores to ``core_edge`` core radii:
where they are exceeded the mesh is refined there (coarsened where flat), the
sinks are re-snapped and the run goes on (a new segment).  So no status is
decided on a mesh that does not resolve the shape; a run whose shape needs more
than ``max_vertices`` ends ``under_resolved``.  A change of the shape's class
(:func:`relax.mesh.descriptors.classify_shape`: sphere-like, icosahedral,
platelet, other) is an event, recorded in ``transitions``; the run goes on to
its own end (``check_family`` stops it there instead, ``left_family``).

The mesh (connectivity and tangential positions) is fixed between upkeeps:
one objective per mesh, whose energy only falls.  **Re-basing** (new base
positions = the current shape, new normals, when ``max|u|`` exceeds
``rebase``, and before a certificate) moves no vertex and changes no energy.
**Mesh upkeep** (:func:`relax.mesh.remesh.upkeep`) runs only when the
smallest angle falls below ``upkeep_min_angle`` or a triangle folds (with
refinement on, it first collapses the crowded edges,
:func:`relax.mesh.refine.collapse_crowded`); it changes the energy, and each
upkeep's change is recorded.  ``max_upkeeps`` bounds the mesh events
(upkeeps, refinements during the run) that bring no progress.  No upkeep
follows a certificate.

Force density: ``max_i |(Π_S^T ∂F/∂u)_i| / a`` over the vertices free to
move, with ``a`` the initial mean vertex area (units κ/R³): the normal force
per area after the pressure (the volume multiplier), net force and net torque
are removed.

Statuses (:data:`STATUSES`)
---------------------------
- ``minimum``: force density ≤ gtol on a fixed mesh and ``λ_min > eig_margin``;
- ``saddle``: stationary with ``λ_min < −eig_margin``, escape off or exhausted;
- ``marginal``: stationary, ``|λ_min| ≤ eig_margin`` (neither certified);
- ``stationary``: stationary, the certificate switched off;
- ``stalled``: the energy stopped falling (Newton cannot lower it or the
  force density) with the force density above gtol;
- ``iteration_cap``; ``left_family`` (the class changed, with ``check_family``);
  ``unbounded`` (area beyond ``runaway_area`` × the sphere's on a resolved mesh:
  the runaway of SPEC section 5); ``mesh_failure`` (folds or degenerate
  triangles that refinement and upkeep cannot repair); ``under_resolved`` (the
  shape needs more than ``max_vertices``); ``interrupted`` (a callback asked to
  stop; resumable).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..energy.total import Parameters
from ..mesh import geometry as geo
from ..options.relaxer import RelaxOptions
from .objective import record
from .relaxation import END_STATUS, Relaxation, energy_noise  # noqa: F401  (energy_noise: public since 0.2)
from .stability import one_blas_thread

__all__ = ["RelaxOptions", "RelaxResult", "WarmStart", "relax_droplet", "relax_from", "STATUSES"]

STATUSES = ("minimum", "saddle", "marginal", "stationary", "stalled", "iteration_cap", "left_family",
            "unbounded", "mesh_failure", "under_resolved", "interrupted")
assert set(END_STATUS.values()) == set(STATUSES)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """Factorisations of a finished relaxation that a next one on the same mesh can reuse.

    Attributes
    ----------
    faces : (m, 3) int64
        The mesh they belong to.
    defect_vertices : (k,) int64 or None
    defects : relax.mesh.defects.Defects or None
    stress_solver : relax.stress.StressSolver or None
        Its kept factor and initial guesses (reused exactly: the solver iterates to its
        tolerance from them).
    metric_order : (n,) int64
        The metric's elimination order (the metric itself depends on the parameters and is
        refactorised).
    colouring : tuple or None
        The Hessian assembly's colouring of the mesh.
    modes : (n, k) float64 or None
        The last certificate's eigenvectors (normal displacements): the next run's eigensolver
        starts its block from them, so a nearby state is certified in a few iterations.
    """

    faces: np.ndarray
    defect_vertices: np.ndarray | None
    defects: object
    stress_solver: object
    metric_order: np.ndarray
    colouring: tuple | None
    modes: np.ndarray | None = None

    def fits(self, faces, defect_vertices, defects):
        """Whether this belongs to the same mesh and defects."""
        if self.faces.shape != faces.shape or not np.array_equal(self.faces, faces):
            return False
        if (self.defect_vertices is None) != (defect_vertices is None):
            return False
        if defect_vertices is not None and not np.array_equal(self.defect_vertices, defect_vertices):
            return False
        return self.defects is defects


@dataclass
class RelaxResult:
    """Outcome of :func:`relax_droplet` (scipy-like plus the droplet's record).

    Attributes
    ----------
    x : (n, 3) float64
        Final physical vertex positions (volume exact).
    faces : (m, 3) int64
    defect_vertices : (k,) int64 or None
    fun : float
        Final total energy E.
    jac : (n,) float64
        Final gradient ∂F/∂u (normal displacements).
    nit : int
        L-BFGS iterations plus Newton steps.
    nfev : int
        Objective evaluations (every one: line searches, Hessian–vector products).
    success : bool
        True for ``minimum``.
    status : str
        One of :data:`STATUSES`.
    message : str
    initial, final : dict
        Every term (raw, R = 1), total energy, Phi*, descriptors, family.
    gnorm : float
        Final force density (κ/R³).
    volume_error : float
        ``|V/V0 − 1|`` of ``x``.
    seconds : float
    stability : dict or None
        The last certificate (:func:`relax.optimize.stability.certificate`).
    saddles : list of dict
        Saddles met: ``iteration, energy, lambda, l`` (and whether the escape worked).
    upkeep : dict
        ``count``, ``energy_change`` (sum), ``records`` (iteration, energy before/after,
        flips, splits, collapses, min angle), and totals.
    work : dict
        ``lbfgs_iterations, newton_steps, newton_rejected, hessian_vector_products
        {newton, eigen}, hessian_assembly_calls, rebases, segments``.
    history : list of dict
        Per iteration: ``iteration, energy, gnorm, kind, segment``.
    stress : relax.stress.StressResult or None
        The stress solution of the final shape (the one ``final["E_S"]`` comes from), for output fields.
    warm : WarmStart or None
        The final mesh's factorisations, for :func:`relax_from` (a next relaxation on this mesh).
    transitions : list of dict
        Changes of the shape's class: ``iteration, from, to, energy, H_edge``.
    refinements : list of dict
        Refinements of the mesh (at the start and during the run): ``iteration, reason,
        vertices_before, vertices_after, H_edge_before, H_edge_after, splits, collapses,
        energy_before, energy_after``.
    resolution : dict
        At the end: ``H_edge`` (largest per-edge ``|H| x edge``), ``cores_resolved``, ``target``
        and ``resolved`` (both met).
    modes : tuple or None
        ``(vectors (n, k) float64, normals (n, 3) float64)``: the last certificate's eigenvectors
        (normal displacements along ``normals``, M-normalised, lowest first), when the final mesh is
        the certified one; None otherwise.
    """

    x: np.ndarray
    faces: np.ndarray
    defect_vertices: np.ndarray | None
    fun: float
    jac: np.ndarray
    nit: int
    nfev: int
    success: bool
    status: str
    message: str
    initial: dict
    final: dict
    gnorm: float
    volume_error: float
    seconds: float
    stability: dict | None = None
    saddles: list = field(default_factory=list)
    upkeep: dict = field(default_factory=dict)
    work: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    stress: object = None
    warm: WarmStart | None = None
    transitions: list = field(default_factory=list)
    refinements: list = field(default_factory=list)
    resolution: dict = field(default_factory=dict)
    modes: tuple | None = None


def relax_droplet(vertices, faces, defects, defect_vertices, params: Parameters, options=None,
                  *, state=None, callback=None, phi=None, warm=None, modes=None, metric=None):
    """Relax a droplet to a certified local minimum (or a named status); see the module docstring.

    Parameters
    ----------
    vertices : (n, 3) float64
        Initial positions at R = 1 (the initial volume is held).
    faces : (m, 3) int64
    defects : Defects or None
    defect_vertices : (k,) int64 or None
    params : Parameters
    options : RelaxOptions
    state : dict, optional
        A checkpoint from ``info["checkpoint"]()`` of an earlier run, to resume
        exactly where it stopped.
    callback : callable, optional
        ``callback(info) -> bool`` after every unit of work; ``info`` has
        ``iteration, energy, gnorm, seconds, status, phase`` and the callables
        ``checkpoint()`` and ``physical()``, and ``faces`` and ``defect_vertices``.  Returning True
        stops the run with status ``interrupted``.
    phi : float, optional
        Fixed screening flux (default: the optimal one at every shape).
    warm : WarmStart, optional
        Factorisations of an earlier run on the same mesh (``RelaxResult.warm``), reused
        when ``faces`` and the defects match (else ignored).
    modes : (n, j) float64, optional
        Start vectors (normal displacements) for the eigensolver of the first certificates on the
        start mesh, e.g. a coarse level's block carried onto its subdivision
        (:func:`subdivided_modes`); ignored once the mesh changes, and by a ``warm`` start with
        modes of its own.
    metric : BendingMetric, optional
        The start's metric made ahead, its factorisation under way on the side threads
        (:attr:`CoarseStart.metric`); used when it is the one the start would make (its base, mesh, normals
        and parameters: :meth:`~relax.optimize.metric.BendingMetric.fits`), else ignored.

    Returns
    -------
    RelaxResult

    Notes
    -----
    BLAS runs on one thread for the whole run (threadpoolctl, as a sweep's workers do by their
    environment): the relaxer's dense products are tall and thin, where a second BLAS thread gains
    little, and OpenBLAS's waiting threads took the cores that the parallel kernels and the side
    threads need (coarse to fine from 642, r 0.5, Γ 3: 2.91 → 2.56 s at 40,962 vertices, 11.7 →
    9.8 s at 163,842, whole processes).  The previous limit is restored at the end.

    Examples
    --------
    The icosahedron template relaxes into the sphere at r = 0.5, Γ = 3 (no stretching);
    the sphere's exact energy there is 8π − 8π + 3π = 3π ≈ 9.42, and its lowest eigenvalue
    19 (SPEC section 6):

    >>> from shapes.templates import make_template
    >>> from relax.energy.total import Parameters
    >>> t = make_template("icosahedron", n_vertices=642)
    >>> v, f, defects, dv = t.arrays()
    >>> res = relax_droplet(v, f, defects, dv, Parameters(0.5, 3.0, 0.0, 0.0))
    >>> res.status, res.final["family"]
    ('minimum', 'sphere-like')
    >>> round(res.fun, 1), round(res.stability["lambda_min"])
    (9.4, 18)
    """
    with one_blas_thread():
        return _relax_droplet(vertices, faces, defects, defect_vertices, params, options, state, callback, phi, warm,
                              modes, metric)


def _relax_droplet(vertices, faces, defects, defect_vertices, params, options, state, callback, phi, warm, modes,
                   metric=None):
    """The body of :func:`relax_droplet` (same arguments), inside its one-BLAS-thread context."""
    options = RelaxOptions() if options is None else options
    t0 = time.perf_counter()
    run = Relaxation(defects, params, options, phi=phi)
    if state is None:
        run.start(vertices, faces, defect_vertices, warm=warm, modes=modes, metric=metric)
    else:
        run.restore(state)

    def elapsed():
        return run.seconds0 + time.perf_counter() - t0

    status, message = None, ""
    while status is None:
        event = run.step()
        if event is not None and event.terminal:
            status, message = END_STATUS[event.kind], event.message
        if callback is not None:
            info = {"iteration": run.ctl.nit, "energy": run.lstate.f, "gnorm": run.gnorm(), "seconds": elapsed(),
                    "status": status, "phase": run.ctl.phase, "checkpoint": lambda: run.state(elapsed()),
                    "physical": run.physical, "faces": run.faces, "defect_vertices": run.dv}
            if callback(info) and status is None:
                status, message = END_STATUS["stop_requested"], "stopped by request; resume from the checkpoint"
    return _result(run, status, message, elapsed())


def _result(run, status, message, seconds):
    P = run.physical()
    kept = {}
    perm = run.record_perm()
    stress = run.obj.stress_at(P)
    if stress is None:
        stress = run.record_stress(P)      # solved ahead, while the certificate ran (Upsilon 0)
    final = record(P, run.faces, run.defects, run.dv, run.params, run.z_wall, keep=kept, perm=perm,
                   stress=stress, descriptors=run.descriptors(P))
    upk = {"count": len(run.upkeeps), "energy_change": float(sum(r["energy_change"] for r in run.upkeeps)),
           "flips": sum(r["flips"] for r in run.upkeeps), "splits": sum(r["splits"] for r in run.upkeeps),
           "collapses": sum(r["collapses"] for r in run.upkeeps),
           "crowded": sum(r.get("crowded", 0) for r in run.upkeeps), "unproductive": run.unproductive_mesh_events(),
           "records": list(run.upkeeps)}
    modes = run.modes if run.modes is not None and len(run.modes[0]) == len(P) else None
    warm = WarmStart(faces=run.faces, defect_vertices=run.dv, defects=run.defects, stress_solver=run.obj.stress_solver,
                     metric_order=run._order, colouring=run._colouring,
                     modes=run.block if run.block is not None and len(run.block) == len(P) else None)
    h, cores = run.resolution(P)
    resolution = {"H_edge": float(h), "cores_resolved": bool(cores), "target": run.opt.target,
                  "resolved": bool(h <= run.opt.target and cores)}
    return RelaxResult(
        x=P, faces=run.faces, defect_vertices=run.dv, fun=final["E"], jac=np.asarray(run.lstate.g),
        nit=run.ctl.nit, nfev=run.work.nfev, success=status == "minimum", status=status, message=message,
        initial=run.initial, final=final, gnorm=run.gnorm(),
        volume_error=abs(geo.enclosed_volume(P, run.faces) / run.V0 - 1.0), seconds=seconds,
        stability=run.stability, saddles=list(run.saddles), upkeep=upk, work=run.work.report(),
        history=list(run.history), stress=kept.get("stress"), warm=warm, transitions=list(run.transitions),
        refinements=list(run.refinements), resolution=resolution,
        modes=modes)


def relax_from(previous, params: Parameters, options=None, *, vertices=None, callback=None, phi=None):
    """Relax again from an earlier result, under new parameters: the corrector of a continuation.

    Starts at ``vertices`` (default the earlier final shape; e.g. a predictor's guess on the
    same mesh, at the same volume) with the earlier run's faces and defect vertices, reusing
    its stress factorisation, metric order and Hessian colouring (``previous.warm``).

    Parameters
    ----------
    previous : RelaxResult
    params : Parameters
    options : RelaxOptions, optional
    vertices : (n, 3) float64, optional
    callback, phi
        As in :func:`relax_droplet`.

    Returns
    -------
    RelaxResult

    Examples
    --------
    >>> from shapes.templates import make_template
    >>> from relax.energy.total import Parameters
    >>> v, f, defects, dv = make_template("sphere", n_vertices=642).arrays()
    >>> a = relax_droplet(v, f, defects, dv, Parameters(0.5, 3.0, 0.0, 0.0))
    >>> b = relax_from(a, Parameters(0.5, 2.9, 0.0, 0.0))
    >>> b.status, round(b.fun - a.fun, 2)          # ΔE = ΔΓ r² E_C = -0.1 x 0.25 x 4π
    ('minimum', -0.31)
    """
    X = previous.x if vertices is None else vertices
    return relax_droplet(X, previous.faces, previous.warm.defects, previous.defect_vertices, params, options,
                         callback=callback, phi=phi, warm=previous.warm)


def subdivide_result(res, defects, options=None, *, wall=False):
    """A relaxed shape subdivided once: ``(vertices, faces, defect_vertices)`` of the next level.

    Every triangle becomes four (:func:`relax.mesh.refine.uniform_refine`, surface-following new
    points, the volume restored exactly); defects keep their vertices and the sinks are re-snapped
    (``options.resnap_sinks``).  ``wall``: the top wall at the shape's highest point holds its
    contact line (Π > 0).
    """
    from ..mesh.defects import resnap_sinks
    from ..mesh.refine import uniform_refine

    o = RelaxOptions() if options is None else options
    ur = uniform_refine(res.x, res.faces, res.defect_vertices, wall_z=float(res.x[:, 2].max()) if wall else None)
    dv = ur.protected
    if o.resnap_sinks and defects is not None and dv is not None:
        dv = resnap_sinks(defects, ur.vertices, ur.faces, dv)
    return ur.vertices, ur.faces, dv


def subdivided_modes(res):
    """The last certificate's block of ``res`` carried onto its :func:`subdivide_result` mesh.

    Linear interpolation (:func:`relax.mesh.refine.prolong_uniform`): a start for the fine level's
    eigensolver (``relax_droplet(..., modes=...)``), which then needs a few iterations where a random
    start needs tens.  None when ``res`` has no block on its final mesh.
    """
    from ..mesh.refine import prolong_uniform

    w = getattr(res, "warm", None)
    if w is None or w.modes is None or len(w.modes) != len(res.x):
        return None
    return prolong_uniform(w.modes, res.faces)


@dataclass
class CoarseStart:
    """The start of a coarse-to-fine relaxation's last level (:func:`coarse_to_fine`).

    vertices : (n, 3) float64, faces : (m, 3) int64, defect_vertices : (k,) int64 or None
        The last coarse level's shape subdivided: the fine level's start.
    levels : list of dict
        Per coarse level: ``vertices, status, iterations, E, gnorm, seconds``.
    result : RelaxResult
        The last coarse level's result.
    stopped : bool
        A coarse level did not end stationary (its ``result`` is then the run's outcome).
    modes : (n, b) float64 or None
        The first level's certificate block carried onto the fine start mesh (linear interpolation
        at each subdivision): the start of the fine level's eigensolver (``relax_droplet(...,
        modes=...)``); None without a certificate, or when a level's upkeep changed its mesh.
    metric : BendingMetric or None
        The fine start's metric, made as soon as the last level is subdivided so that its elimination order
        and factorisation run on the side threads while the caller records the coarse levels and writes its
        first frame (``relax_droplet(..., metric=...)``: 0.1-0.2 s of the fine level's wait at 40,962
        vertices); None when the process may not use side threads.
    """

    vertices: np.ndarray
    faces: np.ndarray
    defect_vertices: np.ndarray | None
    levels: list
    result: RelaxResult
    stopped: bool = False
    modes: np.ndarray | None = None
    metric: object = None


def coarse_to_fine(vertices, faces, defects, defect_vertices, params: Parameters, options=None, *, levels):
    """Relax, subdivide, relax ... ``levels`` times: the start of a fine relaxation (Surface Evolver's practice).

    Each coarse level is relaxed on its own uniform mesh (``refine`` off: a coarse level only
    carries the shape to the next), then subdivided (:func:`subdivide_result`).  The fine level,
    ``4^levels`` times the triangles, is the caller's :func:`relax_droplet`: its iterations are the
    few a nearly relaxed shape needs, and its certificate is the run's.

    The coarse levels are not certified, except the first when ``options.certify`` is on: its
    certificate (without an escape: a saddle is left to the fine level) costs little on the coarsest
    mesh, and its block, carried onto the fine mesh (:attr:`CoarseStart.modes`), starts the fine
    level's eigensolver, which is then tested from its first iteration (at 40,962 vertices, 3
    iterations and 49 Hessian products instead of 5 and 73 from a random block).  A level ends
    ``stationary`` (``minimum``, ``saddle`` or ``marginal`` for the certified one) or stops the
    run.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    defects, defect_vertices, params, options
        As in :func:`relax_droplet`.
    levels : int
        Subdivisions (>= 1): the fine level has ``4^levels (n - 2) + 2`` vertices.

    Returns
    -------
    CoarseStart

    Examples
    --------
    >>> from shapes.templates import make_template
    >>> from relax.energy.total import Parameters
    >>> v, f, d, dv = make_template("icosahedron", n_vertices=642).arrays()
    >>> p = Parameters(0.5, 3.0, 0.0, 0.0)
    >>> start = coarse_to_fine(v, f, d, dv, p, levels=1)
    >>> len(start.vertices), start.levels[0]["status"]
    (2562, 'minimum')
    >>> relax_droplet(start.vertices, start.faces, d, start.defect_vertices, p).status
    'minimum'
    """
    if int(levels) != levels or levels < 1:
        raise ValueError(f"levels must be a whole number >= 1, got {levels!r}")
    from ..mesh.refine import prolong_uniform

    o = RelaxOptions() if options is None else options
    coarse = replace(o, certify=False, refine=False)
    first = replace(coarse, certify=o.certify, escape=False)
    V, F, dv = vertices, faces, defect_vertices
    recs = []
    modes = on = None     # the first level's block, and the faces it lives on
    # without stretching (Υ 0) a coarse level needs no stress solve: its records' E_S is not wanted
    d = defects if params.upsilon > 0 else None
    for level in range(int(levels)):
        res = relax_droplet(V, F, d, dv, params, first if level == 0 else coarse)
        recs.append({"vertices": int(len(V)), "status": res.status, "iterations": int(res.nit), "E": float(res.fun),
                     "gnorm": float(res.gnorm), "seconds": float(res.seconds)})
        if res.status not in ("stationary", "minimum", "saddle", "marginal"):
            return CoarseStart(res.x, res.faces, res.defect_vertices, recs, res, stopped=True)
        if level == 0 and res.warm is not None and res.warm.modes is not None and len(res.warm.modes) == len(res.x):
            modes, on = res.warm.modes, res.faces
        if modes is not None:      # onto the subdivision of the level's mesh (if no upkeep changed it)
            modes = prolong_uniform(modes, res.faces) if np.array_equal(on, res.faces) else None
        V, F, dv = subdivide_result(res, defects, o, wall=params.pi > 0)
        on = F
    return CoarseStart(V, F, dv, recs, res, modes=modes, metric=_metric_ahead(V, F, dv, defects, params, o))


def _metric_ahead(vertices, faces, defect_vertices, defects, params, options):
    """The BendingMetric a relaxation started at ``vertices`` makes first (the relaxer's: the base's unit
    normals, the wall and the stretching of ``params``), its order and factorisation started on the side
    threads; None where the process may not use them (a sweep worker), off the main thread, or when the
    start will be refined first (its mesh is then another: :meth:`Relaxation.resolves`)."""
    from ..linalg.factor import side_threads_here
    from ..mesh import geometry as geo
    from .metric import BendingMetric
    from .objective import uses_stress

    if not side_threads_here():
        return None
    if options.refine:
        probe = Relaxation(defects, params, options)
        probe.dv = None if defect_vertices is None else np.asarray(defect_vertices, np.int64)
        if not probe.resolves(vertices, faces, probe.dv)[0]:
            return None
    X = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    return BendingMetric(X, f, geo.vertex_normals(X, f), params, wall=params.pi > 0,
                         stretching=uses_stress(params, defects), background=True)
