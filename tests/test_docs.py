"""The documentation's examples run: the notebook-style API walk-through in docs/api.md, and its torch
Dataset loop (examples/torch_dataset_loop.py)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
EXAMPLE = DOCS.parent / "examples" / "torch_dataset_loop.py"


def python_blocks(markdown: str) -> list[str]:
    """The ```python fenced blocks of a markdown text, in order."""
    return re.findall(r"^```python\n(.*?)^```", markdown, flags=re.S | re.M)


def test_python_blocks_are_found() -> None:
    text = "intro\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny = 2\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = 2\n"]


@pytest.mark.slow
def test_api_walkthrough_runs(tmp_path: Path) -> None:
    code = python_blocks((DOCS / "api.md").read_text())[0]  # the walk-through comes first
    script = tmp_path / "walkthrough.py"
    script.write_text(code)
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert out.startswith("done 4 scenes,"), out[:500]
    assert "| Model" in out and "Single Step" in out and "Zero" in out, out[-2000:]


def test_the_torch_dataset_loop_is_the_example_and_runs_in_seconds(tmp_path: Path) -> None:
    [block] = [b for b in python_blocks((DOCS / "api.md").read_text()) if "SplitDataset" in b]
    example = EXAMPLE.read_text()
    assert example.endswith(block) and example[: -len(block)].rstrip().endswith('"""')  # word for word
    done = subprocess.run(
        [sys.executable, str(EXAMPLE)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-3000:]
    val = [float(line.split("val L1 ")[1].split()[0]) for line in done.stdout.splitlines()]
    assert len(val) == 5 and val[-1] < val[0], done.stdout  # it learns
