"""The relaxer's options, :class:`RelaxOptions`: the ``[relax]`` section of every config file.

Declared here, in the options layer, so that every workflow (the relax command, the sweep,
the main job, the continuation) reads, validates and records them without importing the
relaxer; :mod:`relax.optimize` re-exports the class.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from . import option, validate

__all__ = ["RelaxOptions"]


@dataclass(frozen=True)
class RelaxOptions:
    """Options of :func:`relax.optimize.relax_droplet` (lengths in R, energies in κ): the ``[relax]`` section.

    Each field is declared with its kind, range and unit (:func:`relax.options.option`) and
    checked by the one validator :func:`relax.options.validate`.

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
        O(1e-6) relative).  Against the wall (Π > 0) Newton always uses central products.
    certify_central : bool
        The certificate's Hessian by central differences: the sparse assembly of the geometric terms
        (two kernel calls a colour) and the stretching products (two stress solves each).  Forward
        differences' rounding grows with the largest eigenvalue (like N²): with them the sphere's
        l = 2 eigenvalue (19 at r 0.5, Γ 3) reads 18.943 / 18.958 / 18.762 / 17.11 at 10,242 /
        40,962 / 163,842 / 655,362 vertices, centrally 18.947 / 18.987 / 18.997 (h² to 19); on a
        graded mesh the forward stretching products' error, weighed by the small vertices' areas,
        bounds the eigenvalues' residuals above small eigenvalues.
    gtol_floor : float
        When Newton can lower neither the energy nor the force density and the force density is
        within this factor of gtol, the point is taken as stationary (its rounding floor) and certified.
    certify_tilt : float
        A stationary point is certified along the base normals when they are within this angle
        (rad) of the shape's own normals, or when no vertex has moved more than 1e-3 edge from the
        base; else the run re-bases first (and Newton polishes on the new base).  The
        eigenvalues move at first order in the tilt (the energy couples normal and tangential
        motions).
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
        More mesh events (upkeeps, and refinements during the run) than this that bring no progress is
        a mesh failure (the mesh cannot keep up): an event counts when the energy at the next one (or
        now) is not below the energy at which it was needed.  Events after which the relaxation goes on
        descending do not count, however many: a shape that travels far (the platelet at r 10, Γ 0.33,
        Υ 4 contracts into a six-armed star) needs an upkeep every few iterations, each of which
        restores its triangles.
    upkeep_budget : int
        Upkeeps in all, productive or not: a shape that needs more (one every few iterations over
        hundreds of iterations: the platelet at r 9.15, Γ 0.8 descends from E 1,369 to 680 in 476
        iterations with 103 upkeeps, each followed by descent) is one the mesh cannot follow, a mesh
        failure (``under_resolved`` where the mesh does not resolve the shape); the paper's-point
        platelet needs 44.
    stall_upkeeps : int
        Upkeeps allowed when Newton stalls with a triangle at a right angle (the mixed Voronoi
        area, hence E, has a kink there, and a minimum of normal motion can sit on it); each moves
        the vertices tangentially off the kink and the run continues.  0: such a run is ``stalled``.
    runaway_area : float
        Area ratio A / 4πR² beyond which the run is ``unbounded`` (decided on a resolved mesh).
    runaway_growth : float
        Also ``unbounded``: the area ratio grew beyond this multiple of the start's while the energy
        kept falling (no template's minimum is that far from its start at fixed volume).
    check_family : bool
        Stop with ``left_family`` when the shape's class (:func:`relax.mesh.descriptors.classify_shape`)
        changes; off (default): a change of class is recorded (``transitions``) and the run goes on.
    check_every : int
        Iterations between checks of shape, resolution and mesh (and at every stationary point).
    smoothing_iterations : int
        Tangential smoothing passes of an upkeep.
    refine : bool
        Keep the mesh resolved during the run: at the start and at every check, where the per-edge
        ``|H| × edge`` exceeds ``target`` or a defect core is coarser than ``core_edge``, the mesh is
        refined there (and coarsened where flat) and the run goes on; no status is decided on a mesh
        that is not resolved.  Off: the mesh keeps its resolution (statuses say nothing of it).
    target : float
        Largest per-edge ``max(|H_i|, |H_j|) × |x_i − x_j|`` of a resolved mesh (dimensionless:
        the edge in units of the local curvature radius).
    max_vertices : int
        Vertex budget of refinement; a run that needs more ends ``under_resolved``.
    runaway_vertices : int
        Vertex budget once the shape runs away (its area past the runaway test): an ``unbounded`` end
        needs no finer level, so a study whose minima must leave room for one (the coarse level of
        :func:`relax.workflows.resolved.resolved_minimum`) can still resolve its runaways up to the
        whole budget.  0: ``max_vertices``.
    core_edge : float
        Edges within two core radii of a defect with a Gaussian core are at most ``core_edge`` core
        radii long (the core of 0.04 R holds the stretching energy and the cone; 0: not resolved).
    coarsen : bool
        Let a refinement also coarsen where the surface is flat, never beyond the run's starting
        edge length.
    regrade : bool
        At a stationary point whose mesh is over-resolved over a quarter of its edges (``|H| × edge``
        below a quarter of ``target`` on edges shorter than half the start's: a rim refined while it was
        sharp that has since smoothed out), coarsen there and relax again (at most twice a run) before the
        certificate.  The coarse level of :func:`relax.workflows.resolved.resolved_minimum` turns it on, so
        that its fine level (a uniform subdivision) does not quadruple a band of needless vertices.
    resnap_sinks : bool
        After each refinement, put every sink on the vertex nearest its nominal direction
        (:func:`relax.mesh.defects.resnap_sinks`); the disclinations keep their vertices.
    """

    SECTION: ClassVar[str] = "relax"

    max_iter: int = option(500, "int", low=1)
    gtol: float = option(1e-6, "float", low=0.0, low_open=True, unit="kappa/R^3")
    memory: int = option(12, "int", low=1)
    max_step: float = option(0.1, "float", low=0.0, low_open=True, unit="R")
    rebase: float = option(0.2, "float", low=0.0, low_open=True, unit="R")
    newton_switch: float = option(1e-2, "float", low=0.0, low_open=True, unit="kappa/R^3")
    newton_max_cg: int = option(100, "int", low=1)
    newton_radius: float = option(0.05, "float", low=0.0, low_open=True, unit="R")
    certify: bool = option(True, "bool")
    eigenvalues: int = option(8, "int", low=1)
    eig_tol: float = option(1e-4, "float", low=0.0, low_open=True)
    eig_decide: bool = option(True, "bool")
    eig_maxiter: int = option(60, "int", low=1)
    eig_margin: float = option(1e-6, "float", low=0.0, low_open=True, unit="kappa/R^4")
    certify_tilt: float = option(1e-3, "float", low=0.0, low_open=True, unit="rad")
    certify_central: bool = option(True, "bool")
    gtol_floor: float = option(10.0, "float", low=1.0)
    central_hv: bool = option(False, "bool")
    escape: bool = option(True, "bool")
    max_escapes: int = option(4, "int", low=0)
    escape_step: float = option(0.05, "float", low=0.0, low_open=True, unit="R")
    upkeep: bool = option(True, "bool")
    upkeep_min_angle: float = option(10.0, "float", low=0.0, low_open=True, high=60.0, unit="deg")
    failure_min_angle: float = option(1.0, "float", low=0.0, low_open=True, high=60.0, unit="deg")
    max_upkeeps: int = option(20, "int", low=1)
    upkeep_budget: int = option(100, "int", low=1)
    stall_upkeeps: int = option(2, "int", low=0)
    runaway_area: float = option(3.5, "float", low=1.0, low_open=True)
    runaway_growth: float = option(1.5, "float", low=1.0, low_open=True)
    check_family: bool = option(False, "bool")
    check_every: int = option(20, "int", low=1)
    smoothing_iterations: int = option(3, "int", low=1)
    refine: bool = option(True, "bool")
    target: float = option(0.5, "float", low=0.0, low_open=True)
    max_vertices: int = option(200_000, "int", low=12)
    runaway_vertices: int = option(0, "int", low=0)
    core_edge: float = option(1.0, "float", low=0.0)
    coarsen: bool = option(False, "bool")
    regrade: bool = option(False, "bool")
    resnap_sinks: bool = option(True, "bool")

    def __post_init__(self):
        validate(self)
