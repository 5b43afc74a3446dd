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
from dataclasses import asdict, dataclass

import numpy as np

from ..mesh import geometry as geo
from ..mesh.descriptors import classify_shape, left_family, shape_descriptors
from .hessian import HessianOperator, MidpointWarmStart, assemble_geometric_hessian, hessian_colouring, \
    hessian_vector_fd
from .lbfgs import LBFGSOptions, LBFGSState, lbfgs_step, new_state
from .metric import BendingMetric
from .newton import truncated_newton_step
from .objective import DropletObjective, record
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
    "stop_requested": "interrupted",
}

#: a stall with a triangle this close to a right angle (degrees) is at a kink of the mixed areas
KINK_ANGLE_DEG = 1e-3


@dataclass(frozen=True)
class Event:
    """Something that happened in a unit of work.

    Attributes
    ----------
    kind : str
        A key of :data:`END_STATUS` (the run ends) or a non-terminal kind
        (``"upkeep"``, ``"escape"``, ``"rebase"``).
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
    nfev: int = 0

    def report(self):
        """The ``work`` dict of a result."""
        return {"lbfgs_iterations": self.lbfgs_iterations, "newton_steps": self.newton_steps,
                "newton_rejected": self.newton_rejected,
                "hessian_vector_products": {"newton": self.hv_newton, "eigen": self.hv_eigen},
                "hessian_assembly_calls": self.assembly_calls, "rebases": self.rebases, "segments": self.segments,
                "escapes": self.escapes}


@dataclass
class Control:
    """What steers the next unit of work."""

    nit: int = 0                  # L-BFGS iterations plus accepted Newton steps
    phase: str = "lbfgs"          # "lbfgs" or "newton"
    radius: float | None = None   # Newton trust radius (RMS displacement x sqrt(area))
    last_check: int = 0           # iteration of the last shape and mesh check
    newton_failures: int = 0      # consecutive rejected Newton steps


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


_OLD_WORK = {"hv_newton": "hv_newton", "hv_eigen": "hv_eigen", "assembly_calls": "assembly_calls"}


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
        self.stability = None
        self.seconds0 = 0.0
        self._mesh_key = None
        self._order = None
        self._colouring = None

    # -- set-up --------------------------------------------------------------
    def start(self, vertices, faces, defect_vertices, warm=None):
        """Begin at ``vertices`` (their volume is held); ``warm``: factorisations of the same mesh to reuse."""
        f = np.array(faces, dtype=np.int64)   # own, writable copies (the kernels' one specialisation)
        X = np.array(vertices, dtype=np.float64)
        self.faces = f
        self.dv = None if defect_vertices is None else np.asarray(defect_vertices, np.int64).copy()
        self.V0 = geo.enclosed_volume(X, f)
        self.z_wall = float(X[:, 2].max())
        self.initial = record(X, f, self.defects, self.dv, self.params, self.z_wall)
        self.edge0 = float(np.mean(np.linalg.norm(X[f[:, 0]] - X[f[:, 1]], axis=1)))
        self.area0 = float(self.initial["descriptors"]["area"]) / len(X)
        solver = None
        if warm is not None and warm.fits(f, self.dv, self.defects):
            self._mesh_key, self._order, self._colouring = f.tobytes(), warm.metric_order, warm.colouring
            solver = warm.stress_solver
        self._build(X, stress_solver=solver)
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.work.nfev += 1

    def _build(self, base, stress_solver=None, stress_state=None):
        """Objective and metric on a new base.

        On the same mesh (a re-base: ``stress_solver`` given) the stress solver, the metric's
        elimination order and the Hessian colouring are kept; after an upkeep they are rebuilt.
        """
        same_mesh = stress_solver is not None or (self._mesh_key is not None and self._mesh_key == self.faces.tobytes())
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
        """Force density (kappa/R^3) at ``u`` (default: the current point)."""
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

    def noise(self):
        return energy_noise(self.obj.last_scale)

    def _log(self, kind):
        self.history.append({"iteration": self.ctl.nit, "energy": float(self.lstate.f), "gnorm": self.gnorm(),
                             "kind": kind, "segment": self.work.segments})

    def _fresh_point(self):
        """An empty L-BFGS memory at u = 0 of the current objective."""
        self.lstate = new_state(self.obj, self.obj.project(self.obj.initial_u()))
        self.work.nfev += 1

    # -- changes of base and mesh ----------------------------------------------
    def rebase(self):
        """New base = the current shape (same mesh, no energy change)."""
        self._build(self.physical(), stress_solver=self.obj.stress_solver)
        self._fresh_point()
        self.work.rebases += 1

    def shape_event(self, P):
        """``runaway`` or ``left_family`` when the shape calls for it, else None."""
        o = self.opt
        desc = shape_descriptors(P, self.faces)
        if desc["area_ratio"] > o.runaway_area:
            return Event("runaway", f"area grew to {desc['area_ratio']:.2f} x the sphere's while E kept falling "
                                    f"(E = {self.lstate.f:.6g}): runaway, the energy is not bounded below "
                                    f"(SPEC section 5)")
        if o.check_family and left_family(self.initial["descriptors"], desc):
            return Event("left_family",
                         f"shape left its template family (relax.mesh.descriptors.left_family): now "
                         f"{classify_shape(desc)} (area ratio {desc['area_ratio']:.3f}, height/width "
                         f"{desc['height_width']:.3f}, asphericity {desc['asphericity']:.3f}, "
                         f"max|H| {desc['max_abs_H']:.2f})")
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
        if len(self.upkeeps) >= o.max_upkeeps:
            return Event("mesh_failed", f"the mesh needed more than {o.max_upkeeps} upkeeps (min angle {amin:.2f} "
                                        f"deg, {folds} folds): it cannot follow the shape")
        return self.mesh_upkeep(P, amin, folds)

    def check_shape(self):
        """Runaway, family and mesh health (an upkeep may run): the event, or None."""
        self.ctl.last_check = self.ctl.nit
        P = self.physical()
        if P is None:
            return Event("mesh_failed", "volume became non-positive")
        return self.shape_event(P) or self.mesh_event(P)

    def kink_upkeep(self):
        """On a Newton stall: an upkeep if a triangle sits at a right angle (a kink of E); its event or None."""
        o = self.opt
        if not o.upkeep or sum(r.get("reason") == "kink" for r in self.upkeeps) >= o.stall_upkeeps \
                or len(self.upkeeps) >= o.max_upkeeps:
            return None
        P = self.physical()
        if P is None:
            return None
        dev = _right_angle_deviation_deg(P, self.faces)
        if dev > KINK_ANGLE_DEG:
            return None
        log.info("Newton stalled with a right-angled triangle (%.2e deg off 90): upkeep off the kink", dev)
        ev = self.mesh_upkeep(P, _min_angle_deg(P, self.faces), _inverted_faces(P, self.faces), reason="kink")
        if ev.kind == "upkeep":
            self.ctl.newton_failures = 0
        return ev

    def mesh_upkeep(self, P, amin, folds, reason="angles"):
        """Flips, splits, collapses and smoothing (a new segment): an ``upkeep`` or ``mesh_failed`` event."""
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
            return Event("mesh_failed", f"degenerate triangles after upkeep (min angle {amin2:.2f} deg, {folds2} "
                                        f"folds)")
        self.faces = np.ascontiguousarray(faces_new, dtype=np.int64)
        if self.dv is not None:
            self.dv = np.asarray(res.protected, np.int64)
        self._build(base)
        self._fresh_point()
        self.work.segments += 1
        self.ctl.phase = "lbfgs"
        self.ctl.radius = None
        rec = {"iteration": self.ctl.nit, "energy_before": e_before, "energy_after": float(self.lstate.f),
               "energy_change": float(self.lstate.f) - e_before, "min_angle_before": amin, "folds_before": folds,
               "min_angle_after": amin2, "flips": int(res.n_flipped), "splits": int(res.n_split),
               "collapses": int(res.n_collapsed), "vertices": int(len(base)), "reason": reason}
        self.upkeeps.append(rec)
        log.info("mesh upkeep at iteration %d: min angle %.1f -> %.1f deg, E %.10g -> %.10g", self.ctl.nit, amin,
                 amin2, e_before, self.lstate.f)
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
            return hessian_vector_fd(obj, u, np.where(free, v, 0.0), self.edge0, warm=warm,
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
        if ctl.newton_failures > 8:
            ev = self.kink_upkeep()
            if ev is not None:
                return ev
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
        elif fdt <= o.newton_switch and fdt > o.gtol and self._needs_rebase():
            # in the quadratic basin (this step took the force density below newton_switch):
            # finish on the shape's own normals, so Newton converges once, on the base that
            # is certified, instead of converging, re-basing and polishing again
            self.rebase()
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
            self._colouring = hessian_colouring(self.faces, len(P))
        pattern, colour = self._colouring
        H, calls = assemble_geometric_hessian(P, self.faces, obj.normals, (w["E_W"], w["E_H"], w["E_C"], w["E_G"]),
                                              p, pattern, colour, z_wall=obj.z_wall, edge=self.edge0)
        self.work.assembly_calls += calls
        self.work.nfev += calls
        grad_s = None
        if obj.use_stress:
            def grad_s(v):
                self.work.nfev += 1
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
        """Certify (or not) the current stationary point, escape from a saddle: the event."""
        o = self.opt
        ev = self.check_shape()
        if ev is not None:
            return ev
        if not o.certify:
            return Event("stationary_unchecked", f"force density {self.gnorm():.3g} <= gtol {o.gtol:.3g}; the "
                                                 f"Hessian was not checked (certify off)")
        free = self.free_mask()
        metric = self.metric_for(free)
        apply, op = self.hessian_operator(metric, free)
        seed = 1000003 * len(self.saddles) + self.ctl.nit
        rec, mode = certificate(self.physical(), apply, metric, k=o.eigenvalues, margin=o.eig_margin, tol=o.eig_tol,
                                maxiter=o.eig_maxiter, seed=seed, decide=o.eig_decide)
        self.work.hv_eigen += op.n_products
        rec["iteration"] = self.ctl.nit
        rec["energy"] = float(self.lstate.f)
        self.stability = rec
        return self._judge_certificate(rec, mode, free)

    def _judge_certificate(self, rec, mode, free):
        o = self.opt
        lmin = rec["lambda_min"]
        if rec["certified"]:
            return Event("certified_minimum", f"force density {self.gnorm():.3g} <= gtol {o.gtol:.3g} and lowest "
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
        fd = self.gnorm()
        if fd <= o.gtol:
            if self._needs_rebase():
                self.rebase()   # certify along the shape's own normals; Newton polishes on the new base
                ctl.phase = "newton"
                return None
            return self.at_stationary_point()
        if ctl.nit >= o.max_iter:
            return Event("iteration_cap", f"reached max_iter = {o.max_iter} (force density {fd:.3g})")
        if ctl.nit - ctl.last_check >= o.check_every:
            ev = self.check_shape()
            if ev is not None and ev.terminal:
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
        for k, a in self.lstate.to_arrays().items():
            arrays["lbfgs_" + k] = a
        meta = {"V0": self.V0, "z_wall": self.z_wall, "edge0": self.edge0, "area0": self.area0,
                "initial": self.initial, "work": asdict(self.work), "control": asdict(self.ctl),
                "history": list(self.history), "saddles": list(self.saddles), "upkeeps": list(self.upkeeps),
                "stability": self.stability, "seconds": seconds}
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
            self.work = Work(**{k: int(c[k]) for k in Work.__dataclass_fields__})
            self.ctl = Control(nit=int(m["nit"]), phase=m["phase"], radius=m["radius"],
                               last_check=int(c["last_check"]), newton_failures=int(c["newton_failures"]))
        if self.ctl.radius is not None:
            self.ctl.radius = float(self.ctl.radius)
        self.history, self.saddles, self.upkeeps = list(m["history"]), list(m["saddles"]), list(m["upkeeps"])
        self.stability = m["stability"]
        self.seconds0 = float(m["seconds"])
        if "metric_order" in a:
            self._mesh_key = self.faces.tobytes()
            self._order, self._colouring = np.array(a["metric_order"], dtype=np.int64), None
        self._build(np.array(a["base"], dtype=np.float64), stress_state=state.get("stretching"))
        self.lstate = LBFGSState.from_arrays({k[6:]: v for k, v in a.items() if k.startswith("lbfgs_")})
