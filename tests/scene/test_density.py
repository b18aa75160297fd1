"""Graph density (``BuildParams.k_nearest``, ``build-graphs --k-nearest``): per node and relation type only
the k nearest relations are kept: lon the leader(s), lat per side, int the conflict met first."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgpred.errors import OptionError
from sgpred.lanes.graph import ConflictKind
from sgpred.scene.build import BuildParams, build_scene_graphs
from sgpred.scene.density import nearest_mask
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.relations import INT, LAT, LON, RelationIndex, RelationParams, find_relations

CROSSING = int(ConflictKind.CROSSING)


@pytest.fixture
def three_lanes_two_crossings(make_lanes, matches):
    """Lanes 2 | 0 | 1 (left, middle, right) along x, crossed by lanes 3 (at x = 40) and 4 (x = 55).

    Node 0 on the middle lane at s = 10 has two leaders (1 at +10 m, 2 at +25 m), two neighbours on
    each side (3 at +4 and 4 at +30 on the left, 5 at -3 and 6 at +15 on the right) and three conflicts:
    7 and 8 on lane 3 (both 30 m from node 0's crossing point; 7 is 10 m from it, 8 30 m) and 9 on lane 4
    (45 m from node 0's second crossing).
    """
    lanes = make_lanes(
        lines=[
            [(0, 0), (200, 0)],
            [(0, -3.5), (200, -3.5)],
            [(0, 3.5), (200, 3.5)],
            [(40, -50), (40, 50)],
            [(55, -50), (55, 50)],
        ],
        left=[2, 0, -1, -1, -1],
        right=[1, -1, 0, -1, -1],
        conflicts=[(0, 3, CROSSING, 40.0, 50.0), (0, 4, CROSSING, 55.0, 50.0)],
    )
    rows = [(0, 0, 10.0), (1, 0, 20.0), (2, 0, 35.0), (3, 2, 14.0), (4, 2, 40.0), (5, 1, 7.0),
            (6, 1, 25.0), (7, 3, 40.0), (8, 3, 20.0), (9, 4, 45.0)]  # fmt: skip
    return lanes, matches([(a, lane, s, 1.0) for a, lane, s in rows])


def out_edges(e, keep, node=0) -> dict[int, set[int]]:
    """{type: {dst}} of ``node``'s kept edges."""
    got: dict[int, set[int]] = {LON: set(), LAT: set(), INT: set()}
    for i, j, t, k in zip(e.src, e.dst, e.etype, keep, strict=True):
        if i == node and k:
            got[int(t)].add(int(j))
    return got


def test_k_nearest_keeps_the_leader_the_nearest_per_side_and_the_first_conflict(three_lanes_two_crossings):
    lanes, m = three_lanes_two_crossings
    e = find_relations(RelationIndex(lanes, RelationParams(max_distance=50.0)), m)
    dist = {
        (int(i), int(j), int(t)): float(d) for i, j, t, d in zip(e.src, e.dst, e.etype, e.dist, strict=True)
    }
    side = {
        (int(i), int(j), int(t)): int(s) for i, j, t, s in zip(e.src, e.dst, e.etype, e.side, strict=True)
    }
    assert out_edges(e, np.ones(len(e), bool)) == {LON: {1, 2}, LAT: {3, 4, 5, 6}, INT: {7, 8, 9}}
    assert dist[0, 7, INT] == dist[0, 8, INT] == pytest.approx(30.0) and dist[0, 9, INT] == pytest.approx(
        45.0
    )
    assert [side[0, j, LAT] for j in (3, 4, 5, 6)] == [1, 1, -1, -1]  # left, left, right, right
    assert side[3, 0, LAT] == -1 and side[5, 0, LAT] == 1 and side[0, 1, LON] == 0

    def kept(k: int) -> dict[int, set[int]]:
        return out_edges(e, nearest_mask(e.src, e.dst, e.etype, e.side, e.dist, e.prob, k))

    # 7 and 8 tie on node 0's distance to the crossing; 7 is the nearer to it
    assert kept(1) == {LON: {1}, LAT: {3, 5}, INT: {7}}
    assert kept(2) == {LON: {1, 2}, LAT: {3, 4, 5, 6}, INT: {7, 8}}
    assert kept(3) == {LON: {1, 2}, LAT: {3, 4, 5, 6}, INT: {7, 8, 9}}
    keep1 = nearest_mask(e.src, e.dst, e.etype, e.side, e.dist, e.prob, 1)
    counts = np.bincount(e.src[keep1] * 3 + e.etype[keep1])
    assert counts.max() == 2 and len(e.src[keep1]) < len(e)  # two lat (one per side) at most


def test_lat_side_across_a_successor_both_directions(make_lanes, matches):
    """j behind on the lane before i's right neighbour: the reverse lat entry; j is on i's right and
    i on j's left."""
    lanes = make_lanes(
        lines=[[(0, 0), (100, 0)], [(100, 0), (200, 0)], [(100, 3.5), (200, 3.5)]],
        succ=[[1], [], []],
        left=[-1, 2, -1],
        right=[-1, -1, 1],
    )
    e = find_relations(RelationIndex(lanes), matches([(0, 2, 10.0, 1.0), (1, 0, 95.0, 1.0)]))
    got = {(int(i), int(j)): (float(d), int(s)) for i, j, t, d, s in zip(e.src, e.dst, e.etype, e.dist, e.side, strict=True) if t == LAT}  # fmt: skip
    assert got[0, 1][0] == pytest.approx(-15.0) and got[0, 1][1] == -1
    assert got[1, 0][0] == pytest.approx(15.0) and got[1, 0][1] == 1


def road_rows(track: str, x0: float, y: float, frames=np.arange(1, 6)) -> pd.DataFrame:
    n = len(frames)
    return pd.DataFrame(
        {"dataset": "test", "scene": "s1", "location": "", "track_id": track, "frame": frames,
         "timestamp_ms": 100 * frames, "agent_type": "car", "x": x0 + frames, "y": y, "heading": 0.0,
         "vx": 10.0, "vy": 0.0, "speed": np.full(n, 10.0), "length": 4.5, "width": 1.8, "is_ego": False}
    )  # fmt: skip


def graph_edges(shard, g: int = 0) -> dict[tuple[str, str, str], float]:
    data = shard.graph(g)
    tid = [shard.track_ids[t] for t in data.track.tolist()]
    return {
        (tid[i], tid[j], BUILTIN_FEATURES[int(np.argmax(a[:3]))]): float(a[BUILTIN_FEATURES.index("dist")])
        for (i, j), a in zip(data.edge_index.T.tolist(), data.edge_attr.numpy(), strict=True)
    }


def test_build_with_k_nearest_1_keeps_only_the_leader_and_edges_per_node_drop(make_lanes):
    lanes = make_lanes([[(0, 0), (200, 0)], [(0, 3.5), (200, 3.5)]], left=[1, -1], right=[-1, 0])
    df = pd.concat(
        [road_rows("follower", 10, 0.0), road_rows("leader", 30, 0.0), road_rows("second", 45, 0.0),
         road_rows("beside", 20, 3.5), road_rows("beside2", 50, 3.5)], ignore_index=True
    )  # fmt: skip
    full, c_all = build_scene_graphs(df, lanes, BuildParams(), dataset="test", scene="s1")
    thin, c_k1 = build_scene_graphs(df, lanes, BuildParams(k_nearest=1), dataset="test", scene="s1")
    e_all, e_k1 = graph_edges(full), graph_edges(thin)
    assert {("follower", "leader", "lon"), ("follower", "second", "lon")} <= e_all.keys()
    assert ("follower", "leader", "lon") in e_k1 and ("follower", "second", "lon") not in e_k1
    assert e_k1[("follower", "leader", "lon")] == pytest.approx(20.0, abs=0.01)
    assert ("follower", "beside", "lat") in e_k1 and ("follower", "beside2", "lat") not in e_k1
    assert e_k1.items() <= e_all.items()  # kept edges are unchanged
    assert c_k1["edges"] < c_all["edges"] == c_k1["edges_found"] and "edges_found" not in c_all
    assert c_k1["edges"] == len(thin.edge_attr) and c_k1["edges_lon"] < c_all["edges_lon"]
    assert (thin.edge_ptr[-1] == len(thin.edge_attr)) and thin.edge_index.shape[1] == c_k1["edges"]


def test_k_nearest_is_checked_and_in_the_manifest_only_when_set():
    assert "k_nearest" not in BuildParams().to_dict()  # default manifests as before: no rebuild
    assert BuildParams(k_nearest=2).to_dict()["k_nearest"] == 2
    for bad, message in (
        (0, "must be at least 1"),
        (True, "must be an integer"),
        (1.5, "must be an integer"),
    ):
        with pytest.raises(OptionError, match=message) as err:
            BuildParams(k_nearest=bad)
        assert err.value.key == "k_nearest"


def test_a_plugin_type_is_a_group_of_its_own():
    """Types after lon / lat / int (plug-ins, sgpred.scene.relation_types) keep their own k nearest."""
    src, dst = np.zeros(4, np.int64), np.array([1, 2, 1, 2])
    etype, side = np.array([0, 0, 3, 3]), np.zeros(4, np.int8)
    keep = nearest_mask(src, dst, etype, side, np.array([5.0, 3.0, 1.0, 9.0]), np.ones(4), 1)
    assert keep.tolist() == [False, True, True, False]
