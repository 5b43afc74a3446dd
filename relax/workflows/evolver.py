"""Surface Evolver reference runs of the closed droplet (issue 4 benchmark).

The dimensionless droplet energy at R = 1 without defects, buoyancy or
stretching (energies in kappa, lengths in R, ``r = H0 R``) is

    E = E_W - E_H r + Gamma E_C r^2 = 2 int (H - r)^2 dA + (Gamma - 2) r^2 A,

with ``H = (k1 + k2) / 2`` positive on a sphere with outward normals
(:mod:`relax.energy.total`).  This module writes that energy as a Surface
Evolver datafile, runs the ``evolver`` executable (Debian package
``evolver-nox``) on it with gradient and Hessian steps at fixed volume, and
parses the final energy and vertex positions, so that the wall time and the
minimum can be compared with :func:`relax.optimize.minimize.relax_droplet` on the same
mesh.  The triangulation is never remeshed; with ``refinements > 0`` (:func:`command_script`) Evolver
starts from a coarse mesh and refines it (``r``: every triangle into four) up to the final vertex
count, relaxing each level before refining it: its usual coarse-to-fine protocol.

Energy mapping
--------------
Evolver's ``star_perp_sq_mean_curvature`` method (manual, "Named methods")
assigns to each vertex

    h = (1/2) F.N / N.N,        e_v = (h - h_zero)^2 A_v / 3,

where ``F`` is the gradient of area, ``N`` the gradient of enclosed volume at
the vertex and ``A_v`` the area of its facet star.  Since
``dA = 2 H dV`` for a normal displacement, ``F.N / N.N -> 2 H``, so ``h`` is
the *mean* curvature ``(k1 + k2) / 2`` (not the sum), positive on a sphere
whose facets are oriented outward (``h = 1 / R``), and the sum of
``A_v / 3`` is the total area: the quantity tends to ``int (H - h_zero)^2 dA``.
Hence

- quantity modulus ``2`` (the factor of ``E_W = 2 int H^2``),
- ``h_zero = r`` (``H0 R``; the surface is at R = 1),
- facet tension ``(Gamma - 2) r^2`` (the area term left after completing
  the square, ``2 int (H - r)^2 = E_W - 4 r int H + 2 r^2 A``),

and the body carries the volume constraint ``4 pi / 3``.  For a sphere of
radius 1 this gives ``2 (1 - r)^2 4 pi + (Gamma - 2) r^2 4 pi``, which is
``3 pi`` at ``r = 0.5, Gamma = 3``.  Checked numerically in
``tests/test_evolver.py``: on a 642-vertex icosphere at R = 1 the quantity
is ``2 pi`` (``h = k1 + k2 = 2`` or a flipped sign ``h = -1`` would both give
``2 (1.5)^2 4 pi = 18 pi``) and the total is ``3 pi`` within 0.5 %,
with an error that shrinks four-fold per subdivision (+6.8 %, +1.7 %,
+0.44 %, +0.11 % at 42, 162, 642, 2562 vertices).
Hessian steps use ``hessian_normal`` (see :func:`command_script`), so the
converged Evolver surface is stationary under normal vertex motion only.

The discrete values differ from the cotangent-Laplacian energies of
:mod:`relax.energy` at the discretisation-error level, so the two minima
agree only to that accuracy.
"""
from __future__ import annotations

import logging
import math
import os
import re
import shutil
import subprocess
import tempfile
import time

import numpy as np

from ..mesh.geometry import as_arrays, enclosed_volume
from ..mesh.topology import Topology

__all__ = ["UNIT_VOLUME", "evolver_executable", "evolver_available", "evolver_energy_parameters",
           "write_fe", "command_script", "refined_vertex_count", "run_evolver", "evaluate_evolver_energy",
           "EvolverError"]

logger = logging.getLogger(__name__)

UNIT_VOLUME = 4.0 * math.pi / 3.0
"""Volume of the R = 1 droplet."""

_EXECUTABLES = ("evolver", "evolver-nox-d", "evolver-nox")
_TAG = re.compile(r"^EVO_(\w+)((?:\s+\S+)*)\s*$")


class EvolverError(RuntimeError):
    """Evolver failed, timed out or produced unparseable output."""


def evolver_executable():
    """Path of the Surface Evolver executable, or None if none is installed.

    The environment variable ``EVOLVER`` takes precedence over
    ``evolver``, ``evolver-nox-d`` and ``evolver-nox`` on ``PATH``.

    Returns
    -------
    str or None
    """
    env = os.environ.get("EVOLVER")
    if env:
        found = shutil.which(env)
        return found
    for name in _EXECUTABLES:
        found = shutil.which(name)
        if found:
            return found
    return None


