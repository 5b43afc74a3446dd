"""Command-line pieces shared by the scripts (argparse options and their checks).

The scripts stay thin: each builds its parser from these and calls the library.
"""
from __future__ import annotations

__all__ = ["add_table_options", "add_figure_options", "figure_paths", "write_figures"]


def add_table_options(ap):
    """``--table``, ``--convention`` and ``--vertices`` (an energy table to work from)."""
    ap.add_argument("--table", default="paper", help="'paper', 'computed' or a .json/.toml table file (default: paper)")
    ap.add_argument("--convention", choices=("signed", "paper"), default="signed",
                    help="E_H convention for --table computed (default: signed)")
    ap.add_argument("--vertices", type=int, default=None, help="mesh resolution for --table computed")


def add_figure_options(ap):
    """``--png``, ``--pdf``, ``--svg``: where to write the figure."""
    ap.add_argument("--png", metavar="FILE", help="write the figure as PNG")
    ap.add_argument("--pdf", metavar="FILE", help="write the figure as PDF")
    ap.add_argument("--svg", metavar="FILE", help="write the figure as SVG")


def write_figures(paths, plot, *args, **kwargs):
    """Draw ``relax.viz.plots.<plot>(*args, **kwargs)`` once and save it to every path (none: nothing is imported)."""
    if not paths:
        return
    from ..viz import plots

    fig = getattr(plots, plot)(*args, **kwargs)
    for p in paths:
        plots.save_figure(fig, p)


def figure_paths(args) -> list[str]:
    """The figure files asked for, each checked to end in its format's extension."""
    out = []
    for ext in ("png", "pdf", "svg"):
        p = getattr(args, ext)
        if p is not None:
            if not p.lower().endswith("." + ext):
                raise ValueError(f"--{ext} {p!r}: the file name must end in .{ext}")
            out.append(p)
    return out
