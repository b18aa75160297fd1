"""Lane matching: P(i, lane) ordering, normalisation, ambiguity, lane ends, NaN heading, vectorisation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sgpred.lanes.graph import LaneGraph, LaneType
from sgpred.lanes.lanelet2_map import assemble
from sgpred.scene.matching import (
    LaneMatches,
    MatchIndex,
    MatchKind,
    MatchParams,
    lane_scale,
    match_frame,
    search_radius,
)


def _graph(lines, succ=None, width=None) -> LaneGraph:
    n = len(lines)
    return assemble(
        lane_ids=np.arange(n),
        lines=[np.asarray(ln, dtype=float) for ln in lines],
        succ=succ or [[] for _ in range(n)],
        left=np.full(n, -1),
        right=np.full(n, -1),
        left_change=np.zeros(n, bool),
        right_change=np.zeros(n, bool),
        conflicting=set(),
        width=np.full(n, 3.5) if width is None else np.asarray(width, float),
    )


def _probs(m: LaneMatches, agent: int) -> dict[int, float]:
    sel = m.agent == agent
    return dict(zip(m.lane[sel].tolist(), m.prob[sel].tolist(), strict=True))


PARALLEL = _graph([[(0, 0), (50, 0)], [(0, 3.5), (50, 3.5)]])


def test_closer_lane_gets_higher_probability():
    m = match_frame(PARALLEL, np.array([[10, 1.5], [10, 2.0]]), np.zeros(2))
    p0, p1 = _probs(m, 0), _probs(m, 1)
    assert p0[0] > p0[1] and p1[1] > p1[0]
    for a in (0, 1):
        assert sum(_probs(m, a).values()) == pytest.approx(1.0)
    assert m.s[(m.agent == 0) & (m.lane == 0)][0] == pytest.approx(10.0)
    assert m.offset[(m.agent == 0) & (m.lane == 0)][0] == pytest.approx(1.5)  # left of lane 0
    assert m.offset[(m.agent == 0) & (m.lane == 1)][0] == pytest.approx(-2.0)


def test_better_aligned_lane_gets_higher_probability():
    # two lanes through the same point, 30 degrees apart; heading 5 degrees off lane 0
    ang = np.radians(30)
    g = _graph(
        [[(-20, 0), (20, 0)], [(-20 * np.cos(ang), -20 * np.sin(ang)), (20 * np.cos(ang), 20 * np.sin(ang))]]
    )
    m = match_frame(g, np.array([[0.0, 0.0], [0.0, 0.0]]), np.radians([5.0, 25.0]))
    assert _probs(m, 0)[0] > _probs(m, 0).get(1, 0.0)
    assert _probs(m, 1)[1] > _probs(m, 1).get(0, 0.0)


def test_ambiguity_keeps_two_lanes_and_threshold_drops_unlikely():
    m = match_frame(PARALLEL, np.array([[10, 1.75], [10, 0.0]]), np.zeros(2))
    p = _probs(m, 0)
    assert set(p) == {0, 1} and p[0] == pytest.approx(0.5) and p[1] == pytest.approx(0.5)
    # on lane 0's centerline, lane 1 (3.5 m away) scores exp(-6.1) relative: below keep, dropped
    assert _probs(m, 1) == {0: pytest.approx(1.0)}


def test_opposite_heading_and_far_lanes_are_not_matched():
    m = match_frame(PARALLEL, np.array([[10, 0.0], [10, -4.0], [10, 10.0]]), np.array([np.pi, 0.0, 0.0]))
    assert len(m) == 0 and not m.matched(3).any()


def test_past_the_end_is_extrapolated_and_limited():
    g = _graph([[(0, 0), (10, 0), (20, 0)]])
    xy = np.array([[21.0, 0.5], [-1.5, 0.0], [23.0, 0.0], [10.0, 0.0]])
    m = match_frame(g, xy, np.zeros(4))
    assert m.agent.tolist() == [0, 1, 3]
    assert m.s.tolist() == pytest.approx([21.0, -1.5, 10.0])
    assert m.offset[0] == pytest.approx(0.5)


def test_lane_joint_matches_the_lane_continued_into():
    g = _graph([[(0, 0), (20, 0)], [(20, 0), (40, 0)]], succ=[[1], []])
    m = match_frame(g, np.array([[21.0, 0.0], [19.0, 0.0]]), np.zeros(2))
    assert _probs(m, 0) == {1: pytest.approx(1.0)} and m.s[m.agent == 0][0] == pytest.approx(1.0)
    assert _probs(m, 1) == {0: pytest.approx(1.0)}


def test_nan_heading_or_position_is_unmatched_and_flagged():
    m = match_frame(PARALLEL, np.array([[10, 0.0], [10, 0.0], [np.nan, 0.0]]), np.array([0.0, np.nan, 0.0]))
    assert m.agent.tolist() == [0]
    assert m.invalid.tolist() == [False, True, True]
    assert m.best(3).tolist() == [0, -1, -1]


def test_wide_lane_widens_search_and_sigma():
    p = MatchParams()
    g = _graph([[(0, 0), (50, 0)]], width=[14.0])
    assert search_radius(g.widths(), p)[0] == pytest.approx(3.0 + 5.25)
    assert lane_scale(g.widths(), p)[0] == pytest.approx(4.0)
    m = match_frame(g, np.array([[10, 6.0]]), np.zeros(1))
    assert m.agent.tolist() == [0]
    narrow = _graph([[(0, 0), (50, 0)]])
    assert len(match_frame(narrow, np.array([[10, 6.0]]), np.zeros(1))) == 0


def test_empty_inputs():
    m = match_frame(PARALLEL, np.zeros((0, 2)), np.zeros(0))
    assert len(m) == 0 and m.invalid.shape == (0,)


def _reference(lanes: LaneGraph, xy, heading, p: MatchParams):
    """A slow loop over participants, lanes and segments implementing the documented model."""
    widths = lanes.widths()
    out = []
    for i in range(len(xy)):
        if not (np.isfinite(xy[i]).all() and np.isfinite(heading[i])):
            continue
        cands = {}
        for k in range(lanes.num_lanes):
            line = lanes.centerline(k)
            arc = lanes.arc[lanes.point_ptr[k] : lanes.point_ptr[k + 1]]
            segs = []
            for j in range(len(line) - 1):
                a, b = line[j], line[j + 1]
                seg = np.linalg.norm(b - a)
                u = (b - a) / seg
                t = float(np.dot(xy[i] - a, u))
                lo = -p.max_overshoot if j == 0 else 0.0
                hi = seg + (p.max_overshoot if j == len(line) - 2 else 0.0)
                if (j == 0 and t < lo) or (j == len(line) - 2 and t > hi):
                    continue  # too far before the start / past the end
                tc = min(max(t, lo), hi)
                d = float(np.linalg.norm(xy[i] - (a + tc * u)))
                if tc >= seg and j < len(line) - 2:  # at the vertex to the next segment
                    u = u + (line[j + 2] - b) / np.linalg.norm(line[j + 2] - b)
                if tc <= 0 and j > 0:
                    u = u + (a - line[j - 1]) / np.linalg.norm(a - line[j - 1])
                segs.append((d, j, arc[j] + tc, float(np.arctan2(u[1], u[0]))))
            if not segs:
                continue
            d, _, s, ang = min(segs)
            dth = (heading[i] - ang + np.pi) % (2 * np.pi) - np.pi
            scale = max(1.0, widths[k] / p.lane_width)
            radius = p.max_distance + max(0.0, (widths[k] - p.lane_width) / 2)
            if d <= radius and abs(dth) <= p.max_heading_diff:
                w = np.exp(-0.5 * (d / (p.sigma * scale)) ** 2) * np.exp(p.kappa * (np.cos(dth) - 1))
                cands[k] = (w, s, lanes.lengths[k])
        drop = set()
        for k, (wk, sk, lk) in cands.items():
            for r in lanes.successors(k):
                if int(r) not in cands:
                    continue
                wr, sr, _ = cands[int(r)]
                if sk > lk:
                    drop.add(k)
                elif sr < 0:
                    drop.add(int(r))
                else:
                    drop.add(k if wk < wr else int(r))
        cands = {k: v for k, v in cands.items() if k not in drop}
        total = sum(v[0] for v in cands.values())
        top = max((v[0] for v in cands.values()), default=0.0)
        kept = {k: v for k, v in cands.items() if v[0] / total >= p.keep or v[0] == top}
        total = sum(v[0] for v in kept.values())
        out += [(i, k, v[1], v[0] / total) for k, v in sorted(kept.items())]
    return out


def test_vectorised_equals_slow_reference_on_random_input():
    rng = np.random.default_rng(7)
    lines = []
    for _ in range(12):
        start = rng.uniform(0, 60, 2)
        steps = rng.normal(0, 1, (6, 2)) + rng.normal(0, 1, 2) * 3
        lines.append(np.vstack([start, start + np.cumsum(steps, axis=0)]))
    succ = [[int(rng.integers(12))] if rng.random() < 0.4 else [] for _ in range(12)]
    g = _graph(lines, succ=succ, width=rng.uniform(3, 8, 12))
    index = MatchIndex(g)
    p = MatchParams()
    xy = rng.uniform(-5, 75, (400, 2))
    heading = rng.uniform(-np.pi, np.pi, 400)
    heading[::37] = np.nan
    m = index.match(xy, heading, p)
    ref = _reference(g, xy, heading, p)
    got = sorted(zip(m.agent.tolist(), m.lane.tolist(), m.s.tolist(), m.prob.tolist(), strict=True))
    assert len(got) == len(ref) > 50
    for (a1, l1, s1, p1), (a2, l2, s2, p2) in zip(got, ref, strict=True):
        assert (a1, l1) == (a2, l2)
        assert s1 == pytest.approx(s2, abs=1e-6) and p1 == pytest.approx(p2, abs=1e-9)
    assert np.all(np.diff(m.agent) >= 0)  # sorted by agent
    # a second parameter set on the same index rebuilds its tree and still agrees
    p2 = MatchParams(max_distance=5.0, keep=0.0)
    assert len(index.match(xy, heading, p2)) == len(_reference(g, xy, heading, p2))


# (location, recording, least share of vehicle positions matched). Measured on frames 1..1000 with the
# defaults: FT 1.000, MA 0.9998, EP0 0.997, MT 0.962 (MT's unmatched vehicles are east of x = 1009 m,
# beyond the map's last lanelet at x = 1006.7 m: tracks outside the map stay unmatched).
LOCATIONS = [
    ("DR_USA_Roundabout_FT", "vehicle_tracks_000", 0.99),
    ("DR_USA_Intersection_MA", "vehicle_tracks_000", 0.99),
    ("DR_USA_Intersection_EP0", "vehicle_tracks_000", 0.98),
    ("DR_DEU_Merging_MT", "vehicle_tracks_013", 0.95),
]


@pytest.mark.realdata
@pytest.mark.parametrize(("location", "recording", "least"), LOCATIONS)
def test_most_real_vehicles_are_matched(interaction_root, location, recording, least):
    import pandas as pd

    from sgpred.lanes.lanelet2_map import load_lanelet2_map

    lanes = load_lanelet2_map(interaction_root / "maps" / f"{location}.osm")
    df = pd.read_csv(interaction_root / "recorded_trackfiles" / location / f"{recording}.csv")
    df = df[df.frame_id <= 1000]  # a slice
    m = MatchIndex(lanes).match(df[["x", "y"]].to_numpy(), df["psi_rad"].to_numpy())
    share = m.matched(len(df)).mean()
    assert share > least, f"{location}: {share:.3f} of vehicle positions matched"
    np.testing.assert_allclose(np.bincount(m.agent, weights=m.prob)[m.matched(len(df))], 1.0)


def test_best_lane_is_kept_even_among_many_weak_candidates():
    # twelve identical parallel lanes 0.1 m apart: each gets P = 1/12 < keep, the best is still kept
    g = _graph([[(0, 0.1 * k), (50, 0.1 * k)] for k in range(12)])
    m = match_frame(g, np.array([[10.0, 0.0]]), np.zeros(1))
    assert m.matched(1)[0] and m.prob.sum() == pytest.approx(1.0)


# a vehicle lane along y = 0 (x 0..50) and a bike lane beside it at y = 2.5 (x 0..20)
ROAD_AND_BIKE = _graph([[(0, 0), (50, 0)], [(0, 2.5), (20, 2.5)]], width=[3.5, 1.5])
TYPED = dataclasses.replace(ROAD_AND_BIKE, lane_type=np.array([LaneType.VEHICLE, LaneType.BIKE], np.int8))


def test_lane_types_put_cars_on_vehicle_lanes_and_bicycles_on_bike_lanes():
    xy = np.array([[10.0, 1.5], [10.0, 1.5], [40.0, 1.0], [10.0, 1.5]])
    kind = np.array([MatchKind.VEHICLE, MatchKind.BICYCLE, MatchKind.BICYCLE, MatchKind.ANY])
    m = match_frame(TYPED, xy, np.zeros(4), kind=kind)
    assert _probs(m, 0) == {0: pytest.approx(1.0)}  # a car: only the vehicle lane
    assert _probs(m, 1) == {1: pytest.approx(1.0)}  # a bicycle beside a bike lane: only the bike lane
    assert _probs(m, 2) == {0: pytest.approx(1.0)}  # no bike lane near: the vehicle lane
    assert set(_probs(m, 3)) == {0, 1}  # ANY: both, as without types
    untyped = match_frame(ROAD_AND_BIKE, xy, np.zeros(4), kind=kind)  # a graph without types: no filter
    assert set(_probs(untyped, 0)) == set(_probs(untyped, 1)) == {0, 1}


def test_lane_types_filter_only_where_known():
    m = match_frame(TYPED, np.array([[10.0, 1.5]]), np.zeros(1))  # no kind: no filter
    assert set(_probs(m, 0)) == {0, 1}
    half = dataclasses.replace(TYPED, lane_type=np.array([LaneType.ANY, LaneType.BIKE], np.int8))
    m = match_frame(half, np.array([[10.0, 1.5]]), np.zeros(1), kind=[MatchKind.VEHICLE])
    assert set(_probs(m, 0)) == {0}  # a lane of unknown type matches everyone, a bike lane not a car
    with pytest.raises(ValueError, match="kind has shape"):
        match_frame(TYPED, np.zeros((2, 2)), np.zeros(2), kind=[MatchKind.VEHICLE])
