"""Import layers: every import in relax/ and shapes/ goes down the layer table, and none goes in a circle.

Layers (a package may import lower layers only; two packages on the same layer are independent):

    0  relax.mesh, relax.linalg
    1  relax.io, relax.stress, shapes
    2  relax.energy, relax.options
    3  relax.optimize, relax.tables
    4  relax.phase
    5  relax.viz
    6  relax.workflows
    7  relax.cli

``relax/__init__.py`` imports nothing from the package.  Every import counts: module level and inside
functions, absolute and relative.  Inside one package modules may import each other, but the module
graph of relax + shapes has no cycle.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP = ("relax", "shapes")

LAYERS = {
    "relax.mesh": 0, "relax.linalg": 0,
    "relax.io": 1, "relax.stress": 1, "shapes": 1,
    "relax.energy": 2, "relax.options": 2,
    "relax.optimize": 3, "relax.tables": 3,
    "relax.phase": 4,
    "relax.viz": 5,
    "relax.workflows": 6,
    "relax.cli": 7,
}


def module_files(root=ROOT):
    """``{module name: (path, is_package)}`` of every .py file under relax/ and shapes/."""
    out = {}
    for top in TOP:
        for p in sorted((root / top).rglob("*.py")):
            parts = list(p.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            out[".".join(parts)] = (p, is_pkg)
    return out


def imports_of(source, name, is_pkg, known):
    """Full names of the relax/shapes modules that ``source`` (module ``name``) imports, with line numbers.

    ``from X import a`` counts as an import of ``X.a`` when that is a module, else of ``X``.
    Imports anywhere in the file count (module level, functions, try blocks), and so do
    ``importlib.import_module("...")`` calls with a literal name.
    """
    package = name.split(".") if is_pkg else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)] if node.level > 1 else package
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.append((sub if sub in known else mod, node.lineno))
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              == "import_module" and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            found.append((node.args[0].value, node.lineno))
    return [(m, line) for m, line in found if m.split(".")[0] in TOP]


def import_graph(root=ROOT):
    """``{module: {imported module: first line}}`` over relax + shapes."""
    files = module_files(root)
    graph = {}
    for name, (path, is_pkg) in files.items():
        edges = graph.setdefault(name, {})
        for target, line in imports_of(path.read_text(encoding="utf-8"), name, is_pkg, files):
            edges.setdefault(target, line)
    return graph


def unit(module):
    """The layered package a module belongs to (``"relax"`` for the top-level ``__init__``), or None."""
    if module == "relax":
        return "relax"
    for pkg in LAYERS:
        if module == pkg or module.startswith(pkg + "."):
            return pkg
    return None


def layer_violations(graph):
    """One line per import that climbs a layer, crosses to a same-layer package, or leaves the table."""
    bad = []
    for src, edges in sorted(graph.items()):
        u = unit(src)
        if u is None:
            bad.append(f"{src}: module outside the layer table")
            continue
        for dst, line in sorted(edges.items()):
            v = unit(dst)
            where = f"{src} (line {line}) imports {dst}"
            if dst not in graph:
                bad.append(f"{where}: no such module in relax/ or shapes/")
            elif u == "relax":
                bad.append(f"{where}: the top-level relax/__init__.py must import nothing from the package")
            elif v is None:
                bad.append(f"{where}: module outside the layer table")
            elif v == "relax" or v == u:
                continue                      # the (empty) root package, or inside one package
            elif LAYERS[v] > LAYERS[u]:
                bad.append(f"{where}: climbs from layer {LAYERS[u]} ({u}) to layer {LAYERS[v]} ({v})")
            elif LAYERS[v] == LAYERS[u]:
                bad.append(f"{where}: {u} and {v} are both on layer {LAYERS[u]} and must be independent")
    return bad


def find_cycles(graph):
    """One cycle (a list of modules, first repeated at the end) per strongly connected component."""
    index, low, on_stack, stack, sccs = {}, {}, set(), [], []
    counter = [0]

    def connect(v):                           # Tarjan; the graph is small, recursion is fine
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                sccs.append(set(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    cycles = []
    for comp in sccs:                         # a shortest path back to the start, inside the component
        start = min(comp)
        prev, frontier = {start: None}, [start]
        while frontier and start not in [w for v in frontier for w in graph[v]]:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w in comp and w not in prev:
                        prev[w] = v
                        nxt.append(w)
            frontier = nxt
        last = next(v for v in frontier if start in graph[v])
        path = [last]
        while prev[path[-1]] is not None:
            path.append(prev[path[-1]])
        cycles.append(path[::-1] + [start])
    return cycles


# --------------------------------------------------------------------------- the package itself

def test_graph_is_read():
    """The scan sees the package: lazy, relative and absolute imports all land in the graph."""
    g = import_graph()
    assert "relax.mesh.base" in g and "shapes.templates" in g
    assert "relax.mesh.geometry" in g["relax.energy.total"]              # from ..mesh import geometry
    assert "relax.stress.poisson" in g["relax.energy.total"]             # inside a function
    assert "relax.mesh.defects" in g["shapes.templates"]                 # absolute
    assert sum(len(e) for e in g.values()) > 50


def test_imports_follow_the_layers():
    bad = layer_violations(import_graph())
    assert not bad, "imports that break the layer table:\n  " + "\n  ".join(bad)


def test_no_import_cycles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles:\n  " + "\n  ".join(" -> ".join(c) for c in cycles)


# --------------------------------------------------------------------------- the checker catches violations

def test_checker_flags_a_climbing_import():
    src = "def f():\n    from ..energy.total import Parameters\n"
    known = {"relax.mesh.base", "relax.energy.total", "relax.energy"}
    graph = {m: {} for m in known}
    graph["relax.mesh.base"] = dict(imports_of(src, "relax.mesh.base", False, known))
    assert graph["relax.mesh.base"] == {"relax.energy.total": 2}
    bad = layer_violations(graph)
    assert len(bad) == 1 and "climbs from layer 0 (relax.mesh) to layer 2 (relax.energy)" in bad[0]


def test_checker_flags_same_layer_and_root_imports():
    graph = {"relax": {"relax.mesh.base": 3}, "relax.mesh.base": {},
             "shapes.templates": {"relax.io.meshio_io": 1}, "relax.io.meshio_io": {}}
    bad = layer_violations(graph)
    assert any("relax/__init__.py must import nothing" in b for b in bad)
    assert any("both on layer 1" in b for b in bad)


def test_checker_reports_a_cycle():
    graph = {"relax.tables.a": {"relax.tables.b": 1}, "relax.tables.b": {"relax.tables.c": 1},
             "relax.tables.c": {"relax.tables.a": 1}, "relax.tables.d": {"relax.tables.a": 1}}
    assert layer_violations(graph) == []
    assert find_cycles(graph) == [["relax.tables.a", "relax.tables.b", "relax.tables.c", "relax.tables.a"]]


def test_phase_and_tables_load_no_kernels():
    """The phase scripts need names and tables only: importing them loads no numba (a fast start)."""
    import subprocess
    import sys

    code = ("import sys, relax.phase, relax.phase.units, relax.tables; "
            "print(sorted(m for m in ('numba', 'relax.mesh.geometry', 'relax.energy.total') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
