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

The mesh (connectivity and tangential positions) is fixed between upkeeps:
one objective per mesh, whose energy only falls.  **Re-basing** (new base
positions = the current shape, new normals, when ``max|u|`` exceeds
``rebase``, and before a certificate) moves no vertex and changes no energy.
**Mesh upkeep** (:func:`relax.mesh.remesh.upkeep`) runs only when the
smallest angle falls below ``upkeep_min_angle`` or a triangle folds; it
changes the energy, and each upkeep's change is recorded.  No upkeep follows
a certificate.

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
- ``iteration_cap``, ``left_family`` (:func:`relax.mesh.descriptors.left_family`),
  ``unbounded`` (area beyond ``runaway_area`` × the sphere's: the runaway of
  SPEC section 5), ``mesh_failure`` (folds or degenerate triangles upkeep
  cannot repair), ``interrupted`` (a callback asked to stop; resumable).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..energy.total import Parameters
from ..mesh import geometry as geo
from ..mesh.descriptors import classify_shape, left_family, shape_descriptors
from .hessian import (HessianOperator, MidpointWarmStart, assemble_geometric_hessian, hessian_colouring,
                      hessian_vector_fd)
from .lbfgs import LBFGSOptions, LBFGSState, lbfgs_step, new_state
from .metric import BendingMetric
from .newton import truncated_newton_step
from .objective import DropletObjective, record
from .stability import certificate

__all__ = ["RelaxOptions", "RelaxResult", "relax_droplet", "STATUSES"]

log = logging.getLogger(__name__)

STATUSES = ("minimum", "saddle", "marginal", "stationary", "stalled", "iteration_cap", "left_family",
            "unbounded", "mesh_failure", "interrupted")


