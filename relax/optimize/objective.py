"""The volume-exact droplet objective on a flat array, and the record of a state.

:class:`DropletObjective` is ``F(u) = E(P(X(u)))``: the minimiser's variables
``u`` (one normal displacement per vertex, or every coordinate) are mapped to
free positions ``X(u)`` and then to the physical droplet ``P(X) = w + s(X) (X - w)``
with ``s = (V0 / V(X))^(1/3)``, so every evaluated shape has the initial volume
(see :mod:`relax.optimize.minimize` for the whole relaxation).
"""
from __future__ import annotations

import numpy as np

from ..energy.fused import FusedWorkspace, geometric_energies_and_gradients
from ..energy.total import Parameters, combine
from ..mesh import geometry as geo
from ..mesh.descriptors import classify_shape, shape_descriptors

__all__ = ["DropletObjective", "evaluate_terms", "record"]


def evaluate_terms(vertices, faces, defects, defect_vertices, z_wall=None, phi=None, keep=None, perm=None,
                   stress=None, with_stress=True):
    """The five raw terms of a mesh (E_H signed), E_G from ``z_wall`` (default max z).

    ``keep``: a dict that receives the stress solution under ``"stress"`` (for output fields,
    so that they need no second solve).  ``perm``: an elimination order of the mesh for the
    stress solve (:func:`relax.stress.poisson.solve_stress`).  ``stress``: the StressResult of
    these positions at the optimal flux, already computed (no solve then).  ``with_stress``
    False: no stress solve (``E_S`` and ``Phi`` NaN unless ``stress`` is given): for a record
    at Υ = 0, where E_S is no part of the energy.

    Returns
    -------
    dict with ``E_W, E_H, E_C, E_S, E_G, Phi, volume``.
    """
    vals, _, _ = geometric_energies_and_gradients(vertices, faces, 0, 0, 0, 0, z_wall=z_wall)
    out = {"E_W": float(vals[0]), "E_H": float(vals[1]), "E_C": float(vals[2]), "E_G": float(vals[3]),
           "volume": float(vals[4]), "E_S": float("nan"), "Phi": float("nan")}
    given = stress if phi is None else None
    if defects is not None and (with_stress or given is not None):
        from ..stress.poisson import solve_stress

        res = given if given is not None else \
            solve_stress(vertices, faces, defects, defect_vertices, phi=phi, perm=perm)
        out["E_S"], out["Phi"] = float(res.energy), float(res.phi)
        if keep is not None:
            keep["stress"] = res
    return out


