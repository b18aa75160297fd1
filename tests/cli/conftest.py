"""The CLI tests' fixture: ``sgpred`` run in-process through its real entry point (sgpred.cli.main), as a
user's shell would."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from sgpred.cli import main


@pytest.fixture
def sgpred_cli(monkeypatch, capsys) -> Callable[..., tuple[int, str, str]]:
    """``sgpred_cli(*args)`` runs ``sgpred ARGS`` and returns (exit code, stdout, stderr)."""

    def run(*args) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["sgpred", *map(str, args)])
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code or 0
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


@pytest.fixture(scope="session")
def synth_tracks(tmp_path_factory) -> Path:
    """A workspace holding the converted tracks of one short synthetic INTERACTION recording (shared by
    the tests: copy it before changing it)."""
    from sgpred import api

    ws = tmp_path_factory.mktemp("synth-tracks")
    api.synth("interaction", ws / "raw", workspace=ws, duration=12.0, vehicles=6, pedestrians=1)
    api.convert("interaction", ws / "raw", workspace=ws)
    return ws
