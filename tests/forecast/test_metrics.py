"""The forecasting metrics against hand-computed cases: minADE / minFDE over the first K modes, the
INTERPRET miss (its piecewise longitudinal threshold, the lateral bound), the Argoverse 2 miss at 2 m and
brier-minFDE, FDE at a horizon, masks."""

from __future__ import annotations

import numpy as np
import pytest

from sgpred.forecast.metrics import (
    Forecast,
    brier_min_fde,
    case_metrics,
    distance_miss,
    interpret_miss,
    min_ade,
    min_fde,
    min_fde_at,
    miss_threshold,
)

T = 30


def straight(speed: float, lateral: float = 0.0) -> np.ndarray:
    """(T, 2) positions at ``speed`` m/s along x, ``lateral`` m to the left, 10 Hz."""
    t = 0.1 * np.arange(1, T + 1)
    return np.stack([speed * t, np.full(T, lateral)], axis=1)


def one_case(*modes: np.ndarray) -> np.ndarray:
    return np.stack(modes)[None]


def test_min_ade_and_fde_take_the_best_of_the_first_k_modes():
    """Truth at 10 m/s; mode 0 is 1 m to the left all along (ADE 1, FDE 1), mode 1 at 9 m/s (error
    1 m/s * t: ADE mean(0.1 * (1..30)) = 1.55, FDE 3) wins minFDE but not minADE. K = 1: mode 0 only."""
    future = straight(10.0)[None]
    traj = one_case(straight(10.0, 1.0), straight(9.0))
    mask = np.ones((1, T), bool)
    assert min_ade(traj, future, mask, 1) == pytest.approx([1.0])
    assert min_fde(traj, future, mask, 1) == pytest.approx([1.0])
    assert min_ade(traj, future, mask, 6) == pytest.approx([1.0])
    assert min_fde(traj, future, mask, 6) == pytest.approx([1.0])
    assert min_ade(traj[:, 1:], future, mask, 6) == pytest.approx([1.55])
    assert min_fde(traj[:, 1:], future, mask, 6) == pytest.approx([3.0])
    assert min_fde_at(traj[:, 1:], future, 9, 6) == pytest.approx([1.0])  # 1 s: 1 m behind


def test_masked_steps_are_left_out():
    """Only the first 10 steps valid: the FDE is at step 10 (1 m), the ADE the mean over 10 steps."""
    future = straight(10.0)[None]
    traj = one_case(straight(9.0))
    mask = np.zeros((1, T), bool)
    mask[0, :10] = True
    assert min_fde(traj, future, mask, 6) == pytest.approx([1.0])
    assert min_ade(traj, future, mask, 6) == pytest.approx([0.55])


@pytest.mark.parametrize(
    ("speed", "threshold"),
    [
        pytest.param(0.5, 1.0, id="slow-below-1.4"),
        pytest.param(1.4, 1.0, id="at-1.4"),
        pytest.param(6.2, 1.5, id="ramp-midway"),
        pytest.param(11.0, 2.0, id="at-11"),
        pytest.param(20.0, 2.0, id="fast-above-11"),
    ],
)
def test_miss_threshold_branches(speed, threshold):
    """1 m below 1.4 m/s, 1 + (v - 1.4) / 9.6 m up to 11 m/s (6.2 m/s: 1.5 m), 2 m above."""
    assert miss_threshold(np.array([speed])) == pytest.approx([threshold])


@pytest.mark.parametrize(
    ("speed", "lon_error", "missed"),
    [
        pytest.param(1.0, 0.9, False, id="slow-inside-1m"),
        pytest.param(1.0, 1.1, True, id="slow-outside-1m"),
        pytest.param(6.2, 1.4, False, id="ramp-inside-1.5m"),
        pytest.param(6.2, 1.6, True, id="ramp-outside-1.5m"),
        pytest.param(15.0, 1.9, False, id="fast-inside-2m"),
        pytest.param(15.0, 2.1, True, id="fast-outside-2m"),
    ],
)
def test_interpret_miss_longitudinal(speed, lon_error, missed):
    """One mode ``lon_error`` m ahead of the truth at the end (no lateral error)."""
    future = np.zeros((1, T, 2))
    traj = np.zeros((1, 1, T, 2))
    traj[0, 0, -1, 0] = lon_error
    got = interpret_miss(traj, future, np.ones((1, T), bool), np.array([speed]), 6)
    assert got.tolist() == [missed]


