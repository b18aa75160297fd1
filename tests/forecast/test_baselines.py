"""The forecasting baselines on hand-made histories and lanes: constant velocity, constant acceleration
(and its stop), constant velocity along each lane hypothesis (from the target, turns followed, a
misaligned centerline, ranking, padding, the no-lane fallback)."""

from __future__ import annotations

import numpy as np
import pytest

from sgpred.forecast.baselines import ConstantAcceleration, ConstantVelocity, LaneConstantVelocity

STEPS = 0.1 * np.arange(1, 31)  # s after the last observed step


def history_at(speed: float, accel: float = 0.0, h: int = 10) -> np.ndarray:
    """(1, h, 2) positions along x ending at (0, 0): speed ``speed`` at the end, constant ``accel``."""
    t = 0.1 * np.arange(-(h - 1), 1)
    x = speed * t + 0.5 * accel * t**2
    return np.stack([x, np.zeros(h)], axis=1)[None]


def test_constant_velocity_extends_the_last_step(make_cases):
    """Last step 1 m to the left-front ((1, 1) per 0.1 s): the mode goes on at (10, 10) m/s."""
    hist = np.zeros((1, 10, 2))
    hist[0, -2] = (-1.0, -1.0)
    fc = ConstantVelocity().predict(make_cases(hist))
    assert fc.trajectories.shape == (1, 1, 30, 2) and fc.probabilities.tolist() == [[1.0]]
    np.testing.assert_allclose(fc.trajectories[0, 0], np.stack([10 * STEPS, 10 * STEPS], 1), atol=1e-4)


@pytest.mark.parametrize(
    ("accel", "expected_x"),
    [
        pytest.param(2.0, lambda t: 10 * t + t**2, id="accelerating"),
        pytest.param(0.0, lambda t: 10 * t, id="steady"),
        pytest.param(-5.0, lambda t: np.where(t < 2, 10 * t - 2.5 * t**2, 10.0), id="braking-stops-at-2s"),
    ],
)
def test_constant_acceleration(make_cases, accel, expected_x):
    """The speed at the end, 10 m/s, is taken from the last step; the acceleration from the speeds 0.4 s
    apart; braking at 5 m/s^2 stops after 2 s, 10 m on, and stays. (Speeds from steps of the sampled
    positions are those of the half step before, so the values are within a few cm.)"""
    fc = ConstantAcceleration().predict(make_cases(history_at(10.0 + accel * 0.05, accel)))
    np.testing.assert_allclose(fc.trajectories[0, 0, :, 0], expected_x(STEPS), atol=0.05)
    np.testing.assert_allclose(fc.trajectories[0, 0, :, 1], 0.0, atol=1e-6)


def straight_lane(y: float, points: int = 20, spacing: float = 3.0) -> np.ndarray:
    return np.stack([spacing * np.arange(points), np.full(points, y)], axis=1)


def test_lane_mode_starts_at_the_target(make_cases):
    """Lane 0.5 m to the right of the target: it goes on along x at 10 m/s from where it is."""
    lanes = straight_lane(-0.5)[None, None]
    fc = LaneConstantVelocity().predict(make_cases(history_at(10.0), lanes, [[1.0]]))
    np.testing.assert_allclose(fc.trajectories[0, 0], np.stack([10 * STEPS, np.zeros(30)], 1), atol=1e-4)


def test_lane_mode_follows_the_course_not_a_misaligned_centerline(make_cases):
    """The centerline's first point 7 m to the right, its direction 60 degrees off (a wide lanelet):
    the mode goes on in the target's heading, then turns left by 90 degrees where the lane does (after
    20 m: at 10 m/s, from 2 s on)."""
    a = np.radians(-60.0)
    first = np.array([0.0, -7.0])
    along = np.array([np.cos(a), np.sin(a)])
    left = np.array([-np.sin(a), np.cos(a)])
    lane = np.stack([first + along * 20 * u for u in np.linspace(0, 1, 5)] +
                    [first + along * 20 + left * 5 * k for k in range(1, 4)])  # fmt: skip
    fc = LaneConstantVelocity().predict(make_cases(history_at(10.0), lane[None, None], [[1.0]]))
    np.testing.assert_allclose(fc.trajectories[0, 0, 9], [10.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(fc.trajectories[0, 0, 19], [20.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(fc.trajectories[0, 0, 29], [20.0, 10.0], atol=1e-4)


def test_lane_mode_follows_a_turn_and_extends_past_the_end(make_cases):
    """An L-shaped lane, 10 m along x then up y: at 10 m/s the target is at (10, 5) after 1.5 s and
    (10, 20) after 3 s, past the lane's last point (10, 12): extended along its last segment."""
    lane = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 6.0], [10.0, 12.0]])
    fc = LaneConstantVelocity().predict(make_cases(history_at(10.0), lane[None, None], [[1.0]]))
    np.testing.assert_allclose(fc.trajectories[0, 0, 14], [10.0, 5.0], atol=1e-4)
    np.testing.assert_allclose(fc.trajectories[0, 0, 29], [10.0, 20.0], atol=1e-4)


def test_lane_modes_ranked_and_padded(make_cases):
    """Hypotheses given 0.2 / 0.6 (left lane, right lane): the right lane is mode 1 (probability 0.75
    after normalising), then the left one; modes 3..6 copy mode 1 at probability 0."""
    lanes = np.stack([straight_lane(3.0), straight_lane(-3.0)])[None]
    fc = LaneConstantVelocity().predict(make_cases(history_at(5.0), lanes, [[0.2, 0.6]]))
    assert fc.trajectories.shape == (1, 6, 30, 2)
    np.testing.assert_allclose(fc.probabilities[0], [0.75, 0.25, 0, 0, 0, 0], atol=1e-6)
    # both start at the target and run along x
    np.testing.assert_allclose(fc.trajectories[0, 0, -1], [15.0, 0.0], atol=1e-4)
    for k in range(2, 6):
        np.testing.assert_array_equal(fc.trajectories[0, k], fc.trajectories[0, 0])


def test_no_lane_falls_back_to_constant_velocity(make_cases):
    cases = make_cases(history_at(8.0))
    lane = LaneConstantVelocity().predict(cases)
    cv = ConstantVelocity().predict(cases)
    np.testing.assert_allclose(lane.trajectories[:, 0], cv.trajectories[:, 0], atol=1e-5)
    assert lane.probabilities[0].tolist() == [1.0, 0, 0, 0, 0, 0]