@dataclass(frozen=True)
class RelaxOptions:
    """Options of :func:`relax_droplet` (lengths in R, energies in κ).

    Parameters
    ----------
    max_iter : int
        Cap on L-BFGS iterations plus Newton steps.
    gtol : float
        Stationary when the force density (module docstring; κ/R³) is ≤ gtol.
    memory : int
        L-BFGS correction pairs.
    max_step : float
        Largest vertex displacement of one L-BFGS step (R).
    rebase : float
        New base when a displacement exceeds this (R); no energy change.
    newton_switch : float
        Force density below which Newton steps take over.
    newton_max_cg : int
        Conjugate-gradient iterations (Hessian–vector products) per Newton step.
    newton_radius : float
        Initial trust radius, as an RMS displacement (R).
    certify : bool
        Compute the stability certificate at stationary points.
    eigenvalues : int
        Lowest eigenvalues computed and reported.
    eig_tol : float
        Relative residual at which the eigenpairs are converged.
    eig_decide : bool
        Stop the eigensolver as soon as the lowest eigenvalue's sign is decided
        (``|λ_1| > 10 × its residual + eig_margin``); off: every pair to ``eig_tol``.
    eig_maxiter : int
        LOBPCG iterations at most.
    eig_margin : float
        ``minimum`` needs ``λ_min > eig_margin``, ``saddle`` ``λ_min < −eig_margin`` (κ/R⁴).
    central_hv : bool
        Hessian–vector products of the Newton steps and of the stretching part of the
        certificate by central differences of the gradient (two evaluations each); default
        forward differences from the gradient already known at the point (one evaluation,
        O(1e-6) relative).  Against the wall (Π > 0) Newton always uses central products: with
        forward ones one point of the default job's gravity slice (r 8, Γ 0.05, icosahedron)
        stalled on its fine level at force density 0.024, every Newton step rejected down to a
        trust radius of 7e-7 (cause not found; with central products it ends a certified minimum).
    certify_tilt : float
        A stationary point is certified along the base normals when they are within this angle
        (rad) of the shape's own normals, or when no vertex has moved more than 1e-3 edge from the
        base; else the run re-bases first (and Newton polishes on the new base).  The
        eigenvalues move at first order in the tilt (the energy couples normal and tangential
        motions): measured on the sphere at 2,562 vertices, r 3.16, Γ 0.05, Υ 4, a tilt of
        2.6e-3 rad moved a mid-spectrum eigenvalue by 3 %, 2e-4 rad by 0.1 %, λ_min by 1e-4
        (tests/test_stability.py checks the default against a tight re-base).
    escape : bool
        Step off saddles along the negative mode and continue.
    max_escapes : int
    escape_step : float
        Largest vertex displacement of an escape step (R).
    upkeep : bool
        Mesh upkeep when triangles degrade (else a degenerate mesh is a ``mesh_failure``).
    upkeep_min_angle : float
        Degrees; upkeep runs when the smallest angle falls below this, or a triangle folds.
    failure_min_angle : float
        Degrees; a mesh still below this after upkeep is a mesh failure.
    max_upkeeps : int
        More upkeeps than this in one run is a mesh failure (the mesh cannot keep up).
    stall_upkeeps : int
        Upkeeps allowed when Newton stalls with a triangle at a right angle (the mixed Voronoi
        area, hence E, has a kink there, and a minimum of normal motion can sit on it); each moves
        the vertices tangentially off the kink and the run continues.  0: such a run is ``stalled``.
    runaway_area : float
        Area ratio A / 4πR² beyond which the run is ``unbounded``.
    check_family : bool
        Stop with ``left_family`` when the shape leaves its template family.
    check_every : int
        Iterations between checks of shape and mesh (and at every stationary point).
    smoothing_iterations : int
        Tangential smoothing passes of an upkeep.
    """

    max_iter: int = 500
    gtol: float = 1e-6
    memory: int = 12
    max_step: float = 0.1
    rebase: float = 0.2
    newton_switch: float = 1e-2
    newton_max_cg: int = 100
    newton_radius: float = 0.05
    certify: bool = True
    eigenvalues: int = 8
    eig_tol: float = 1e-4
    eig_decide: bool = True
    eig_maxiter: int = 60
    eig_margin: float = 1e-6
    certify_tilt: float = 1e-3
    central_hv: bool = False
    escape: bool = True
    max_escapes: int = 4
    escape_step: float = 0.05
    upkeep: bool = True
    upkeep_min_angle: float = 10.0
    failure_min_angle: float = 1.0
    max_upkeeps: int = 20
    stall_upkeeps: int = 2
    runaway_area: float = 3.5
    check_family: bool = True
    check_every: int = 20
    smoothing_iterations: int = 3

    def __post_init__(self):
        for k in ("max_iter", "memory", "newton_max_cg", "eigenvalues", "check_every", "smoothing_iterations",
                  "max_upkeeps", "eig_maxiter"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"relax option {k} must be a positive integer, got {v!r}")
        if isinstance(self.stall_upkeeps, bool) or not isinstance(self.stall_upkeeps, (int, np.integer)) \
                or self.stall_upkeeps < 0:
            raise ValueError(f"relax option stall_upkeeps must be a non-negative integer, got {self.stall_upkeeps!r}")
        if isinstance(self.max_escapes, bool) or not isinstance(self.max_escapes, (int, np.integer)) \
                or self.max_escapes < 0:
            raise ValueError(f"relax option max_escapes must be an integer >= 0, got {self.max_escapes!r}")
        for k in ("gtol", "max_step", "rebase", "newton_switch", "newton_radius", "eig_tol", "eig_margin",
                  "certify_tilt", "escape_step", "upkeep_min_angle", "failure_min_angle", "runaway_area"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"relax option {k} must be finite and > 0, got {v!r}")
        for k in ("certify", "escape", "upkeep", "check_family", "eig_decide", "central_hv"):
            if not isinstance(getattr(self, k), (bool, np.bool_)):
                raise ValueError(f"relax option {k} must be true or false, got {getattr(self, k)!r}")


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


#: a stall with a triangle this close to a right angle (degrees) is at a kink of the mixed areas
KINK_ANGLE_DEG = 1e-3


def _right_angle_deviation_deg(P, faces):
    """Smallest ``|angle - 90|`` over the corners, degrees."""
    cot = geo.cotangents(P, faces)
    return float(np.degrees(np.min(np.abs(np.arctan(cot)))))


def _min_angle_deg(P, faces):
    cot = geo.cotangents(P, faces)
    if not np.all(np.isfinite(cot)):
        return 0.0
    return float(np.degrees(np.arctan2(1.0, cot.max())))


