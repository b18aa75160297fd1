"""Lanes inferred from trajectories: hand-made scenes with known lanes, and the synthetic PandaSet sequence."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgpred.lanes.graph import ConflictKind
from sgpred.lanes.inferred import InferParams, infer_lanes
from sgpred.scene.matching import MatchIndex


def _polyline(*pts) -> np.ndarray:
    return np.asarray(pts, dtype=float)


def _drive(line: np.ndarray, s0: float, speed: float, frames: int = 80) -> np.ndarray:
    """Positions (frames, 2) of a vehicle on ``line`` starting at arc length s0, at constant speed."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.clip(s0 + speed * 0.1 * np.arange(frames), 0, arc[-1])
    return np.stack([np.interp(s, arc, line[:, 0]), np.interp(s, arc, line[:, 1])], axis=1)


def _tracks(
    runs: list[tuple[np.ndarray, float, float]], noise=0.05, seed=0, agent_type="car"
) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for i, (line, s0, speed) in enumerate(runs):
        xy = _drive(line, s0, speed) + rng.normal(0, noise, (80, 2))
        d = np.gradient(xy, axis=0)
        rows.append(pd.DataFrame({
            "track_id": f"t{i}", "frame": np.arange(80), "x": xy[:, 0], "y": xy[:, 1],
            "heading": np.arctan2(d[:, 1], d[:, 0]), "agent_type": agent_type, "is_ego": False,
        }))  # fmt: skip
    return pd.concat(rows, ignore_index=True)


EAST0 = _polyline((0, 0), (300, 0))
EAST1 = _polyline((0, 3.5), (300, 3.5))
WEST = _polyline((300, 7.5), (0, 7.5))


def _lane_near(graph, y: float, direction: float) -> int:
    """The longest lane at median height y driving in +x (direction 1) or -x (-1)."""
    hits = []
    for k in range(graph.num_lanes):
        c = graph.centerline(k)
        if abs(np.median(c[:, 1]) - y) < 0.5 and np.sign(c[-1, 0] - c[0, 0]) == direction:
            hits.append(k)
    assert hits, f"no lane at y={y}"
    return max(hits, key=lambda k: graph.lengths[k])


def _chains(graph) -> int:
    """Lanes without a predecessor: each starts one chain of successors (a road's lane)."""
    return int((np.bincount(graph.succ, minlength=graph.num_lanes) == 0).sum())


def test_parallel_lanes_neighbours_and_bridged_gaps():
    # platoons at one speed cover disjoint stretches: 12 m/s * 8 s = 96 m each, 100 m apart
    runs = [(EAST0, s, 12.0) for s in (0, 100, 200)] + [(EAST1, s, 12.0) for s in (5, 105)]
    runs += [(WEST, s, 11.0) for s in (0, 100)]
    graph = infer_lanes(_tracks(runs))
    # three lanes; the y = 0 lane is cut where its neighbour starts (x = 5) and ends (x = 201), so that
    # each piece has one left neighbour
    assert _chains(graph) == 3 and graph.num_lanes == 5
    e0, e1, w = _lane_near(graph, 0.0, 1), _lane_near(graph, 3.5, 1), _lane_near(graph, 7.5, -1)
    east = [k for k in range(graph.num_lanes) if abs(np.median(graph.centerline(k)[:, 1])) < 0.5]
    assert graph.lengths[east].sum() > 280  # three stretches joined
    assert graph.left[e0] == e1 and graph.right[e1] == e0 and graph.left_change[e0]
    assert graph.left[e1] == -1 and graph.right[w] == -1 and graph.left[w] == -1  # oncoming: no neighbour
    assert np.abs(graph.centerline(e0)[:, 1]).max() < 0.15  # noise 0.05 m averaged out
    assert graph.widths() == pytest.approx(3.5)


def test_crossing_lanes_get_a_crossing_point():
    north = _polyline((150, -100), (150, 100))
    runs = [(EAST0, 0, 12.0), (EAST0, 80, 12.0), (north, 20, 12.0), (north, 60, 10.0)]
    graph = infer_lanes(_tracks(runs, noise=0.02))
    e, n = (
        _lane_near(graph, 0.0, 1),
        next(k for k in range(graph.num_lanes) if abs(np.median(graph.centerline(k)[:, 0]) - 150) < 0.5),
    )
    lanes, kinds, s, s_other = graph.conflicts(e)
    assert list(lanes) == [n] and kinds[0] == ConflictKind.CROSSING
    start_e, start_n = graph.centerline(e)[0], graph.centerline(n)[0]
    assert s[0] == pytest.approx(150 - start_e[0], abs=0.3)
    assert s_other[0] == pytest.approx(0 - start_n[1], abs=0.3)


