"""The three template surfaces of Table 1: sphere, rounded icosahedron, platelet.

Every template is a closed triangulated surface scaled so that its enclosed
volume is exactly ``4 pi / 3`` (R = 1), centred on its volume centroid, and
carries its defect layout (:mod:`shapes.defects`) snapped to mesh vertices.

- ``sphere``: geodesic icosphere (``10 * 4**k + 2`` vertices), its 12 fivefold
  vertices on the icosahedron's vertex directions; a Fibonacci sphere for
  other counts.
- ``icosahedron``: Minkowski sum of a sharp icosahedron (a face normal to +z)
  with a ball of radius ``rounding`` (R = 1 units).
- ``platelet``: the sharp regular hexagonal prism of side ``s`` and height
  ``h = aspect * s`` (hexagons normal to z, a corner on +x) with all edges
  and corners rounded off at radius ``rounding``: the Minkowski sum of the
  inset prism (side ``s - 2 rho / sqrt 3``, height ``h - 2 rho``) with a ball.

Both rounded shapes have exact Steiner integrals (``meta["steiner"]``),
against which the meshes converge.

Default shape parameters (:data:`ICOSAHEDRON_ROUNDING`, :data:`PLATELET_ASPECT`,
:data:`PLATELET_ROUNDING`) are those of ``scripts/calibrate_templates.py``: the least-squares fit,
with equal weights, of the relative residuals of the *mesh* values of ``E_W = 2 sum H^2 A``,
``E_C = A`` and ``E_G = int (z_top - z) dV`` against Table 1 at the finest default resolution
(40,962 vertices), not of the closed forms.  The script fits the Steiner closed forms first, then
corrects each by its mesh/closed-form ratio at 40,962 vertices and re-solves to a fixed point.

- icosahedron: ``rounding = 0.3461`` (one parameter; core edge 0.793);
- platelet: ``aspect = 0.10659``, ``rounding = 0.11544`` (side 2.490, height 0.2654 after
  scaling).  SPEC's nominal aspect is 0.1; ``aspect=0.1`` remains available.

Because the mesh E_W converges at first order (below), the defaults are tied to 40,962
vertices: at other resolutions the mesh E_W differs from Table 1, and the closed-form values lie
above it.  The residuals and the alternatives tried are in ``docs/notes.md``.

Discretisation: the offset surfaces are C^1 with curvature jumps at the junctions of faces,
cylinders and spheres; the vertex-based discrete Willmore energy therefore converges to the
Steiner value at first order only, whereas area, volume, ``E_G`` and ``int H`` converge at second
order.

Platelet meshing is coarse-to-fine (``shapes.rounding.mesh_offset_surface`` with
``base_level=3``): the 642-vertex mesh is relaxed from the premap, then subdivided and relaxed
10 steps per level.
"""
from __future__ import annotations

import inspect
import numbers
from dataclasses import dataclass, field

import numpy as np

from relax.mesh.defects import Defects, snap_to_vertices
from relax.mesh.base import Mesh
from relax.mesh.quality import mesh_quality

from .defects import DEFAULT_CORE, icosahedral_defects, platelet_defects
from .names import TEMPLATE_NAMES
from .polyhedra import UNIT_VOLUME, icosahedron as sharp_icosahedron, prism_side_for_unit_volume

# The meshing module (numba kernels, scipy) is imported by the builders when they run, not here:
# a template loaded from the disk cache (:func:`make_template`) needs neither.

__all__ = [
    "Template",
    "TemplateError",
    "TEMPLATE_NAMES",
    "ICOSAHEDRON_ROUNDING",
    "PLATELET_ROUNDING",
    "PLATELET_ASPECT",
    "MIN_VERTICES",
    "MAX_VERTICES",
    "sphere",
    "icosahedron",
    "platelet",
    "make_template",
]

ICOSAHEDRON_ROUNDING = 0.3461
PLATELET_ROUNDING = 0.11544
PLATELET_ASPECT = 0.10659
MIN_VERTICES = 642
MAX_VERTICES = 2_621_442

# meshing parameters (see shapes.rounding.mesh_offset_surface)
_ICO_MESHING = {"premap": (1.0, 1.0, 1.0), "iterations": 30, "grading": 0.0, "max_size_ratio": 1.0}
_PLATELET_MESHING = {"premap": (2.6, 2.6, 0.3), "iterations": 100, "grading": 0.15, "max_size_ratio": 2.0,
                     "base_level": 3, "refine_iterations": 10, "rotate_z": 30.0}


class TemplateError(ValueError):
    """Invalid template request."""


