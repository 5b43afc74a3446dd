"""The ``Examples`` sections of the public entry points, run as doctests.

One test per module: :func:`doctest.testmod` with ELLIPSIS and NORMALIZE_WHITESPACE; a failure
reports doctest's own account (the example, what was expected, what came).  The modules of
:data:`MUST_HAVE_EXAMPLES` must also run at least one example, so that an Examples section
deleted or renamed out of its docstring cannot pass unnoticed; the others may have none yet.
"""
from __future__ import annotations

import doctest
import importlib
import io
import contextlib

import pytest

#: Modules whose docstrings are run as doctests.
MODULES = (
    "relax.options",
    "relax.optimize.minimize",
    "relax.workflows.resolved",
    "relax.stress.poisson",
    "relax.tables.table1",
    "shapes.templates",
)

#: Modules with public entry points that must carry examples (relax_droplet, solve_stress,
#: table_row, make_template, the options validator).
MUST_HAVE_EXAMPLES = frozenset({
    "relax.options",
    "relax.optimize.minimize",
    "relax.stress.poisson",
    "relax.tables.table1",
    "shapes.templates",
})

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    report = io.StringIO()
    with contextlib.redirect_stdout(report):
        result = doctest.testmod(module, optionflags=FLAGS, report=True)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed\n{report.getvalue()}"
    if name in MUST_HAVE_EXAMPLES:
        assert result.attempted > 0, f"{name}: no example ran (its Examples section is missing)"
