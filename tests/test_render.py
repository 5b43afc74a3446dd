"""Off-screen renders (relax.viz.render): PNGs written, one window reused, colour maps, no pyvista."""
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from relax.viz import colormaps

ROOT = Path(__file__).resolve().parents[1]


def png_size(path):
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def png_pixels(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOImage import vtkPNGReader

    r = vtkPNGReader()
    r.SetFileName(str(path))
    r.Update()
    img = r.GetOutput()
    w, h, _ = img.GetDimensions()
    return vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)


@pytest.fixture(scope="module")
def surface():
    from relax.mesh import geometry as geo
    from shapes.templates import make_template

    t = make_template("icosahedron", n_vertices=642)
    v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
    return v, f, geo.mean_curvature(v, f)


@pytest.fixture(scope="module")
def render(tmp_path_factory, surface):
    from relax.viz import render as R

    v, f, H = surface
    try:
        R.render_field(tmp_path_factory.mktemp("probe") / "probe.png", v, f, H)
    except Exception as exc:  # no off-screen GL here
        pytest.skip(f"off-screen rendering unavailable: {exc}")
    return R


def test_picture_is_written_through_one_reused_window(render, surface, tmp_path):
    v, f, H = surface
    before = render._renderer()
    n0 = before.pictures
    p1 = render.render_field(tmp_path / "a.png", v, f, H, label="H (1/R)", title="a", cmap="coolwarm")
    p2 = render.render_field(tmp_path / "b.png", v, f, v[:, 2], label="z", title="b", window_size=(400, 300),
                             view="top")
    assert render._renderer() is before and before.pictures == n0 + 2
    assert png_size(p1) == (900, 800) and png_size(p2) == (400, 300)
    px = png_pixels(p1)
    assert (px[..., :3] < 200).any(axis=-1).mean() > 0.05          # a surface, not a white page
    assert not [q for q in tmp_path.iterdir() if ".tmp" in q.name]


def test_views_and_log_scale(render, surface, tmp_path):
    v, f, H = surface
    s2 = (v[:, 0] ** 2 + 1e-3)
    a = render.render_field(tmp_path / "iso.png", v, f, s2, log_scale=True, clim=(1e-3, s2.max()), cmap="inferno")
    b = render.render_field(tmp_path / "side.png", v, f, s2, log_scale=True, clim=(1e-3, s2.max()), cmap="inferno",
                            view="side")
    assert not np.array_equal(png_pixels(a), png_pixels(b))
    with pytest.raises(ValueError, match="log_scale"):
        render.render_field(tmp_path / "bad.png", v, f, s2, log_scale=True, clim=(0.0, 1.0))


def test_argument_checks(surface, tmp_path):
    from relax.viz.render import render_field

    v, f, H = surface
    p = tmp_path / "x.png"
    p.write_bytes(b"keep")
    with pytest.raises(FileExistsError):
        render_field(p, v, f, H)
    assert p.read_bytes() == b"keep"
    with pytest.raises(ValueError, match="shape"):
        render_field(tmp_path / "y.png", v, f, H[:-1])
    with pytest.raises(ValueError, match="view"):
        render_field(tmp_path / "y.png", v, f, H, view="front")


@pytest.mark.parametrize("name", colormaps.NAMES)
def test_builtin_colour_maps_are_matplotlibs(name):
    import matplotlib

    want = np.round(matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3] * 255)
    assert np.array_equal(colormaps.lookup_table(name), want)
    assert np.array_equal(colormaps.lookup_table(name + "_r"), want[::-1])
    assert colormaps.lookup_table("plasma").shape == (256, 3)
    with pytest.raises(ValueError):
        colormaps.lookup_table("no-such-map")


def test_render_imports_neither_pyvista_nor_matplotlib(tmp_path):
    code = ("import sys, numpy as np\n"
            "from shapes.templates import make_template\n"
            "from relax.viz.render import render_field\n"
            "t = make_template('sphere', n_vertices=642)\n"
            "v = np.array(t.mesh.vertices)\n"
            "try:\n"
            f"    render_field({str(tmp_path / 'p.png')!r}, v, t.mesh.faces, v[:, 2], cmap='coolwarm')\n"
            "except Exception as exc:\n"
            "    print('skip', exc)\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'pyvista', 'matplotlib', 'vtk'}))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout + out.stderr
    assert "bad X server" not in out.stderr and "WARN" not in out.stderr