def _inverted_faces(P, faces):
    """Faces whose normal points against the mean normal of their vertices (folds)."""
    fn = geo.face_normals(P, faces) * geo.face_areas(P, faces)[:, None]
    vn = geo.vertex_normals(P, faces)
    ref = vn[faces].sum(axis=1)
    return int(np.sum(np.einsum("ij,ij->i", fn, ref) <= 0))


def energy_noise(scale):
    """Rounding level of an energy whose terms sum to ``scale`` in absolute value."""
    return 1e-12 * max(1.0, float(scale))


class _Relaxation:
    """The state of one relaxation and its steps (see the module docstring)."""

    def __init__(self, defects, params: Parameters, options: RelaxOptions, phi=None):
        self.defects = defects
        self.params = params
        self.opt = options
        self.phi = phi

    # -- set-up --------------------------------------------------------------
    def start(self, vertices, faces, defect_vertices):
        o = self.opt
        f = np.array(faces, dtype=np.int64)   # own, writable copies (the kernels' one specialisation)
        X = np.array(vertices, dtype=np.float64)
        self.faces = f
        self.dv = None if defect_vertices is None else np.asarray(defect_vertices, np.int64).copy()
        self.V0 = geo.enclosed_volume(X, f)
        self.z_wall = float(X[:, 2].max())
        self.initial = record(X, f, self.defects, self.dv, self.params, self.z_wall)
        self.edge0 = float(np.mean(np.linalg.norm(X[f[:, 0]] - X[f[:, 1]], axis=1)))
        self.area0 = float(self.initial["descriptors"]["area"]) / len(X)
        self.counts = {"lbfgs_iterations": 0, "newton_steps": 0, "newton_rejected": 0, "hv_newton": 0,
                       "hv_eigen": 0, "assembly_calls": 0, "rebases": 0, "segments": 1, "escapes": 0,
                       "nfev": 0, "newton_failures": 0, "last_check": 0}
        self.nit = 0
        self.phase = "lbfgs"
        self.radius = None
        self.history, self.saddles, self.upkeeps = [], [], []
        self.stability = None
        self.status, self.message = None, ""
        self.seconds0 = 0.0
        self._build(X, stress_solver=None)
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.counts["nfev"] += 1

    def _build(self, base, stress_solver=None, stress_state=None):
        """Objective and metric on a new base.

        On the same mesh (a re-base: ``stress_solver`` given) the stress solver, the metric's
        elimination order and the Hessian colouring are kept; after an upkeep they are rebuilt.
        """
        same_mesh = stress_solver is not None or (getattr(self, "_mesh_key", None) is not None
                                                  and self._mesh_key == self.faces.tobytes())
        if not same_mesh:
            self._mesh_key = self.faces.tobytes()
            self._order = None
            self._colouring = None
        self.obj = DropletObjective(base, self.faces, self.defects, self.dv, self.params, self.V0, self.z_wall,
                                    phi=self.phi, stress_state=stress_state, stress_solver=stress_solver)
        self.metric = BendingMetric(self.obj.base, self.faces, self.obj.normals, self.params,
                                    wall=self.obj.wall, stretching=self.obj.use_stress, order=self._order)
        self._order = self.metric.order
        self._metric_free = None

    def lbfgs_options(self):
        return LBFGSOptions(memory=self.opt.memory, gtol=self.opt.gtol, max_iter=self.opt.max_iter,
                            max_step=self.opt.max_step)

    # -- measures ------------------------------------------------------------
    def free_mask(self, u=None, g=None):
        u = self.lstate.x if u is None else u
        g = self.lstate.g if g is None else g
        return self.obj.free_mask(u, g)

    def metric_for(self, free):
        """The metric restricted to the free vertices (refactorised when the held set changes)."""
        if free.all():
            return self.metric
        key = free.tobytes()
        if self._metric_free is None or self._metric_free[0] != key:
            m = BendingMetric(self.obj.base, self.faces, self.obj.normals, self.params, free=free,
                              wall=self.obj.wall, stretching=self.obj.use_stress)
            self._metric_free = (key, m)
        return self._metric_free[1]

    def forces(self, u=None, g=None):
        u = self.lstate.x if u is None else u
        g = self.lstate.g if g is None else g
        free = self.free_mask(u, g)
        return self.metric_for(free).projT(np.where(free, g, 0.0))

    def gnorm(self, u=None, g=None):
        return float(np.max(np.abs(self.forces(u, g))) / self.area0)

    def physical(self):
        return self.obj.physical(self.lstate.x)

    def normal_tilt(self):
        """Largest angle (rad) between the base normals the variables move along and the shape's own."""
        P = self.physical()
        if P is None:
            return np.inf
        c = np.einsum("ij,ij->i", geo.vertex_normals(P, self.faces), self.obj.normals)
        return float(np.arccos(np.clip(c.min(), -1.0, 1.0)))

    def _needs_rebase(self):
        """The base normals are too far from the shape's own to certify along them."""
        return (float(np.max(np.abs(self.lstate.x))) > 1e-3 * self.edge0
                and self.normal_tilt() > self.opt.certify_tilt)

    def noise(self):
        return energy_noise(self.obj.last_scale)

    def _log(self, kind):
        self.history.append({"iteration": self.nit, "energy": float(self.lstate.f), "gnorm": self.gnorm(),
                             "kind": kind, "segment": self.counts["segments"]})

    # -- changes of base and mesh ----------------------------------------------
    def rebase(self):
        P = self.physical()
        self._build(P, stress_solver=self.obj.stress_solver)
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.counts["nfev"] += 1
        self.counts["rebases"] += 1

    def check_shape(self):
        """Runaway, family and mesh health; may end the run or run an upkeep. True if the mesh changed."""
        o = self.opt
        self.counts["last_check"] = self.nit
        P = self.physical()
        if P is None:
            self.status, self.message = "mesh_failure", "volume became non-positive"
            return False
        desc = shape_descriptors(P, self.faces, analysis=False)
        if desc["area_ratio"] > o.runaway_area:
            self.status = "unbounded"
            self.message = (f"area grew to {desc['area_ratio']:.2f} x the sphere's while E kept falling "
                            f"(E = {self.lstate.f:.6g}): runaway, the energy is not bounded below (SPEC section 5)")
            return False
        if o.check_family and left_family(self.initial["descriptors"], desc):
            self.status = "left_family"
            self.message = (f"shape left its template family (relax.mesh.descriptors.left_family): now "
                            f"{classify_shape(shape_descriptors(P, self.faces))} (area ratio {desc['area_ratio']:.3f}, height/width "
                            f"{desc['height_width']:.3f}, asphericity {desc['asphericity']:.3f}, "
                            f"max|H| {desc['max_abs_H']:.2f})")
            return False
        amin = _min_angle_deg(P, self.faces)
        folds = _inverted_faces(P, self.faces)
        if amin >= o.upkeep_min_angle and folds == 0:
            return False
        if not o.upkeep:
            if amin < o.failure_min_angle or folds:
                self.status = "mesh_failure"
                self.message = f"degenerate or folded triangles (min angle {amin:.2f} deg, {folds} folds), upkeep off"
            return False
        if len(self.upkeeps) >= o.max_upkeeps:
            self.status = "mesh_failure"
            self.message = (f"the mesh needed more than {o.max_upkeeps} upkeeps (min angle {amin:.2f} deg, "
                            f"{folds} folds): it cannot follow the shape")
            return False
        return self.mesh_upkeep(P, amin, folds)

    def kink_upkeep(self):
        """On a Newton stall: an upkeep if a triangle sits at a right angle (a kink of E). True if it ran."""
        o = self.opt
        if not o.upkeep or sum(r.get("reason") == "kink" for r in self.upkeeps) >= o.stall_upkeeps \
                or len(self.upkeeps) >= o.max_upkeeps:
            return False
        P = self.physical()
        if P is None:
            return False
        dev = _right_angle_deviation_deg(P, self.faces)
        if dev > KINK_ANGLE_DEG:
            return False
        log.info("Newton stalled with a right-angled triangle (%.2e deg off 90): upkeep off the kink", dev)
        ok = self.mesh_upkeep(P, _min_angle_deg(P, self.faces), _inverted_faces(P, self.faces), reason="kink")
        if ok:
            self.counts["newton_failures"] = 0
        return ok

    def mesh_upkeep(self, P, amin, folds, reason="angles"):
        from ..mesh.remesh import upkeep as mesh_upkeep

        o = self.opt
        e_before = float(self.lstate.f)
        res = mesh_upkeep(P, self.faces, self.dv if self.dv is not None else np.zeros(0, np.int64), self.edge0,
                          smoothing_iterations=o.smoothing_iterations,
                          wall_z=self.z_wall if self.obj.wall else None)
        base, faces_new = res.vertices, res.faces
        amin2 = _min_angle_deg(base, faces_new)
        folds2 = _inverted_faces(base, faces_new)
        if amin2 < o.failure_min_angle or folds2:
            self.status = "mesh_failure"
            self.message = f"degenerate triangles after upkeep (min angle {amin2:.2f} deg, {folds2} folds)"
            return False
        self.faces = np.ascontiguousarray(faces_new, dtype=np.int64)
        if self.dv is not None:
            self.dv = np.asarray(res.protected, np.int64)
        self._build(base)
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.counts["nfev"] += 1
        self.counts["segments"] += 1
        self.phase = "lbfgs"
        self.radius = None
        rec = {"iteration": self.nit, "energy_before": e_before, "energy_after": float(self.lstate.f),
               "energy_change": float(self.lstate.f) - e_before, "min_angle_before": amin, "folds_before": folds,
               "min_angle_after": amin2, "flips": int(res.n_flipped), "splits": int(res.n_split),
               "collapses": int(res.n_collapsed), "vertices": int(len(base)), "reason": reason}
        self.upkeeps.append(rec)
        log.info("mesh upkeep at iteration %d: min angle %.1f -> %.1f deg, E %.10g -> %.10g", self.nit, amin, amin2,
                 e_before, self.lstate.f)
        return True

    # -- steps ---------------------------------------------------------------
    def lbfgs_iteration(self):
        o = self.opt
        st = self.lstate
        free = self.free_mask()
        metric = self.metric_for(free)
        nfev0 = st.nfev
        f0 = st.f
        ok = lbfgs_step(self.obj, st, self.lbfgs_options(), project=self.obj.project, free_mask=self.obj.free_mask,
                        precondition=metric.solve)
        if not ok and st.s:
            st.s.clear()
            st.y.clear()
            ok = lbfgs_step(self.obj, st, self.lbfgs_options(), project=self.obj.project,
                            free_mask=self.obj.free_mask, precondition=metric.solve)
        self.counts["nfev"] += st.nfev - nfev0
        if not ok:   # no lower energy along the preconditioned direction: rounding level, or a kink
            self.phase = "newton"
            return
        self.nit += 1
        self.counts["lbfgs_iterations"] += 1
        self._log("lbfgs")
        gn = self.history[-1]["gnorm"]
        if gn <= o.newton_switch or (f0 - st.f) <= 10.0 * self.noise():
            self.phase = "newton"
        if float(np.max(np.abs(st.x))) > o.rebase:
            self.rebase()

    def newton_iteration(self):
        o = self.opt
        st = self.lstate
        u, g, f = st.x, st.g, st.f
        free = self.free_mask()
        metric = self.metric_for(free)
        fd = self.gnorm()
        if self.radius is None:
            self.radius = o.newton_radius * np.sqrt(float(np.sum(metric.M)))
        obj = self.obj
        # the stress solver's last call was at u (the accepted point): central differences about u
        # start its iterations there (fewer sweeps, same results within its tolerance)
        warm = MidpointWarmStart(obj.stress_solver) if obj.use_stress else None

        # forward products by default; central ones against the wall (see RelaxOptions.central_hv)
        central = o.central_hv or obj.wall

        def hessp(v):
            self.counts["hv_newton"] += 1
            self.counts["nfev"] += 2 if central else 1
            return hessian_vector_fd(obj, u, np.where(free, v, 0.0), self.edge0, warm=warm,
                                     g0=None if central else g)

        target = max(0.1 * o.gtol, 1e-2 * fd)
        step = truncated_newton_step(hessp, np.where(free, g, 0.0), metric, self.area0, target, self.radius,
                                     o.newton_max_cg)
        trial = obj.project(u + step.p)
        ft, gt = obj(trial)
        self.counts["nfev"] += 1
        noise = self.noise()
        fdt = self.gnorm(trial, gt) if np.isfinite(ft) else np.inf
        accept = np.isfinite(ft) and ft <= f + noise and (ft < f - noise or fdt < fd)
        if accept:
            pred = step.predicted
            rho = (ft - f) / pred if pred < -noise else 1.0
            if step.info in ("boundary", "negative_curvature") and rho > 0.75:
                self.radius *= 2.0
            elif rho < 0.25:
                self.radius *= 0.25
            st.x, st.f, st.g = trial, float(ft), np.asarray(gt, dtype=np.float64).copy()
            st.s.clear()
            st.y.clear()
            self.nit += 1
            self.counts["newton_steps"] += 1
            self.counts["newton_failures"] = 0
            self._log("newton")
            if fdt > 10.0 * max(fd, o.newton_switch):   # far from the quadratic basin again
                self.phase = "lbfgs"
            elif fdt <= o.newton_switch and fdt > o.gtol and self._needs_rebase():
                # in the quadratic basin (this step took the force density below newton_switch):
                # finish on the shape's own normals, so Newton converges once, on the base that
                # is certified, instead of converging, re-basing and polishing again
                self.rebase()
                return
            if float(np.max(np.abs(st.x))) > o.rebase:
                self.rebase()
            return
        self.counts["newton_rejected"] += 1
        self.counts["newton_failures"] += 1
        self.radius *= 0.25
        if self.counts["newton_failures"] > 8 and not self.kink_upkeep():
            self.status = "stalled"
            self.message = (f"the energy stopped falling: Newton steps lower neither E nor the force density "
                            f"{fd:.3g} > gtol {o.gtol:.3g} (trust radius {self.radius:.2e})")

    # -- stationary points ------------------------------------------------------
    def hessian_operator(self, metric, free):
        """The constrained Hessian at the current shape along the base normals."""
        obj = self.obj
        P = obj.physical(self.lstate.x)
        w = obj.w
        E, gE, gV, _ = obj.energy_and_gradient_physical(P)
        gn = np.einsum("ij,ij->i", gE, obj.normals)
        a = np.einsum("ij,ij->i", gV, obj.normals)
        Mi = np.where(free, 1.0 / metric.M, 0.0)
        p = float(np.sum(Mi * a * gn) / np.sum(Mi * a * a))
        if self._colouring is None:
            self._colouring = hessian_colouring(self.faces, len(P))
        pattern, colour = self._colouring
        H, calls = assemble_geometric_hessian(P, self.faces, obj.normals, (w["E_W"], w["E_H"], w["E_C"], w["E_G"]),
                                              p, pattern, colour, z_wall=obj.z_wall, edge=self.edge0)
        self.counts["assembly_calls"] += calls
        self.counts["nfev"] += calls
        grad_s = None
        if obj.use_stress:
            def grad_s(v):
                self.counts["nfev"] += 1
                return w["E_S"] * np.einsum("ij,ij->i", obj.stretching_gradient(P + v[:, None] * obj.normals),
                                            obj.normals)
        # the stress solver's last call was at P (just above): warm starts about P
        op = HessianOperator(H, grad_s, edge=self.edge0,
                             warm=MidpointWarmStart(obj.stress_solver) if obj.use_stress else None,
                             central=self.opt.central_hv)
        mask = np.where(free, 1.0, 0.0)

        def apply(V):
            V = np.asarray(V)
            out = op(V * (mask if V.ndim == 1 else mask[:, None]))
            return out * (mask if out.ndim == 1 else mask[:, None])

        return apply, op

    def at_stationary_point(self):
        """Certify (or not) the current stationary point, escape from a saddle."""
        o = self.opt
        if self.check_shape() or self.status is not None:
            return
        if not o.certify:
            self.status = "stationary"
            self.message = (f"force density {self.gnorm():.3g} <= gtol {o.gtol:.3g}; the Hessian was not checked "
                            f"(certify off)")
            return
        free = self.free_mask()
        metric = self.metric_for(free)
        apply, op = self.hessian_operator(metric, free)
        P = self.physical()
        seed = 1000003 * len(self.saddles) + self.nit
        rec, mode = certificate(P, apply, metric, k=o.eigenvalues, margin=o.eig_margin, tol=o.eig_tol,
                                maxiter=o.eig_maxiter, seed=seed, decide=o.eig_decide)
        self.counts["hv_eigen"] += op.n_products
        rec["iteration"] = self.nit
        rec["energy"] = float(self.lstate.f)
        self.stability = rec
        lmin = rec["lambda_min"]
        if rec["certified"]:
            self.status = "minimum"
            self.message = (f"force density {self.gnorm():.3g} <= gtol {o.gtol:.3g} and lowest Hessian eigenvalue "
                            f"{lmin:.6g} > 0 (area metric): a local minimum")
            return
        err = rec["residuals"][0]
        if lmin + err >= -o.eig_margin:
            self.status = "marginal"
            self.message = (f"stationary (force density {self.gnorm():.3g}) with lowest eigenvalue {lmin:.4g} +- "
                            f"{err:.2g}: not certified either way (margin {o.eig_margin:g})")
            return
        entry = {"iteration": self.nit, "energy": float(self.lstate.f), "lambda": lmin, "l": rec["mode"]["l"]}
        self.saddles.append(entry)
        if not o.escape or self.counts["escapes"] >= o.max_escapes:
            entry["escaped"] = False
            self.status = "saddle"
            self.message = (f"stationary with lowest eigenvalue {lmin:.6g} < 0 (mode l = {rec['mode']['l']}): a saddle"
                            + ("; escape off" if not o.escape else f"; {o.max_escapes} escapes used"))
            return
        entry["escaped"] = self.escape(mode, free)
        if not entry["escaped"]:
            self.status = "saddle"
            self.message = (f"stationary with lowest eigenvalue {lmin:.6g} < 0 (mode l = {rec['mode']['l']}), but no "
                            f"step along the mode lowers the energy")

    def escape(self, mode, free):
        o = self.opt
        st = self.lstate
        v = np.where(free, mode, 0.0)
        t = o.escape_step / max(float(np.max(np.abs(v))), 1e-300)
        noise = self.noise()
        for _ in range(6):
            best = None
            for sgn in (1.0, -1.0):
                trial = self.obj.project(st.x + sgn * t * v)
                ft, gt = self.obj(trial)
                self.counts["nfev"] += 1
                if np.isfinite(ft) and ft < st.f - noise and (best is None or ft < best[0]):
                    best = (float(ft), trial, np.asarray(gt, dtype=np.float64).copy())
            if best is not None:
                st.f, st.x, st.g = best[0], best[1], best[2]
                st.s.clear()
                st.y.clear()
                self.counts["escapes"] += 1
                self.phase = "lbfgs"
                self.radius = None
                self._log("escape")
                if float(np.max(np.abs(st.x))) > o.rebase:
                    self.rebase()
                return True
            t *= 0.5
        return False

    # -- the loop --------------------------------------------------------------
    def step(self):
        """One unit of work (an iteration, a re-base, a certificate); sets ``status`` when the run ends."""
        o = self.opt
        fd = self.gnorm()
        if fd <= o.gtol:
            if self._needs_rebase():
                self.rebase()   # certify along the shape's own normals; Newton polishes on the new base
                self.phase = "newton"
                return
            self.at_stationary_point()
            return
        if self.nit >= o.max_iter:
            self.status, self.message = "iteration_cap", f"reached max_iter = {o.max_iter} (force density {fd:.3g})"
            return
        if self.nit - self.counts["last_check"] >= o.check_every:
            self.check_shape()
            if self.status is not None:
                return
        if self.phase == "lbfgs":
            self.lbfgs_iteration()
        else:
            self.newton_iteration()

    # -- checkpoints -------------------------------------------------------------
    def state(self, seconds):
        """Everything needed to resume exactly: ``{"arrays": {...}, "meta": {...}, "stretching": ...}``."""
        arrays = {"base": np.array(self.obj.base), "faces": np.array(self.faces)}
        if self.dv is not None:
            arrays["defect_vertices"] = np.array(self.dv)
        for k, a in self.lstate.to_arrays().items():
            arrays["lbfgs_" + k] = a
        meta = {"V0": self.V0, "z_wall": self.z_wall, "edge0": self.edge0, "area0": self.area0,
                "initial": self.initial, "counts": dict(self.counts), "nit": self.nit, "phase": self.phase,
                "radius": self.radius, "history": list(self.history), "saddles": list(self.saddles),
                "upkeeps": list(self.upkeeps), "stability": self.stability, "seconds": seconds}
        return {"arrays": arrays, "meta": meta, "stretching": self.obj.stress_state()}

    def restore(self, state):
        a, m = state["arrays"], state["meta"]
        self.faces = np.array(a["faces"], dtype=np.int64)
        self.dv = np.array(a["defect_vertices"], np.int64) if "defect_vertices" in a else None
        self.V0, self.z_wall, self.edge0, self.area0 = (float(m[k]) for k in ("V0", "z_wall", "edge0", "area0"))
        self.initial = m["initial"]
        self.counts = dict(m["counts"])
        self.nit = int(m["nit"])
        self.phase = m["phase"]
        self.radius = None if m["radius"] is None else float(m["radius"])
        self.history, self.saddles, self.upkeeps = list(m["history"]), list(m["saddles"]), list(m["upkeeps"])
        self.stability = m["stability"]
        self.status, self.message = None, ""
        self.seconds0 = float(m["seconds"])
        self._build(np.array(a["base"], dtype=np.float64), stress_state=state.get("stretching"))
        self.lstate = LBFGSState.from_arrays({k[6:]: v for k, v in a.items() if k.startswith("lbfgs_")})


