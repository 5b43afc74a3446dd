"""Off-screen pictures and movies through pyvista (relax.viz.render): one plotter reused, each picture
drawn afresh, titled movies, no display and no VTK warnings."""
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def png_size(path):
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def pixels(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def ink(img):
    """Fraction of pixels that are not white: a surface, not a blank page."""
    return float((np.asarray(img)[..., :3] < 200).any(axis=-1).mean())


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


def test_picture_is_written_through_one_reused_plotter(render, surface, tmp_path):
    v, f, H = surface
    before = render._renderer()
    n0 = before.pictures
    p1 = render.render_field(tmp_path / "a.png", v, f, H, label="H (1/R)", title="a", cmap="coolwarm")
    p2 = render.render_field(tmp_path / "b.png", v, f, v[:, 2], label="z", title="b", window_size=(400, 300),
                             view="top")
    assert render._renderer() is before and before.pictures == n0 + 2
    assert png_size(p1) == (900, 800) and png_size(p2) == (400, 300)
    assert ink(pixels(p1)) > 0.05 and pixels(p1).std() > 20          # a surface, not a white page
    assert not [q for q in tmp_path.iterdir() if ".tmp" in q.name]


def test_each_picture_shows_its_own_surface(render, surface):
    """A reused plotter must draw every picture afresh (pyvista's screenshot renders only the first time)."""
    v, f, H = surface
    a = render.render_image(v, f, H, window_size=(200, 200), scalar_bar=False)
    b = render.render_image(v * [1.0, 1.0, 0.3], f, H, window_size=(200, 200), scalar_bar=False)
    c = render.render_image(v, f, H, window_size=(200, 200), scalar_bar=False)
    assert np.array_equal(a, c)
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 5           # the flattened shape looks different


def test_views_and_log_scale(render, surface, tmp_path):
    v, f, H = surface
    s2 = (v[:, 0] ** 2 + 1e-3)
    a = render.render_field(tmp_path / "iso.png", v, f, s2, log_scale=True, clim=(1e-3, s2.max()), cmap="inferno")
    b = render.render_field(tmp_path / "side.png", v, f, s2, log_scale=True, clim=(1e-3, s2.max()), cmap="inferno",
                            view="side")
    c = render.render_field(tmp_path / "dir.png", v, f, s2, log_scale=True, clim=(1e-3, s2.max()), cmap="inferno",
                            view=(0.0, -1.0, 0.0))
    assert not np.array_equal(pixels(a), pixels(b))
    assert np.array_equal(pixels(b), pixels(c))                       # "side" is the -y direction
    with pytest.raises(ValueError, match="log_scale"):
        render.render_field(tmp_path / "bad.png", v, f, s2, log_scale=True, clim=(0.0, 1.0))


def test_argument_checks(surface, tmp_path):
    from relax.viz.render import render_field, write_movie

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
    with pytest.raises(ValueError, match=r"\.gif or an \.mp4"):
        write_movie(tmp_path / "m.avi", [])
    with pytest.raises(ValueError, match="no frames"):
        write_movie(tmp_path / "m.gif", [])


def test_movie_frames_share_camera_and_colours(render, surface, tmp_path):
    import imageio.v3 as iio

    v, f, H = surface
    frames = [render.MovieFrame(v * [1.0, 1.0, s], f, H * s, f"frame {k}") for k, s in enumerate((1.0, 0.6, 0.3))]
    path = render.write_movie(tmp_path / "m.gif", frames, label="H", cmap="coolwarm", window_size=(320, 280))
    movie = iio.imread(path, index=None)
    assert movie.shape[:3] == (3, 280, 320)
    blank = np.full(movie.shape[1:], 255, dtype=np.uint8)
    assert all(fr[..., :3].std() > blank.std() + 10 for fr in movie)
    assert ink(movie[2]) < ink(movie[0])           # one camera: the flattened frame covers less of it
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return
    import imageio.v2 as iio2

    mp4 = render.write_movie(tmp_path / "m.mp4", frames, window_size=(320, 280))
    assert iio2.get_reader(mp4).count_frames() == 3


def test_headless_window_choice(monkeypatch):
    from relax.viz.render import headless_window

    monkeypatch.setenv("DISPLAY", ":0")
    assert headless_window() is None
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert headless_window() in ("vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow", None)


def test_a_picture_prints_no_vtk_warnings(tmp_path):
    """On this headless machine: no "bad X server connection", no VTK WARN lines; pyvista only when drawing."""
    code = ("import sys, numpy as np\n"
            "from shapes.templates import make_template\n"
            "import relax.viz.render as R\n"
            "assert 'pyvista' not in sys.modules\n"
            "t = make_template('sphere', n_vertices=642)\n"
            "v = np.array(t.mesh.vertices)\n"
            "try:\n"
            f"    R.render_field({str(tmp_path / 'p.png')!r}, v, t.mesh.faces, v[:, 2], cmap='coolwarm')\n"
            "    print(R._renderer().plotter.render_window.GetClassName())\n"
            "except Exception as exc:\n"
            "    print('skip', exc)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    if out.stdout.startswith("skip"):
        pytest.skip(out.stdout)
    assert "bad X server" not in out.stderr and "WARN" not in out.stderr, out.stderr
    assert png_size(tmp_path / "p.png") == (900, 800)
