"""The lane hypotheses ahead of a forecasting target (sgpred.forecast.lanes_ahead) on hand-built lane
graphs: routes along successors split at forks, ranking across matches, points every spacing metres
from the projection, extended past a dead end."""

from __future__ import annotations

import numpy as np
import pytest

from sgpred.forecast.lanes_ahead import lane_hypotheses, routes_from


def hypotheses(lanes, matches, max_routes: int = 6, points: int = 6):
    """lane_hypotheses of (lane, s, prob) matches, 3 m apart."""
    lane, s, prob = (np.array(col) for col in zip(*matches, strict=True))
    return lane_hypotheses(lanes, lane, s, prob, max_routes=max_routes, spacing=3.0, points=points)


@pytest.fixture
def fork(make_lanes):
    """Lane 0 along x (0..10 m) forks into lane 1 (straight on to 30 m) and lane 2 (up, to (10, 20))."""
    return make_lanes(
        [[(0, 0), (10, 0)], [(10, 0), (30, 0)], [(10, 0), (10, 20)]],
        succ=[[1, 2], [], []],
    )


def test_routes_split_the_probability_at_a_fork(fork):
    routes = routes_from(fork, 0, 2.0, 0.8, length=12.0)
    assert sorted((r.lanes, r.prob) for r in routes) == [((0, 1), 0.4), ((0, 2), 0.4)]


def test_short_route_needs_no_successor(fork):
    """8 m past s = 1 fits in lane 0 (10 m long): one route of lane 0 alone."""
    assert [(r.lanes, r.prob) for r in routes_from(fork, 0, 1.0, 1.0, length=8.0)] == [((0,), 1.0)]


def test_points_every_spacing_and_past_the_end(fork):
    """From s = 4 on lane 0, every 3 m for 6 points: 4, 7, 10 on lane 0, then 13, 16, 19 on the branch;
    the turning branch goes up from (10, 0); routes ranked by probability (the other match's 0.2 last)."""
    pts, prob = hypotheses(fork, [(1, 0.0, 0.2), (0, 4.0, 0.8)])
    assert prob.tolist() == pytest.approx([0.4, 0.4, 0.2])
    xs = {tuple(np.round(p[-1], 6)) for p in pts[:2]}
    assert xs == {(19.0, 0.0), (10.0, 9.0)}
    np.testing.assert_allclose(pts[0][:3], [[4, 0], [7, 0], [10, 0]])
    np.testing.assert_allclose(pts[2][:, 0], [10, 13, 16, 19, 22, 25])  # lane 1 from its start


def test_dead_end_is_extended(make_lanes):
    """A lone 5 m lane: points at 0, 3, 6, 9 m lie on its line past the end."""
    lanes = make_lanes([[(0, 0), (5, 0)]])
    pts, prob = hypotheses(lanes, [(0, 0.0, 1.0)], points=4)
    np.testing.assert_allclose(pts[0], [[0, 0], [3, 0], [6, 0], [9, 0]])
    assert prob.tolist() == [1.0]


def test_max_routes_keeps_the_most_probable(fork):
    pts, prob = hypotheses(fork, [(0, 4.0, 0.7), (1, 0.0, 0.3)], max_routes=2)
    assert len(pts) == 2 and prob.tolist() == pytest.approx([0.35, 0.35])
