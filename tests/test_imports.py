"""No import circles among the package's modules, counting imports inside functions.

Every module of ``multiprox`` is parsed with :mod:`ast` (nothing is imported); each ``import`` /
``from ... import`` statement, at module level or inside a function or class, becomes an edge
to the ``multiprox`` module it names (relative imports resolved; ``from pkg import name`` is an
import of the submodule ``pkg.name`` when there is one, else of ``pkg``; an import of a package
is an import of its ``__init__``). Imports under ``if TYPE_CHECKING:`` never run and are not
edges. A cycle (a strongly connected component of two or more modules, or a module importing
itself) fails the test, naming the modules and the import lines that close it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import multiprox

PACKAGE = Path(multiprox.__file__).resolve().parent


def package_modules(root: Path = PACKAGE, name: str = "multiprox") -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is_package) for every .py file under ``root``."""
    mods = {}
    for path in sorted(root.rglob("*.py")):
        parts = [name, *path.relative_to(root).with_suffix("").parts]
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        mods[".".join(parts)] = (path, is_pkg)
    return mods


def _type_checking_block(node: ast.AST) -> bool:
    if not isinstance(node, ast.If):
        return False
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _import_nodes(tree: ast.AST):
    """Every import statement of ``tree`` at any depth, except inside ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if _type_checking_block(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _owner(name: str, mods) -> str | None:
    """The module ``name`` refers to: itself, else its longest prefix that is a module."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(mods: dict[str, tuple[Path, bool]], top: str = "multiprox") -> dict[str, dict[str, int]]:
    """module -> {imported module: line of the first such import}."""
    graph: dict[str, dict[str, int]] = {}
    for mod, (path, is_pkg) in mods.items():
        package = mod if is_pkg else mod.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in _import_nodes(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base_name = ".".join(base + ([node.module] if node.module else []))
                else:
                    base_name = node.module or ""
                for a in node.names:
                    sub = f"{base_name}.{a.name}"
                    targets.append(sub if sub in mods else base_name)
            for t in targets:
                if t != top and not t.startswith(top + "."):
                    continue
                owner = _owner(t, mods)
                if owner is not None:
                    edges.setdefault(owner, node.lineno)
        graph[mod] = edges
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with a cycle (Tarjan, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found = []
    counter = 0
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(graph.get(start, ())))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(graph.get(w, ()))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1 or v in graph.get(v, {}):
                    found.append(sorted(comp))
    return found


def describe(comp: list[str], graph, mods) -> str:
    inside = set(comp)
    lines = [
        f"  {a} -> {b} ({mods[a][0].relative_to(PACKAGE.parent)}:{line})"
        for a in comp
        for b, line in sorted(graph[a].items())
        if b in inside
    ]
    return "import cycle among " + ", ".join(comp) + ":\n" + "\n".join(lines)


def test_no_import_cycles_among_the_package_modules():
    mods = package_modules()
    graph = import_graph(mods)
    found = cycles(graph)
    assert not found, "\n".join(describe(c, graph, mods) for c in found)


def test_the_walk_sees_function_level_relative_and_package_imports_and_reports_a_planted_cycle(tmp_path):
    """A planted cycle through a function-level relative import is reported; a TYPE_CHECKING
    import is not an edge; ``from pkg import name`` of a non-module is the package's __init__."""
    pkg = tmp_path / "multiprox"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from multiprox.sub.b import B\n")
    (pkg / "a.py").write_text("import os\nfrom multiprox.sub import B  # the package's __init__\n")
    (pkg / "sub" / "b.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from multiprox import a\n"
        "B = 1\n"
        "def f():\n    from ..c import g\n    return g\n"
    )
    (pkg / "c.py").write_text("def g():\n    from multiprox.sub import b\n    return b\n")
    mods = package_modules(pkg)
    graph = import_graph(mods)
    assert graph["multiprox.a"] == {"multiprox.sub": 2}
    assert graph["multiprox.sub"] == {"multiprox.sub.b": 1}
    assert graph["multiprox.sub.b"] == {"multiprox.c": 6}  # relative, in a function; not `a`
    assert graph["multiprox.c"] == {"multiprox.sub.b": 2}
    assert cycles(graph) == [["multiprox.c", "multiprox.sub.b"]]
    (pkg / "c.py").write_text("def g():\n    return 1\n")
    assert cycles(import_graph(package_modules(pkg))) == []


def test_at_run_time_the_config_imports_no_shell_and_each_first_import_works():
    """Importing a submodule runs its packages' ``__init__`` first, which the walk above does not
    count: ``multiprox.env`` imports its shells on first use, so the config (which imports the
    env's scenarios and social-force leaves) does not import the world (which imports the
    config). Each module below, imported first in a fresh interpreter, imports cleanly."""
    import subprocess
    import sys

    code = (
        "import sys, multiprox.config; "
        "assert 'multiprox.env.world' not in sys.modules, 'the config imported the world'; "
        "import multiprox.env; assert 'multiprox.env.world' not in sys.modules; "
        "from multiprox.env import parallel_env, VectorEnv; assert callable(parallel_env)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    for first in ("multiprox.env.scenarios", "multiprox.env.world", "multiprox.reward.proxemic"):
        subprocess.run([sys.executable, "-c", f"import {first}, multiprox.config"], check=True)
