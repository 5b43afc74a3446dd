"""The state of one relaxation and its units of work (the machine behind :func:`relax.optimize.relax_droplet`).

A :class:`Relaxation` holds the mesh, the objective on its current base, the metric,
the L-BFGS state and two small records kept apart:

- :class:`Work`: what was done, as reported (iterations, Newton steps, Hessian-vector
  products, evaluations, re-bases, segments, escapes);
- :class:`Control`: what steers the next step (phase, trust radius, the iteration of the
  last shape check, consecutive Newton failures, the iteration count).

Every unit of work (:meth:`Relaxation.step`) returns an :class:`Event` or None.  An event
says what happened; whether it ends the run and with which status is decided in one
place, :data:`END_STATUS` (terminal kinds) -- the relaxation itself never assigns a
status.  Non-terminal events (an upkeep, a saddle escaped) are only recorded.
"""
from __future__ import annotations

import logging
from contextlib import nullcontext
from dataclasses import asdict, dataclass

import numpy as np

from ..linalg.factor import side_after, side_executor, side_threads_allowed
from ..mesh import geometry as geo
from ..mesh.descriptors import classify_shape, shape_descriptors
from .hessian import HessianOperator, MidpointWarmStart, assemble_geometric_hessian, assembly_index, \
    hessian_colouring, hessian_vector_fd
from .lbfgs import LBFGSOptions, LBFGSState, lbfgs_step, new_state
from ..linalg.ordering import nested_dissection_orders
from .metric import LEAF as METRIC_LEAF, BendingMetric
from .newton import truncated_newton_step
from .objective import DropletObjective, record, uses_stress
from .stability import certificate

__all__ = ["Relaxation", "Work", "Control", "Event", "END_STATUS", "energy_noise", "KINK_ANGLE_DEG"]

log = logging.getLogger(__name__)

#: terminal event kinds and the status each ends a run with (the one place statuses are decided)
END_STATUS = {
    "certified_minimum": "minimum",
    "saddle_kept": "saddle",
    "undecided_curvature": "marginal",
    "stationary_unchecked": "stationary",
    "no_descent": "stalled",
    "iteration_cap": "iteration_cap",
    "left_family": "left_family",
    "runaway": "unbounded",
    "mesh_failed": "mesh_failure",
    "budget_spent": "under_resolved",
    "stop_requested": "interrupted",
}

#: a stall with a triangle this close to a right angle (degrees) is at a kink of the mixed areas
KINK_ANGLE_DEG = 1e-3

#: a refinement aims at this fraction of the H_edge target, and the core test allows edges this many times
#: the core size field's: a shape that moves on after a refinement does not call for another one at once
REFINE_TO = 0.6
CORE_SLACK = 1.5
#: with refinement on, no step may take the shape to a per-edge |H| x edge above this multiple of the
#: target: the shape cannot outrun its mesh between two resolution checks (they refine at the target)
STEP_CAP = 1.5
#: a refinement that stops short of its goal with this fraction of the budget used has spent the budget;
#: below it, it stalled on a crease (both are ``under_resolved``: the message says which)
REFINE_FULL = 0.9
#: passes without progress before a refinement is declared not converging (a crease): an under-resolved
#: wrinkle's discrete curvature changes as its neighbours split, so progress is not monotone
REFINE_STALL = 5
#: L-BFGS restarts allowed after Newton stalls, in a run
STALL_RESTARTS = 3
#: a stalled Newton phase is stationary when its force density is within this factor of the measured
#: rounding floor (:meth:`Relaxation.force_floor`): the floor grows like N² (1.8e-9 at 10,242 vertices,
#: 5.4e-7 at 163,842, 9.0e-6 at 655,362 for the sphere at r 0.5, Γ 3), above any fixed gtol at large N
FLOOR_FACTOR = 3.0
#: Newton rejections in a row after which a force density within FLOOR_CAP x gtol is measured against
#: its floor: the first (a rejected step moves nothing: a point at its floor is certified where it stands,
#: without more trial steps of 0.3-0.5 s each at 163,842 vertices; the measurement costs two gradients)
FLOOR_PROBE = 1
#: ... but never above this multiple of gtol: a floor that high is not rounding of a sound mesh but of
#: sliver triangles (a platelet's rim at 0.01 degrees measured 1e-4 at 10,089 vertices), and a point
#: there is ``stalled``, not certified
FLOOR_CAP = 100.0
#: the rigid translation (R) of that measurement, in x and y (a wall's plane and buoyancy stay put)
FLOOR_SHIFT = (0.25, -0.15, 0.0)
#: re-grading (``RelaxOptions.regrade``): an edge is over-resolved when its ``|H| x edge`` is below this
#: fraction of the target and it is shorter than half the start's mean edge (and not held by a defect core);
#: a stationary point whose mesh has more than REGRADE_FRACTION of its edges over-resolved (a rim refined
#: while it was sharp, now smooth) is coarsened there and relaxed again, at most MAX_REGRADES times a run
REGRADE_BELOW = 0.25
REGRADE_FRACTION = 0.25
MAX_REGRADES = 2
#: a re-base in the quadratic basin (onto the shape's own normals, before a certificate) keeps the metric's
#: factorisation while no vertex has moved more than this many mean edges from where it was factorised: the
#: preconditioner P of a base that close (M, the constraints and the certificate's metric are the new
#: base's); farther, or on a large-step re-base, P is refactorised (0.23 s of 0.3 at 40,962 vertices)
FACTOR_KEEP = 0.25
#: an edge shorter than this fraction of the longest the resolution allows at its ends is crowded: with refinement
#: on, an upkeep collapses it first (:func:`relax.mesh.refine.collapse_crowded`)
CROWDED = 0.125
#: tangential smoothing passes after a refinement (:meth:`Relaxation._settle`)
SETTLE_PASSES = 1
#: a refinement whose new mesh has a larger H_edge than this multiple of the old one's is refused
ROUGHER = 1.2


@dataclass(frozen=True)
class Event:
    """Something that happened in a unit of work.

    Attributes
    ----------
    kind : str
        A key of :data:`END_STATUS` (the run ends) or a non-terminal kind
        (``"upkeep"``, ``"escape"``, ``"refined"``).
    message : str
    """

    kind: str
    message: str = ""

    @property
    def terminal(self):
        return self.kind in END_STATUS


@dataclass
class Work:
    """Work done by a relaxation (reported in ``RelaxResult.work``)."""

    lbfgs_iterations: int = 0
    newton_steps: int = 0
    newton_rejected: int = 0
    hv_newton: int = 0
    hv_eigen: int = 0
    assembly_calls: int = 0
    rebases: int = 0
    segments: int = 1
    escapes: int = 0
    refinements: int = 0
    nfev: int = 0

    def report(self):
        """The ``work`` dict of a result."""
        return {"lbfgs_iterations": self.lbfgs_iterations, "newton_steps": self.newton_steps,
                "newton_rejected": self.newton_rejected,
                "hessian_vector_products": {"newton": self.hv_newton, "eigen": self.hv_eigen},
                "hessian_assembly_calls": self.assembly_calls, "rebases": self.rebases, "segments": self.segments,
                "escapes": self.escapes, "refinements": self.refinements}


@dataclass
class Control:
    """What steers the next unit of work."""

    nit: int = 0                  # L-BFGS iterations plus accepted Newton steps
    phase: str = "lbfgs"          # "lbfgs" or "newton"
    radius: float | None = None   # Newton trust radius (RMS displacement x sqrt(area))
    last_check: int = 0           # iteration of the last shape and mesh check
    newton_failures: int = 0      # consecutive rejected Newton steps
    floor: float | None = None    # a force density accepted as stationary: Newton's rounding floor
    measured_floor: float | None = None   # the rounding floor measured there (Relaxation.force_floor)
    restarts: int = 0             # L-BFGS restarts after a Newton stall


def energy_noise(scale):
    """Rounding level of an energy whose terms sum to ``scale`` in absolute value."""
    return 1e-12 * max(1.0, float(scale))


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


def _merge_refinements(first, second):
    """One RefineResult for two refinements in a row (the second of the first's output)."""
    from dataclasses import replace

    return replace(second, n_split=first.n_split + second.n_split, n_collapsed=first.n_collapsed + second.n_collapsed,
                   n_flipped=first.n_flipped + second.n_flipped, passes=first.passes + second.passes,
                   H_edge_before=first.H_edge_before, old_to_new=np.where(first.old_to_new >= 0,
                                                                          second.old_to_new[first.old_to_new], -1))