def relax_droplet(vertices, faces, defects, defect_vertices, params: Parameters, options=None,
                  *, state=None, callback=None, phi=None):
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

    Returns
    -------
    RelaxResult
    """
    options = RelaxOptions() if options is None else options
    t0 = time.perf_counter()
    run = _Relaxation(defects, params, options, phi=phi)
    if state is None:
        run.start(vertices, faces, defect_vertices)
    else:
        run.restore(state)

    def elapsed():
        return run.seconds0 + time.perf_counter() - t0

    while run.status is None:
        run.step()
        if callback is not None:
            info = {"iteration": run.nit, "energy": run.lstate.f, "gnorm": run.gnorm(), "seconds": elapsed(),
                    "status": run.status, "phase": run.phase, "checkpoint": lambda: run.state(elapsed()),
                    "physical": run.physical, "faces": run.faces, "defect_vertices": run.dv}
            if callback(info) and run.status is None:
                run.status, run.message = "interrupted", "stopped by request; resume from the checkpoint"
    P = run.physical()
    kept = {}
    final = record(P, run.faces, defects, run.dv, params, run.z_wall, keep=kept)
    c = run.counts
    work = {"lbfgs_iterations": c["lbfgs_iterations"], "newton_steps": c["newton_steps"],
            "newton_rejected": c["newton_rejected"],
            "hessian_vector_products": {"newton": c["hv_newton"], "eigen": c["hv_eigen"]},
            "hessian_assembly_calls": c["assembly_calls"], "rebases": c["rebases"], "segments": c["segments"],
            "escapes": c["escapes"]}
    upk = {"count": len(run.upkeeps), "energy_change": float(sum(r["energy_change"] for r in run.upkeeps)),
           "flips": sum(r["flips"] for r in run.upkeeps), "splits": sum(r["splits"] for r in run.upkeeps),
           "collapses": sum(r["collapses"] for r in run.upkeeps), "records": list(run.upkeeps)}
    return RelaxResult(
        x=P, faces=run.faces, defect_vertices=run.dv, fun=final["E"], jac=np.asarray(run.lstate.g), nit=run.nit,
        nfev=c["nfev"], success=run.status == "minimum", status=run.status, message=run.message,
        initial=run.initial, final=final, gnorm=run.gnorm(),
        volume_error=abs(geo.enclosed_volume(P, run.faces) / run.V0 - 1.0), seconds=elapsed(),
        stability=run.stability, saddles=list(run.saddles), upkeep=upk, work=work, history=list(run.history),
        stress=kept.get("stress"))