def evolver_available():
    """True if a Surface Evolver executable is found (see :func:`evolver_executable`)."""
    return evolver_executable() is not None


def evolver_energy_parameters(r, gamma):
    """Evolver modulus, h_zero and facet tension reproducing E (module docstring).

    Parameters
    ----------
    r : float
        ``H0 R`` (> 0).
    gamma : float
        Gamma.

    Returns
    -------
    dict
        ``modulus`` (2.0), ``h_zero`` (``r``) and ``tension`` (``(gamma - 2) r^2``).
    """
    r = float(r)
    gamma = float(gamma)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"r = H0 R must be positive and finite, got {r}")
    if not math.isfinite(gamma):
        raise ValueError(f"gamma must be finite, got {gamma}")
    return {"modulus": 2.0, "h_zero": r, "tension": (gamma - 2.0) * r * r}


def _check_mesh(vertices, faces):
    v, f = as_arrays(vertices, faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain non-finite values")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("faces index outside the vertex array")
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        raise ValueError("degenerate face (repeated vertex)")
    return v, f


def _edges_and_loops(faces):
    """Unique undirected edges and each face's signed edge loop (1-based)."""
    t = Topology(faces)
    if np.any(t.counts != 2):
        raise ValueError("surface is not a closed 2-manifold: every edge must have exactly two faces")
    # each directed half-edge must occur once (consistent orientation)
    if np.any(t.forward != 1):
        raise ValueError("faces are not consistently oriented")
    sign = np.where(faces < np.roll(faces, -1, axis=1), 1, -1)   # edge k of a face runs i -> j, i < j
    return t.edges, sign * (t.face_edge + 1)


def write_fe(path, vertices, faces, r, gamma, volume=UNIT_VOLUME):
    """Write a Surface Evolver datafile of the droplet energy E.

    The surface is one body with a fixed volume; the bending energy is the
    global quantity ``bend`` (method ``star_perp_sq_mean_curvature``, modulus
    2, parameter ``h_zero = r``) and each facet has tension
    ``(gamma - 2) r^2`` (see the module docstring for the derivation).

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.fe`` file.
    vertices : (n, 3) float64
        Positions in units of R (the energy mapping assumes R = 1).
    faces : (m, 3) int64
        Closed, consistently oriented triangles, outward normals
        (counter-clockwise seen from outside).
    r : float
        ``H0 R``.
    gamma : float
        Gamma.
    volume : float
        Target volume of the body (default ``4 pi / 3``).

    Returns
    -------
    dict
        ``n_vertices``, ``n_edges``, ``n_faces``, ``target_volume``,
        ``initial_volume`` (of the input mesh) and the energy parameters of
        :func:`evolver_energy_parameters`.

    Raises
    ------
    ValueError
        Invalid mesh (not closed, inconsistently oriented, inward normals).
    """
    v, f = _check_mesh(vertices, faces)
    par = evolver_energy_parameters(r, gamma)
    volume = float(volume)
    if not (math.isfinite(volume) and volume > 0):
        raise ValueError(f"volume must be positive, got {volume}")
    edges, loops = _edges_and_loops(f)
    vol0 = enclosed_volume(v, f)
    if not vol0 > 0:
        raise ValueError(f"enclosed volume {vol0} is not positive: faces must be oriented outward")
    out = [
        "// droplet energy E = 2 int (H - r)^2 dA + (Gamma - 2) r^2 A at fixed volume",
        f"// written by relax.workflows.evolver.write_fe: r = {float(r)!r}, Gamma = {float(gamma)!r}",
        "",
        f"parameter h_zero = {par['h_zero']!r}",
        f"quantity bend energy modulus {par['modulus']!r} method star_perp_sq_mean_curvature global",
        "",
        "vertices",
    ]
    out.extend(f"{i + 1} {x!r} {y!r} {z!r}" for i, (x, y, z) in enumerate(v.tolist()))
    out += ["", "edges"]
    out.extend(f"{k + 1} {a + 1} {b + 1}" for k, (a, b) in enumerate(edges.tolist()))
    out += ["", "faces"]
    tension = repr(par["tension"])
    out.extend(f"{k + 1} {a} {b} {c} tension {tension}" for k, (a, b, c) in enumerate(loops.tolist()))
    out += ["", "bodies"]
    out.append("1 " + " ".join(str(k + 1) for k in range(len(f))) + f" volume {volume!r}")
    with open(path, "w", encoding="ascii") as fh:
        fh.write("\n".join(out) + "\n")
    return {"n_vertices": len(v), "n_edges": len(edges), "n_faces": len(f), "target_volume": volume,
            "initial_volume": vol0, **par}


def refined_vertex_count(n_vertices, refinements):
    """Vertices of a closed triangulated surface after ``refinements`` Evolver ``r`` refinements
    (each adds a vertex per edge: ``n -> 4 n - 6``)."""
    n = int(n_vertices)
    for _ in range(int(refinements)):
        n = 4 * n - 6
    return n


def command_script(max_steps=200, tol=1e-8, gradient_steps=5, hessian_command="hessian_seek",
                   hessian_normal=True, dump_vertices=True, refinements=0, coarse_max_steps=None):
    """Evolver command script: gradient steps, then Hessian steps to convergence.

    Every step prints a line ``EVO_STEP <kind> <k> <energy> [<hessian scale>]``.
    The Hessian loop stops when a step with a nonzero scale changes the
    energy by at most ``tol * |E|`` (``EVO_CONVERGED 1``) or after
    ``max_steps`` Hessian steps.  Then the body volume, the area and, if
    requested, the vertex coordinates (``EVO_V id x y z``) are printed and
    Evolver exits.

    With ``refinements > 0`` the run is coarse-to-fine: the same gradient and Hessian steps
    (at most ``coarse_max_steps`` Hessian steps, default ``max_steps``) relax the starting mesh,
    ``r`` refines it (``EVO_REFINE <level> <vertex count>``), and so on; the steps after the last
    refinement are the ones counted above.

    Parameters
    ----------
    max_steps : int
        Maximum number of Hessian steps.
    tol : float
        Relative energy change of one Hessian step counted as converged.
    gradient_steps : int
        Plain ``g`` steps (optimising scale) before the Hessian steps, at
        least 1 if ``max_steps > 0``: the Hessian needs the volume's Lagrange multiplier
        (pressure) that a ``g`` step sets.
    hessian_command : {"hessian_seek", "hessian"}
        ``hessian_seek`` line-searches along the Newton direction (never
        increases the energy); ``hessian`` takes the full Newton step.
    hessian_normal : bool
        Restrict Hessian moves to the surface normal (Evolver's toggle, on by
        default in Evolver and here).  With it off the full 3n-dimensional
        Hessian of this energy is indefinite along the tangential
        (reparametrisation) directions and the Newton steps stall or diverge;
        with it on, the converged surface is stationary for normal motion
        only, its tangential vertex distribution being set by the ``g`` steps.
    dump_vertices : bool
    refinements : int
        ``r`` refinements, each after relaxing the current level (0: a fixed triangulation).
    coarse_max_steps : int, optional
        Hessian steps allowed on each level before a refinement (default ``max_steps``).

    Returns
    -------
    str
    """
    if hessian_command not in ("hessian_seek", "hessian"):
        raise ValueError(f"hessian_command must be 'hessian_seek' or 'hessian', got {hessian_command!r}")
    max_steps = int(max_steps)
    gradient_steps = int(gradient_steps)
    refinements = int(refinements)
    coarse_max_steps = max_steps if coarse_max_steps is None else int(coarse_max_steps)
    tol = float(tol)
    if max_steps < 0 or gradient_steps < 0 or coarse_max_steps < 0 or refinements < 0 or not tol >= 0:
        raise ValueError("max_steps, coarse_max_steps, gradient_steps and refinements must be >= 0 and tol >= 0")
    if max(max_steps, coarse_max_steps if refinements else 0) > 0 and gradient_steps < 1:
        raise ValueError("Hessian steps need gradient_steps >= 1: Evolver sets the volume "
                         "constraint's pressure in a 'g' step")
    lines = [
        "check_increase off",
        "hessian_normal " + ("on" if hessian_normal else "off"),
        "recalc",
        'printf "EVO_START %.17g\\n", total_energy',
    ]
    for level in range(refinements + 1):
        steps = max_steps if level == refinements else coarse_max_steps
        lines += [
            "evo_k := 0",
            f"while (evo_k < {gradient_steps}) do {{ g; evo_k := evo_k + 1; "
            'printf "EVO_STEP g %d %.17g\\n", evo_k, total_energy }',
            "evo_old := total_energy",
            "evo_k := 0",
            "evo_conv := 0",
            f"while (evo_k < {steps} && evo_conv == 0) do {{ {hessian_command}; evo_k := evo_k + 1; "
            'printf "EVO_STEP h %d %.17g %.17g\\n", evo_k, total_energy, last_hessian_scale; '
            f"if (abs(total_energy - evo_old) <= {tol!r} * abs(total_energy) && last_hessian_scale != 0) "
            "then evo_conv := 1; evo_old := total_energy }",
        ]
        if level < refinements:
            lines += ["r", f'printf "EVO_REFINE {level + 1} %d\\n", vertex_count']
    lines += [
        "recalc",
        'printf "EVO_CONVERGED %d\\n", evo_conv',
        'printf "EVO_ENERGY %.17g\\n", total_energy',
        'printf "EVO_BEND %.17g\\n", bend.value',
        'printf "EVO_AREA %.17g\\n", total_area',
        'printf "EVO_VOLUME %.17g\\n", body[1].volume',
    ]
    if dump_vertices:
        lines.append('foreach vertex evo_v do printf "EVO_V %d %.17g %.17g %.17g\\n", '
                     "evo_v.id, evo_v.x, evo_v.y, evo_v.z")
    lines.append("quit 0")
    return "\n".join(lines) + "\n"


def _parse(stdout, n_vertices):
    res = {"start": math.nan, "steps": [], "converged": False, "energy": math.nan, "bend": math.nan,
           "area": math.nan, "volume": math.nan, "refinements": []}
    ids, xyz = [], []
    level = 0
    for line in stdout.splitlines():
        m = _TAG.match(line)
        if not m:
            continue
        tag, rest = m.group(1), m.group(2).split()
        try:
            if tag == "START":
                res["start"] = float(rest[0])
            elif tag == "STEP":
                step = {"kind": rest[0], "k": int(rest[1]), "energy": float(rest[2]), "level": level}
                if len(rest) > 3:
                    step["scale"] = float(rest[3])
                res["steps"].append(step)
            elif tag == "REFINE":
                level = int(rest[0])
                res["refinements"].append({"level": level, "vertices": int(rest[1])})
            elif tag == "CONVERGED":
                res["converged"] = bool(int(rest[0]))
            elif tag in ("ENERGY", "BEND", "AREA", "VOLUME"):
                res[tag.lower()] = float(rest[0])
            elif tag == "V":
                ids.append(int(rest[0]))
                xyz.append([float(t) for t in rest[1:4]])
        except (IndexError, ValueError):
            raise EvolverError(f"cannot parse Evolver output line {line!r}") from None
    verts = None
    if ids:
        ids = np.asarray(ids, dtype=np.int64)
        if len(ids) != n_vertices or not np.array_equal(np.sort(ids), np.arange(1, n_vertices + 1)):
            raise EvolverError(f"Evolver dumped {len(ids)} vertices with unexpected ids; expected 1..{n_vertices}")
        verts = np.empty((n_vertices, 3), dtype=np.float64)
        verts[ids - 1] = np.asarray(xyz, dtype=np.float64)
    res["vertices"] = verts
    return res


def _run(fe_text_writer, script, timeout, executable):
    exe = executable or evolver_executable()
    if exe is None:
        raise EvolverError("Surface Evolver is not installed (no 'evolver' on PATH)")
    with tempfile.TemporaryDirectory(prefix="relax_evolver_") as tmp:
        fe = os.path.join(tmp, "droplet.fe")
        cmd = os.path.join(tmp, "commands.cmd")
        info = fe_text_writer(fe)
        with open(cmd, "w", encoding="ascii") as fh:
            fh.write(script)
        argv = [exe, "-x", "-f", cmd, fe]
        logger.info("running %s", " ".join(argv))
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(argv, cwd=tmp, stdin=subprocess.DEVNULL, capture_output=True,
                                  text=True, timeout=timeout)
        except subprocess.TimeoutExpired as e:
            raise EvolverError(f"Evolver did not finish within {timeout} s") from e
        seconds = time.perf_counter() - t0
    return proc, seconds, info, argv


def run_evolver(vertices, faces, r, gamma, max_steps=200, tol=1e-8, timeout=600.0, gradient_steps=5,
                hessian_command="hessian_seek", hessian_normal=True, volume=UNIT_VOLUME, executable=None,
                refinements=0, coarse_max_steps=None):
    """Minimise E with Surface Evolver at fixed volume, on a fixed or a refined triangulation.

    Parameters
    ----------
    vertices : (n, 3) float64
        Start positions (R = 1 units).
    faces : (m, 3) int64
        Closed, outward oriented triangles.
    r, gamma : float
        Material numbers (``H0 R`` and Gamma).
    max_steps : int
        Maximum number of Hessian steps.
    tol : float
        Convergence: relative energy change of one Hessian step.
    timeout : float
        Seconds before the Evolver process is killed (:class:`EvolverError`).
    gradient_steps : int
        ``g`` steps before the Hessian steps.
    hessian_command : {"hessian_seek", "hessian"}
    hessian_normal : bool
        See :func:`command_script`.
    volume : float
        Volume constraint (default ``4 pi / 3``).
    executable : str, optional
        Evolver binary; default :func:`evolver_executable`.
    refinements : int
        Coarse-to-fine: relax the given (coarse) mesh, refine it (``r``), relax, ... this many
        times (see :func:`command_script`); the result then has
        ``refined_vertex_count(len(vertices), refinements)`` vertices.
    coarse_max_steps : int, optional
        Hessian steps allowed per level before a refinement (default ``max_steps``).

    Returns
    -------
    dict
        ``energy`` (float, final total energy, E in units of kappa),
        ``start_energy``, ``bend`` (the quantity's value), ``area``,
        ``volume`` (final body volume), ``seconds`` (wall time of the Evolver
        process, including reading the datafile), ``steps`` (number of
        Hessian steps after the last refinement), ``gradient_steps``, ``history`` (list of per-step
        dicts ``kind, k, energy, level[, scale]``), ``levels`` (the refinements: level and vertex
        count), ``vertices`` ((n, 3) float64, final positions), ``faces`` (the final triangles
        when refined: None, Evolver's are not read back), ``converged`` (bool), ``command`` (argv list),
        ``script`` (the command file), ``log`` (Evolver's stdout),
        ``stderr``, ``returncode``, and the datafile summary of :func:`write_fe`.

    Raises
    ------
    EvolverError
        Evolver missing, failing, timing out, or its output unparseable.
    """
    v, f = _check_mesh(vertices, faces)
    script = command_script(max_steps=max_steps, tol=tol, gradient_steps=gradient_steps,
                            hessian_command=hessian_command, hessian_normal=hessian_normal,
                            refinements=refinements, coarse_max_steps=coarse_max_steps)
    proc, seconds, info, argv = _run(lambda p: write_fe(p, v, f, r, gamma, volume=volume), script,
                                     timeout, executable)
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-20:])
        raise EvolverError(f"Evolver exited with code {proc.returncode}:\n{tail}")
    parsed = _parse(proc.stdout, refined_vertex_count(len(v), refinements))
    if parsed["vertices"] is None or not math.isfinite(parsed["energy"]):
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-20:])
        raise EvolverError(f"Evolver output lacks the final energy or vertices:\n{tail}")
    hsteps = [s for s in parsed["steps"] if s["kind"] == "h" and s["level"] == refinements]
    logger.info("evolver: E = %.12g after %d Hessian steps in %.3f s (converged %s)",
                parsed["energy"], len(hsteps), seconds, parsed["converged"])
    return {
        **info,
        "energy": parsed["energy"], "start_energy": parsed["start"], "bend": parsed["bend"],
        "area": parsed["area"], "volume": parsed["volume"], "seconds": seconds, "steps": len(hsteps),
        "gradient_steps": sum(1 for s in parsed["steps"] if s["kind"] == "g" and s["level"] == refinements),
        "history": parsed["steps"], "levels": parsed["refinements"], "vertices": parsed["vertices"],
        "faces": None if refinements else f, "converged": parsed["converged"],
        "command": argv, "script": script, "log": proc.stdout, "stderr": proc.stderr,
        "returncode": proc.returncode,
    }


def evaluate_evolver_energy(vertices, faces, r, gamma, timeout=60.0, executable=None):
    """Evolver's energy of a surface as given, without moving it.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    r, gamma : float
    timeout : float
    executable : str, optional

    Returns
    -------
    dict
        ``energy``, ``bend``, ``area``, ``volume`` (Evolver's values) and ``seconds``.
    """
    v, f = _check_mesh(vertices, faces)
    script = command_script(max_steps=0, gradient_steps=0, dump_vertices=False)
    proc, seconds, _, _ = _run(lambda p: write_fe(p, v, f, r, gamma), script, timeout, executable)
    if proc.returncode != 0:
        raise EvolverError(f"Evolver exited with code {proc.returncode}:\n{proc.stdout[-2000:]}")
    parsed = _parse(proc.stdout, len(v))
    return {"energy": parsed["energy"], "bend": parsed["bend"], "area": parsed["area"],
            "volume": parsed["volume"], "seconds": seconds}
