"""The ``lane_position`` node-feature group: the lateral offset from the most probable lane and the distance
along the lanes to the next conflict point ahead, as the geometry of a hand-built scene says."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgpred.lanes.graph import ConflictKind
from sgpred.scene.build import BuildParams, build_scene_graphs

CROSSING = int(ConflictKind.CROSSING)


@pytest.fixture
def road_and_crossing(make_lanes):
    """Lane 0 (x 0..60) -> lane 1 (x 60..200) eastwards at y = 0; lane 2 northwards at x = 100 (y -50..50)
    crosses lane 1 at s = 40 on it and s = 50 on lane 2."""
    return make_lanes(
        lines=[[(0, 0), (60, 0)], [(60, 0), (200, 0)], [(100, -50), (100, 50)]],
        succ=[[1], [], []],
        conflicts=[(1, 2, CROSSING, 40.0, 50.0)],
    )


def one_frame(rows: list[tuple[str, str, float, float, float]]) -> pd.DataFrame:
    """Rows (track, agent type, x, y, heading) of frame 1."""
    track, atype, x, y, heading = (list(c) for c in zip(*rows, strict=True))
    n = len(rows)
    return pd.DataFrame(
        {"dataset": "test", "scene": "s1", "location": "", "track_id": track, "frame": 1, "timestamp_ms": 100,
         "agent_type": atype, "x": x, "y": y, "heading": heading, "vx": 0.0, "vy": 0.0, "speed": np.full(n, 5.0),
         "length": 4.5, "width": 1.8, "is_ego": False}
    )  # fmt: skip


def lane_position_of(df, lanes, max_distance=50.0) -> dict[str, tuple[float, float]]:
    params = BuildParams(node_features="type,lane_position,speed", max_distance=max_distance)
    shard, _ = build_scene_graphs(df, lanes, params, dataset="test", scene="s1")
    cols = [shard.node_features.index(c) for c in ("lateral_offset", "to_conflict")]
    x = shard.x.numpy()[:, cols]
    return {
        shard.track_ids[t]: (float(a), float(b)) for t, (a, b) in zip(shard.track.tolist(), x, strict=True)
    }


def test_lateral_offset_and_distance_to_the_next_conflict(road_and_crossing):
    df = one_frame(
        [
            ("a", "car", 55.0, 0.8, 0.0),  # lane 0 at s = 55, left of it; crossing 5 + 40 m ahead via lane 1
            ("f", "car", 5.0, 0.0, 0.0),  # lane 0 at s = 5: the crossing 95 m ahead, beyond 50 m
            ("b", "car", 90.0, -0.5, 0.0),  # lane 1 at s = 30, right of it: 10 m to the crossing
            ("c", "car", 120.0, 0.0, 0.0),  # past the crossing: none ahead
            ("d", "car", 100.3, -20.0, np.pi / 2),  # lane 2 northwards at s = 30, right of it: 20 m
            ("e", "pedestrian", 50.0, 5.0, 0.0),  # not matched
        ]
    )
    got = lane_position_of(df, road_and_crossing)
    want = {
        "a": (0.8, 45.0),
        "f": (0.0, 50.0),
        "b": (-0.5, 10.0),
        "c": (0.0, 50.0),
        "d": (-0.3, 20.0),
        "e": (0.0, 50.0),
    }
    assert got.keys() == want.keys()
    for track, (offset, to_conflict) in want.items():
        assert got[track] == pytest.approx((offset, to_conflict), abs=1e-4), track
    far = lane_position_of(df, road_and_crossing, max_distance=100.0)  # the cap is the search distance
    assert far["f"][1] == pytest.approx(95.0, abs=1e-4) and far["c"][1] == far["e"][1] == 100.0
    assert far["a"][1] == pytest.approx(45.0, abs=1e-4)


def test_lane_position_is_opt_in(road_and_crossing):
    df = one_frame([("a", "car", 55.0, 0.8, 0.0), ("b", "car", 90.0, -0.5, 0.0)])
    shard, _ = build_scene_graphs(df, road_and_crossing, BuildParams(), dataset="test", scene="s1")
    assert "lateral_offset" not in shard.node_features and "to_conflict" not in shard.node_features
    assert (
        BuildParams(node_features="type,speed,lane_position").to_dict()["node_features"][-1]
        == "lane_position"
    )
