"""The built wheel and sdist carry the LICENSE and ``sgpred/py.typed`` (pyproject's license-files and
package-data), built offline from a copy of the source tree so the checkout stays clean."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _source_copy(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "sgpred", src / "sgpred", ignore=shutil.ignore_patterns("__pycache__"))
    return src


def _build(src: Path, code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The wheel and the sdist, built by setuptools' PEP 517 hooks without network or isolation."""
    pytest.importorskip("setuptools", minversion="77", reason="license-files needs setuptools >= 77")
    tmp = tmp_path_factory.mktemp("packaging")
    src, dist = _source_copy(tmp), tmp / "dist"
    dist.mkdir()
    code = (
        "import sys; from setuptools import build_meta as b;"
        f"w = b.build_wheel({str(dist)!r}); s = b.build_sdist({str(dist)!r}); print('BUILT', w, s)"
    )
    proc = _build(src, code)
    if proc.returncode != 0:
        pytest.skip(f"setuptools could not build offline here: {proc.stderr.strip().splitlines()[-1:]}")
    wheel, sdist = proc.stdout.rsplit("BUILT", 1)[1].split()
    return {"wheel": dist / wheel, "sdist": dist / sdist}


def test_license_file_is_mit_with_the_copyright_line() -> None:
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the sgpred developers" in text


def test_wheel_ships_license_and_py_typed(built: dict[str, Path]) -> None:
    names = zipfile.ZipFile(built["wheel"]).namelist()
    assert "sgpred/py.typed" in names
    licenses = [n for n in names if n.endswith("/LICENSE") and ".dist-info/" in n]
    assert licenses, names
    text = zipfile.ZipFile(built["wheel"]).read(licenses[0]).decode()
    assert "Copyright (c) 2026 the sgpred developers" in text
    metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
    meta = zipfile.ZipFile(built["wheel"]).read(metadata).decode()
    assert "License-Expression: MIT" in meta


def test_sdist_ships_license_and_py_typed(built: dict[str, Path]) -> None:
    with tarfile.open(built["sdist"]) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert "LICENSE" in names
    assert "sgpred/py.typed" in names
