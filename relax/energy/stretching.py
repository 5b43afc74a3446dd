"""Stretching energy ``E_S = (1/2) int sigma^2 dA`` and its gradient.

Thin wrappers around :class:`relax.stress.StressSolver` (see that module for
the discretisation and the adjoint gradient).  Values are *raw*, in the mesh's
own units: ``E_S`` scales as ``R^2``, so divide by ``R^2`` (``R = (3V/4pi)^(1/3)``)
for the dimensionless value of SPEC.md.

For repeated evaluations on one connectivity (a relaxation) the symbolic
set-up (edges, nested-dissection ordering, sparsity pattern) is done once: the
wrappers keep the last :class:`~relax.stress.StressSolver` they built and reuse
it while the faces, defect vertices and ``defects`` object are unchanged (or
pass your own as ``solver``).  That solver also keeps its last factorisation
and uses it to precondition conjugate gradients at later, nearby positions
(results agree with a fresh factorisation to ~1e-13 relative), refactorising
when the positions have drifted (see :class:`~relax.stress.StressSolver`).

Determinism.  Through the cache, a result depends on the call history since
the cache was created (the elimination order comes from the positions of the
first call, the kept factor from the last refactorisation) at the 1e-13
level.  To make a resumed run bit-identical to an uninterrupted one:

- :func:`reset_stretching_cache` at the start of a run (drops the solver; the
  next call builds one from its positions and factorises);
- save :func:`stretching_cache_state` with every checkpoint and, on resume,
  call :func:`restore_stretching_cache` with it before the first evaluation.
"""
from __future__ import annotations

import numpy as np

from ..stress.poisson import StressError, StressSolver

__all__ = ["stretching_energy", "stretching_energy_and_gradient",
           "reset_stretching_cache", "stretching_cache_state", "restore_stretching_cache"]


_LAST = {"solver": None}   # one-entry cache: the last solver built by these wrappers

#: Nested-dissection leaf size of the solvers the wrappers build: less fill in ``L`` than the
#: solver's default 64, so cheaper preconditioner sweeps and factorisations.  (solve_stress keeps
#: 64, its own default.)
LEAF = 16


def reset_stretching_cache():
    """Drop the cached solver: the next call builds a new one (ordering from its positions) and factorises."""
    _LAST["solver"] = None


def stretching_cache_state():
    """The cached solver's state (:meth:`StressSolver.get_state`, plain arrays), or None without one.

    Save it with a checkpoint; :func:`restore_stretching_cache` brings the
    cache back so that later calls are bit-identical to an uninterrupted run.
    """
    s = _LAST["solver"]
    return None if s is None else s.get_state()


def restore_stretching_cache(state, faces, defects, defect_vertices):
    """Rebuild the cached solver from :func:`stretching_cache_state` (None: reset).

    ``faces``, ``defects`` and ``defect_vertices`` are those of the calls that
    follow (the cache is used only while they match, ``defects`` by identity).
    The kept factorisation is recomputed from the saved anchor positions.
    """
    if state is None:
        reset_stretching_cache()
        return
    _LAST["solver"] = StressSolver.from_state(faces, defects, defect_vertices, state)


def _solver(vertices, faces, defects, defect_vertices, solver, cache=True):
    if solver is None:
        last = _LAST["solver"]
        if (cache and last is not None and last.defects is defects
                and np.shape(faces) == last.faces.shape and np.array_equal(faces, last.faces)
                and np.shape(defect_vertices) == last.dv.shape
                and np.array_equal(defect_vertices, last.dv)):
            return last
        solver = StressSolver(vertices, faces, defects, defect_vertices, leaf=LEAF)
        if cache:
            _LAST["solver"] = solver
        return solver
    if not isinstance(solver, StressSolver):
        raise StressError(f"solver must be a StressSolver, got {type(solver).__name__}")
    f = np.asarray(faces)
    if f.shape != solver.faces.shape or not np.array_equal(f, solver.faces):
        raise StressError("solver was built for a different connectivity")
    if not np.array_equal(np.asarray(defect_vertices), solver.dv):
        raise StressError("solver was built for different defect vertices")
    return solver


def stretching_energy(vertices, faces, defects, defect_vertices, phi=None, solver=None, cache=True):
    """Raw stretching energy ``(1/2) sum_i A_i sigma_i^2``.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Closed, outward-oriented, genus-0 triangulation.
    defects : relax.mesh.defects.Defects
    defect_vertices : (k,) int64
        Vertex carrying each defect.
    phi : float, optional
        Screening flux; the optimal one when omitted.
    solver : StressSolver, optional
        Reuse the symbolic set-up of an existing solver (same faces and
        defect vertices).
    cache : bool
        When no ``solver`` is given, reuse the one built by the previous call
        if the faces, the defect vertices and the ``defects`` object are the
        same (default True); the result depends on it only at the ~1e-13
        level (the reuse path; see the module's Determinism note).

    Returns
    -------
    float
    """
    s = _solver(vertices, faces, defects, defect_vertices, solver, cache)
    return s.solve(vertices, phi).energy


def stretching_energy_and_gradient(vertices, faces, defects, defect_vertices, phi=None, solver=None,
                                   cache=True):
    """Raw stretching energy and its gradient with respect to the vertices.

    Parameters are those of :func:`stretching_energy`.  At the optimal flux
    (``phi=None``) the gradient is that of ``min_phi E_S``.

    Returns
    -------
    energy : float
    gradient : (n, 3) float64
    """
    s = _solver(vertices, faces, defects, defect_vertices, solver, cache)
    e, g, _ = s.energy_and_gradient(vertices, phi)
    return e, g
