"""The import graph of sgpred: no circles, and no arrow up across the layers of docs/architecture.md.

Every module of ``sgpred/`` is parsed with ``ast``; each ``import`` is resolved to the sgpred module it
loads (relative imports resolved; ``from sgpred.x import y`` points at ``sgpred.x.y`` when ``y`` is a
submodule). Imports under ``if TYPE_CHECKING:`` never run and are left out.

The rules (docs/architecture.md, "Layers" and "Imports inside functions"):

- **No circles.** An import inside a function counts like one at the top of the module: moving an import
  into a function hides a circle, it does not break it. The one exception is an import kept inside a
  function so that ``sgpred --help`` (and the start-up of the other light modules) stays fast; such an
  import carries the marker comment ``# lazy: <why>`` on its line (or on the line above it), and is left
  out of the circle check. The CLI needs no marker: nothing imports the CLI, so it closes no circle.
  Below the CLI, every import of an sgpred module inside a function carries the marker (the others
  belong at the top of their module).
- **No arrow up.** cli -> api -> stage libraries -> foundation. Nothing below the CLI imports the CLI,
  the API imports no CLI, a stage library imports neither the API nor the CLI, and a foundation module
  imports no stage library (nor the API, nor the CLI). This holds for every import, marked or not.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sgpred"
LAZY_MARKER = "# lazy:"

# Top to bottom. A module belongs to the first layer whose prefix it starts with; every other sgpred
# module is a stage library.
CLI, API, STAGE, FOUNDATION = 3, 2, 1, 0
LAYER_NAMES = {CLI: "cli", API: "api", STAGE: "stage library", FOUNDATION: "foundation"}
FOUNDATION_MODULES = (
    "sgpred",
    "sgpred.workspace",
    "sgpred.executor",
    "sgpred.results",
    "sgpred.options",
    "sgpred.errors",
    "sgpred.io",
    "sgpred.tracks",
    "sgpred.interrupts",
)

# Circles not broken yet (a TODO naming its issue beside each): each one's modules. Empty is the goal; a
# new circle always fails, and so does a listed one that is gone (take it off the list).
KNOWN_CIRCLES: set[frozenset[str]] = set()


@dataclass(frozen=True)
class Edge:
    """One import: ``source`` loads ``target``; ``where`` is ``file:line``."""

    source: str
    target: str
    where: str
    in_function: bool
    lazy: bool


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> int:
    if module in ("sgpred.cli", "sgpred.__main__") or module.startswith("sgpred.cli."):
        return CLI
    if module == "sgpred.api":
        return API
    if module in FOUNDATION_MODULES:
        return FOUNDATION
    return STAGE


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, in_function: bool = False) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement that can run, with whether it sits inside a function."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, in_function
        elif isinstance(node, ast.If) and _is_type_checking(node):
            yield from (item for child in node.orelse for item in _imports_of(child, in_function))
        else:
            inside = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            yield from _imports(node, inside)


def _imports_of(node: ast.AST, in_function: bool) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool]]:
    if isinstance(node, ast.Import | ast.ImportFrom):
        yield node, in_function
    else:
        yield from _imports(node, in_function)


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool, known: set[str]) -> set[str]:
    if isinstance(node, ast.Import):
        names = {alias.name for alias in node.names}
    else:
        base = _absolute(node, module, is_package)
        names = {f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names}
    return {_nearest_module(name, known) for name in names if name.split(".")[0] == "sgpred"}


def _nearest_module(name: str, known: set[str]) -> str:
    while name not in known and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def _marked_lazy(lines: list[str], node: ast.stmt) -> bool:
    span = lines[max(0, node.lineno - 2) : (node.end_lineno or node.lineno)]
    return any(LAZY_MARKER in line for line in span)


def import_edges(package: Path = PACKAGE) -> list[Edge]:
    """Every import between sgpred's modules under ``package``."""
    paths = sorted(package.rglob("*.py"))
    known = {module_name(path, package) for path in paths}
    edges = []
    for path in paths:
        source = module_name(path, package)
        text = path.read_text()
        lines = text.splitlines()
        for node, in_function in _imports(ast.parse(text)):
            for target in _targets(node, source, path.name == "__init__.py", known):
                if target != source:
                    where = f"{path.relative_to(package.parent)}:{node.lineno}"
                    edges.append(Edge(source, target, where, in_function, _marked_lazy(lines, node)))
    return edges