def test_merge_splits_the_main_lane_and_links_successors():
    ramp = np.stack([np.linspace(40, 100, 31), -0.004 * (np.linspace(40, 100, 31) - 100) ** 2], axis=1)
    ramp = np.vstack([ramp, [[200, 0]]])  # then along the main lane
    runs = [(EAST0, 0, 12.0), (EAST0, 60, 12.0), (EAST0, 120, 12.0), (ramp, 0, 11.0), (ramp, 10, 11.0)]
    graph = infer_lanes(_tracks(runs, noise=0.02))
    merges = np.flatnonzero(graph.conf_kind == ConflictKind.MERGE)
    assert len(merges) == 2  # one merge, stored for both lanes
    a = int(np.repeat(np.arange(graph.num_lanes), np.diff(graph.conf_ptr))[merges[0]])
    b = int(graph.conf_lane[merges[0]])
    common = set(graph.successors(a).tolist()) & set(graph.successors(b).tolist())
    assert len(common) == 1
    after = common.pop()
    start = graph.centerline(after)[0]
    # the split point: where the ramp comes within cluster_distance (1.5 m) of the main lane, x = 80.6
    assert 75 <= start[0] <= 105 and abs(start[1]) < 0.5


def test_parked_vehicles_and_pedestrians_make_no_lane():
    parked = _tracks([(EAST0, 50, 0.0)])
    walkers = _tracks([(EAST1, 0, 1.4)], agent_type="pedestrian")
    assert infer_lanes(pd.concat([parked, walkers])).num_lanes == 0
    assert infer_lanes(parked.iloc[:0]).num_lanes == 0


def test_lane_change_diagonal_does_not_make_a_lane():
    change = _polyline((0, 0), (100, 0), (130, 3.5), (300, 3.5))
    runs = [(EAST0, 0, 13.0), (EAST0, 100, 13.0), (EAST0, 200, 13.0), (EAST1, 0, 13.0), (EAST1, 100, 13.0),
            (EAST1, 200, 13.0), (change, 40, 13.0)]  # fmt: skip
    graph = infer_lanes(_tracks(runs, noise=0.02))
    assert _chains(graph) == 2 and graph.num_lanes == 2


@pytest.fixture(scope="module")
def synth_pandaset(tmp_path_factory) -> pd.DataFrame:
    from sgpred.datasets.pandaset import ConvertOptions, convert_sequence
    from sgpred.synth.pandaset import generate_pandaset

    root = tmp_path_factory.mktemp("pandaset")
    generate_pandaset(root, seed=0)
    tracks, _ = convert_sequence(root / "001", ConvertOptions())
    return tracks


def test_synthetic_pandaset_moving_objects_are_matched(synth_pandaset):
    from sgpred.tracks import VEHICLE_TYPES

    graph = infer_lanes(synth_pandaset, InferParams())
    vehicles = synth_pandaset[synth_pandaset.agent_type.isin(VEHICLE_TYPES) | synth_pandaset.is_ego]
    moving = vehicles[vehicles.motion_state == "moving"]
    m = MatchIndex(graph).match(moving[["x", "y"]].to_numpy(), moving["heading"].to_numpy())
    per_object = pd.Series(m.matched(len(moving))).groupby(moving.track_id.to_numpy()).mean()
    # measured: 3 chains of lanes (ego lane, its left neighbour, the oncoming lane; the ego lane cut in
    # 3 where the neighbour's observed stretch starts and ends), 15 of 15 moving objects matched in
    # every frame, mean |lateral offset| 0.03 m
    assert _chains(graph) == 3 and graph.num_lanes == 5
    assert (graph.left >= 0).sum() == 1 and (graph.right >= 0).sum() == 1
    assert (per_object >= 0.9).mean() >= 0.9
    assert np.abs(m.offset).mean() < 0.3
    parked = vehicles[vehicles.motion_state == "parked"]
    pm = MatchIndex(graph).match(parked[["x", "y"]].to_numpy(), parked["heading"].to_numpy())
    assert pm.matched(len(parked)).mean() < 0.5  # kerbside parking is beside the lanes, not on them


def test_synthetic_interaction_recording_recovers_the_map(tmp_path):
    """Lanes inferred from the synthetic INTERACTION traffic (sgpred.synth) against the map it drove on."""
    from sgpred.lanes.lanelet2_map import load_lanelet2_map
    from sgpred.synth.interaction import generate_interaction

    res = generate_interaction(tmp_path, seed=0)
    df = pd.read_csv(res.vehicle_file)
    tracks = df.rename(columns={"frame_id": "frame", "psi_rad": "heading"}).assign(is_ego=False)
    tracks = tracks[tracks.frame <= 600]
    graph = infer_lanes(tracks)
    # measured (seed 0, frames 1..600, 24 vehicles): 6 lanes, 2 merge and 4 crossing entries, every
    # vehicle position matched
    kinds = np.bincount(graph.conf_kind, minlength=2)
    assert kinds[ConflictKind.MERGE] == 2 and kinds[ConflictKind.CROSSING] == 4
    m = MatchIndex(graph).match(tracks[["x", "y"]].to_numpy(), tracks["heading"].to_numpy())
    assert m.matched(len(tracks)).mean() > 0.99
    # every inferred centerline vertex lies near a map centerline (the traffic drives on them exactly)
    import shapely

    truth = load_lanelet2_map(res.map_path)
    centers = shapely.union_all([shapely.LineString(truth.centerline(k)) for k in range(truth.num_lanes)])
    gap = shapely.distance(shapely.points(graph.points), centers)
    assert np.quantile(gap, 0.95) < 0.5, np.quantile(gap, [0.5, 0.95, 1.0])
    # neighbours line up: each lane of the two-lane road has its neighbour beside it over its length
    both = np.flatnonzero((graph.left >= 0) | (graph.right >= 0))
    assert len(both) >= 4
