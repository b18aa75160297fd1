"""The forecasting tests' fixtures: a small generated workspace with graphs and cases (``forecast_ws``,
shared: copy it before changing it)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def forecast_ws(tmp_path_factory) -> Path:
    """Four generated INTERACTION recordings (one scene each, so the split by scene has all three parts),
    converted, built and cut into cases with the default options."""
    from sgpred import api

    ws = tmp_path_factory.mktemp("forecast-ws")
    api.synth("interaction", ws / "raw", workspace=ws, duration=14.0, vehicles=8, pedestrians=1, recordings=4)
    api.convert("interaction", ws / "raw", workspace=ws)
    api.build_graphs(workspace=ws)
    api.build_cases(workspace=ws)
    return ws