@dataclass(frozen=True, eq=False)
class Template:
    """A template droplet surface with its defects.

    Parameters
    ----------
    name : str
    mesh : relax.mesh.Mesh
        Closed, outward oriented, volume ``4 pi / 3``, centred.
    defects : relax.mesh.defects.Defects
    defect_vertices : (k,) int64
        Mesh vertex each defect is snapped to.
    meta : dict
        Shape parameters and mesh statistics (``rounding``,
        ``rounding_before_scaling``, sizes before/after scaling, ``level``,
        ``n_vertices``, ``quality`` with the obtuse fraction and edge-length
        statistics, ``steiner`` closed forms for the rounded shapes).
    """

    name: str
    mesh: Mesh
    defects: Defects
    defect_vertices: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        dv = np.ascontiguousarray(np.asarray(self.defect_vertices, dtype=np.int64))
        if dv.shape != (len(self.defects),):
            raise TemplateError(f"defect_vertices has shape {dv.shape}, expected ({len(self.defects)},)")
        if dv.min() < 0 or dv.max() >= self.mesh.n_vertices:
            raise TemplateError("defect_vertices out of range")
        dv.setflags(write=False)
        object.__setattr__(self, "defect_vertices", dv)

    def arrays(self):
        """``(vertices, faces, defects, defect_vertices)`` with writable copies of the arrays.

        Pass these to the compiled kernels (relaxation, stress, Table 1): the template's own arrays
        are read-only, and numba would compile, and cache, a second version of every kernel for
        read-only arguments.
        """
        return (np.array(self.mesh.vertices), np.array(self.mesh.faces), self.defects,
                np.array(self.defect_vertices))


def _check_n(n_vertices):
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, numbers.Integral):
        if isinstance(n_vertices, numbers.Real) and not isinstance(n_vertices, bool) \
                and np.isfinite(n_vertices) and float(n_vertices).is_integer():
            n_vertices = int(n_vertices)
        else:
            raise TemplateError(f"n_vertices must be an integer, got {n_vertices!r}")
    n = int(n_vertices)
    if n < MIN_VERTICES:
        raise TemplateError(f"n_vertices must be at least {MIN_VERTICES}, got {n}")
    if n > MAX_VERTICES:
        raise TemplateError(f"n_vertices must be at most {MAX_VERTICES}, got {n}")
    return n


def _check_core(core):
    try:
        c = float(core)
    except (TypeError, ValueError):
        raise TemplateError(f"core must be a number, got {core!r}") from None
    if not np.isfinite(c) or c < 0:
        raise TemplateError(f"core must be finite and >= 0, got {core!r}")
    return c


def _finish(name, x, f, defects, meta):
    """Centre on the volume centroid, scale to volume 4 pi / 3, snap defects."""
    x = np.asarray(x, dtype=np.float64)
    a, b, c = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    tv = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    V = tv.sum()
    if V < 0:
        f = np.ascontiguousarray(f[:, ::-1])
        tv, V = -tv, -V
    centroid = (tv[:, None] * (a + b + c)).sum(axis=0) / (4.0 * V)
    x = x - centroid
    scale = float(np.cbrt(UNIT_VOLUME / V))
    x = x * scale
    mesh = Mesh(x, f)
    idx = snap_to_vertices(defects.positions, mesh.vertices, center=np.zeros(3))
    # distance of each snapped vertex from the ray through its defect direction
    p = defects.positions / np.linalg.norm(defects.positions, axis=1)[:, None]
    w = mesh.vertices[idx]
    snap_dist = np.linalg.norm(w - np.einsum("ij,ij->i", w, p)[:, None] * p, axis=1)
    q = mesh_quality(mesh.vertices, mesh.faces, topology=mesh.topology)
    meta = dict(meta)
    meta.update({
        "name": name,
        "n_vertices": mesh.n_vertices,
        "n_faces": mesh.n_faces,
        "mesh_scale": scale,
        "centroid_shift": centroid.tolist(),
        "volume": mesh.volume,
        "z_wall": float(mesh.vertices[:, 2].max()),
        "quality": q,
        "obtuse_fraction": q["obtuse_fraction"],
        "core": float(defects.core[0]) if len(defects) else 0.0,
        "snap_distance_max": float(snap_dist.max()),
    })
    mesh = Mesh(mesh.vertices, mesh.faces, validate=False, meta=dict(meta))
    return Template(name, mesh, defects, idx, meta)