def test_interpret_miss_lateral_and_every_mode():
    """1.2 m to the side misses whatever the speed; a case misses only when all K modes miss."""
    future = np.zeros((1, T, 2))
    side = np.zeros((T, 2))
    side[-1, 1] = -1.2
    hit = np.zeros((T, 2))
    hit[-1] = (0.5, 0.5)
    mask, fast = np.ones((1, T), bool), np.array([20.0])
    assert interpret_miss(one_case(side), future, mask, fast, 6).tolist() == [True]
    assert interpret_miss(one_case(side, hit), future, mask, fast, 6).tolist() == [False]
    assert interpret_miss(one_case(side, hit), future, mask, fast, 1).tolist() == [True]


def test_argoverse2_miss_and_brier():
    """Modes ending 3 m and 1.5 m off, probabilities 0.75 / 0.25: MR@2m no miss; brier-minFDE =
    1.5 + (1 - 0.25)^2 = 2.0625. With only the 3 m mode: a miss."""
    future = np.zeros((1, T, 2))
    a, b = np.zeros((T, 2)), np.zeros((T, 2))
    a[-1, 0], b[-1, 1] = 3.0, 1.5
    traj, mask = one_case(a, b), np.ones((1, T), bool)
    prob = np.array([[0.75, 0.25]])
    assert distance_miss(traj, future, mask, 6).tolist() == [False]
    assert distance_miss(traj, future, mask, 1).tolist() == [True]
    assert brier_min_fde(traj, prob, future, mask, 6) == pytest.approx([2.0625])


def test_case_metrics_names_and_values():
    """The report's metric names; Argoverse 2's extra two only when asked; FDE at 1, 2 and 3 s."""
    future = straight(10.0)[None]
    fc = Forecast(one_case(straight(9.0)).astype(np.float32), np.ones((1, 1), np.float32))
    got = case_metrics(fc, future, np.ones((1, T), bool), np.array([10.0]))
    assert {"minADE_1", "minFDE_1", "minADE_6", "minFDE_6", "MR_6", "FDE_6@1s", "FDE_1@3s"} <= set(got)
    assert "MR_6@2m" not in got
    assert got["FDE_6@2s"] == pytest.approx([2.0]) and got["FDE_6@3s"] == pytest.approx(got["minFDE_6"])
    assert got["MR_6"].tolist() == [1.0]  # 3 m behind at 10 m/s: beyond its 1.9 m
    av2 = case_metrics(fc, future, np.ones((1, T), bool), np.array([10.0]), argoverse2=True)
    assert av2["brier-minFDE_6"] == pytest.approx([3.0])


def test_forecast_refuses_wrong_shapes():
    with pytest.raises(ValueError, match=r"\(C, K, T, 2\)"):
        Forecast(np.zeros((2, 6, 30)), np.zeros((2, 6)))


def test_min_ade_by_endpoint_for_argoverse2():
    """Mode 0 exact but for its last step 3 m off (ADE 0.1, FDE 3), mode 1 1 m to the side (ADE 1,
    FDE 1): INTERPRET's minADE_6 is 0.1 (mode 0), Argoverse's the ADE of the best-FDE mode, 1."""
    future = straight(10.0)[None]
    late = straight(10.0)
    late[-1, 1] = 3.0
    traj, mask = one_case(late, straight(10.0, 1.0)), np.ones((1, T), bool)
    assert min_ade(traj, future, mask, 6) == pytest.approx([0.1])
    assert min_ade(traj, future, mask, 6, by_endpoint=True) == pytest.approx([1.0])
    fc = Forecast(traj.astype(np.float32), np.full((1, 2), 0.5, np.float32))
    speed = np.array([10.0])
    assert case_metrics(fc, future, mask, speed)["minADE_6"] == pytest.approx([0.1], abs=1e-5)
    assert case_metrics(fc, future, mask, speed, argoverse2=True)["minADE_6"] == pytest.approx(
        [1.0], abs=1e-5
    )
