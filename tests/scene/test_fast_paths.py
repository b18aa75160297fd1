"""The faster steps of graph building give exactly what the steps they replace gave (issue 15: build-graphs
speed with bit-identical graphs): group minima instead of multi-key sorts, count tables instead of binary
searches, the per-coordinate projection instead of the (K, 2) form, and matching that drops far segments
before the sort."""

from __future__ import annotations

import numpy as np
import pytest

from sgpred.lanes.lanelet2_map import assemble
from sgpred.scene.matching import MatchIndex, MatchParams, _nearest_per_lane, _project, search_radius
from sgpred.scene.relations import _best_per_key, _key_ranges


def _first_of_lexsort(keys: tuple[np.ndarray, ...], group: np.ndarray) -> np.ndarray:
    """The replaced formulation: the first row of each group in ``np.lexsort(keys)`` order."""
    order = np.lexsort(keys)
    g = group[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = g[1:] != g[:-1]
    return order[first]


@pytest.mark.parametrize("seed", range(5))
def test_nearest_per_lane_is_the_first_of_the_four_key_sort(seed):
    rng = np.random.default_rng(seed)
    k, num_lanes = 3000, 7
    agent = np.sort(rng.integers(0, 200, k))
    lane = rng.integers(0, num_lanes, k)
    seg = rng.permutation(k)  # unique per candidate, as the tree's hits are
    dist = rng.choice([0.0, 0.5, 1.0, 1.5, np.inf], k)  # many ties: the lower segment must win
    want = _first_of_lexsort((seg, dist, lane, agent), agent * num_lanes + lane)
    np.testing.assert_array_equal(_nearest_per_lane(agent, lane, seg, dist, num_lanes), want)
    shuffled = rng.permutation(k)  # the result does not depend on the order of the candidates
    a, ln, s, d = agent[shuffled], lane[shuffled], seg[shuffled], dist[shuffled]
    np.testing.assert_array_equal(shuffled[_nearest_per_lane(a, ln, s, d, num_lanes)], want)
    assert len(_nearest_per_lane(agent[:0], lane[:0], seg[:0], dist[:0], num_lanes)) == 0


@pytest.mark.parametrize("seed", range(5))
def test_best_per_key_is_the_first_of_the_three_key_sort(seed):
    rng = np.random.default_rng(seed)
    k = 4000
    key = rng.integers(0, 500, k)
    prob = rng.choice([0.25, 0.5, 1.0], k)
    absd = rng.choice([1.0, 2.0, 3.0], k)  # ties in both: the first candidate must win
    want = _first_of_lexsort((absd, -prob, key), key)
    np.testing.assert_array_equal(_best_per_key(key, prob, absd), want)
    assert len(_best_per_key(key[:0], prob[:0], absd[:0])) == 0


@pytest.mark.parametrize("span_factor", [1, 100])  # the count table, and binary search on sparse keys
def test_key_ranges_equal_searchsorted(span_factor):
    rng = np.random.default_rng(0)
    first, span = -30, 600 * span_factor
    skey = np.sort(rng.integers(first, first + span, 50))
    want = rng.integers(first, first + span, 40)
    want[:3] = (first, first + span - 1, skey[0])
    lo, hi = _key_ranges(skey, want, first, span)
    np.testing.assert_array_equal(lo, np.searchsorted(skey, want, "left"))
    np.testing.assert_array_equal(hi, np.searchsorted(skey, want, "right"))


def _lanes():
    lines = [
        [[0, 0], [10, 0], [20, 1], [30, 5]],
        [[30, 5], [40, 15], [42, 30]],
        [[0, 4], [15, 4.2], [30, 9]],
    ]
    return assemble(
        lane_ids=np.arange(3),
        lines=[np.asarray(ln, dtype=float) for ln in lines],
        succ=[[1], [], []],
        left=np.full(3, -1),
        right=np.full(3, -1),
        left_change=np.zeros(3, bool),
        right_change=np.zeros(3, bool),
        conflicting=set(),
        width=np.array([3.5, 9.0, 3.5]),
    )


def test_projection_per_coordinate_equals_the_pairwise_form():
    """Bit for bit (np.array_equal, not allclose), on the pairs it keeps, and it keeps exactly the
    pairs within the lane's search radius."""
    index = MatchIndex(_lanes())
    p = MatchParams()
    radius = search_radius(index.width, p)
    rng = np.random.default_rng(1)
    xy = rng.uniform([-5, -5], [45, 35], (400, 2))
    agent = np.repeat(np.arange(len(xy)), len(index.a))
    seg = np.tile(np.arange(len(index.a)), len(xy))
    # the replaced (K, 2) form
    rel = xy[agent] - index.a[seg]
    u = index.unit[seg]
    t = np.einsum("ij,ij->i", rel, u)
    lo = np.where(index.first[seg], -p.max_overshoot, 0.0)
    hi = index.seglen[seg] + np.where(index.last[seg], p.max_overshoot, 0.0)
    beyond = (t < lo) & index.first[seg] | (t > hi) & index.last[seg]
    t = np.clip(t, lo, hi)
    dist = np.where(beyond, np.inf, np.linalg.norm(xy[agent] - (index.a[seg] + t[:, None] * u), axis=1))
    offset = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]
    near = dist <= radius[index.lane[seg]]
    got = _project(index, xy, agent, seg, p.max_overshoot, radius)
    for mine, theirs in zip(got, (agent, seg, t, dist, offset), strict=True):
        assert np.array_equal(mine, theirs[near])
    assert 0 < near.sum() < len(near)