def sphere(n_vertices=10242, core=DEFAULT_CORE):
    """Unit-volume sphere template with the icosahedral defect layout.

    Parameters
    ----------
    n_vertices : int
        ``10 * 4**k + 2`` gives the geodesic icosphere aligned with the
        icosahedron (face normal to +z); other counts a Fibonacci sphere.
    core : float
        Gaussian core size of the defects, units of R.

    Returns
    -------
    Template
    """
    from . import rounding as rnd

    n = _check_n(n_vertices)
    core = _check_core(core)
    u, f, level = rnd.sphere_points(n)
    meta = {"shape": "sphere", "level": level, "construction": "icosphere" if level is not None else "fibonacci"}
    return _finish("sphere", u, f, icosahedral_defects(core), meta)


def icosahedron(n_vertices=10242, rounding=ICOSAHEDRON_ROUNDING, core=DEFAULT_CORE):
    """Rounded icosahedron template (Minkowski sum of an icosahedron and a ball).

    Parameters
    ----------
    n_vertices : int
    rounding : float
        Ball radius ``rho`` at R = 1, in (0, 1).
    core : float

    Returns
    -------
    Template
        ``meta`` holds ``rounding``, ``rounding_before_scaling`` (rho relative to
        the sharp icosahedron, before rounding, of volume 4 pi / 3: the shape is
        that icosahedron with its edges rounded off at this radius, then scaled
        to R = 1), ``edge`` (core edge), ``bounding_edge``, and the Steiner
        closed forms under ``steiner``.
    """
    from . import rounding as rnd

    n = _check_n(n_vertices)
    core = _check_core(core)
    try:
        c = rnd.icosahedron_core(rounding)
    except ValueError as e:
        raise TemplateError(str(e)) from None
    rho = float(rounding)
    x, f, level = rnd.mesh_offset_surface(c["vertices"], c["faces"], rho, n, **_ICO_MESHING)
    v0, _, _ = sharp_icosahedron()
    e0 = float(np.linalg.norm(v0[0] - v0[np.argsort(np.linalg.norm(v0 - v0[0], axis=1))[1]]))
    lam = c["bounding_edge"] / e0
    meta = {"shape": "icosahedron", "level": level, "construction": "minkowski_offset",
            "rounding": rho, "rounding_before_scaling": rho / lam, "scale_from_sharp": 1.0 / lam,
            "edge": c["edge"], "bounding_edge": c["bounding_edge"],
            "bounding_edge_before_scaling": e0, "steiner": c["steiner"], "meshing": dict(_ICO_MESHING)}
    return _finish("icosahedron", x, f, icosahedral_defects(core), meta)


def platelet(n_vertices=10242, rounding=PLATELET_ROUNDING, aspect=PLATELET_ASPECT, core=DEFAULT_CORE):
    """Rounded hexagonal platelet template.

    Parameters
    ----------
    n_vertices : int
    rounding : float
        Rounding radius ``rho`` at R = 1, ``0 < rho <= h / 2``.
    aspect : float
        ``h / s`` of the sharp prism before rounding.  SPEC's nominal value
        is 0.1; the default 0.10659 (6.6 % above it) is the Table 1
        calibration at 40,962 vertices (module docstring).
    core : float

    Returns
    -------
    Template
        ``meta`` holds ``rounding``, ``rounding_before_scaling`` (relative to the
        sharp prism of volume 4 pi / 3 and the same aspect), ``side``/``height``
        of the sharp prism before (``*_before_scaling``) and after scaling,
        ``core_side``/``core_height`` and ``steiner``.
    """
    from . import rounding as rnd

    n = _check_n(n_vertices)
    core = _check_core(core)
    try:
        c = rnd.prism_core(rounding, aspect)
    except ValueError as e:
        raise TemplateError(str(e)) from None
    rho = float(rounding)
    aspect = float(aspect)
    x, f, level = rnd.mesh_offset_surface(c["vertices"], c["faces"], rho, n, **_PLATELET_MESHING)
    s0 = prism_side_for_unit_volume(aspect)
    lam = c["side"] / s0
    meta = {"shape": "platelet", "level": level, "construction": "rounded_prism",
            "rounding": rho, "rounding_before_scaling": rho / lam, "scale_from_sharp": 1.0 / lam,
            "aspect": aspect, "side": c["side"], "height": c["height"],
            "side_before_scaling": s0, "height_before_scaling": aspect * s0,
            "core_side": float(c["core_side"]), "core_height": float(c["core_height"]),
            "flat_core": c["flat"], "steiner": c["steiner"], "meshing": dict(_PLATELET_MESHING)}
    return _finish("platelet", x, f, platelet_defects(aspect, core), meta)


_BUILDERS = {"sphere": sphere, "icosahedron": icosahedron, "platelet": platelet}


