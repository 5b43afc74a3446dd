"""Layer 7: the command line.  ``droplet-relax <command> ...`` and the ``scripts/`` files.

Every command is a module here with ``build_parser()`` and ``main(argv=None)``; ``scripts/*.py``
are thin wrappers around the same ``main``.  A module imports only argparse and the standard
library at import time and loads the library after the arguments are parsed, so ``--help`` and a
wrong option cost a fraction of a second (no numpy, scipy, numba, matplotlib or pyvista).

    droplet-relax relax --shape icosahedron --r 0.5 --gamma 3 --out runs/x   (scripts/relax_shape.py)
    droplet-relax sweep ...           (scripts/validate_phase_diagram.py)
    droplet-relax table1 ...          (scripts/table1.py)
    droplet-relax reproduce ...       (scripts/reproduce_paper.py)
    droplet-relax phase-diagram ...   (scripts/phase_diagram.py)
    droplet-relax critical-sizes ...  (scripts/critical_sizes.py)
    droplet-relax delta-gamma ...     (scripts/delta_gamma.py)
    droplet-relax continue ...        (scripts/continue_branch.py)
    droplet-relax cooling ...         (scripts/cooling.py)
    droplet-relax render ...          (scripts/render.py)
"""
from __future__ import annotations

import sys

__all__ = ["COMMANDS", "main", "run", "finish", "library_loaded"]

#: command -> (module in relax.cli, script in scripts/, one line of help)
COMMANDS = {
    "relax": ("relax_shape", "relax_shape.py", "relax a template or a mesh under the full energy"),
    "sweep": ("sweep", "validate_phase_diagram.py",
              "relax all three templates on an (r, Gamma) grid and compare with the fixed-template diagram"),
    "table1": ("table1", "table1.py", "Table 1 from the templates (or one mesh) beside the paper's values"),
    "reproduce": ("reproduce", "reproduce_paper.py", "the main job: every figure, the relaxations, a sweep, report.md"),
    "phase-diagram": ("phase_diagram", "phase_diagram.py", "the fixed-template (r, Gamma) phase diagram (Fig. 2d)"),
    "critical-sizes": ("critical_sizes", "critical_sizes.py", "critical sizes for faceting and flattening (Fig. 3)"),
    "delta-gamma": ("delta_gamma", "delta_gamma.py", "Delta-gamma(R): predict it, or fit Y and 1/H0 (Fig. 1f)"),
    "continue": ("continuation", "continue_branch.py",
                 "follow a branch of certified minima in one parameter: critical points, jumps, hysteresis"),
    "cooling": ("cooling", "cooling.py",
                "the sphere's first critical tension over sizes (cooling-path diagram), the relaxed Fig. 3"),
    "render": ("render", "render.py",
               "off-screen pictures and movies of runs, sweeps, branches and meshes; sigma^2 on the templates"),
}


def _usage() -> str:
    from relax import __version__

    width = max(map(len, COMMANDS))
    lines = [f"usage: droplet-relax <command> [options]      (droplet-relax {__version__})", "",
             "Faceting and flattening of emulsion droplets: template energies, phase diagram, free relaxation.",
             "", "commands:"]
    lines += [f"  {name:{width}s}  {text}" for name, (_, _, text) in COMMANDS.items()]
    lines += ["", "droplet-relax <command> --help shows a command's options. Each command is also a script:",
              "python scripts/<script> takes the same options (droplet-relax relax = scripts/relax_shape.py)."]
    return "\n".join(lines)


def main(argv=None) -> int:
    """Dispatch ``droplet-relax <command> ...`` to ``relax.cli.<module>.main``."""
    import importlib

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        if len(argv) > 1 and argv[0] == "help" and argv[1] in COMMANDS:
            argv = [argv[1], "--help"]
        else:
            print(_usage())
            return 0 if argv else 2
    if argv[0] == "--version":
        from relax import __version__

        print(f"droplet-relax {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"droplet-relax: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"relax.cli.{COMMANDS[name][0]}")
    return module.main(rest, prog=f"droplet-relax {name}")


def library_loaded():
    """Call once a command has imported the library, before its work: the objects made so far (modules,
    numba's and scipy's registries: about 100,000) are moved out of the cyclic garbage collector's
    generations (``gc.freeze``), so that its periodic full collections during the run no longer walk
    them (0.10-0.13 s of full and middle collections in a 3 s coarse-to-fine run at 40,962 vertices,
    0.08 s after).  Nothing is lost: these objects live as long as the process anyway.  Once per process:
    a caller that runs commands in one interpreter (the tests) freezes only what it held at the first."""
    import gc

    if gc.get_freeze_count() == 0:
        gc.freeze()


def finish(code, main_file):
    """Exit the process with ``code`` (what ``sys.exit(code)`` does, faster).

    After the exit handlers have run (log handlers flushed, pools and windows closed), the
    interpreter's own finalization, the teardown of every module and of numba's compiled code, costs
    0.3-0.6 s once a kernel has been loaded.  When ``main_file`` is the program this interpreter was
    started with (``python scripts/x.py ...`` or the ``droplet-relax`` command), the process ends
    right after the handlers instead (``os._exit``).  Anywhere else (``runpy`` in a test,
    ``python -m cProfile``, ``python -m relax.cli``) this is plain ``sys.exit(code)``.
    """
    import atexit
    import os
    from pathlib import Path

    code = 0 if code is None else code
    main = getattr(sys.modules.get("__main__"), "__file__", None)
    orig = getattr(sys, "orig_argv", [])
    try:
        ours = Path(main_file).resolve()
        started_as_ours = (main is not None and Path(main).resolve() == ours and len(orig) >= len(sys.argv) > 0
                           and orig[len(orig) - len(sys.argv) + 1:] == sys.argv[1:]
                           and Path(orig[len(orig) - len(sys.argv)]).resolve() == ours)
    except (OSError, TypeError, ValueError):
        started_as_ours = False
    if not started_as_ours or not isinstance(code, int):
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    os._exit(code)


def run():
    """The ``droplet-relax`` console command: :func:`main`, then :func:`finish`."""
    finish(main(), sys.argv[0])
