"""The CLI tests' fixtures (``sgpred_cli``, which runs the real entry point in-process, is in
tests/conftest.py: other folders use it too)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def synth_tracks(tmp_path_factory) -> Path:
    """A workspace holding the converted tracks of one short synthetic INTERACTION recording (shared by
    the tests: copy it before changing it)."""
    from sgpred import api

    ws = tmp_path_factory.mktemp("synth-tracks")
    api.synth("interaction", ws / "raw", workspace=ws, duration=12.0, vehicles=6, pedestrians=1)
    api.convert("interaction", ws / "raw", workspace=ws)
    return ws
