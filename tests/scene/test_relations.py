"""Relations lon / lat / int: the paper's distance figure, special cases, and the vectorised code against
a slow reference implementation on random lane graphs."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sgpred.lanes.graph import ConflictKind
from sgpred.scene.relations import INT, LAT, LON, RelationIndex, RelationParams, find_relations

MERGE, CROSSING = int(ConflictKind.MERGE), int(ConflictKind.CROSSING)


def edges_of(lanes, m, **params):
    index = RelationIndex(lanes, RelationParams(**params))
    e = find_relations(index, m)
    return {
        (int(i), int(j), int(t)): float(d) for i, j, t, d in zip(e.src, e.dst, e.etype, e.dist, strict=True)
    }


@pytest.fixture
def paper_figure(make_lanes, matches):
    """Lanes of the distance figure: L (left, ends), M (middle) and on-ramp R merging into C.

    Vehicle 1 on L, 2 on M beside and ahead of 1, 3 on R before the merge point p (the end of M and R),
    4 on C after p.
    """
    ramp_len = float(np.hypot(60, 10))
    lanes = make_lanes(
        lines=[
            [(0, 3.5), (60, 3.5)],  # 0 L
            [(0, 0), (30, 0), (60, 0)],  # 1 M
            [(60, 0), (120, 0)],  # 2 C
            [(0, -10), (60, 0)],  # 3 R
        ],
        succ=[[], [2], [], [2]],
        left=[-1, 0, -1, -1],
        right=[1, -1, -1, -1],
        conflicts=[(1, 3, MERGE, 60.0, ramp_len)],
    )
    s1, s2, s3, s4 = 10.0, 30.0, 45.0, 15.0
    m = matches([(0, 0, s1, 1.0), (1, 1, s2, 1.0), (2, 3, s3, 1.0), (3, 2, s4, 1.0)])
    d12 = s2 - s1
    d2p = 60.0 - s2
    d3p = ramp_len - s3
    dp4 = s4
    return lanes, m, dict(d12=d12, d2p=d2p, d3p=d3p, dp4=dp4, d24=d2p + dp4)


def test_paper_distance_figure_has_exactly_the_six_edges(paper_figure):
    lanes, m, d = paper_figure
    got = edges_of(lanes, m, max_distance=50.0)
    want = {
        (0, 1, LAT): d["d12"],
        (1, 0, LAT): -d["d12"],
        (1, 2, INT): d["d2p"],
        (2, 1, INT): d["d3p"],
        (1, 3, LON): d["d24"],
        (2, 3, LON): d["d3p"] + d["dp4"],
    }
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert got[k] == pytest.approx(v), k


def test_merge_passed_is_lon_not_int(paper_figure, matches):
    lanes, _, _ = paper_figure
    # 2 on M has passed the merge point (overshoot past M's end), 3 on R before it: lon 3 -> 2, no int
    m = matches([(1, 1, 61.0, 1.0), (2, 3, 55.0, 1.0)])
    got = edges_of(lanes, m, max_distance=50.0)
    ramp_len = float(np.hypot(60, 10))
    assert got == {(2, 1, LON): pytest.approx(ramp_len - 55.0 + 1.0)}


def test_same_lane_follower_hears_leader_only(make_lanes, matches):
    lanes = make_lanes([[(0, 0), (100, 0)]])
    got = edges_of(lanes, matches([(0, 0, 10.0, 1.0), (1, 0, 35.0, 1.0), (2, 0, 35.0, 1.0)]))
    # 0 -> 1 and 0 -> 2 (both ahead); 1 and 2 side by side at the same s: no lon either way
    assert got == {(0, 1, LON): 25.0, (0, 2, LON): 25.0}


def test_successor_chain_and_max_distance_cut(make_lanes, matches):
    lanes = make_lanes([[(0, 0), (30, 0)], [(30, 0), (60, 0)], [(60, 0), (90, 0)]], succ=[[1], [2], []])
    m = matches([(0, 0, 5.0, 1.0), (1, 1, 10.0, 1.0), (2, 2, 20.0, 1.0)])
    got = edges_of(lanes, m, max_distance=50.0)
    assert got == {(0, 1, LON): 35.0, (1, 2, LON): 40.0}  # 0 -> 2 is 75 m: beyond the cut
    got = edges_of(lanes, m, max_distance=80.0)
    assert got == {(0, 1, LON): 35.0, (1, 2, LON): 40.0, (0, 2, LON): 75.0}


def test_roundabout_cycle_is_bounded_by_distance(make_lanes, matches):
    sq = [(0, 0), (20, 0), (20, 20), (0, 20)]
    lines = [[sq[k], sq[(k + 1) % 4]] for k in range(4)]  # a loop of 4 x 20 m
    lanes = make_lanes(lines, succ=[[1], [2], [3], [0]])
    m = matches([(0, 0, 5.0, 1.0), (1, 0, 15.0, 1.0), (2, 3, 10.0, 1.0)])
    got = edges_of(lanes, m, max_distance=50.0)
    # 0 -> 1 10 m ahead; 2 (lane 3) -> 0 is 15 m ahead around the joint, 2 -> 1 25 m; the long way
    # round (1 -> 0: 70 m, 0 -> 2: 65 m, 1 -> 2: 55 m) is beyond 50 m
    assert got == {(0, 1, LON): 10.0, (2, 0, LON): 15.0, (2, 1, LON): 25.0}
    got = edges_of(lanes, m, max_distance=100.0)
    assert got[(1, 0, LON)] == 70.0 and got[(0, 2, LON)] == 65.0 and got[(1, 2, LON)] == 55.0
    assert len(got) == 6


def test_crossing_int_only_before_either_reached_it(make_lanes, matches):
    lanes = make_lanes([[(0, 0), (100, 0)], [(50, -50), (50, 50)]], conflicts=[(0, 1, CROSSING, 50.0, 50.0)])
    got = edges_of(lanes, matches([(0, 0, 30.0, 1.0), (1, 1, 20.0, 1.0)]))
    assert got == {(0, 1, INT): 20.0, (1, 0, INT): 30.0}
    assert edges_of(lanes, matches([(0, 0, 55.0, 1.0), (1, 1, 20.0, 1.0)])) == {}
    assert edges_of(lanes, matches([(0, 0, 30.0, 1.0), (1, 1, 50.0, 1.0)])) == {}  # at the point: reached


def test_crossing_on_a_later_lane_of_the_route(make_lanes, matches):
    lanes = make_lanes(
        [[(0, 0), (40, 0)], [(40, 0), (100, 0)], [(50, -50), (50, 50)]],
        succ=[[1], [], []],
        conflicts=[(1, 2, CROSSING, 10.0, 50.0)],
    )
    got = edges_of(lanes, matches([(0, 0, 30.0, 1.0), (1, 2, 45.0, 1.0)]))
    assert got == {(0, 1, INT): 20.0, (1, 0, INT): 5.0}


def test_crossing_just_after_a_fork_is_the_fork_not_a_conflict(make_lanes, matches):
    # lane 0 forks into 1 (straight) and 2 (left); their centerlines touch 1 m after the fork
    lanes = make_lanes(
        [[(0, 0), (40, 0)], [(40, 0), (80, 0)], [(40, 0), (60, 20)]],
        succ=[[1, 2], [], []],
        conflicts=[(1, 2, CROSSING, 1.0, 1.0)],
    )
    m = matches([(0, 0, 10.0, 1.0), (1, 0, 20.0, 1.0)])
    assert edges_of(lanes, m) == {(0, 1, LON): 10.0}
    assert edges_of(lanes, m, fork_tolerance=0.5)[(0, 1, INT)] == pytest.approx(31.0)


def test_lat_after_following_successors_both_directions(make_lanes, matches):
    # left lane 0 -> 1, right lane 2 -> 3; 0|2 and 1|3 are neighbours
    lanes = make_lanes(
        [[(0, 3), (40, 3)], [(40, 3), (80, 3)], [(0, 0), (40, 0)], [(40, 0), (80, 0)]],
        succ=[[1], [], [3], []],
        left=[-1, -1, 0, 1],
        right=[2, 3, -1, -1],
    )
    got = edges_of(lanes, matches([(0, 0, 35.0, 1.0), (1, 3, 5.0, 1.0)]))
    assert got == {(0, 1, LAT): pytest.approx(10.0), (1, 0, LAT): pytest.approx(-10.0)}


def test_probability_product_and_most_probable_edge(make_lanes, matches):
    # 0 is ambiguous between two parallel lanes (0.7 / 0.3); 1 ahead on lane 0, 2 ahead on lane 1
    lanes = make_lanes([[(0, 0), (100, 0)], [(0, 3), (100, 3)]], left=[1, -1], right=[-1, 0])
    m = matches(
        [(0, 0, 10.0, 0.7), (0, 1, 12.0, 0.3), (1, 0, 30.0, 1.0), (2, 1, 40.0, 0.5), (2, 0, 41.0, 0.5)]
    )
    index = RelationIndex(lanes, RelationParams())
    e = find_relations(index, m)
    got = {
        (int(i), int(j), int(t)): (float(p), float(d))
        for i, j, t, p, d in zip(e.src, e.dst, e.etype, e.prob, e.dist, strict=True)
    }
    # 0 -> 1 lon: only via lane 0 (P 0.7 * 1.0); 0 -> 1 lat via lane 1 beside lane 0 (0.3)
    assert got[(0, 1, LON)] == pytest.approx((0.7, 20.0))
    assert got[(0, 1, LAT)] == pytest.approx((0.3, 18.0))
    # 0 -> 2 lon: (0 on lane 0, 2 on lane 0) 0.35 and (lane 1, lane 1) 0.15: the more probable wins
    assert got[(0, 2, LON)] == pytest.approx((0.35, 31.0))
    # 0 -> 2 lat: 0.7 * 0.5 (0 on 0, 2 on 1: 30 m) ties with ... nothing else at 0.35; 0.3 * 0.5 loses
    assert got[(0, 2, LAT)] == pytest.approx((0.35, 30.0))


def test_tie_on_probability_takes_shortest_distance(make_lanes, matches):
    # two separate parallel roads (not neighbours); both vehicles are ambiguous between them
    lanes = make_lanes([[(0, 0), (100, 0)], [(0, 20), (100, 20)]])
    m = matches([(0, 0, 10.0, 0.5), (0, 1, 20.0, 0.5), (1, 0, 50.0, 0.5), (1, 1, 50.0, 0.5)])
    got = edges_of(lanes, m)
    assert got == {(0, 1, LON): 30.0}  # candidates 40 m and 30 m, both with P 0.25


@pytest.mark.parametrize("seed", range(int(os.environ.get("SGPRED_RELATION_SEEDS", 25))))
def test_vectorised_equals_reference_on_random_graphs(
    seed, make_lanes, matches, edge_set, reference_relations
):
    rng = np.random.default_rng(seed)
    n_lanes = int(rng.integers(4, 9))
    lines, succ = [], []
    for _k in range(n_lanes):
        start = rng.uniform(-40, 40, 2)
        n_pts = int(rng.integers(2, 5))
        steps = rng.normal(0, 1, (n_pts - 1, 2)) * rng.uniform(5, 20)
        lines.append(np.vstack([start, start + np.cumsum(steps, axis=0)]))
        succ.append(sorted({int(x) for x in rng.choice(n_lanes, int(rng.integers(0, 3)))}))
    left = [-1] * (n_lanes + 2)
    right = [-1] * (n_lanes + 2)
    for twin, base in enumerate(rng.choice(n_lanes, 2, replace=False), start=n_lanes):
        # a parallel lane 3.5 m to the right of a base lane, as lanelet2 neighbours are
        line = lines[base]
        tangent = np.gradient(line, axis=0)
        normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        lines.append(line + 3.5 * normal / np.linalg.norm(normal, axis=1, keepdims=True))
        succ.append(sorted({int(x) for x in rng.choice(n_lanes, int(rng.integers(0, 2)))}))
        left[twin], right[int(base)] = int(base), twin
    n_lanes += 2
    lengths = [float(np.linalg.norm(np.diff(ln, axis=0), axis=1).sum()) for ln in lines]
    conflicts = []
    for _ in range(int(rng.integers(1, 5))):
        a, b = (int(x) for x in rng.choice(n_lanes, 2, replace=False))
        kind = int(rng.integers(0, 2))
        if kind == MERGE and rng.random() < 0.5:
            conflicts.append((a, b, MERGE, lengths[a], lengths[b]))  # as Lanelet2 maps give them
        elif kind == MERGE:  # a merge point inside both lanes (lanes that overlap on after it)
            conflicts.append((a, b, MERGE, rng.uniform(0, lengths[a]), rng.uniform(0, lengths[b])))
        else:
            conflicts.append((a, b, CROSSING, rng.uniform(0, lengths[a]), rng.uniform(0, lengths[b])))
    lanes = make_lanes(lines, succ, left, right, conflicts, change=bool(rng.integers(0, 2)))
    rows = []
    for agent in range(int(rng.integers(3, 12))):
        ks = rng.choice(n_lanes, int(rng.integers(1, 3)), replace=False)
        ps = rng.dirichlet(np.ones(len(ks)))
        for k, p in zip(ks, ps, strict=True):
            rows.append((agent, int(k), float(rng.uniform(0, lengths[k])), float(p)))
    m = matches(rows)
    params = RelationParams(max_distance=float(rng.uniform(20, 80)), lat_change_only=bool(rng.integers(0, 2)))
    fast = edge_set(find_relations(RelationIndex(lanes, params), m))
    ref = reference_relations(lanes, m, params)
    assert fast == ref


def test_batched_frames_equal_frame_by_frame(paper_figure, matches, edge_set):
    lanes, m, _ = paper_figure
    index = RelationIndex(lanes, RelationParams())
    one = edge_set(find_relations(index, m))
    # three copies of the frame with agents renumbered 0..11 and grouped by frame
    rows = [
        (int(a) + 4 * f, int(ln), float(s), float(p))
        for f in range(3)
        for a, ln, s, p in zip(m.agent, m.lane, m.s, m.prob, strict=True)
    ]
    group = np.repeat(np.arange(3), 4)
    many = find_relations(index, matches(rows), group)
    shifted = {(i - 4 * f, j - 4 * f, t, p, d) for i, j, t, p, d in edge_set(many) for f in [i // 4]}
    assert len(many) == 3 * len(one) and shifted == one
    assert np.all(group[many.src] == group[many.dst])


def test_work_grows_with_related_pairs_not_all_pairs(make_lanes, matches):
    # 2000 vehicles on 400 separate short roads: all pairs would be 4 million, related pairs are few
    n_roads = 400
    lines = [[(0, 10.0 * k), (100, 10.0 * k)] for k in range(n_roads)]
    lanes = make_lanes(lines)
    rng = np.random.default_rng(0)
    rows = [(a, a % n_roads, float(rng.uniform(0, 100)), 1.0) for a in range(2000)]
    stats: dict = {}
    e = find_relations(RelationIndex(lanes, RelationParams()), matches(rows), stats=stats)
    assert stats["candidates"] <= 2 * 5 * 4 * 2000  # about (5 per road)^2 ordered pairs per road
    assert 0 < len(e) <= stats["candidates"]
