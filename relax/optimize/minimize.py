"""Free-shape relaxation of a droplet under the full energy.

The droplet (a closed mesh at R = 1, with its defects on fixed vertices)
minimises

    E = E_W - r E_H + (Gamma E_C + Upsilon E_S) r^2 + Pi E_G r^4

(E_H signed) at fixed volume, pressed against a flat top wall.

Constraints
-----------
- **Volume, exactly.**  The minimiser works on free positions ``X``; the
  droplet is ``P(X) = w + s(X) (X - w)`` with ``s = (V0 / V(X))^(1/3)`` and
  ``w`` a point on the wall, so ``V(P) = V0`` to rounding for every ``X`` and
  ``F(X) = E(P(X))`` is minimised without constraints (chain rule:
  ``dF/dX = s g - s (g . (X - w)) / (3 V) dV/dX`` with ``g = dE/dP``).
- **The wall** (only when Pi > 0): a fixed plane ``z = z_wall`` at the top of
  the initial shape; heights are clipped to it and a vertex on the wall whose
  gradient pushes it up is frozen in z (projected L-BFGS).  Scaling about a
  point of the wall keeps ``P_z <= z_wall``.  E_G is measured from the wall,
  which the droplet touches (buoyancy pushes it up), so it equals the
  definition with ``z_wall = max z``.  With Pi = 0 there is no wall force and
  no constraint; E_G is then reported from ``max z``.
- **Rigid modes**: translations and rotations that leave E unchanged (x, y
  translations and rotation about z with a wall; all six without) are
  projected out of the gradient.

Mesh upkeep (:mod:`relax.mesh.remesh`) runs between L-BFGS segments when triangles
degrade; the L-BFGS memory is cleared after any change.  Upkeep never adds
energy: the reported energy is the energy of the mesh returned.

Statuses (:data:`STATUSES`): ``converged``, ``iteration_cap``,
``left_family`` (shape descriptors crossed the thresholds of
:mod:`relax.mesh.descriptors`), ``mesh_failure`` (inverted or degenerate
triangles the upkeep could not repair, or a line search that cannot descend),
``unbounded`` (runaway: area beyond ``runaway_area`` times the sphere's, the
thin-tube escape of SPEC section 5), and ``interrupted`` (stopped by a signal
or a callback; resumable).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh import geometry as geo
from ..mesh.descriptors import classify_shape, left_family, shape_descriptors
from ..energy.fused import geometric_energies_and_gradients
from ..energy.total import Parameters, combine
from .lbfgs import LBFGSOptions, LBFGSState, converged, lbfgs_step, new_state

__all__ = ["RelaxOptions", "DropletObjective", "RelaxResult", "relax_droplet", "STATUSES", "evaluate_terms"]

log = logging.getLogger(__name__)

STATUSES = ("converged", "iteration_cap", "left_family", "mesh_failure", "unbounded", "interrupted")


@dataclass(frozen=True)
class RelaxOptions:
    """Options of :func:`relax_droplet`.

    Parameters
    ----------
    max_iter : int
        L-BFGS iteration cap over the whole run.
    gtol : float
        Stop when the largest force density ``|dF/dx_i| / a`` (``a`` the mean
        vertex area of the initial mesh; units kappa / R^3) is below ``gtol``.
    ftol : float
        Stop when the energy decreased by less than ``ftol * |E|`` over the
        last ``ftol_window`` iterations.
    memory : int
        L-BFGS correction pairs.
    max_step : float
        Largest vertex displacement of one step, in units of the initial mean
        edge length.
    segment : int
        Iterations between checks of the mesh (upkeep, family, runaway).
    upkeep : bool
        Run mesh upkeep (flips, splits, collapses, tangential smoothing)
        when triangles degrade.
    upkeep_min_angle : float
        Degrees; upkeep runs when the smallest angle falls below this.
    failure_min_angle : float
        Degrees; a mesh still below this after upkeep is a mesh failure.
    runaway_area : float
        Area ratio A / 4 pi R^2 beyond which the run is ``unbounded``.
    check_family : bool
        Stop with ``left_family`` when the shape leaves its family.
    motion : {"normal", "full"}
        Variables of L-BFGS: normal displacements (default) or all coordinates
        (see :class:`DropletObjective`).
    smoothing_iterations : int
        Tangential smoothing passes of each upkeep.
    """

    max_iter: int = 3000
    gtol: float = 1e-4
    ftol: float = 1e-11
    ftol_window: int = 20
    memory: int = 12
    max_step: float = 0.25
    segment: int = 100
    upkeep: bool = True
    upkeep_min_angle: float = 15.0
    failure_min_angle: float = 1.0
    runaway_area: float = 3.5
    check_family: bool = True
    motion: str = "normal"
    smoothing_iterations: int = 3

    def __post_init__(self):
        if self.motion not in ("normal", "full"):
            raise ValueError(f"relax option motion must be 'normal' or 'full', got {self.motion!r}")
        for k in ("max_iter", "memory", "segment", "ftol_window", "smoothing_iterations"):
            v = getattr(self, k)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"relax option {k} must be a positive integer, got {v!r}")
        for k in ("gtol", "ftol", "max_step", "upkeep_min_angle", "failure_min_angle", "runaway_area"):
            v = getattr(self, k)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"relax option {k} must be finite and > 0, got {v!r}")


def evaluate_terms(vertices, faces, defects, defect_vertices, z_wall=None, phi=None):
    """The five raw terms of a mesh (E_H signed), E_G from ``z_wall`` (default max z).

    Returns
    -------
    dict with ``E_W, E_H, E_C, E_S, E_G, Phi, volume``.
    """
    vals, _, _ = geometric_energies_and_gradients(vertices, faces, 0, 0, 0, 0, z_wall=z_wall)
    out = {"E_W": float(vals[0]), "E_H": float(vals[1]), "E_C": float(vals[2]), "E_G": float(vals[3]),
           "volume": float(vals[4]), "E_S": float("nan"), "Phi": float("nan")}
    if defects is not None:
        from ..stress.poisson import solve_stress

        res = solve_stress(vertices, faces, defects, defect_vertices, phi=phi)
        out["E_S"], out["Phi"] = float(res.energy), float(res.phi)
    return out


class DropletObjective:
    """``F(u) = E(P(X(u)))`` and its gradient on a flat array (see module docstring).

    The free variable ``u`` is either every coordinate (``motion="full"``,
    ``X = u.reshape(n, 3)``) or one normal displacement per vertex
    (``motion="normal"``, ``X = X0 + u[:, None] * n0`` with ``n0`` the unit
    area-weighted normals of the base positions ``X0``).  Normal motion is the
    default of the relaxer: tangential motion changes no continuum energy, and
    letting the minimiser use it only lowers the *discrete* energy by sliding
    vertices (the triangles degrade).  Tangential redistribution is done
    separately by mesh upkeep between segments.

    Parameters
    ----------
    base : (n, 3) float64
        X0, the positions at u = 0 (normal motion) or the initial X (full).
    faces : (m, 3) int64
    defects : Defects or None
    defect_vertices : (k,) int64
    params : Parameters
    volume : float
        The volume held fixed (V0).
    z_wall : float or None
        Fixed wall height (used when ``params.pi > 0``).
    motion : {"normal", "full"}
    """

    def __init__(self, base, faces, defects, defect_vertices, params: Parameters, volume, z_wall, phi=None,
                 motion="normal", stress_state=None):
        if motion not in ("normal", "full"):
            raise ValueError(f"motion must be 'normal' or 'full', got {motion!r}")
        self.motion = motion
        self.base = np.ascontiguousarray(base, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.normals = geo.vertex_normals(self.base, self.faces) if motion == "normal" else None
        self.defects = defects
        self.defect_vertices = None if defect_vertices is None else np.asarray(defect_vertices, np.int64)
        self.params = params
        self.V0 = float(volume)
        self.wall = params.pi > 0
        self.z_wall = float(z_wall) if self.wall else None
        self.phi = phi
        self.w = params.weights()
        self.nfev = 0
        self.use_stress = params.upsilon > 0 and defects is not None
        # the objective owns its stress solver: it keeps the last factorisation and reuses it
        # (exactly, by preconditioned CG) while the shape changes little; its state is part of a
        # checkpoint so that a resumed run is bit-identical (relax.stress.StressSolver)
        self.stress_solver = None
        if self.use_stress:
            from ..energy.stretching import LEAF
            from ..stress.poisson import StressSolver

            if stress_state is not None:
                self.stress_solver = StressSolver.from_state(self.faces, defects, self.defect_vertices,
                                                             stress_state, leaf=LEAF)
            else:
                self.stress_solver = StressSolver(self.base, self.faces, defects, self.defect_vertices, leaf=LEAF)

    def stress_state(self):
        """Plain-array state of the stress solver (None without stretching)."""
        return None if self.stress_solver is None else self.stress_solver.get_state()

    # --- variables -------------------------------------------------------
    def initial_u(self):
        return np.zeros(len(self.base)) if self.motion == "normal" else self.base.ravel().copy()

    def positions(self, u):
        """X(u), (n, 3) float64 (before the volume correction)."""
        if self.motion == "normal":
            return self.base + u[:, None] * self.normals
        return u.reshape(-1, 3)

    def anchor(self, X):
        """The scaling centre w: on the wall above the centroid (or the centroid)."""
        c = X.mean(axis=0)
        if self.wall:
            c = np.array([c[0], c[1], self.z_wall])
        return c

    def physical(self, u):
        """P(X(u)): the volume-corrected positions, (n, 3) float64, or None."""
        X = self.positions(u)
        V = geo.enclosed_volume(X, self.faces)
        if not V > 0:
            return None
        w = self.anchor(X)
        return w + np.cbrt(self.V0 / V) * (X - w)

    # --- energy ----------------------------------------------------------
    def energy_and_gradient_physical(self, P):
        """E and dE/dP at physical positions, with dV/dP and the raw geometric values."""
        w = self.w
        vals, g, gV = geometric_energies_and_gradients(
            P, self.faces, w["E_W"], w["E_H"], w["E_C"], w["E_G"], z_wall=self.z_wall)
        E = vals[0] * w["E_W"] + vals[1] * w["E_H"] + vals[2] * w["E_C"] + vals[3] * w["E_G"]
        if self.use_stress:
            from ..energy.stretching import stretching_energy_and_gradient

            es, gs = stretching_energy_and_gradient(P, self.faces, self.defects, self.defect_vertices, phi=self.phi,
                                                    solver=self.stress_solver)
            E += w["E_S"] * es
            g = g + w["E_S"] * gs
        return float(E), g, gV, vals

    def rigid_basis(self, X):
        """Rigid motions that leave E unchanged, as columns (3n, k) (not orthonormalised)."""
        n = len(X)
        d = X - X.mean(axis=0)
        cols = []
        for a in ([0, 1] if self.wall else [0, 1, 2]):
            t = np.zeros((n, 3))
            t[:, a] = 1.0
            cols.append(t.ravel())
        for ax in ([np.array([0.0, 0.0, 1.0])] if self.wall else list(np.eye(3))):
            cols.append(np.cross(ax, d).ravel())
        return np.stack(cols, axis=1)

    def __call__(self, u):
        self.nfev += 1
        X = self.positions(u)
        V = geo.enclosed_volume(X, self.faces)
        if not (np.isfinite(V) and V > 0):
            return np.inf, np.zeros_like(u)
        s = np.cbrt(self.V0 / V)
        wpt = self.anchor(X)
        P = wpt + s * (X - wpt)
        E, g, gV, _ = self.energy_and_gradient_physical(P)
        if not np.isfinite(E) or not np.all(np.isfinite(g)):
            return np.inf, np.zeros_like(u)
        gVX = gV / s**2
        gX = s * g - (s * float(np.sum(g * (X - wpt))) / (3.0 * V)) * gVX
        if self.motion == "normal":
            return E, np.einsum("ij,ij->i", gX, self.normals)
        gx = gX.ravel()
        B = self.rigid_basis(X)
        gx = gx - B @ np.linalg.solve(B.T @ B, B.T @ gx)
        return E, gx

    # --- the wall --------------------------------------------------------
    def project(self, u):
        """Clip heights to the wall."""
        if not self.wall:
            return u
        if self.motion == "full":
            X = u.reshape(-1, 3).copy()
            np.minimum(X[:, 2], self.z_wall, out=X[:, 2])
            return X.ravel()
        nz = self.normals[:, 2]
        z0 = self.base[:, 2]
        u = u.copy()
        up = nz > 1e-12
        dn = nz < -1e-12
        u[up] = np.minimum(u[up], (self.z_wall - z0[up]) / nz[up])
        u[dn] = np.maximum(u[dn], (self.z_wall - z0[dn]) / nz[dn])
        return u

    def free_mask(self, u, g):
        """False where a vertex on the wall would be pushed through it."""
        mask = np.ones_like(u, dtype=bool)
        if not self.wall:
            return mask
        X = self.positions(u)
        on_wall = X[:, 2] >= self.z_wall - 1e-12
        if self.motion == "full":
            G = g.reshape(-1, 3)
            mask.reshape(-1, 3)[on_wall & (G[:, 2] < 0), 2] = False
        else:
            mask[on_wall & (-g * self.normals[:, 2] > 0)] = False
        return mask

    def force_density(self, u, g, area):
        """Largest |gradient| per vertex over the free components, divided by ``area``."""
        G = np.where(self.free_mask(u, g), g, 0.0)
        if self.motion == "full":
            return float(np.linalg.norm(G.reshape(-1, 3), axis=1).max() / area)
        return float(np.abs(G).max() / area)


@dataclass
class RelaxResult:
    """Outcome of :func:`relax_droplet` (scipy-like plus the droplet's record).

    Attributes
    ----------
    x : (n, 3) float64
        Final physical vertex positions (volume exact).
    faces : (m, 3) int64
    defect_vertices : (k,) int64
    fun : float
        Final total energy E.
    jac : (n, 3) float64
        Final (projected) gradient dF/dX.
    nit, nfev : int
    success : bool
        True for ``converged``.
    status : str
        One of :data:`STATUSES`.
    message : str
    initial, final : dict
        Every term (raw, R = 1), total energy, Phi*, descriptors, family.
    gnorm : float
        Final max force density (units kappa / R^3).
    volume_error : float
        |V / V0 - 1| of ``x``.
    seconds : float
    upkeep : dict
        Counts of upkeep passes, flips, splits, collapses.
    history : list of dict
        (iteration, energy, gnorm) samples.
    """

    x: np.ndarray
    faces: np.ndarray
    defect_vertices: np.ndarray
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
    upkeep: dict = field(default_factory=dict)
    history: list = field(default_factory=list)


def record(P, faces, defects, defect_vertices, params, z_wall=None):
    """Terms, total energy, descriptors and family of a physical state."""
    zw = z_wall if (z_wall is not None and params.pi > 0) else None
    terms = evaluate_terms(P, faces, defects, defect_vertices, z_wall=zw)
    t = {k: terms[k] for k in ("E_W", "E_H", "E_C", "E_S", "E_G")}
    if not np.isfinite(t["E_S"]):
        t["E_S"] = 0.0
    desc = shape_descriptors(P, faces)
    out = dict(terms)
    out["E"] = combine(t, params)
    out["z_top"] = float(P[:, 2].max())
    out["descriptors"] = desc
    out["family"] = classify_shape(desc)
    return out


def _min_angle_deg(P, faces):
    cot = geo.cotangents(P, faces)
    if not np.all(np.isfinite(cot)):
        return 0.0
    return float(np.degrees(np.arctan2(1.0, cot.max())))


def _inverted_faces(P, faces):
    """Faces whose normal points against the mean normal of their vertices (folds)."""
    fn = geo._face_cross(np.ascontiguousarray(P), faces)
    vn = geo._vertex_normals(len(P), faces, fn)
    ref = vn[faces].sum(axis=1)
    return int(np.sum(np.einsum("ij,ij->i", fn, ref) <= 0))


def relax_droplet(vertices, faces, defects, defect_vertices, params: Parameters, options=None,
                  *, state=None, callback=None, phi=None):
    """Relax a droplet; see the module docstring.

    The run is a sequence of *segments*: L-BFGS on the normal displacements
    of the current base mesh for at most ``options.segment`` iterations,
    then the checks (runaway, family, mesh health), then mesh upkeep when the
    triangles need it, then a new base and a fresh L-BFGS memory.  The run
    has converged when a segment's L-BFGS meets the tolerances and the mesh
    needs no upkeep.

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
        ``callback(info) -> bool`` after every iteration; ``info`` has
        ``iteration, energy, gnorm, seconds, status`` and the callables
        ``checkpoint()`` and ``physical()``.  Returning True stops the run
        with status ``interrupted`` (after the callback has had its chance
        to save a checkpoint).

    Returns
    -------
    RelaxResult
    """
    options = RelaxOptions() if options is None else options
    t0 = time.perf_counter()
    if state is None:
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        dv = None if defect_vertices is None else np.asarray(defect_vertices, np.int64).copy()
        X = np.ascontiguousarray(vertices, dtype=np.float64).copy()
        V0 = geo.enclosed_volume(X, faces)
        z_wall = float(X[:, 2].max())
        initial = record(X, faces, defects, dv, params, z_wall)
        edge0 = float(np.mean(np.linalg.norm(X[faces[:, 0]] - X[faces[:, 1]], axis=1)))
        area0 = float(initial["descriptors"]["area"]) / len(X)
        upk = {"passes": 0, "flips": 0, "splits": 0, "collapses": 0}
        history = []
        nit_total, nfev_total, seg_start = 0, 0, 0
        lstate = None
        elapsed0 = 0.0
        stress_state0 = None
    else:
        X = np.array(state["base"], dtype=np.float64)
        faces = np.array(state["faces"], dtype=np.int64)
        dv = None if state["defect_vertices"] is None else np.array(state["defect_vertices"], np.int64)
        V0, z_wall, edge0, area0 = (float(state[k]) for k in ("V0", "z_wall", "edge0", "area0"))
        initial, upk, history = state["initial"], dict(state["upkeep"]), list(state["history"])
        nit_total, nfev_total, seg_start = int(state["nit"]), int(state["nfev"]), int(state["seg_start"])
        lstate = LBFGSState.from_arrays(state["lbfgs"])
        elapsed0 = float(state["seconds"])
        stress_state0 = state.get("stretching")
    lopts = LBFGSOptions(memory=options.memory, gtol=options.gtol, ftol=options.ftol,
                         ftol_window=options.ftol_window, max_iter=options.max_iter,
                         max_step=options.max_step * edge0)

    def make_objective(base, faces_, dv_, stress_state=None):
        return DropletObjective(base, faces_, defects, dv_, params, V0, z_wall, phi=phi, motion=options.motion,
                                stress_state=stress_state)

    obj = make_objective(X, faces, dv, stress_state0)
    if lstate is None:
        lstate = new_state(obj, obj.project(obj.initial_u()))
        nfev_total += 1

    def gnorm():
        return obj.force_density(lstate.x, lstate.g, area0)

    def snapshot():
        st = checkpoint_state(obj.base, obj.faces, dv, lstate, V0, z_wall, edge0, area0, initial, upk,
                              history, nit_total, nfev_total, seg_start, elapsed0 + time.perf_counter() - t0)
        st["stretching"] = obj.stress_state()
        return st

    status, message = None, ""
    while status is None:
        # ---- one L-BFGS iteration inside the current segment -------------
        gn = gnorm()
        code = converged(lstate, lopts, gn) if lstate.nit > 0 or gn <= options.gtol else None
        seg_done = code is not None or lstate.nit >= options.segment
        if nit_total >= options.max_iter and not seg_done:
            status, message = "iteration_cap", f"reached max_iter = {options.max_iter}"
            break
        if not seg_done:
            nfev_before = lstate.nfev
            ok = lbfgs_step(obj, lstate, lopts, project=obj.project, free_mask=obj.free_mask)
            nfev_total += lstate.nfev - nfev_before
            if not ok:
                if lstate.s:  # retry once from steepest descent
                    lstate.s.clear()
                    lstate.y.clear()
                    continue
                seg_done = True
                code = "linesearch"
            else:
                nit_total += 1
                history.append({"iteration": nit_total, "energy": lstate.f, "gnorm": gnorm()})
        if seg_done:
            # ---- end of a segment: checks, upkeep, new base ---------------
            P = obj.physical(lstate.x)
            if P is None:
                status, message = "mesh_failure", "volume became non-positive"
                break
            desc = shape_descriptors(P, obj.faces)
            amin = _min_angle_deg(P, obj.faces)
            if desc["area_ratio"] > options.runaway_area:
                status = "unbounded"
                message = (f"area grew to {desc['area_ratio']:.2f} x the sphere's while E kept falling "
                           f"(E = {lstate.f:.6g}): runaway, the energy is not bounded below (SPEC section 5)")
                break
            if options.check_family and left_family(initial["descriptors"], desc):
                status = "left_family"
                message = (f"shape left its template family (relax.mesh.descriptors.left_family): now {classify_shape(desc)} "
                           f"(area ratio {desc['area_ratio']:.3f}, height/width {desc['height_width']:.3f}, "
                           f"asphericity {desc['asphericity']:.3f}, max|H| {desc['max_abs_H']:.2f})")
                break
            if amin < options.failure_min_angle and not options.upkeep:
                status, message = "mesh_failure", f"degenerate triangles (min angle {amin:.2f} deg), upkeep off"
                break
            quiet = lstate.nit <= 1  # the segment could not move: nothing left to relax
            if code is not None and code != "linesearch" and amin >= options.upkeep_min_angle:
                status = "converged"
                message = (f"force density {gn:.3g} <= gtol {options.gtol:.3g}" if code == 0 else
                           f"relative energy change below ftol {options.ftol:.3g} over {options.ftol_window} iterations")
                break
            if code == "linesearch" and quiet and amin >= options.upkeep_min_angle:
                h = lstate.f_history
                status = "converged" if gn < 100 * options.gtol else "mesh_failure"
                message = (f"line search cannot decrease E further (force density {gn:.3g})" if status == "converged"
                           else f"line search failed far from convergence (force density {gn:.3g})")
                break
            base, faces_new, dv_new = P, obj.faces, dv
            if options.upkeep and (amin < options.upkeep_min_angle or not quiet):
                from ..mesh.remesh import upkeep as mesh_upkeep

                res = mesh_upkeep(P, obj.faces, dv if dv is not None else np.zeros(0, np.int64), edge0,
                                  smoothing_iterations=options.smoothing_iterations,
                                  wall_z=z_wall if obj.wall else None)
                upk["passes"] += 1
                upk["flips"] += int(res.n_flipped)
                upk["splits"] += int(res.n_split)
                upk["collapses"] += int(res.n_collapsed)
                base, faces_new = res.vertices, res.faces
                if dv is not None:
                    dv_new = np.asarray(res.protected, np.int64)
                amin2 = _min_angle_deg(base, faces_new)
                if amin2 < options.failure_min_angle:
                    status, message = "mesh_failure", f"degenerate triangles after upkeep (min angle {amin2:.2f} deg)"
                    break
            elif quiet:
                status = "converged" if gn < 100 * options.gtol else "mesh_failure"
                message = f"no further progress (force density {gn:.3g})"
                break
            if _inverted_faces(base, faces_new):
                status, message = "mesh_failure", f"{_inverted_faces(base, faces_new)} inverted (folded) triangles"
                break
            dv = dv_new
            obj = make_objective(base, faces_new, dv)
            lstate = new_state(obj, obj.project(obj.initial_u()))
            nfev_total += 1
            seg_start = nit_total
            if nit_total >= options.max_iter:
                status, message = "iteration_cap", f"reached max_iter = {options.max_iter}"
                break
        if callback is not None:
            info = {"iteration": nit_total, "energy": lstate.f, "gnorm": gnorm(),
                    "seconds": elapsed0 + time.perf_counter() - t0, "status": status,
                    "checkpoint": snapshot, "physical": lambda: obj.physical(lstate.x), "faces": obj.faces}
            if callback(info):
                status, message = "interrupted", "stopped by request; resume from the checkpoint"
                break
    P = obj.physical(lstate.x)
    final = record(P, obj.faces, defects, dv, params, z_wall)
    seconds = elapsed0 + time.perf_counter() - t0
    return RelaxResult(
        x=P, faces=obj.faces, defect_vertices=dv, fun=final["E"], jac=np.asarray(lstate.g), nit=nit_total,
        nfev=nfev_total, success=status == "converged", status=status, message=message,
        initial=initial, final=final, gnorm=gnorm(),
        volume_error=abs(geo.enclosed_volume(P, obj.faces) / V0 - 1.0), seconds=seconds, upkeep=upk,
        history=history)


def checkpoint_state(base, faces, dv, lstate, V0, z_wall, edge0, area0, initial, upk, history, nit, nfev,
                     seg_start, seconds):
    """Everything :func:`relax_droplet` needs to resume exactly (plain data)."""
    return {"base": np.array(base), "faces": np.array(faces),
            "defect_vertices": None if dv is None else np.array(dv),
            "V0": V0, "z_wall": z_wall, "edge0": edge0, "area0": area0, "initial": initial,
            "upkeep": dict(upk), "history": list(history), "nit": nit, "nfev": nfev, "seg_start": seg_start,
            "lbfgs": lstate.to_arrays(), "seconds": seconds}
