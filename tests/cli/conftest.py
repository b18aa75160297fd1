"""The CLI tests' fixture: ``sgpred`` run in-process through its real entry point (sgpred.cli.main), as a
user's shell would."""

from __future__ import annotations

import sys
from collections.abc import Callable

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
