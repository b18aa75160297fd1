"""The code stays readable: short functions, a thin CLI, a fast ``sgpred --help``.

Limits from the project's standards: no function in sgpred/ over 100 lines (generated-data simulators
included), none in sgpred/cli/ over 60 (a nested function counts in its parent too), and no stage logic
in the CLI (manifests, executors and the workspace's Stage belong to the library under sgpred.api).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sgpred"
LIBRARY_LIMIT = 100
CLI_LIMIT = 60
STAGE_LOGIC = ("make_executor", "Stage(", "Manifest", "fingerprint(", "require_stage_output")


def _functions(path: Path) -> list[tuple[str, int]]:
    """(``file:line name``, length in lines) of every function and method in ``path``."""
    tree = ast.parse(path.read_text())
    return [
        (f"{path.name}:{node.lineno} {node.name}", node.end_lineno - node.lineno + 1)
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    ]


def _modules(under: Path) -> list[Path]:
    return sorted(under.rglob("*.py"))


@pytest.mark.parametrize(
    "limit, folder", [(LIBRARY_LIMIT, PACKAGE), (CLI_LIMIT, PACKAGE / "cli")], ids=["library", "cli"]
)
def test_functions_are_short(limit: int, folder: Path) -> None:
    long = [f"{name} ({n} lines)" for path in _modules(folder) for name, n in _functions(path) if n > limit]
    assert not long, f"functions over {limit} lines: {long}"


def test_cli_holds_no_stage_logic() -> None:
    found = [
        f"{path.name}: {word}"
        for path in _modules(PACKAGE / "cli")
        for word in STAGE_LOGIC
        if word in path.read_text()
    ]
    assert not found, f"stage logic in sgpred/cli/ (belongs under sgpred.api): {found}"


def test_the_shape_check_sees_a_long_function(tmp_path: Path) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(CLI_LIMIT + 1))
    path = tmp_path / "long.py"
    path.write_text(f"def long():\n{body}\n")
    assert _functions(path) == [("long.py:1 long", CLI_LIMIT + 2)]


def test_help_imports_no_heavy_library() -> None:
    code = "import sys, sgpred.cli, sgpred.api; print(sorted(m for m in ('torch', 'pandas', 'pyarrow', 'lanelet2') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
