"""Shared fixtures. Tests that read the real data in ../shared/data skip cleanly when it is absent."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("SGPRED_NO_PROGRESS", "1")


# The Ctrl-C tests send SIGINT to the sgpred processes they start. A shell that starts pytest in the
# background (`nohup make test &`) hands it SIGINT ignored, which exec passes on to those children, so
# they would never see the signal: give the suite Python's default handler (exec then resets it).
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SGPRED_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Root of the real data files (INTERACTION, PandaSet); skips the test when absent."""
    if not (SHARED_DATA / "README.md").exists():
        pytest.skip(f"real data not available at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def interaction_root(shared_data: Path) -> Path:
    return shared_data / "interaction"


@pytest.fixture(scope="session")
def pandaset_root(shared_data: Path) -> Path:
    return shared_data / "pandaset"


@pytest.fixture
def sgpred_cli(monkeypatch, capsys) -> Callable[..., tuple[int, str, str]]:
    """``sgpred_cli(*args)`` runs ``sgpred ARGS`` in-process through its real entry point
    (sgpred.cli.main), as a user's shell would, and returns (exit code, stdout, stderr)."""
    from sgpred.cli import main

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