def _edge_allowance(field, P, dv, E):
    """The longest each edge ``E`` may be under a size field (the shorter of its ends' allowances)."""
    allowed = field(P, dv)
    return np.minimum(allowed[E[:, 0]], allowed[E[:, 1]])


def _colouring_and_index(faces, n):
    """The Hessian colouring of a mesh and its :func:`assembly_index` (a side thread's work)."""
    colouring = hessian_colouring(faces, n)
    return colouring, assembly_index(*colouring)


def _unresolved(h, target, cores):
    """What is not resolved, in words: ``H_edge`` above the target and/or the defect cores."""
    if h > target:
        return f"H_edge {h:.3g} > {target:g}" + ("" if cores else ", defect cores unresolved")
    return f"defect cores unresolved (H_edge {h:.3g} <= {target:g})"

class Relaxation:
    """One relaxation: its state and its units of work (see the module docstring).

    Parameters
    ----------
    defects : Defects or None
    params : relax.energy.total.Parameters
    options : relax.optimize.RelaxOptions
    phi : float, optional
        Fixed screening flux (default: the optimal one at every shape).
    """

    def __init__(self, defects, params, options, phi=None):
        self.defects = defects
        self.params = params
        self.opt = options
        self.phi = phi
        self.work = Work()
        self.ctl = Control()
        self.history, self.saddles, self.upkeeps = [], [], []
        self.transitions, self.refinements = [], []
        self.eig_start = None         # (n, b) a warm start's modes: the eigensolver's start block on their mesh
        self._record_stress = None    # (P, faces, defect vertices, order, future): the final record's stress, ahead
        self._colouring_pending = None    # (mesh key, future): the Hessian colouring of the mesh, computed ahead
        self.block = None             # (n, b) the last certificate's whole block (the next run's eig_start)
        self._block_k = 0             # how many of its columns are the wanted modes
        self._block_normals = None    # (n, 3) the base normals they are displacements along
        self._descriptors = None      # (P, faces, descriptors) of the last shape_descriptors call (descriptors())
        self._topology = None         # (faces key, Topology) of the last mesh asked about (_topology_of)
        self.pending = None           # an event found at the start (a start mesh the budget cannot resolve)
        self.stability = None
        self.seconds0 = 0.0
        self._mesh_key = None
        self._order_value = None
        self._order_of = None         # a metric whose elimination order is (or is being) made: _order's source
        self._factor_base = None      # (n, 3) the base the metric's factorisation is of (a basin re-base keeps it)
        self._floor_probe = None      # ((iteration, force density), floor): the last floor measurement
        self._colouring = None
        self._assembly_index = None   # (colouring, assembly_index of it): what the assembly reads, per mesh
        self._resolution_kept = None  # (P, faces, (per-edge |H| x edge, edge lengths)) of the last resolution()
        self._resolved_at = -1
        self._metric_ahead = None     # the start's BendingMetric made by the caller (start(metric=...)), until used

    # -- set-up --------------------------------------------------------------
    @property
    def _order(self):
        """The metric's elimination order on the current mesh (kept across re-bases), or None."""
        if self._order_of is not None:
            self._order_value, self._order_of = self._order_of.order, None
        return self._order_value

    @_order.setter
    def _order(self, value):
        self._order_value, self._order_of = value, None

    @property
    def modes(self):
        """``(vectors (n, k), normals (n, 3))``: the last certificate's wanted modes (the first columns of
        its block) and the base normals they are along; None before a certificate."""
        if self.block is None:
            return None
        return self.block[:, :self._block_k], self._block_normals

    def start(self, vertices, faces, defect_vertices, warm=None, modes=None, metric=None):
        """Begin at ``vertices`` (their volume is held); ``warm``: factorisations of the same mesh to reuse;
        ``modes``: the eigensolver's start vectors on this mesh (when the start needs no refinement);
        ``metric``: the start's BendingMetric made ahead (used when it :meth:`~BendingMetric.fits` the start's
        base, mesh and parameters)."""
        self._metric_ahead = metric
        f = np.array(faces, dtype=np.int64)   # own, writable copies (the kernels' one specialisation)
        X = np.array(vertices, dtype=np.float64)
        self.dv = None if defect_vertices is None else np.asarray(defect_vertices, np.int64).copy()
        self.V0 = geo.enclosed_volume(X, f)
        self.z_wall = float(X[:, 2].max())
        self.edge_start = float(np.mean(np.linalg.norm(X[f[:, 0]] - X[f[:, 1]], axis=1)))
        if self.opt.refine:
            X, f = self._resolve_start(X, f)
        self.faces = f
        solver = perm = None
        if warm is not None and warm.fits(f, self.dv, self.defects):
            self._mesh_key, self._order, self._colouring = f.tobytes(), warm.metric_order, warm.colouring
            solver = warm.stress_solver
            perm = None if solver is None else solver.perm   # the initial record's solve reuses its order
            if warm.modes is not None and len(warm.modes) == len(X):
                self.eig_start = np.array(warm.modes, dtype=np.float64)
        self._set_mesh_scales(X, f)
        self._build(X, stress_solver=solver)
        if modes is not None and self.eig_start is None and len(modes) == len(X) \
                and np.array_equal(f, np.asarray(faces)):     # the start mesh, not refined on the way
            self.eig_start = np.array(modes, dtype=np.float64).reshape(len(X), -1)
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.work.nfev += 1
        # the start's record: its stress is the first evaluation's (no second solve)
        P0 = self.obj.physical(self.lstate.x)
        # at Υ 0 the start's E_S is no part of E: no stress solve for it (the final record has one)
        stress, with_stress = self.obj.stress_at(P0), self.params.upsilon != 0
        if perm is None and self.defects is not None and with_stress and stress is None:
            perm = self.record_perm()       # only for a solve of the record's own (it waits for the metric's order)
        self.initial = record(P0, f, self.defects, self.dv, self.params, self.z_wall, perm=perm, stress=stress,
                              with_stress=with_stress, descriptors=self.descriptors(P0))
        self.family = self.initial["family"]

    def record_perm(self):
        """An elimination order for a record's stress solve on the current mesh: the stress solver's, else
        the metric's when it orders every vertex (the same nested dissection of the same vertex graph:
        at Υ 0 a record's solve then needs no ordering of its own), else None."""
        if self.obj.stress_solver is not None:
            return self.obj.stress_solver.perm
        if self._order is not None and len(self._order) == len(self.obj.base):
            return self._order
        return None

    def _build(self, base, stress_solver=None, stress_state=None, keep_factor=False, factor_base=None):
        """Objective and metric on a new base.

        On the same mesh (a re-base: ``stress_solver`` given) the stress solver, the metric's
        elimination order and the Hessian colouring are kept; after an upkeep they are rebuilt.
        ``keep_factor``: a re-base in the quadratic basin keeps the metric's factorisation (within
        :data:`FACTOR_KEEP`); ``factor_base``: the base a restored run's factorisation is of.
        """
        stress_perm = None
        same_mesh = stress_solver is not None or (self._mesh_key is not None and self._mesh_key == self.faces.tobytes())
        if not same_mesh:
            self._mesh_key = self.faces.tobytes()
            self._order = None
            self._colouring = None
            self.eig_start = None
            if stress_state is None and uses_stress(self.params, self.defects):
                from ..energy.stretching import LEAF as STRESS_LEAF   # (the stress code loads on use)

                # the new stress solver's order and the metric's from one dissection (the same digits as two)
                stress_perm, self._order = nested_dissection_orders(
                    np.ascontiguousarray(base, dtype=np.float64), self._edges(self.faces), STRESS_LEAF, METRIC_LEAF)
        self.obj = DropletObjective(base, self.faces, self.defects, self.dv, self.params, self.V0, self.z_wall,
                                    phi=self.phi, stress_state=stress_state, stress_solver=stress_solver,
                                    stress_perm=stress_perm)
        if self.opt.refine:
            cap = max(STEP_CAP * self.opt.target, 1.01 * self.resolution(self.obj.base, cores=False)[0])
            self.obj.admissible = lambda P: self.resolution(P, cores=False)[0] <= cap
        kw = dict(wall=self.obj.wall, stretching=self.obj.use_stress)
        reuse = None
        if factor_base is not None:
            reuse = BendingMetric(factor_base, self.faces, self.obj.normals, self.params, order=self._order, **kw)
        elif (keep_factor and same_mesh and self._factor_base is not None and self._factor_base.shape == base.shape
              and float(np.max(np.abs(base - self._factor_base))) <= FACTOR_KEEP * self.edge0):
            reuse, factor_base = self.metric, self._factor_base
        # factorised on the side threads while the caller evaluates the new base (the first solve waits), or
        # made ahead by the caller for exactly this base (start(metric=...))
        ahead, self._metric_ahead = self._metric_ahead, None
        if (ahead is not None and reuse is None and not same_mesh
                and ahead.fits(self.obj.base, self.faces, self.obj.normals, self.params, order=self._order, **kw)):
            self.metric = ahead
        else:
            self.metric = BendingMetric(self.obj.base, self.faces, self.obj.normals, self.params, order=self._order,
                                        reuse=reuse, background=True, **kw)
        self._factor_base = self.obj.base if factor_base is None else factor_base
        if not same_mesh:     # once the metric's order and factors are made (the first iteration waits for them)
            self._prefetch_colouring(len(base), after=self.metric.factorised)
        # its order once it is made: a background factorisation's, on first use (record_perm, a checkpoint)
        self._order_of = self.metric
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
        """Force density (kappa/R^3) at ``u`` (default: the current point): ``max_i |f_i| / a`` with ``a``
        the mesh's mean vertex area (the normal force per area; on a graded mesh the fine vertices'
        residual is weighed by their share of the mean area, which keeps the test above rounding)."""
        return float(np.max(np.abs(self.forces(u, g))) / self.area0)

    def physical(self):
        """The current physical positions, (n, 3) float64 (None if the volume became non-positive)."""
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

    def _at_floor(self, fd, unmeasured):
        """Whether the force density ``fd`` of a Newton stall is at its rounding floor: within ``unmeasured``
        (no measurement), or within FLOOR_FACTOR of the floor measured here (:meth:`_floor_at`) and below
        FLOOR_CAP x gtol.  If so the point is taken as stationary (``ctl.floor``) and certified."""
        cap = FLOOR_CAP * self.opt.gtol
        floor = self._floor_at(fd) if unmeasured < fd <= cap else 0.0
        if fd <= max(unmeasured, min(FLOOR_FACTOR * floor, cap)):
            self.ctl.floor, self.ctl.measured_floor = fd, floor or None
            return True
        return False

    def _floor_at(self, fd):
        """:meth:`force_floor` at the current point, measured once per stall (iteration and force density)."""
        key = (self.ctl.nit, float(fd))
        if self._floor_probe is None or self._floor_probe[0] != key:
            self._floor_probe = (key, self.force_floor())
        return self._floor_probe[1]

    def force_floor(self):
        """The force density's rounding floor at the current state, measured (κ/R³).

        Every term of the energy is invariant under a rigid translation in x and y, so the change of
        the forces between the shape and its translated copy (:data:`FLOOR_SHIFT`) is rounding (and
        the stress solver's tolerance) alone: the largest such change per mean vertex area, over the
        free vertices' normal components.  Two gradient evaluations; the stress solver's guesses are
        left as they were (:meth:`StressSolver.unchanged`), so the run goes on exactly as without the measurement.
        """
        obj = self.obj
        P = self.physical()
        with (obj.stress_solver.unchanged() if obj.stress_solver is not None else nullcontext()):
            _, g2, _, _ = obj.energy_and_gradient_physical(P + np.asarray(FLOOR_SHIFT))
            _, g1, _, _ = obj.energy_and_gradient_physical(P)
        self.work.nfev += 2
        d = np.einsum("ij,ij->i", g1 - g2, obj.normals)
        free = self.free_mask()
        return float(np.max(np.abs(self.metric_for(free).projT(np.where(free, d, 0.0)))) / self.area0)

    def noise(self):
        return energy_noise(self.obj.last_scale)

    def _log(self, kind):
        self.history.append({"iteration": self.ctl.nit, "energy": float(self.lstate.f), "gnorm": self.gnorm(),
                             "kind": kind, "segment": self.work.segments})

    def _fresh_point(self):
        """An empty L-BFGS memory at u = 0 of the current objective (a new base: no rounding floor yet)."""
        self.ctl.floor = self.ctl.measured_floor = None
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.work.nfev += 1

    def _set_mesh_scales(self, X, f):
        """The mean edge (difference steps, upkeep, re-base threshold) and the short end of the edge
        lengths (upkeep of a graded mesh collapses edges far below it) of the current mesh."""
        L = np.linalg.norm(X[f[:, 0]] - X[f[:, 1]], axis=1)
        self.edge0 = float(np.mean(L))
        # the short end of the mesh's sizes (a low percentile, not the shortest edge: slivers would set it)
        self.edge_floor = float(np.percentile(L, 1.0))
        self.area0 = float(geo.face_areas(X, f).sum()) / len(X)

    # -- resolution ----------------------------------------------------------------
    def _size_field(self, slack=1.0):
        """The defect cores' size field (with stretching only: without it the cores hold no energy);
        ``slack`` > 1 loosens it (the resolution test, against the refinement's own goal)."""
        from ..mesh.defects import core_size_field

        if self.defects is None or self.dv is None or not self.params.upsilon > 0:
            return None
        return core_size_field(self.defects, self.opt.core_edge * slack)

    def resolution(self, P=None, faces=None, dv=None, cores=True):
        """``(H_edge, cores_resolved)`` of a mesh (default the current shape): the largest per-edge
        ``|H| x edge`` and whether every edge near a defect core meets ``core_edge`` (not checked,
        True, with ``cores=False``)."""
        from ..mesh.refine import edge_curvature

        P = self.physical() if P is None else P
        faces = self.faces if faces is None else faces
        dv = self.dv if dv is None else dv
        E = self._edges(faces)
        kept = self._resolution_kept
        if kept is not None and kept[1] is faces and kept[0].shape == P.shape and np.array_equal(kept[0], P):
            per_edge, L = kept[2]
        else:
            # kept for the next call at the same shape (an iteration's check after the evaluation's
            # admissibility test of the same point: 5-7 ms each at 40,962 vertices)
            per_edge, L = edge_curvature(P, faces, E)
            self._resolution_kept = (np.array(P, dtype=np.float64), faces, (per_edge, L))
        h = float(np.max(per_edge))
        ok = True
        field = self._size_field(CORE_SLACK) if cores else None
        if field is not None:
            ok = bool(np.all(L <= _edge_allowance(field, P, dv, E)))
        return h, ok

    def _topology_of(self, faces):
        """The :class:`~relax.mesh.topology.Topology` of ``faces``, kept for the last mesh asked about: its
        edges serve the resolution checks, its edges and wings the shape descriptors."""
        key = faces.tobytes()
        if self._topology is None or self._topology[0] != key:
            from ..mesh.topology import Topology

            self._topology = (key, Topology(np.ascontiguousarray(faces, dtype=np.int64)))
        return self._topology[1]

    def _edges(self, faces):
        """The unique edges of ``faces``, (e, 2) int64 (:meth:`_topology_of`)."""
        return self._topology_of(faces).edges

    def _refined_mesh(self, P, faces, dv, passes=20, budget=None, coarsen=None, coarsen_edge=None):
        """Refine (and coarsen where flat) a mesh to the target: ``(RefineResult, defect vertices)``.

        ``passes``: split passes at most.  During a run one pass is made per check: the relaxation
        then settles the new vertices before the next pass (refining a frozen, under-resolved surface
        over several passes feeds its roughness back into the curvature of the new vertices).

        The sinks are re-snapped after the refinement; a sink that moves to another vertex is refined
        around again (up to three rounds), so that its core is resolved where it now is.  ``budget``:
        the vertex budget (default ``max_vertices``); ``coarsen``: coarsen where flat first (default the
        ``coarsen`` option), to edges of at most ``coarsen_edge`` (default the start's mean edge).
        """
        from ..mesh.defects import resnap_sinks
        from ..mesh.refine import refine_adaptive

        o = self.opt
        budget = o.max_vertices if budget is None else budget
        coarsen = o.coarsen if coarsen is None else coarsen
        prot = dv if dv is not None else np.zeros(0, np.int64)
        wall = self.z_wall if self.params.pi > 0 else None
        rr = refine_adaptive(P, faces, prot, target=REFINE_TO * o.target, max_vertices=max(budget, len(P)),
                             coarsen_below=REGRADE_BELOW * o.target if coarsen else None,
                             coarsen_max_edge=(coarsen_edge or self.edge_start) if coarsen else None,
                             wall_z=wall, max_length=self._size_field(), stall_passes=REFINE_STALL,
                             max_passes=passes)
        rr = self._settle(rr, wall)
        if dv is None:
            return rr, None
        new_dv = np.asarray(rr.protected, np.int64)
        for _ in range(3):
            if not (o.resnap_sinks and self.defects is not None):
                break
            snapped = resnap_sinks(self.defects, rr.vertices, rr.faces, new_dv)
            if np.array_equal(snapped, new_dv):
                break
            new_dv = snapped
            if self._size_field() is None:
                break       # no core to resolve around the sinks' new vertices
            again = refine_adaptive(rr.vertices, rr.faces, new_dv, target=REFINE_TO * o.target,
                                    max_vertices=max(budget, rr.n_vertices), wall_z=wall,
                                    max_length=self._size_field(), stall_passes=REFINE_STALL, max_passes=passes)
            if again.n_split == 0:
                break
            rr = _merge_refinements(rr, again)
            new_dv = np.asarray(rr.protected, np.int64)
        return rr, new_dv

    def _settle(self, rr, wall):
        """One pass of uniform tangential smoothing of a refined mesh (defects fixed), its volume restored:
        red-green bisection of near-equilateral triangles makes right angles, where the mixed Voronoi
        areas, hence the energy, have a kink that stalls Newton."""
        from dataclasses import replace

        from ..mesh.refine import restore_volume
        from ..mesh.remesh import tangential_smoothing

        if rr.n_split == 0:
            return rr
        fixed = np.zeros(len(rr.vertices), bool)
        fixed[np.asarray(rr.protected, np.int64)] = True
        V = tangential_smoothing(rr.vertices, rr.faces, SETTLE_PASSES, fixed_mask=fixed, weighting="uniform",
                                 wall_z=wall)
        V, _, _ = restore_volume(V, rr.faces, self.V0, wall_z=wall)
        return replace(rr, vertices=V)

    def resolves(self, X, f, dv):
        """``(resolved, H_edge, cores)``: whether the mesh ``(X, f)`` with defects on ``dv`` resolves its shape
        (H_edge <= target and the defect cores), as a start must (:meth:`start` refines it otherwise)."""
        h, cores = self.resolution(X, f, dv)
        return h <= self.opt.target and cores, h, cores

    def _resolve_start(self, X, f):
        """The start mesh refined until it resolves the start shape (H_edge <= target at iteration 0)."""
        ok, h, cores = self.resolves(X, f, self.dv)
        if ok:
            return X, f
        rr, dv = self._refined_mesh(X, f, self.dv)
        self.dv = dv
        self.refinements.append({"iteration": 0, "reason": "start", "vertices_before": int(len(X)),
                                 "vertices_after": int(rr.n_vertices), "H_edge_before": float(h),
                                 "H_edge_after": float(rr.H_edge_after), "splits": int(rr.n_split),
                                 "collapses": int(rr.n_collapsed), "energy_before": None, "energy_after": None})
        self.work.refinements += 1
        if not rr.reached:
            self.pending = Event("budget_spent", f"the start mesh cannot be resolved within {self.opt.max_vertices} "
                                                 f"vertices: {rr.message}")
        return np.array(rr.vertices), np.ascontiguousarray(rr.faces, dtype=np.int64)

    def budget(self, why=None):
        """The vertex budget of a refinement for ``why`` (``runaway_vertices`` for a runaway, when set)."""
        o = self.opt
        if why == "runaway" and o.runaway_vertices > 0:
            return max(o.max_vertices, o.runaway_vertices)
        return o.max_vertices

    def resolve(self, P, why, cores=True):
        """Refine the current shape where it is not resolved: a ``refined`` event (a new segment), or
        ``budget_spent`` when the budget cannot resolve it, ``mesh_failed`` when refinement cannot
        (a crease or a fold).  ``cores=False``: only ``H_edge`` is tested (the cheap check of every
        iteration).  A runaway (``why == "runaway"``) may use ``runaway_vertices``."""
        o = self.opt
        budget = self.budget(why)
        h, cores = self.resolution(P, cores=cores)
        if h <= o.target and cores:
            return None
        if len(P) >= budget:
            return Event("budget_spent", f"{why}: {_unresolved(h, o.target, cores)} at {len(P)} vertices, the budget "
                                         f"of {budget}")
        e_before = float(self.lstate.f)
        rr, dv = self._refined_mesh(P, self.faces, self.dv, passes=1, budget=budget)
        if rr.n_split == 0 and rr.n_collapsed == 0:
            return Event("budget_spent", f"{why}: {_unresolved(h, o.target, cores)} and the mesh cannot be refined "
                                         f"further ({rr.message})")
        faces = np.ascontiguousarray(rr.faces, dtype=np.int64)
        h2, cores2 = self.resolution(rr.vertices, faces, dv)
        if rr.n_vertices >= REFINE_FULL * budget and (h2 > o.target or not cores2):
            return Event("budget_spent", f"{why}: H_edge {h2:.3g} > {o.target:g} at {rr.n_vertices} vertices: the "
                                         f"budget of {budget} is spent")
        if h2 > ROUGHER * max(h, o.target):
            return Event("budget_spent", f"{why}: H_edge {h:.3g} > {o.target:g}, and refinement makes the surface "
                                         f"rougher (H_edge {h2:.3g} at {rr.n_vertices} vertices): the shape has features "
                                         f"finer than its mesh can follow")
        return self._adopt(rr, faces, dv, P, why, h, h2, e_before)

    def _adopt(self, rr, faces, dv, P, why, h, h2, e_before):
        """Go on from a refined (or re-graded) mesh, a new segment: a ``refined`` event (``budget_spent`` if the
        new mesh has no finite energy)."""
        self.faces = faces
        self.dv = dv
        self._set_mesh_scales(rr.vertices, self.faces)
        self._build(np.array(rr.vertices))
        try:
            self._fresh_point()
        except ValueError as exc:
            return Event("budget_spent", f"{why}: the refined mesh has no finite energy ({exc})")
        self.work.segments += 1
        self.work.refinements += 1
        self.ctl.phase = "lbfgs"
        self.ctl.radius = None
        self.refinements.append({"iteration": self.ctl.nit, "segment": self.work.segments, "reason": why,
                                 "vertices_before": int(len(P)),
                                 "vertices_after": int(rr.n_vertices), "H_edge_before": float(h),
                                 "H_edge_after": float(h2), "splits": int(rr.n_split),
                                 "collapses": int(rr.n_collapsed), "energy_before": e_before,
                                 "energy_after": float(self.lstate.f)})
        log.info("refined at iteration %d (%s): %d -> %d vertices, H_edge %.3g -> %.3g", self.ctl.nit, why, len(P),
                 rr.n_vertices, h, h2)
        return Event("refined", f"{why}: {len(P)} -> {rr.n_vertices} vertices")

    def over_resolved(self, P=None):
        """``(fraction, edge)``: the fraction of the edges that are over-resolved (``|H| x edge`` below
        ``REGRADE_BELOW x target`` and twice their length still below it, shorter than half the start's mean
        edge and, with stretching, than half of what the core size field allows) and the edge length they may
        be coarsened to (0.8 ``REGRADE_BELOW x target`` over the 90th percentile of their ``|H|``, at most the
        start's mean edge: coarsening removes a vertex only where ``|H|`` times that edge is below the
        threshold, so it must not sit at it)."""
        from ..mesh.refine import edge_curvature

        P = self.physical() if P is None else P
        E = self._edges(self.faces)
        per_edge, L = edge_curvature(P, self.faces, E)
        below = REGRADE_BELOW * self.opt.target
        flat = (2.0 * per_edge < below) & (L < 0.5 * self.edge_start)
        field = self._size_field()
        if field is not None:
            flat &= 2.0 * L <= _edge_allowance(field, P, self.dv, E)
        if not flat.any():
            return 0.0, self.edge_start
        H = np.percentile(per_edge[flat] / L[flat], 90.0)
        return float(np.mean(flat)), float(min(self.edge_start, 0.8 * below / max(H, 1e-12)))

    def regrade(self, P):
        """Coarsen a stationary point's mesh where it is over-resolved (and refine where that leaves it short of
        the target or the cores): a ``refined`` event (the run relaxes on), or None when the mesh is kept."""
        o = self.opt
        if not (o.regrade and o.refine) or sum(r["reason"] == "regrade" for r in self.refinements) >= MAX_REGRADES:
            return None
        frac, edge = self.over_resolved(P)
        if frac <= REGRADE_FRACTION:
            return None
        h, _ = self.resolution(P, cores=False)
        e_before = float(self.lstate.f)
        rr, dv = self._refined_mesh(P, self.faces, self.dv, budget=max(o.max_vertices, len(P)), coarsen=True,
                                    coarsen_edge=edge)
        if rr.n_vertices > (1.0 - 0.5 * REGRADE_FRACTION) * len(P):
            return None                          # coarsening could not remove much: keep the mesh
        faces = np.ascontiguousarray(rr.faces, dtype=np.int64)
        h2, cores2 = self.resolution(rr.vertices, faces, dv)
        if h2 > o.target or not cores2:
            return None
        log.info("stationary at iteration %d with %.0f %% of the edges over-resolved: re-graded", self.ctl.nit,
                 100 * frac)
        return self._adopt(rr, faces, dv, P, "regrade", h, h2, e_before)

    # -- changes of base and mesh ----------------------------------------------
    def rebase(self, keep_factor=False):
        """New base = the current shape (same mesh, no energy change); ``keep_factor``: a re-base in the
        quadratic basin, which keeps the metric's factorisation (:data:`FACTOR_KEEP`)."""
        self._build(self.physical(), stress_solver=self.obj.stress_solver, keep_factor=keep_factor)
        self._fresh_point()
        self.work.rebases += 1

    def descriptors(self, P):
        """:func:`shape_descriptors` of ``P`` on the current mesh, kept for the next call at the same
        positions (a stationary point's check and the final record see the same shape: 0.2 s at 40,962
        vertices each)."""
        kept = self._descriptors
        if kept is not None and kept[1] is self.faces and np.array_equal(kept[0], P):
            return dict(kept[2])
        # the mesh's kept Topology (its edges and wings: a third of the cost at 40,962 vertices)
        desc = shape_descriptors(P, self.faces, topology=self._topology_of(self.faces))
        self._descriptors = (np.array(P, dtype=np.float64), self.faces, desc)
        return dict(desc)

    def shape_event(self, P):
        """The shape's class (a change is recorded in ``transitions``), its resolution (a refinement
        runs when it is not resolved) and the runaway: the event, or None."""
        o = self.opt
        desc = self.descriptors(P)
        cls = classify_shape(desc)
        if cls != self.family:
            h, _ = self.resolution(P)
            self.transitions.append({"iteration": self.ctl.nit, "from": self.family, "to": cls,
                                     "energy": float(self.lstate.f), "H_edge": float(h)})
            log.info("iteration %d: the shape changed class, %s -> %s", self.ctl.nit, self.family, cls)
            prev, self.family = self.family, cls
            if o.check_family:
                return Event("left_family",
                             f"shape changed class {prev} -> {cls} (area ratio {desc['area_ratio']:.3f}, height/width "
                             f"{desc['height_width']:.3f}, asphericity {desc['asphericity']:.3f}, max|H| "
                             f"{desc['max_abs_H']:.2f}); check_family stops here")
        grown = desc["area_ratio"] > min(o.runaway_area, o.runaway_growth * self.initial["descriptors"]["area_ratio"])
        if o.refine:
            ev = self.resolve(P, "runaway" if grown else "check")
            if ev is not None:
                return ev
        if grown:
            h, _ = self.resolution(P)
            return Event("runaway", f"area grew to {desc['area_ratio']:.2f} x the sphere's (from "
                                    f"{self.initial['descriptors']['area_ratio']:.2f}) while E kept falling "
                                    f"(E = {self.lstate.f:.6g}, H_edge {h:.3g}): runaway, the energy is not bounded "
                                    f"below (SPEC section 5)")
        return None

    def mesh_event(self, P):
        """Mesh health: None when healthy, an ``upkeep`` event when one ran, ``mesh_failed`` when none can."""
        o = self.opt
        amin = _min_angle_deg(P, self.faces)
        folds = _inverted_faces(P, self.faces)
        if amin >= o.upkeep_min_angle and folds == 0:
            return None
        if not o.upkeep:
            if amin < o.failure_min_angle or folds:
                return Event("mesh_failed", f"degenerate or folded triangles (min angle {amin:.2f} deg, {folds} "
                                            f"folds), upkeep off")
            return None
        spent = self._upkeeps_spent()
        if spent is not None:
            return Event("mesh_failed", f"the mesh needed more than {spent[0]} ({spent[1]}; min angle {amin:.2f} deg, "
                                        f"{folds} folds): it cannot follow the shape")
        return self.mesh_upkeep(P, amin, folds)

    def _upkeeps_spent(self):
        """Which upkeep budget is spent, in words ``(budget, detail)``: ``max_upkeeps`` mesh events without
        progress, or ``upkeep_budget`` upkeeps in all; None while neither is."""
        o = self.opt
        if self.unproductive_mesh_events() >= o.max_upkeeps:
            return (f"{o.max_upkeeps} upkeeps or refinements that brought no progress",
                    f"{len(self.upkeeps)} upkeeps, {len(self.refinements)} refinements in all")
        if len(self.upkeeps) >= o.upkeep_budget:
            return (f"the budget of {o.upkeep_budget} upkeeps",
                    f"one every {self.ctl.nit / len(self.upkeeps):.1f} iterations")
        return None

    def _at_iteration_cap(self, fd):
        """The event at ``max_iter``: ``iteration_cap``, or ``budget_spent`` (``under_resolved``) when the mesh is
        what kept the run from converging, i.e. its upkeeps and refinements came more often than one per
        L-BFGS memory (each starts a new segment, and the memory anew): the shape outran its mesh, and the
        iterations were spent following it (a spiking rim at r 40 took an upkeep or a refinement every 5.4
        iterations, and ran into max_iter or the upkeep budget by rounding)."""
        o, nit = self.opt, self.ctl.nit
        events = len(self.upkeeps) + sum(1 for r in self.refinements if r["iteration"] > 0)
        if events and events * o.memory >= nit:
            P = self.physical()
            h = self.resolution(P, cores=False)[0] if P is not None else float("nan")
            return Event("budget_spent", f"reached the budget of max_iter = {o.max_iter} iterations following the "
                                         f"shape with its mesh: {len(self.upkeeps)} upkeeps and {events - len(self.upkeeps)} "
                                         f"refinements, one every {nit / events:.1f} iterations (an L-BFGS memory "
                                         f"is {o.memory}): it cannot follow the shape (H_edge {h:.3g}, force density "
                                         f"{fd:.3g})")
        return Event("iteration_cap", f"reached max_iter = {o.max_iter} (force density {fd:.3g})")

    def unproductive_mesh_events(self):
        """How many mesh events (upkeeps, and refinements during the run) brought no progress: the energy at
        the next one (for the last one, now) is not below the energy at which this one was needed (by more than
        10 x the rounding noise), i.e. the relaxation did not get past the point where the mesh gave way.
        ``max_upkeeps`` bounds these: a shape that keeps its mesh busy while its energy goes nowhere, or up
        (refinement revealing that a low energy was the mesh's), cannot be followed."""
        events = sorted((r for r in self.upkeeps + self.refinements if r.get("energy_before") is not None),
                        key=lambda r: (r["iteration"], r.get("segment", 0)))
        noise = self.noise()
        at = [r["energy_before"] for r in events]
        return sum(not (b < a - 10.0 * noise) for a, b in zip(at, at[1:] + [float(self.lstate.f)]))

    def check_shape(self):
        """Class, resolution, runaway and mesh health (a refinement or an upkeep may run): the event, or None.

        A mesh that fails while it does not resolve the shape (refinement on) is ``budget_spent``
        (``under_resolved``): the shape outran its mesh; on a resolved mesh it is ``mesh_failed``."""
        self.ctl.last_check = self.ctl.nit
        P = self.physical()
        if P is None:
            return Event("mesh_failed", "volume became non-positive")
        ev = self.mesh_event(P)             # first a healthy mesh: refining next to a sliver makes spikes
        if ev is None or not ev.terminal:
            P = self.physical()
            ev = self.shape_event(P) if P is not None else Event("mesh_failed", "volume became non-positive")
        if ev is not None and ev.kind == "mesh_failed" and self.opt.refine:
            P2 = self.physical()
            h, cores = self.resolution(P2 if P2 is not None else P, cores=False)
            if h > self.opt.target:
                return Event("budget_spent", f"{ev.message}, on a mesh that does not resolve the shape (H_edge "
                                             f"{h:.3g} > {self.opt.target:g}): the shape outran its mesh")
        return ev

    def kink_upkeep(self):
        """On a Newton stall: an upkeep if a triangle sits at a right angle (a kink of E), or, with refinement
        on (the mesh is graded and upkeep only flips, collapses slivers and smooths), any stall; its event or
        None.  At most ``stall_upkeeps`` of them."""
        o = self.opt
        if not o.upkeep or sum(r.get("reason") in ("kink", "stall") for r in self.upkeeps) >= o.stall_upkeeps \
                or self._upkeeps_spent() is not None:
            return None
        P = self.physical()
        if P is None:
            return None
        dev = _right_angle_deviation_deg(P, self.faces)
        if dev > KINK_ANGLE_DEG and not o.refine:
            return None
        reason = "kink" if dev <= KINK_ANGLE_DEG else "stall"
        log.info("Newton stalled (%s, %.2e deg off a right angle): upkeep", reason, dev)
        ev = self.mesh_upkeep(P, _min_angle_deg(P, self.faces), _inverted_faces(P, self.faces), reason=reason)
        if ev.kind == "upkeep":
            self.ctl.newton_failures = 0
        return ev

    def allowance(self, P, faces, dv):
        """``(n,) float64``: the longest edge the resolution allows at each vertex (R): ``target / |H|``, the
        defect cores' size field, at most the start's mean edge."""
        H = np.abs(geo.mean_curvature(P, faces))
        a = np.minimum(self.opt.target / np.maximum(H, 1e-300), self.edge_start)
        field = self._size_field()
        if field is not None and dv is not None:
            a = np.minimum(a, field(P, dv))
        return a

    def _uncrowd(self, P, faces, dv):
        """The crowded edges collapsed (:func:`relax.mesh.refine.collapse_crowded`, defects kept):
        ``(P, faces, dv, collapses)``.  Normal motion crowds the vertices of a curved region that moves
        inward by more than its radius (the rim of a contracting platelet: hundreds of vertices within
        0.01 R of a corner, edges of 1e-4 R where 0.03 R resolves it); such a mesh stalls Newton."""
        from ..mesh.refine import collapse_crowded

        prot = dv if dv is not None else np.zeros(0, np.int64)
        V, F, o2n, nc, _ = collapse_crowded(P, faces, prot, allowance=self.allowance(P, faces, dv), factor=CROWDED,
                                            wall_z=self.z_wall if self.obj.wall else None)
        if nc == 0:
            return P, faces, dv, 0
        return V, F, (None if dv is None else o2n[dv]), nc

    def mesh_upkeep(self, P, amin, folds, reason="angles"):
        """Flips, splits, collapses and smoothing (a new segment): an ``upkeep`` or ``mesh_failed`` event.
        With refinement on, the crowded edges are collapsed first (:meth:`_uncrowd`)."""
        from ..mesh.remesh import upkeep as mesh_upkeep

        o = self.opt
        e_before = float(self.lstate.f)
        faces, dv, crowded = self.faces, self.dv, 0
        if o.refine:
            # the mesh's sizes are the refinement's business (it may be graded): upkeep flips, smooths
            # and collapses only edges far shorter than the shortest the mesh had
            length, factors = self.edge_floor, {"min_factor": 0.3, "max_factor": 1e9, "weighting": "uniform"}
            P, faces, dv, crowded = self._uncrowd(P, faces, dv)
        else:
            length, factors = self.edge0, {}
        res = mesh_upkeep(P, faces, dv if dv is not None else np.zeros(0, np.int64), length,
                          smoothing_iterations=o.smoothing_iterations,
                          wall_z=self.z_wall if self.obj.wall else None, **factors)
        base, faces_new = res.vertices, res.faces
        amin2 = _min_angle_deg(base, faces_new)
        folds2 = _inverted_faces(base, faces_new)
        if amin2 < o.failure_min_angle or folds2:
            return Event("mesh_failed", f"degenerate triangles after upkeep (min angle {amin2:.2f} deg, {folds2} "
                                        f"folds)")
        self.faces = np.ascontiguousarray(faces_new, dtype=np.int64)
        if self.dv is not None:
            self.dv = np.asarray(res.protected, np.int64)
        if crowded:
            self._set_mesh_scales(base, self.faces)     # the short end of the sizes was the crowd's
        self._build(base)
        self._fresh_point()
        self.work.segments += 1
        self.ctl.phase = "lbfgs"
        self.ctl.radius = None
        rec = {"iteration": self.ctl.nit, "segment": self.work.segments, "energy_before": e_before,
               "energy_after": float(self.lstate.f),
               "energy_change": float(self.lstate.f) - e_before, "min_angle_before": amin, "folds_before": folds,
               "min_angle_after": amin2, "flips": int(res.n_flipped), "splits": int(res.n_split),
               "collapses": int(res.n_collapsed), "crowded": int(crowded), "vertices": int(len(base)),
               "reason": reason}
        self.upkeeps.append(rec)
        log.info("mesh upkeep at iteration %d: min angle %.1f -> %.1f deg, E %.10g -> %.10g%s", self.ctl.nit, amin,
                 amin2, e_before, self.lstate.f, f" ({crowded} crowded edges collapsed)" if crowded else "")
        return Event("upkeep", f"{reason}: min angle {amin:.1f} -> {amin2:.1f} deg")

    # -- steps ---------------------------------------------------------------
    def lbfgs_iteration(self):
        """One preconditioned L-BFGS iteration (or a hand-over to Newton when it cannot descend)."""
        o = self.opt
        st = self.lstate
        metric = self.metric_for(self.free_mask())
        nfev0 = st.nfev
        f0 = st.f
        ok = lbfgs_step(self.obj, st, self.lbfgs_options(), project=self.obj.project, free_mask=self.obj.free_mask,
                        precondition=metric.solve)
        if not ok and st.s:
            st.s.clear()
            st.y.clear()
            ok = lbfgs_step(self.obj, st, self.lbfgs_options(), project=self.obj.project,
                            free_mask=self.obj.free_mask, precondition=metric.solve)
        self.work.nfev += st.nfev - nfev0
        if not ok:   # no lower energy along the preconditioned direction: rounding level, or a kink
            self.ctl.phase = "newton"
            return None
        self.ctl.nit += 1
        self.work.lbfgs_iterations += 1
        self._log("lbfgs")
        gn = self.history[-1]["gnorm"]
        if gn <= o.newton_switch or (f0 - st.f) <= 10.0 * self.noise():
            self.ctl.phase = "newton"
        if float(np.max(np.abs(st.x))) > o.rebase:
            self.rebase()
        return None

    def _newton_products(self, u, g, free):
        """``v -> H v`` at ``u`` by differences of the gradient (forward, or central against the wall)."""
        obj = self.obj
        # the stress solver's last call was at u (the accepted point): central differences about u
        # start its iterations there (fewer sweeps, same results within its tolerance)
        warm = MidpointWarmStart(obj.stress_solver) if obj.use_stress else None
        central = self.opt.central_hv or obj.wall

        def hessp(v):
            self.work.hv_newton += 1
            self.work.nfev += 2 if central else 1
            return hessian_vector_fd(obj.unchecked, u, np.where(free, v, 0.0), self.edge0, warm=warm,
                                     g0=None if central else g)

        return hessp

    def newton_iteration(self):
        """One trust-region truncated-Newton step: accepted (maybe a re-base follows) or rejected."""
        o = self.opt
        st, ctl = self.lstate, self.ctl
        u, g, f = st.x, st.g, st.f
        free = self.free_mask()
        metric = self.metric_for(free)
        fd = self.gnorm()
        if ctl.radius is None:
            ctl.radius = o.newton_radius * np.sqrt(float(np.sum(metric.M)))
        target = max(0.1 * o.gtol, 1e-2 * fd)
        step = truncated_newton_step(self._newton_products(u, g, free), np.where(free, g, 0.0), metric, self.area0,
                                     target, ctl.radius, o.newton_max_cg)
        trial = self.obj.project(u + step.p)
        ft, gt = self.obj(trial)
        self.work.nfev += 1
        noise = self.noise()
        fdt = self.gnorm(trial, gt) if np.isfinite(ft) else np.inf
        if np.isfinite(ft) and ft <= f + noise and (ft < f - noise or fdt < fd):
            self._accept_newton(step, ft, gt, trial, fdt, fd, f, noise)
            return None
        self.work.newton_rejected += 1
        ctl.newton_failures += 1
        ctl.radius *= 0.25
        # a few rejections in a row: is the force density rounding?  (a rejected step moves nothing, so one
        # measurement serves the stall); after more, also within gtol_floor x gtol unmeasured.  This comes
        # before any stall upkeep: an upkeep at the floor would only move the point off it
        if (ctl.newton_failures == FLOOR_PROBE and self._at_floor(fd, o.gtol)) or \
                (ctl.newton_failures > 8 and self._at_floor(fd, o.gtol_floor * o.gtol)):
            return None
        if ctl.newton_failures > 8:
            ev = self.kink_upkeep()
            if ev is not None:
                return ev
            if ctl.restarts < STALL_RESTARTS:
                # Newton's model fails (a kink of the energy, e.g. an angle at 90 degrees): back to L-BFGS,
                # which needs only descent, from an empty memory
                ctl.restarts += 1
                ctl.phase, ctl.radius, ctl.newton_failures = "lbfgs", None, 0
                self.lstate.s.clear()
                self.lstate.y.clear()
                return None
            return Event("no_descent", f"the energy stopped falling: Newton steps lower neither E nor the force "
                                       f"density {fd:.3g} > gtol {o.gtol:.3g} (trust radius {ctl.radius:.2e})")
        return None

    def _accept_newton(self, step, ft, gt, trial, fdt, fd, f, noise):
        o, st, ctl = self.opt, self.lstate, self.ctl
        pred = step.predicted
        rho = (ft - f) / pred if pred < -noise else 1.0
        if step.info in ("boundary", "negative_curvature") and rho > 0.75:
            ctl.radius *= 2.0
        elif rho < 0.25:
            ctl.radius *= 0.25
        st.x, st.f, st.g = trial, float(ft), np.asarray(gt, dtype=np.float64).copy()
        st.s.clear()
        st.y.clear()
        ctl.nit += 1
        self.work.newton_steps += 1
        ctl.newton_failures = 0
        self._log("newton")
        if fdt > 10.0 * max(fd, o.newton_switch):   # far from the quadratic basin again
            ctl.phase = "lbfgs"
        elif o.certify and fdt <= o.newton_switch and fdt > o.gtol and self._needs_rebase():
            # in the quadratic basin (this step took the force density below newton_switch):
            # finish on the shape's own normals, so Newton converges once, on the base that
            # is certified, instead of converging, re-basing and polishing again
            self.rebase(keep_factor=True)
            return
        if float(np.max(np.abs(st.x))) > o.rebase:
            self.rebase()

    # -- stationary points ------------------------------------------------------
    def hessian_operator(self, metric, free):
        """The constrained Hessian at the current shape along the base normals: ``(apply, operator)``."""
        obj = self.obj
        P = obj.physical(self.lstate.x)
        w = obj.w
        E, gE, gV, _ = obj.energy_and_gradient_physical(P)
        gn = np.einsum("ij,ij->i", gE, obj.normals)
        a = np.einsum("ij,ij->i", gV, obj.normals)
        Mi = np.where(free, 1.0 / metric.M, 0.0)
        p = float(np.sum(Mi * a * gn) / np.sum(Mi * a * a))
        if self._colouring is None:
            pending, self._colouring_pending = self._colouring_pending, None
            if pending is not None and pending[0] == self._mesh_key:
                self._colouring, index = pending[1].result()
                self._assembly_index = (self._colouring, index)
            else:
                self._colouring = hessian_colouring(self.faces, len(P))
        pattern, colour = self._colouring
        if self._assembly_index is None or self._assembly_index[0] is not self._colouring:
            self._assembly_index = (self._colouring, assembly_index(pattern, colour))
        H, calls = assemble_geometric_hessian(P, self.faces, obj.normals, (w["E_W"], w["E_H"], w["E_C"], w["E_G"]),
                                              p, pattern, colour, z_wall=obj.z_wall, edge=self.edge0,
                                              scheme="central" if self.opt.certify_central else "forward",
                                              index=self._assembly_index[1])
        self.work.assembly_calls += calls
        self.work.nfev += calls
        grad_s = None
        if obj.use_stress:
            # the mixed areas held on P's branches: the products differentiate P's piece of E_S
            branch = geo._mixed_area_branches(P, self.faces)

            def grad_s(v):
                self.work.nfev += 1
                with obj.stress_solver.held_branches(branch):
                    gs = obj.stretching_gradient(P + v[:, None] * obj.normals)
                return w["E_S"] * np.einsum("ij,ij->i", gs, obj.normals)
        # the stress solver's last call was at P (just above): warm starts about P
        op = HessianOperator(H, grad_s, edge=self.edge0,
                             warm=MidpointWarmStart(obj.stress_solver) if obj.use_stress else None,
                             central=self.opt.central_hv or self.opt.certify_central)
        mask = np.where(free, 1.0, 0.0)

        def apply(V):
            V = np.asarray(V)
            out = op(V * (mask if V.ndim == 1 else mask[:, None]))
            return out * (mask if out.ndim == 1 else mask[:, None])

        return apply, op

    def at_stationary_point(self):
        """Certify (or not) the current stationary point, escape from a saddle: the event."""
        o = self.opt
        ev = self.check_shape()
        if ev is None and o.regrade:
            ev = self.regrade(self.physical())
        if ev is not None:
            return ev
        if not o.certify:
            return Event("stationary_unchecked", f"force density {self.gnorm():.3g} <= gtol {o.gtol:.3g}; the "
                                                 f"Hessian was not checked (certify off)")
        free = self.free_mask()
        metric = self.metric_for(free)
        apply, op = self.hessian_operator(metric, free)
        # after the assembly (both cores' work): the eigensolver's sweeps are one thread's
        self._prefetch_record_stress()
        seed = 1000003 * len(self.saddles) + self.ctl.nit
        rec, vectors = certificate(self.physical(), apply, metric, k=o.eigenvalues, margin=o.eig_margin, tol=o.eig_tol,
                                   maxiter=o.eig_maxiter, seed=seed, decide=o.eig_decide, start=self.eig_start)
        self.work.hv_eigen += op.n_products
        rec["iteration"] = self.ctl.nit
        rec["energy"] = float(self.lstate.f)
        self.stability = rec
        self.block = vectors.copy()
        self._block_k, self._block_normals = len(rec["eigenvalues"]), self.obj.normals.copy()
        return self._judge_certificate(rec, vectors[:, 0].copy(), free)

    def _prefetch_colouring(self, n, after=None):
        """Start the Hessian colouring of a new mesh on a side thread (certificates on, two threads
        allowed), once the future ``after`` (the metric's background factorisation) is done: it runs
        outside the GIL while the shape relaxes (0.6 s at 163,842 vertices), and the first certificate on
        the mesh takes it (:meth:`hessian_operator`)."""
        self._colouring_pending = None
        if not self.opt.certify or not side_threads_allowed():
            return

        faces = self.faces.copy()
        self._colouring_pending = (self._mesh_key, side_after(after, _colouring_and_index, faces, n))

    def _prefetch_record_stress(self):
        """Start the final record's stress solve for the current shape on a side thread.

        Only where the record needs a solve of its own (Υ = 0: E_S is reported, but no evaluation has
        solved for it, since it is no part of the energy) and the process may use two threads: the
        solve (2.5 s at 163,842 vertices, mostly SuperLU's factorisation, outside the GIL) then runs
        while the certificate's eigensolver does (one thread's work; started after the Hessian's
        assembly, which keeps both cores busy).  The record takes it (:meth:`record_stress`) if the
        run ends at this shape; else it is dropped.  The same call as the record's own, so the same
        digits.
        """
        self._record_stress = None
        if self.obj.use_stress or self.defects is None or self.dv is None or not side_threads_allowed():
            return
        from ..stress.poisson import solve_stress

        P, faces, dv = np.array(self.physical()), self.faces.copy(), np.array(self.dv)
        perm = self.record_perm()
        perm = None if perm is None else np.array(perm)
        fut = side_executor().submit(solve_stress, P, faces, self.defects, dv, perm=perm)
        self._record_stress = (P, faces, dv, perm, fut)

    def record_stress(self, P):
        """The StressResult of a record of ``P`` on the current mesh if it was solved ahead
        (:meth:`_prefetch_record_stress`) for exactly these positions, else None (the record solves)."""
        pre, self._record_stress = self._record_stress, None
        if pre is None:
            return None
        P0, faces, dv, perm, fut = pre
        now = self.record_perm()
        if not (np.array_equal(P0, P) and np.array_equal(faces, self.faces) and np.array_equal(dv, self.dv)
                and (perm is None) == (now is None) and (perm is None or np.array_equal(perm, now))):
            fut.cancel()
            return None
        try:
            return fut.result()
        except Exception:     # the record's own solve meets it again, and reports it as it would have
            return None

    def _judge_certificate(self, rec, mode, free):
        o = self.opt
        lmin = rec["lambda_min"]
        if rec["certified"]:
            if self.ctl.floor is None:
                tol = f"<= gtol {o.gtol:.3g}"
            elif self.ctl.measured_floor:
                tol = (f"at the force density's rounding floor (<= {FLOOR_FACTOR:g} x {self.ctl.measured_floor:.2g}, the "
                       f"change of the forces under a rigid translation; gtol {o.gtol:.3g})")
            else:
                tol = f"at Newton's rounding floor (<= {o.gtol_floor:g} x gtol {o.gtol:.3g})"
            return Event("certified_minimum", f"force density {self.gnorm():.3g} {tol} and lowest "
                                              f"Hessian eigenvalue {lmin:.6g} > 0 (area metric): a local minimum")
        err = rec["residuals"][0]
        if lmin + err >= -o.eig_margin:
            return Event("undecided_curvature", f"stationary (force density {self.gnorm():.3g}) with lowest "
                                                f"eigenvalue {lmin:.4g} +- {err:.2g}: not certified either way "
                                                f"(margin {o.eig_margin:g})")
        entry = {"iteration": self.ctl.nit, "energy": float(self.lstate.f), "lambda": lmin, "l": rec["mode"]["l"]}
        self.saddles.append(entry)
        if not o.escape or self.work.escapes >= o.max_escapes:
            entry["escaped"] = False
            return Event("saddle_kept", f"stationary with lowest eigenvalue {lmin:.6g} < 0 (mode l = "
                                        f"{rec['mode']['l']}): a saddle"
                                        + ("; escape off" if not o.escape else f"; {o.max_escapes} escapes used"))
        entry["escaped"] = self.escape(mode, free)
        if not entry["escaped"]:
            return Event("saddle_kept", f"stationary with lowest eigenvalue {lmin:.6g} < 0 (mode l = "
                                        f"{rec['mode']['l']}), but no step along the mode lowers the energy")
        return Event("escape", f"left a saddle along its l = {rec['mode']['l']} mode")

    def escape(self, mode, free):
        """Step along ``mode`` (both signs, halving up to six times) to a lower energy; True if one was found."""
        o, st = self.opt, self.lstate
        v = np.where(free, mode, 0.0)
        t = o.escape_step / max(float(np.max(np.abs(v))), 1e-300)
        noise = self.noise()
        for _ in range(6):
            best = None
            for sgn in (1.0, -1.0):
                trial = self.obj.project(st.x + sgn * t * v)
                ft, gt = self.obj(trial)
                self.work.nfev += 1
                if np.isfinite(ft) and ft < st.f - noise and (best is None or ft < best[0]):
                    best = (float(ft), trial, np.asarray(gt, dtype=np.float64).copy())
            if best is not None:
                st.f, st.x, st.g = best[0], best[1], best[2]
                st.s.clear()
                st.y.clear()
                self.work.escapes += 1
                self.ctl.phase = "lbfgs"
                self.ctl.radius = None
                self._log("escape")
                if float(np.max(np.abs(st.x))) > o.rebase:
                    self.rebase()
                return True
            t *= 0.5
        return False

    # -- the loop --------------------------------------------------------------
    def step(self):
        """One unit of work (an iteration, a re-base, a certificate): its event, or None."""
        o, ctl = self.opt, self.ctl
        if self.pending is not None:
            ev, self.pending = self.pending, None
            return ev
        fd = self.gnorm()
        if fd <= o.gtol or (self.ctl.floor is not None and fd <= self.ctl.floor * (1 + 1e-12)):
            if o.certify and self._needs_rebase():
                # certify along the shape's own normals; Newton polishes on the new base
                self.rebase(keep_factor=True)
                ctl.phase = "newton"
                return None
            return self.at_stationary_point()
        if ctl.nit >= o.max_iter:
            return self._at_iteration_cap(fd)
        if ctl.nit - ctl.last_check >= o.check_every:
            ev = self.check_shape()
            if ev is not None and ev.terminal:
                return ev
        elif o.refine and ctl.nit != self._resolved_at:
            # every iteration: a feature that sharpens faster than the checks come is refined at once
            # (after an upkeep when triangles degenerated: refining next to a sliver makes spikes)
            self._resolved_at = ctl.nit
            P = self.physical()
            ev = None
            if P is not None and self.resolution(P, cores=False)[0] > o.target:
                ev = self.check_shape()
            if ev is not None:
                return ev
        if ctl.phase == "lbfgs":
            return self.lbfgs_iteration()
        return self.newton_iteration()

    # -- checkpoints -------------------------------------------------------------
    def state(self, seconds):
        """Everything needed to resume exactly: ``{"arrays": {...}, "meta": {...}, "stretching": ...}``."""
        arrays = {"base": np.array(self.obj.base), "faces": np.array(self.faces)}
        if self.dv is not None:
            arrays["defect_vertices"] = np.array(self.dv)
        if self._order is not None:
            # the metric's elimination order comes from the positions where this mesh was first
            # factorised (it is kept across re-bases): a resumed run must use the same one
            arrays["metric_order"] = np.array(self._order)
        if self._factor_base is not None and self._factor_base is not self.obj.base:
            arrays["metric_base"] = np.array(self._factor_base)   # a basin re-base kept the factorisation
        if self.eig_start is not None:
            arrays["eig_start"] = np.array(self.eig_start)
        for k, a in self.lstate.to_arrays().items():
            arrays["lbfgs_" + k] = a
        meta = {"V0": self.V0, "z_wall": self.z_wall, "edge0": self.edge0, "area0": self.area0,
                "initial": self.initial, "work": asdict(self.work), "control": asdict(self.ctl),
                "history": list(self.history), "saddles": list(self.saddles), "upkeeps": list(self.upkeeps),
                "transitions": list(self.transitions), "refinements": list(self.refinements), "family": self.family,
                "edge_start": self.edge_start, "edge_floor": self.edge_floor, "stability": self.stability,
                "seconds": seconds}
        return {"arrays": arrays, "meta": meta, "stretching": self.obj.stress_state()}

    def restore(self, state):
        """Continue from :meth:`state` (also the layout of checkpoints before version 0.3)."""
        a, m = state["arrays"], state["meta"]
        self.faces = np.array(a["faces"], dtype=np.int64)
        self.dv = np.array(a["defect_vertices"], np.int64) if "defect_vertices" in a else None
        self.V0, self.z_wall, self.edge0, self.area0 = (float(m[k]) for k in ("V0", "z_wall", "edge0", "area0"))
        self.initial = m["initial"]
        if "work" in m:
            self.work, self.ctl = Work(**m["work"]), Control(**m["control"])
        else:   # one dict of counters, nit, phase and radius apart
            c = m["counts"]
            self.work = Work(**{k: int(c.get(k, 0)) for k in Work.__dataclass_fields__})
            self.ctl = Control(nit=int(m["nit"]), phase=m["phase"], radius=m["radius"],
                               last_check=int(c["last_check"]), newton_failures=int(c["newton_failures"]))
        if self.ctl.radius is not None:
            self.ctl.radius = float(self.ctl.radius)
        self.history, self.saddles, self.upkeeps = list(m["history"]), list(m["saddles"]), list(m["upkeeps"])
        self.transitions, self.refinements = list(m.get("transitions", [])), list(m.get("refinements", []))
        self.family = m.get("family", self.initial["family"])
        self.edge_start = float(m.get("edge_start", self.edge0))
        self.edge_floor = float(m.get("edge_floor", self.edge0))
        self.stability = m["stability"]
        self.seconds0 = float(m["seconds"])
        if "metric_order" in a:
            self._mesh_key = self.faces.tobytes()
            self._order, self._colouring = np.array(a["metric_order"], dtype=np.int64), None
        self._build(np.array(a["base"], dtype=np.float64), stress_state=state.get("stretching"),
                    factor_base=np.array(a["metric_base"], dtype=np.float64) if "metric_base" in a else None)
        if "eig_start" in a:
            self.eig_start = np.array(a["eig_start"], dtype=np.float64)
        self.lstate = LBFGSState.from_arrays({k[6:]: v for k, v in a.items() if k.startswith("lbfgs_")})