def _cache_key(name, fn, kw):
    """The construction arguments of ``fn(**kw)`` with defaults filled in, as plain numbers (the cache
    key), or None when one of them is not a finite number (the builder then reports it)."""
    bound = inspect.signature(fn).bind(**kw)
    bound.apply_defaults()
    args = {}
    for k, v in bound.arguments.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            return None
        if k == "n_vertices":
            try:
                v = _check_n(v)
            except TemplateError:
                return None
        else:
            v = float(v)
            if not np.isfinite(v):
                return None
        args[k] = v
    return {"kind": "template", "builder": name, "args": args}


def _pack(t):
    arrays = {"vertices": t.mesh.vertices, "faces": t.mesh.faces, "defect_vertices": t.defect_vertices,
              "defects_positions": t.defects.positions, "defects_q": t.defects.q,
              "defects_q_off": t.defects.q_off, "defects_core": t.defects.core}
    doc = {"name": t.name, "meta": t.meta, "mesh_meta": t.mesh.meta, "defects_meta": t.defects.meta,
           "defects_check": t.defects.check}
    return arrays, doc


def _unpack(a, doc):
    defects = Defects(a["defects_positions"], a["defects_q"], a["defects_q_off"], a["defects_core"],
                      check=doc["defects_check"], meta=doc["defects_meta"])
    mesh = Mesh(a["vertices"], a["faces"], validate=False, meta=doc["mesh_meta"])
    return Template(doc["name"], mesh, defects, a["defect_vertices"], doc["meta"])


def make_template(name, *, cache=None, **kw):
    """Build template ``name`` ("sphere", "icosahedron" or "platelet") with keyword arguments.

    The result is kept in a disk cache (:mod:`shapes.cache`) keyed by the shape, every
    construction argument, the code version and the platform: the second request of the same
    template, in any process, loads it (milliseconds) instead of building it (seconds), and the
    loaded template is bit-identical to a fresh build.  ``cache=False`` builds afresh and leaves the
    cache alone; ``DROPLET_RELAX_CACHE=off`` does so everywhere.

    Parameters
    ----------
    name : {"sphere", "icosahedron", "platelet"}
        Case-insensitive.
    cache : bool, optional
        False: build afresh, without the disk cache; None (default): follow ``$DROPLET_RELAX_CACHE``.
    **kw
        The builder's arguments: ``n_vertices`` and ``core`` for every shape, ``rounding`` for the
        icosahedron, ``rounding`` and ``aspect`` for the platelet (see :func:`sphere`,
        :func:`icosahedron`, :func:`platelet`).

    Returns
    -------
    Template

    Raises
    ------
    TemplateError
        Unknown name or argument, or an invalid argument value.

    Examples
    --------
    The 642-vertex sphere encloses exactly the unit sphere's volume 4π/3, carries the 12
    disclinations and 20 sinks of the icosahedral layout, and its discrete Willmore energy
    ``2 ∫ H² dA`` is near the continuum 8π:

    >>> import numpy as np
    >>> from relax.energy.willmore import willmore_energy
    >>> t = make_template("sphere", n_vertices=642)
    >>> t.mesh.n_vertices, len(t.defects), int(t.defects.q.sum())
    (642, 32, 12)
    >>> round(t.mesh.volume / (4 * np.pi / 3), 12)
    1.0
    >>> v, f, defects, dv = t.arrays()
    >>> round(willmore_energy(v, f) / np.pi, 1)          # E_W / π, 8 on the continuum sphere
    8.0

    The default rounded icosahedron's closed-form (Steiner) E_W, which its meshes converge to at
    first order (Table 1 of the paper: 49.2, matched by the 40,962-vertex mesh):

    >>> round(make_template("icosahedron", n_vertices=642).meta["steiner"]["E_W"], 1)
    50.2
    """
    if not isinstance(name, str):
        # a Template (or anything else) in place of its name: name the type, not a page of arrays
        raise TemplateError(f"template name must be a string ({', '.join(TEMPLATE_NAMES)}), got a "
                            f"{type(name).__name__}" + (f" (the {name.name!r} template: pass its name)"
                                                        if isinstance(getattr(name, 'name', None), str) else ""))
    if name.lower() not in _BUILDERS:
        raise TemplateError(f"unknown template {name!r}; choose one of {', '.join(TEMPLATE_NAMES)}")
    name = name.lower()
    fn = _BUILDERS[name]
    allowed = set(inspect.signature(fn).parameters)
    bad = sorted(set(kw) - allowed)
    if bad:
        raise TemplateError(f"template {name!r} takes {sorted(allowed)}, got unexpected {bad}")
    key = None if cache is False else _cache_key(name, fn, kw)
    if key is None:
        return fn(**kw)
    from . import cache as _cache

    label = f"{name}-{key['args']['n_vertices']}"
    return _cache.get_or_build(label, key, lambda: fn(**kw), _pack, _unpack, enabled=cache)
