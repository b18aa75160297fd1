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


def _make_cases(history, lanes=None, lane_prob=None, horizon: int = 30, future=None):
    """A CaseShard of hand-made cases: ``history`` (C, H, 2) target-frame positions, optional ``lanes``
    (C, L, P, 2) with ``lane_prob`` (C, L) (all present), ``future`` (C, T, 2) (zeros by default)."""
    import numpy as np
    import torch

    from sgpred.forecast.cases import CaseShard

    history = np.asarray(history, dtype=np.float32)
    c, h = history.shape[:2]
    if lanes is None:
        lanes, lane_prob, present = np.zeros((c, 6, 2, 2)), np.zeros((c, 6)), np.zeros((c, 6), bool)
    else:
        lanes, lane_prob = np.asarray(lanes), np.asarray(lane_prob)
        present = np.ones(lane_prob.shape, bool)
    future = np.zeros((c, horizon, 2)) if future is None else np.asarray(future)
    t = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt)  # noqa: E731
    ints = torch.arange(c, dtype=torch.int64)
    return CaseShard(
        scene="hand", dataset="interaction", track_ids=[str(i) for i in range(c)], observed=h, horizon=horizon,
        period_s=0.1, lane_spacing_m=3.0, frame=ints, timestamp_ms=ints * 100, graph=ints, node=ints,
        track=ints, role=torch.zeros(c, dtype=torch.int8), origin=torch.zeros(c, 3), history=t(history),
        history_mask=torch.ones(c, h, dtype=torch.bool), future=t(future),
        future_mask=torch.ones(c, horizon, dtype=torch.bool), speed=torch.ones(c), lanes=t(lanes),
        lane_prob=t(lane_prob), lane_mask=t(present, torch.bool),
    )  # fmt: skip


@pytest.fixture(scope="session")
def make_cases():
    """``make_cases(history, lanes=None, lane_prob=None, horizon=30, future=None)`` -> CaseShard."""
    return _make_cases
