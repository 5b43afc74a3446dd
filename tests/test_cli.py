"""The command line: ``droplet-relax`` (relax.cli), its subcommands and the scripts/ wrappers."""
import os
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import relax.cli as cli

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
HEAVY = {"numpy", "scipy", "numba", "matplotlib", "pyvista", "vtk", "vtkmodules", "meshio"}


def run(*argv, **kw):
    return subprocess.run([sys.executable, *map(str, argv)], env=ENV, capture_output=True, text=True, **kw)


def test_top_level_help_lists_every_command():
    r = run("-m", "relax.cli", "--help")
    assert r.returncode == 0, r.stderr
    for name in cli.COMMANDS:
        assert name in r.stdout
    assert run("-m", "relax.cli").returncode == 2
    bad = run("-m", "relax.cli", "no-such-command")
    assert bad.returncode == 2 and "unknown command" in bad.stderr
    v = run("-m", "relax.cli", "--version")
    assert v.returncode == 0 and v.stdout.startswith("droplet-relax ")


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_every_subcommand_has_help(name):
    r = run("-m", "relax.cli", name, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: droplet-relax {name}")


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_scripts_are_wrappers_of_the_same_main(name):
    module, script, _ = cli.COMMANDS[name]
    ns = runpy.run_path(str(ROOT / "scripts" / script), run_name="not_main")
    mod = __import__(f"relax.cli.{module}", fromlist=["main"])
    assert ns["main"] is mod.main
    r = run(ROOT / "scripts" / script, "--help")
    assert r.returncode == 0 and r.stdout.startswith(f"usage: {script}")


@pytest.mark.parametrize("name", sorted(set(cli.COMMANDS) - {"delta-gamma"}))
def test_help_loads_no_numerics(name):
    """--help parses before importing the library (delta-gamma shows physical defaults: numpy only)."""
    code = ("import sys, relax.cli\n"
            "try:\n"
            f"    relax.cli.main([{name!r}, '--help'])\n"
            "except SystemExit:\n"
            "    pass\n"
            f"sys.stderr.write(repr(sorted({{m.split('.')[0] for m in sys.modules}} & set({sorted(HEAVY)!r}))))\n")
    r = run("-c", code)
    assert r.stderr.strip() == "[]"


def test_in_process_dispatch(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["relax", "--help"])
    assert e.value.code == 0
    assert "usage: droplet-relax relax" in capsys.readouterr().out
    assert cli.main(["table1", "--mesh", "/nonexistent/x.msh"]) == 2


def test_entry_point_is_declared():
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert meta["project"]["scripts"]["droplet-relax"] == "relax.cli:run"
    exe = shutil.which("droplet-relax")
    if exe is None:
        pytest.skip("droplet-relax is not installed in this environment (pip install -e .)")
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, env=ENV)
    assert r.returncode == 0 and "commands:" in r.stdout


def test_help_defaults_match_the_library():
    from relax.cli import table1
    from relax.tables import table1 as lib

    assert table1.DEFAULT_VERTICES == lib.DEFAULT_VERTICES


@pytest.mark.parametrize("render", [False, True])
def test_a_relaxation_imports_neither_pyvista_nor_matplotlib(tmp_path, render):
    out = tmp_path / "run"
    argv = ["--shape", "sphere", "--vertices", "642", "--r", "1", "--gamma", "2.5", "--max-iter", "5",
            "--out", str(out), "--quiet"] + ([] if render else ["--no-render"])
    code = ("import sys, runpy\n"
            f"sys.argv = ['relax_shape.py'] + {argv!r}\n"
            "try:\n"
            f"    runpy.run_path({str(ROOT / 'scripts' / 'relax_shape.py')!r}, run_name='__main__')\n"
            "except SystemExit as e:\n"
            "    assert e.code == 0, e.code\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'pyvista', 'matplotlib', 'vtkmodules', 'meshio'}))\n")
    r = run("-c", code)
    assert r.returncode == 0, r.stderr
    loaded = r.stdout.strip().splitlines()[-1]
    summary = (out / "summary.json").read_text()
    if render and '"png": "final.png"' in summary:       # pyvista draws it (and loads VTK and matplotlib)
        assert loaded == "['matplotlib', 'meshio', 'pyvista', 'vtkmodules']"
    else:                                               # meshio writes the .vtu files
        assert loaded == "['meshio']"
    assert "bad X server" not in r.stderr and "WARN" not in r.stderr, r.stderr


def test_finish_in_process_is_sys_exit():
    """Called anywhere but as the started program (here: inside pytest) finish() is sys.exit."""
    with pytest.raises(SystemExit) as e:
        cli.finish(3, ROOT / "scripts" / "relax_shape.py")
    assert e.value.code == 3
    with pytest.raises(SystemExit) as e:
        cli.finish(None, __file__)
    assert e.value.code == 0


def test_fast_exit_keeps_output_and_exit_codes(tmp_path):
    import json

    r = run(ROOT / "scripts" / "table1.py", "--vertices", "642", "--json")
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)) >= {"sphere", "icosahedron", "platelet"}
    r = run(ROOT / "scripts" / "relax_shape.py", "--shape", "sphere", "--r", "1", "--quiet")
    assert r.returncode == 2 and "missing required options: --gamma, --out" in r.stderr
    code = ("import atexit, sys\n"
            f"atexit.register(lambda: open({str(tmp_path / 'handler_ran')!r}, 'w').close())\n"
            "from relax.cli import finish\n"
            "print('done', flush=False)\n"
            "finish(4, __file__)\n")
    (tmp_path / "prog.py").write_text(code)
    r = run(tmp_path / "prog.py")
    assert r.returncode == 4 and r.stdout == "done\n" and (tmp_path / "handler_ran").exists()


def test_write_figures_draws_once_and_saves_every_path(tmp_path, monkeypatch):
    """One figure object for all requested files; each file is the format its name says."""
    from relax.viz import plots
    from relax.workflows.cli import write_figures
    from relax.tables import load_table
    from relax import phase

    calls = []
    real = plots.plot_phase_diagram

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(plots, "plot_phase_diagram", counted)
    pd = phase.phase_diagram(load_table("paper"), 4.0, [0.0], r_range=(1.0, 100.0), gamma_range=(0.0, 1.3),
                             n_r=40, n_gamma=30)
    paths = [str(tmp_path / "a.png"), str(tmp_path / "a.svg")]
    write_figures(paths, "plot_phase_diagram", pd)
    assert len(calls) == 1
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "a.svg").read_bytes()[:2000]
    write_figures([], "plot_phase_diagram", pd)
    assert len(calls) == 1


def test_library_loaded_freezes_once_per_process():
    """The first call moves every object made so far out of the collector's generations; a second call
    (a caller running several commands in one interpreter) freezes nothing more."""
    code = ("import gc\nfrom relax.cli import library_loaded\nassert gc.get_freeze_count() == 0\n"
            "library_loaded()\na = gc.get_freeze_count()\nkeep = [[i] for i in range(1000)]\n"
            "library_loaded()\nprint(a, gc.get_freeze_count())\n")
    r = run("-c", code)
    assert r.returncode == 0, r.stderr
    a, b = map(int, r.stdout.split())
    assert a > 1000 and b == a
