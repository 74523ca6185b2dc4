"""The layering of the packages, checked on the source: no upward import, no import cycle, and one
pipeline registry (docs/architecture.md).

Every ``.py`` file of the packages in :data:`LAYERS` is parsed (``ast``, so function-level imports
count too, and nothing is executed). An import is resolved to the project module it names
(``from hdl import ESTMD`` -> ``hdl``, ``from fpga import synth`` -> ``fpga.synth``, relative
imports included); imports of other distributions are ignored.
"""

import ast
import os

import pytest

import pipelines

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: Bottom first. A module may import its own package and the packages before it, never a later one.
LAYERS = ("emdfx_base", "golden", "fixedpoint", "hdl", "pipelines", "testvectors", "fpga", "studies", "emdfx")


def module_files(root, packages):
    """``{module name: path}`` of every ``.py`` file under ``root/<package>``."""
    out = {}
    for package in packages:
        for folder, dirs, names in os.walk(os.path.join(root, package)):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            for name in sorted(names):
                if name.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, name), root)[:-3].split(os.sep)
                    if rel[-1] == "__init__":
                        rel = rel[:-1]
                    out[".".join(rel)] = os.path.join(folder, name)
    return out


def _is_package(path):
    return os.path.basename(path) == "__init__.py"


def imports(modules):
    """``[(importer, imported, line)]``: every import of a project module by a project module."""
    edges = []
    for name, path in modules.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), filename=path)
        package = name if _is_package(path) else name.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[:len(base) - node.level + 1]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module
                # "from pkg import sub" imports the module pkg.sub when there is one.
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:   # "import a.b.c": the deepest project module
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.append((name, target, node.lineno))
    return edges


def _where(path):
    return os.path.relpath(path, ROOT) if path.startswith(ROOT + os.sep) else path


def _top(module):
    return module.partition(".")[0]


def upward_imports(modules, edges, layers):
    """Messages for every import of a later layer (``layers`` is bottom first)."""
    rank = {p: i for i, p in enumerate(layers)}
    return [f"{_where(modules[src])}:{line}: {src} imports {dst}, "
            f"but {_top(dst)} is above {_top(src)} (order: {' < '.join(layers)})"
            for src, dst, line in edges if rank[_top(dst)] > rank[_top(src)]]


def cycles(edges):
    """Import cycles (Tarjan's strongly connected components of more than one module), each as a
    message naming the imports that close it."""
    graph, where = {}, {}
    for src, dst, line in edges:
        graph.setdefault(src, set()).add(dst)
        graph.setdefault(dst, set())
        where.setdefault((src, dst), line)
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    messages = []
    for component in found:
        links = [f"{a} imports {b} (line {where[a, b]})" for a in component for b in sorted(graph[a])
                 if b in component]
        messages.append("import cycle: " + "; ".join(links))
    return messages


def pipeline_literals(modules, names, allowed):
    """``path:line: 'name'`` for every string constant equal to a pipeline name, outside
    docstrings, ``__all__`` lists and the ``allowed`` modules."""
    out = []
    for module, path in modules.items():
        if module in allowed:
            continue
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), filename=path)
        skip = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
                first = node.body[0]
                if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                    skip.add(id(first.value))
            if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
                skip.update(id(n) for n in ast.walk(node.value))
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in names and id(node) not in skip:
                out.append(f"{_where(path)}:{node.lineno}: {node.value!r}")
    return out


# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def project():
    modules = module_files(ROOT, LAYERS)
    return modules, imports(modules)


def test_every_package_is_a_layer():
    packages = {n for n in os.listdir(ROOT) if os.path.isfile(os.path.join(ROOT, n, "__init__.py"))}
    assert packages - {"tests"} == set(LAYERS)


def test_nothing_imports_upward(project):
    modules, edges = project
    assert len(edges) > 100   # the walk found the imports at all
    assert upward_imports(modules, edges, LAYERS) == []


def test_no_import_cycles(project):
    _, edges = project
    assert cycles(edges) == []


def test_pipeline_names_only_in_the_registry(project):
    """A pipeline is named in :mod:`pipelines` only; ``fixedpoint.config``'s ``PIPELINE`` class
    attributes (the TOML key, below the registry, which reads its names from them) excepted."""
    modules, _ = project
    assert pipeline_literals(modules, set(pipelines.NAMES), {"pipelines", "fixedpoint.config"}) == []


def test_registry_entries_are_consistent():
    for name, p in pipelines.PIPELINES.items():
        assert p.name == name == p.config_class.PIPELINE
        assert p.config_class.default().params == p.params_class()
        assert set(p.sqnr_outputs) | set(p.mi_outputs) | set(p.budget_outputs) <= set(p.outputs)
        assert p.hardware.__name__ == p.hardware_name
        for preset in p.presets:
            assert p.params_class(preset=preset).preset == preset


# The checker itself, on a small made-up tree: it must be able to fail.

def _tree(root, files):
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_checker_finds_an_upward_import_and_a_cycle(tmp_path):
    _tree(tmp_path, {
        "low/__init__.py": "",
        "low/a.py": "def f():\n    from high.b import g   # upward, at function level\n",
        "high/__init__.py": "from . import b\n",
        "high/b.py": "import low.a\nfrom . import c\n",
        "high/c.py": "from .b import x\n",
    })
    modules = module_files(str(tmp_path), ("low", "high"))
    edges = imports(modules)
    assert sorted((s, d) for s, d, _ in edges) == [
        ("high", "high.b"), ("high.b", "high.c"), ("high.b", "low.a"), ("high.c", "high.b"), ("low.a", "high.b")]
    up = upward_imports(modules, edges, ("low", "high"))
    assert len(up) == 1 and "low.a imports high.b, but high is above low" in up[0] and "a.py:2" in up[0]
    found = cycles(edges)
    assert len(found) == 1
    assert "high.b imports high.c (line 2)" in found[0] and "high.c imports high.b (line 1)" in found[0]
    assert "low.a imports high.b" in found[0]   # the upward import closes a cycle too


def test_checker_finds_pipeline_literals(tmp_path):
    _tree(tmp_path, {
        "m/__init__.py": '"""Docstring: \'pixel-emd\' is fine here."""\n__all__ = ["estmd"]\n',
        "m/x.py": 'def f(p):\n    """estmd"""\n    return p == "estmd"\n',
    })
    modules = module_files(str(tmp_path), ("m",))
    found = pipeline_literals(modules, {"estmd", "pixel-emd"}, set())
    assert len(found) == 1 and found[0].endswith(os.path.join("m", "x.py") + ":3: 'estmd'")