def uses_stress(params, defects):
    """Whether the energy has the stretching term (Υ > 0 and defects given): a stress solver is needed."""
    return params.upsilon > 0 and defects is not None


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
                 motion="normal", stress_state=None, stress_solver=None, stress_perm=None):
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
        self.use_stress = uses_stress(params, defects)
        # the objective owns its stress solver: it keeps the last factorisation and reuses it
        # (exactly, by preconditioned CG) while the shape changes little; its state is part of a
        # checkpoint so that a resumed run is bit-identical (relax.stress.StressSolver)
        self.stress_solver = None
        self.last_scale = 1.0   # sum of |weighted terms| at the last evaluation (its rounding scale)
        self._workspace = None  # the geometric kernel's buffers (relax.energy.fused.FusedWorkspace), made on use
        # an optional test of the shapes the minimiser may go to (P -> bool): a shape that fails it
        # counts as a failed trial (energy inf), so line searches and trust regions step back from it
        self.admissible = None
        if self.use_stress and stress_solver is not None:
            self.stress_solver = stress_solver   # same mesh, new base: keep the solver and its factor
        elif self.use_stress:
            from ..energy.stretching import LEAF
            from ..stress.poisson import StressSolver

            if stress_state is not None:
                self.stress_solver = StressSolver.from_state(self.faces, defects, self.defect_vertices,
                                                             stress_state, leaf=LEAF)
            else:
                self.stress_solver = StressSolver(self.base, self.faces, defects, self.defect_vertices, leaf=LEAF,
                                                  perm=stress_perm)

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
        ws = self._workspace
        if ws is None or ws.shape != (len(P), len(self.faces)):
            ws = self._workspace = FusedWorkspace(len(P), len(self.faces))
        vals, g, gV = geometric_energies_and_gradients(
            P, self.faces, w["E_W"], w["E_H"], w["E_C"], w["E_G"], z_wall=self.z_wall, workspace=ws)
        # the workspace's arrays are overwritten by the next call: the caller gets its own
        vals, g, gV = vals.copy(), g.copy(), gV.copy()
        E = vals[0] * w["E_W"] + vals[1] * w["E_H"] + vals[2] * w["E_C"] + vals[3] * w["E_G"]
        scale = abs(vals[0] * w["E_W"]) + abs(vals[1] * w["E_H"]) + abs(vals[2] * w["E_C"]) + abs(vals[3] * w["E_G"])
        if self.use_stress:
            es, gs, res = self.stress_solver.energy_and_gradient(P, phi=self.phi)
            self._last_stress = (np.array(P), res)
            E += w["E_S"] * es
            scale += abs(w["E_S"] * es)
            g = g + w["E_S"] * gs
        self.last_scale = float(scale)
        return float(E), g, gV, vals

    def stress_at(self, P):
        """The StressResult of the last evaluation if it was at exactly ``P`` and at the optimal flux
        (what a record of ``P`` would solve for), else None."""
        last = getattr(self, "_last_stress", None)
        if last is None or self.phi is not None or last[0].shape != np.shape(P) or not np.array_equal(last[0], P):
            return None
        return last[1]

    def stretching_gradient(self, P):
        """dE_S/dP (unweighted) at physical positions P, (n, 3) float64, through the objective's solver."""
        from ..energy.stretching import stretching_energy_and_gradient

        _, gs = stretching_energy_and_gradient(P, self.faces, self.defects, self.defect_vertices, phi=self.phi,
                                               solver=self.stress_solver)
        return gs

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
        return self.evaluate(u)

    def unchecked(self, u):
        """``self(u)`` without the ``admissible`` test: for the difference quotients of Hessian
        products, whose steps (1e-6 of an edge) never leave the admissible set in any way that
        matters and must not turn into an infinite energy when the point lies on its edge."""
        return self.evaluate(u, check=False)

    def evaluate(self, u, check=True):
        """``(F, dF/du)`` at ``u``; a shape failing ``admissible`` (``check``) is ``(inf, 0)``."""
        self.nfev += 1
        X = self.positions(u)
        V = geo.enclosed_volume(X, self.faces)
        if not (np.isfinite(V) and V > 0):
            return np.inf, np.zeros_like(u)
        s = np.cbrt(self.V0 / V)
        wpt = self.anchor(X)
        P = wpt + s * (X - wpt)
        if check and self.admissible is not None and not self.admissible(P):
            return np.inf, np.zeros_like(u)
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


def record(P, faces, defects, defect_vertices, params, z_wall=None, keep=None, perm=None, stress=None,
           with_stress=True, descriptors=None):
    """Terms, total energy, descriptors and family of a physical state (``keep``, ``perm``, ``stress``,
    ``with_stress``: see evaluate_terms; ``descriptors``: :func:`shape_descriptors` of ``P``, already
    computed)."""
    zw = z_wall if (z_wall is not None and params.pi > 0) else None
    terms = evaluate_terms(P, faces, defects, defect_vertices, z_wall=zw, keep=keep, perm=perm, stress=stress,
                           with_stress=with_stress)
    t = {k: terms[k] for k in ("E_W", "E_H", "E_C", "E_S", "E_G")}
    if not np.isfinite(t["E_S"]):
        t["E_S"] = 0.0
    desc = shape_descriptors(P, faces) if descriptors is None else descriptors
    out = dict(terms)
    out["E"] = combine(t, params)
    out["z_top"] = float(P[:, 2].max())
    out["descriptors"] = desc
    out["family"] = classify_shape(desc)
    return out
