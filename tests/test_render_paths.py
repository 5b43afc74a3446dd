"""``droplet-relax render PATH`` (relax.cli.render, relax.viz.folders, relax.viz.gallery): a run folder gives
final.png and a trajectory GIF, a branch folder its movie, a sweep folder its gallery; the files are opened."""
import csv
import json

import numpy as np
import pytest

from relax.cli import render as cli

pytestmark = pytest.mark.filterwarnings("error")


@pytest.fixture(scope="module", autouse=True)
def _gl(tmp_path_factory):
    from relax.viz.render import render_image

    try:
        render_image(np.eye(3, k=0) + [[0, 0, 0.1], [0, 0.1, 0], [0.1, 0, 0]], np.array([[0, 1, 2]]), np.zeros(3))
    except Exception as exc:  # no off-screen GL here
        pytest.skip(f"off-screen rendering unavailable: {exc}")


def _frames(path):
    import imageio.v3 as iio

    return iio.imread(path, index=None)[..., :3]


def _picture(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


BLANK_STD = 0.0                 # a blank (white) image has no variance


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    from relax.workflows.runner import RunConfig, run_relaxation

    out = tmp_path_factory.mktemp("runs") / "ico"
    run_relaxation(RunConfig(out=str(out), shape="icosahedron", vertices=642, r=0.5, gamma=3.0, upsilon=4.0,
                             render=False), handle_signals=False)
    return out


def test_run_folder_gives_final_png_and_a_trajectory_gif(run_folder, capsys):
    from relax.io import read_pvd

    assert cli.main([str(run_folder), "--window", "400x360"]) == 0
    printed = capsys.readouterr().out
    assert str(run_folder / "final.png") in printed and str(run_folder / "trajectory.gif") in printed
    png = _picture(run_folder / "final.png")
    assert png.shape == (360, 400, 3) and png.std() > BLANK_STD + 20
    movie = _frames(run_folder / "trajectory.gif")
    assert len(movie) == len(read_pvd(run_folder / "trajectory.pvd")) >= 8
    assert movie.shape[1:] == (360, 400, 3)
    assert all(fr.std() > BLANK_STD + 20 for fr in movie)
    assert np.abs(movie[0].astype(int) - movie[-1].astype(int)).mean() > 2     # the icosahedron became a sphere
    # again: the pictures are kept, unless asked; sigma2 goes to its own files
    assert cli.main([str(run_folder)]) == 0
    assert "exists, kept" in capsys.readouterr().out
    assert cli.main([str(run_folder), "--scalars", "sigma2", "--camera", "top", "--window", "300x300"]) == 0
    assert _picture(run_folder / "final_sigma2.png").shape == (300, 300, 3)
    assert len(_frames(run_folder / "trajectory_sigma2.gif")) == len(movie)


def test_bad_requests_are_one_line_errors(run_folder, tmp_path, capsys):
    assert cli.main([str(run_folder), "--scalars", "nope", "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no point data 'nope'" in err and "sigma2" in err
    assert cli.main([str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main([str(run_folder), "--camera", "0,0,0"])
    capsys.readouterr()
    assert cli.main([str(run_folder), "--movie", "x.avi"]) == 2
    assert "--movie must end in .gif or .mp4" in capsys.readouterr().err
    assert cli.main([]) == 2


def _branch(folder, with_csv=True):
    """A synthetic continuation branch: the sphere template relaxed, then squashed twice (three frames)."""
    from relax.io import write_pvd, write_vtu
    from relax.io.series import series_csv
    from relax.stress import solve_stress
    from relax.viz.fields import surface_fields
    from shapes.templates import make_template

    t = make_template("sphere", n_vertices=642)
    v0, f, d, dv = t.arrays()
    folder.mkdir()
    (folder / "frames").mkdir()
    entries, rows = [], []
    for k, (squash, status) in enumerate(((1.0, "minimum"), (0.8, "minimum"), (0.6, "saddle"))):
        v = v0 * [1.0 / np.sqrt(squash), 1.0 / np.sqrt(squash), squash]       # same volume
        fields = surface_fields(v, f, solve_stress(v, f, d, dv))
        name = f"frames/step_{k:04d}.vtu"
        write_vtu(folder / name, v, f, {"H": fields["H"], "sigma2": fields["sigma2"]})
        entries.append((k, name))
        rows.append({"step": k, "parameter": "Pi", "value": 0.1 * k, "E": 10.0 + k, "status": status})
    write_pvd(folder / "branch.pvd", entries)
    if with_csv:
        (folder / "branch.csv").write_text(series_csv(rows))
    return folder


def test_branch_folder_gives_the_branch_movie(tmp_path, capsys):
    from relax.io.series import read_series

    b = _branch(tmp_path / "branch")
    frames = read_series(b / "branch.pvd")
    assert [(fr.step, fr.parameter, fr.value, fr.status) for fr in frames] == [
        (0, "Pi", 0.0, "minimum"), (1, "Pi", 0.1, "minimum"), (2, "Pi", 0.2, "saddle")]
    assert cli.main([str(b), "--window", "320x300"]) == 0
    movie = _frames(b / "branch.gif")
    assert movie.shape == (3, 300, 320, 3)
    assert all(fr.std() > BLANK_STD + 20 for fr in movie)
    band = [(fr[60:240] < 200).any(axis=-1).any(axis=0) for fr in movie]   # columns the shape covers
    width = [np.ptp(np.flatnonzero(b)) for b in band]
    assert width[0] < 0.9 * width[2]          # one camera for all frames: the squashed, wider shape looks wider
    assert _picture(b / "branch.png").shape == (300, 320, 3)
    from relax.viz.folders import frame_title

    assert frame_title("branch", frames[2]) == "branch: step 2, Pi = 0.2, E = 12, saddle"


def test_branch_without_csv_uses_field_data(tmp_path):
    import pyvista as pv

    from relax.io.series import read_series

    b = _branch(tmp_path / "b", with_csv=False)
    frames = read_series(b / "branch.pvd")
    assert [fr.step for fr in frames] == [0, 1, 2] and all(np.isnan(fr.E) for fr in frames)
    m = pv.read(frames[1].file)                # a writer that stores VTK field data (pyvista, VTK)
    m.field_data["step"] = [7]
    m.field_data["E"] = [3.5]
    m.save(frames[1].file)
    fr = read_series(b / "branch.pvd")[1]
    assert (fr.step, fr.E) == (7, 3.5)


def _sweep(folder, pi):
    """A synthetic sweep folder: 2 x 1 grid, two templates, relaxed meshes stood in by templates."""
    from relax.io import write_vtu
    from relax.mesh import geometry as geo
    from relax.workflows.sweep import COLUMNS
    from shapes.templates import make_template

    (folder / "meshes").mkdir(parents=True)
    (folder / "sweep.json").write_text(json.dumps({"r": [1.0, 10.0], "gamma": [0.33], "pi": pi}))
    rows = []
    for point, r in enumerate((1.0, 10.0)):
        for name, status, E in (("sphere", "minimum", 5.0 + point), ("icosahedron", "minimum" if point else
                                                                     "saddle", 4.0 + 2 * point)):
            t = make_template(name, n_vertices=642)
            v, f = np.array(t.mesh.vertices), np.array(t.mesh.faces)
            write_vtu(folder / "meshes" / f"{name}_{point:04d}.vtu", v, f, {"H": geo.mean_curvature(v, f)})
            row = {c: "nan" for c in COLUMNS}
            row.update(point=point, r=r, gamma=0.33, template=name, status=status, E_extrapolated=E,
                       **{"class": "sphere-like" if name == "sphere" else "icosahedral"})
            rows.append(row)
    with open(folder / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return folder


@pytest.mark.parametrize("pi", [0.0, 1e-3])
def test_gallery_of_a_sweep(tmp_path, pi):
    from relax.viz.gallery import gallery_cells, plot_gallery

    s = _sweep(tmp_path / "sweep", pi)
    cells, rs, gammas, got_pi = gallery_cells(s)
    assert rs == [1.0, 10.0] and gammas == [0.33] and got_pi == pi
    # the lowest certified minimum: the sphere at both points (at r = 1 the icosahedron's lower E is a saddle's)
    assert [c["template"] for c in cells[(1.0, 0.33)]] == ["sphere"]
    assert [c["template"] for c in cells[(10.0, 0.33)]] == ["sphere"]            # E 6 < 8
    assert len(gallery_cells(s, every_template=True)[0][(1.0, 0.33)]) == 2
    p = plot_gallery(s, tmp_path / "gallery.png")
    img = _picture(p)
    assert img.shape[0] > 300 and img.shape[1] > 300 and img.std() > BLANK_STD + 20
    q = plot_gallery(s, tmp_path / "every.png", every_template=True)
    assert _picture(q).shape[1] > img.shape[1]        # two thumbnails a cell


def test_sweep_folder_gives_pictures_and_the_gallery(tmp_path):
    s = _sweep(tmp_path / "sweep", 0.0)
    assert cli.main([str(s), "--window", "200x200"]) == 0
    assert sorted(p.name for p in (s / "pictures").iterdir()) == [
        "icosahedron_0000.png", "icosahedron_0001.png", "sphere_0000.png", "sphere_0001.png"]
    assert (s / "gallery.png").stat().st_size > 10_000


def test_a_mesh_file_gives_its_picture(tmp_path, run_folder):
    import trimesh

    from shapes.templates import make_template

    t = make_template("platelet", n_vertices=642)
    trimesh.Trimesh(t.mesh.vertices, t.mesh.faces, process=False).export(tmp_path / "plate.stl")
    assert cli.main([str(tmp_path / "plate.stl"), "--out", str(tmp_path / "pics"), "--window", "240x200"]) == 0
    assert _picture(tmp_path / "pics" / "plate.png").shape == (200, 240, 3)      # H from the geometry
    assert cli.main([str(run_folder / "final.vtu"), "--out", str(tmp_path / "pics"), "--scalars", "K"]) == 0
    assert _picture(tmp_path / "pics" / "final_K.png").std() > 20