def circles(edges: list[Edge]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {}
    for edge in edges:
        if not edge.lazy:
            graph.setdefault(edge.source, set()).add(edge.target)
            graph.setdefault(edge.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def _describe(component: list[str], edges: list[Edge]) -> str:
    members = set(component)
    arrows = sorted(
        f"{e.source} -> {e.target} ({e.where}{', in a function' if e.in_function else ''})"
        for e in edges
        if e.source in members and e.target in members and not e.lazy
    )
    return f"{', '.join(component)}:\n    " + "\n    ".join(arrows)


def upward(edges: list[Edge]) -> list[str]:
    return sorted(
        f"{e.where}: {e.source} ({LAYER_NAMES[layer(e.source)]}) imports {e.target} ({LAYER_NAMES[layer(e.target)]})"
        for e in edges
        if layer(e.target) > layer(e.source)
    )


def test_no_import_circle() -> None:
    edges = import_edges()
    new = [c for c in circles(edges) if frozenset(c) not in KNOWN_CIRCLES]
    assert not new, "import circles among sgpred's modules:\n" + "\n".join(_describe(c, edges) for c in new)


def test_known_circles_are_still_there() -> None:
    gone = KNOWN_CIRCLES - {frozenset(c) for c in circles(import_edges())}
    assert not gone, f"circles broken since: take them off KNOWN_CIRCLES: {sorted(map(sorted, gone))}"


def test_no_import_upward_across_layers() -> None:
    found = upward(import_edges())
    assert not found, "imports upward across the layers of docs/architecture.md:\n" + "\n".join(found)


def unmarked_function_imports(edges: list[Edge]) -> list[str]:
    """``file:line`` of every import of an sgpred module inside a function, below the CLI, without the
    ``# lazy:`` marker: it belongs at the top of its module (the CLI's stay in its functions unmarked)."""
    return sorted({e.where for e in edges if e.in_function and not e.lazy and layer(e.source) != CLI})


def test_function_level_imports_say_why() -> None:
    found = unmarked_function_imports(import_edges())
    assert not found, (
        "imports of sgpred modules inside functions without '# lazy: <why>' (move each to the top of its "
        "module; only one that keeps a heavy library off `sgpred --help` or a light module stays, marked):\n"
        + "\n".join(found)
    )


# a.py:2 is unmarked; the marked one, another library's and the CLI's need no marker
UNMARKED = {
    "a.py": "def f():\n    from sgpred import b\n\ndef g():\n    import sgpred.b  # lazy: --help\n",
    "b.py": "def h():\n    import json\n",
    "cli/__init__.py": "def main():\n    from sgpred import a\n",
}


def test_the_check_sees_an_unmarked_function_import(tmp_path: Path) -> None:
    package = _write_package(tmp_path, {"__init__.py": "", **UNMARKED})
    assert unmarked_function_imports(import_edges(package)) == ["sgpred/a.py:2"]


def test_lazy_imports_say_why() -> None:
    """A ``# lazy:`` marker sits on an import inside a function and names its reason."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text().splitlines()
        for number, line in enumerate(lines, 1):
            if LAZY_MARKER in line and not line.split(LAZY_MARKER, 1)[1].strip():
                bad.append(f"{path.relative_to(PACKAGE.parent)}:{number}")
    marked_at_top = [e.where for e in import_edges() if e.lazy and not e.in_function]
    assert not bad, f"'# lazy:' without a reason: {bad}"
    assert not marked_at_top, f"'# lazy:' on a module-level import (it is not lazy): {marked_at_top}"


def _write_package(root: Path, files: dict[str, str]) -> Path:
    package = root / "sgpred"
    for name, text in files.items():
        path = package / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return package


CASES = {
    "module-level circle": (
        {"a.py": "import sgpred.b\n", "b.py": "from sgpred import a\n"},
        [["sgpred.a", "sgpred.b"]],
    ),
    "function-level circle": (
        {"a.py": "from sgpred.b import f\n", "b.py": "def f():\n    from sgpred.a import g\n"},
        [["sgpred.a", "sgpred.b"]],
    ),
    "relative circle": (
        {"p/__init__.py": "", "p/a.py": "from .b import x\n", "p/b.py": "from . import a\n"},
        [["sgpred.p.a", "sgpred.p.b"]],
    ),
    "lazy import breaks none": (
        {"a.py": "import sgpred.b\n", "b.py": "def f():\n    import sgpred.a  # lazy: --help\n"},
        [],
    ),
    "type-checking import breaks none": (
        {
            "a.py": "import sgpred.b\n",
            "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import sgpred.a\n",
        },
        [],
    ),
    "chain": ({"a.py": "import sgpred.b\n", "b.py": "import sgpred.c\n", "c.py": ""}, []),
}


@pytest.mark.parametrize("files, expected", CASES.values(), ids=CASES.keys())
def test_the_check_finds_circles(tmp_path: Path, files: dict[str, str], expected: list[list[str]]) -> None:
    package = _write_package(tmp_path, {"__init__.py": "", **files})
    assert circles(import_edges(package)) == expected


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    package = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "io.py": "def f():\n    from sgpred.scene import build  # lazy: x\n",
            "scene/__init__.py": "",
            "scene/build.py": "from sgpred.cli import app\n",
            "cli/__init__.py": "",
        },
    )
    found = upward(import_edges(package))
    assert [line.split(": ", 1)[1] for line in found] == [
        "sgpred.io (foundation) imports sgpred.scene.build (stage library)",
        "sgpred.scene.build (stage library) imports sgpred.cli (cli)",
    ]
