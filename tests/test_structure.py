"""Structure: no import cycle among adaptive_rb's modules, counting the imports inside functions."""
import ast
from pathlib import Path

import adaptive_rb

PACKAGE = Path(adaptive_rb.__file__).resolve().parent


def import_graph(pkg_dir: Path, pkg: str):
    """module -> the package modules it imports (at module level or inside a function); ``from . import x``
    is an edge to the submodule x when there is one, else to the package that defines x."""
    modules = {}
    for path in pkg_dir.rglob("*.py"):
        rel = path.relative_to(pkg_dir).with_suffix("")
        parts = [pkg, *rel.parts]
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        modules[".".join(parts)] = (path, is_pkg)
    graph = {m: set() for m in modules}
    for mod, (path, is_pkg) in modules.items():
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
                names = [None]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    anchor = base[:len(base) - node.level + 1]
                    target = ".".join(anchor + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                targets = []
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    targets.append(sub if sub in modules else target)
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    graph[mod].add(t)
    return graph

def cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    def strong(v):
        index[v] = low[v] = counter[0]; counter[0] += 1
        stack.append(v); on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v: break
            if len(comp) > 1: out.append(sorted(comp))
    for v in graph:
        if v not in index: strong(v)
    return out


def test_no_import_cycle_including_imports_inside_functions():
    graph = import_graph(PACKAGE, "adaptive_rb")
    assert len(graph) > 50 and "adaptive_rb.controllers.registry" in graph["adaptive_rb.controllers"]
    assert cycles(graph) == []


def test_the_scanner_sees_a_function_level_cycle(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .a import f\nNAMES = ()\n")
    (pkg / "a.py").write_text("def f():\n    from . import NAMES\n    return NAMES\n")
    (pkg / "b.py").write_text("from . import a\n")
    assert cycles(import_graph(pkg, "pkg")) == [["pkg", "pkg.a"]]
