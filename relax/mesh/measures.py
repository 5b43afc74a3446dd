"""Array coercion, enclosed volume and the equivalent radius: the measures every layer needs.

Plain numpy, no compiled kernel and no scipy, so that :class:`relax.mesh.Mesh` and a cached
template load without the numerical stack (``import shapes.templates`` stays light).
:mod:`relax.mesh.geometry` re-exports the coercion and the radius; its ``enclosed_volume`` is the
same formula compiled (one pass over the faces, for the relaxer's per-evaluation volume), equal
to this one to rounding.
"""
from __future__ import annotations

import numpy as np

__all__ = ["as_arrays", "as_mesh_arrays", "enclosed_volume", "equivalent_radius"]


def as_arrays(vertices, faces):
    """The arrays a kernel takes: contiguous ``vertices (n, 3) float64``, ``faces (m, 3) int64``.

    Coercion only (no copy when the input already is such a writable array, no validation): the
    one converter of every public wrapper of the kernels, here and in :mod:`relax.energy`.  A
    read-only array (a frozen :class:`relax.mesh.Mesh`'s, a cached template's) is copied: numba
    compiles a separate specialisation of every kernel for read-only arguments, so the kernels
    only ever see writable ones (one compiled specialisation each).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if not v.flags.writeable:
        v = v.copy()
    if not f.flags.writeable:
        f = f.copy()
    return v, f


def as_mesh_arrays(vertices, faces, error=ValueError):
    """:func:`as_arrays` plus the shape check of a public entry point: ``(n, 3)`` and ``(m, 3)``, else
    ``error`` (the caller's exception class: MeshError, StressError, ...) naming the bad shape."""
    v, f = as_arrays(vertices, faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise error(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise error(f"faces must have shape (m, 3), got {f.shape}")
    return v, f


def enclosed_volume(vertices, faces):
    """Signed enclosed volume (a float, positive for outward faces) of ``vertices (n, 3) float64`` and
    ``faces (m, 3) int64``: ``sum a . (b x c) / 6`` over the faces, in plain numpy.

    ``relax.mesh.signed_volume`` is this function; :func:`relax.mesh.geometry.enclosed_volume` is its
    compiled twin for the hot paths (tests/test_geometry.py checks that they agree).
    """
    v, f = as_arrays(vertices, faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def equivalent_radius(volume):
    """``R = (3 V / 4 pi)^(1/3)``, the radius of the sphere of the same volume (the unit of length)."""
    return float(np.cbrt(3.0 * volume / (4.0 * np.pi)))
