"""build-graphs: labels, shards, the CLI end to end on the synthetic INTERACTION scenario, bad input,
and the real INTERACTION recordings (slices)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from sgpred.scene.build import BuildParams, build_scene_graphs, labels, prepare_rows
from sgpred.scene.reader import load_graphs
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import GraphShard
from sgpred.tracks import AGENT_TYPES, to_table, write_scene, write_scenes_table

REPO = Path(__file__).resolve().parents[2]
SGPRED = [sys.executable, "-m", "sgpred"]


def rows(track, frames, x, y, speed, heading=0.0, agent_type="car", ts=None):
    frames = np.asarray(frames)
    n = len(frames)
    speed = np.broadcast_to(np.asarray(speed, dtype=float), (n,))
    return pd.DataFrame(
        {
            "dataset": "test",
            "scene": "s1",
            "location": "",
            "track_id": str(track),
            "frame": frames,
            "timestamp_ms": 100 * frames if ts is None else ts,
            "agent_type": agent_type,
            "x": np.broadcast_to(np.asarray(x, dtype=float), (n,)),
            "y": np.broadcast_to(np.asarray(y, dtype=float), (n,)),
            "heading": np.broadcast_to(np.asarray(heading, dtype=float), (n,)),
            "vx": speed,
            "vy": 0.0,
            "speed": speed,
            "length": 4.5,
            "width": 1.8,
            "is_ego": False,
        }
    )


def test_label_is_speed_change_over_the_actual_time_difference():
    f = np.arange(1, 31)
    a = rows("a", f, x=f * 1.0, y=0.0, speed=0.1 * f)  # +1 m/s per s
    ts = 100 * f
    ts[15:] += 100  # the clock jumps 0.1 s after frame 15
    b = rows("b", f, x=0.0, y=5.0, speed=0.1 * f, ts=ts)
    c = rows("c", np.r_[1:5, 12:20], x=0.0, y=10.0, speed=1.0)  # frames 5..11 missing
    df, _ = prepare_rows(pd.concat([a, b, c], ignore_index=True))
    y, mask = labels(df, 10)
    at = lambda tr, fr: np.flatnonzero((df.track_id == tr) & (df.frame == fr))[0]  # noqa: E731
    assert y[at("a", 1)] == pytest.approx(1.0) and mask[at("a", 1)]
    assert y[at("a", 20)] == pytest.approx(1.0) and mask[at("a", 20)]
    assert not mask[at("a", 21)] and y[at("a", 21)] == 0.0  # no future row: masked, not faked
    assert y[at("b", 5)] == pytest.approx(1.0)  # both before the jump
    assert y[at("b", 10)] == pytest.approx(1.0 / 1.1)  # 1 m/s gained over 1.1 s of timestamps
    assert y[at("b", 16)] == pytest.approx(1.0)  # both after the jump
    # c: futures of frames 2, 3, 4 (12, 13, 14) exist; 1 -> 11 and 12..19 -> 22..29 do not
    assert [fr for fr in (1, 2, 3, 4, 12, 19) if mask[at("c", fr)]] == [2, 3, 4]
    assert mask.sum() == 20 + 20 + 3


@pytest.fixture
def two_lane_road(make_lanes):
    return make_lanes([[(0, 0), (200, 0)], [(0, 3.5), (200, 3.5)]], left=[1, -1], right=[-1, 0])


def test_scene_graphs_on_a_two_lane_road_and_shard_round_trip(tmp_path, two_lane_road):
    f = np.arange(1, 21)
    df = pd.concat(
        [
            rows("follower", f, x=10 + f, y=0.0, speed=10.0),
            rows("leader", f, x=30 + f, y=0.0, speed=10.0),
            rows("beside", f, x=20 + f, y=3.5, speed=10.0),
            rows("walker", f, x=25.0, y=-5.0, speed=1.0, heading=np.pi / 2, agent_type="pedestrian"),
        ],
        ignore_index=True,
    )
    params = BuildParams(node_features=("type", "speed", "heading", "lanes"))
    shard, counts = build_scene_graphs(df, two_lane_road, params, dataset="test", scene="s1")
    assert shard.num_graphs == 20 and counts["graphs"] == 20
    assert counts["vehicles"] == 60 and counts["matched"] == 60 and counts["unmatched"] == 0
    g0 = shard.graph(0)
    tid = [shard.track_ids[t] for t in g0.track.tolist()]
    edges = {
        (tid[i], tid[j], BUILTIN_FEATURES[int(np.argmax(a[:3]))]): float(a[BUILTIN_FEATURES.index("dist")])
        for (i, j), a in zip(g0.edge_index.T.tolist(), g0.edge_attr.numpy(), strict=True)
    }
    assert edges[("follower", "leader", "lon")] == pytest.approx(20.0, abs=0.01)
    assert edges[("follower", "beside", "lat")] == pytest.approx(10.0, abs=0.01)
    assert edges[("beside", "follower", "lat")] == pytest.approx(-10.0, abs=0.01)
    assert ("leader", "follower", "lon") not in edges
    assert not any("walker" in k[:2] for k in edges)  # pedestrians are nodes without lane edges
    assert g0.x.shape == (4, len(AGENT_TYPES) + 1 + 2 + 1)
    assert shard.node_features[:2] == ["type_car", "type_truck"] and shard.node_features[-1] == "lane_matches"
    speed_col = shard.node_features.index("speed")
    assert torch.allclose(g0.x[:, speed_col], torch.tensor([10.0, 10.0, 10.0, 1.0]))
    assert torch.isfinite(shard.edge_attr).all() and torch.isfinite(shard.x).all()
    assert shard.y_mask.sum() == 4 * 10  # frames 1..10 have a row 10 frames later
    path = tmp_path / "s1.pt"
    shard.save(path)
    raw = torch.load(path, weights_only=True)
    back = GraphShard.from_dict(raw)
    assert torch.equal(back.edge_index, shard.edge_index) and back.track_ids == shard.track_ids
    assert torch.equal(back.edge_attr, shard.edge_attr) and torch.equal(back.y_mask, shard.y_mask)


def test_single_participant_and_nan_heading_are_counted_not_fatal(two_lane_road):
    df = pd.concat(
        [
            rows("a", np.arange(1, 6), x=10.0, y=0.0, speed=0.0),
            rows("b", np.arange(1, 3), x=20.0, y=0.0, speed=0.0, heading=np.nan),
        ],
        ignore_index=True,
    )
    shard, counts = build_scene_graphs(df, two_lane_road, BuildParams(), dataset="test", scene="s1")
    assert counts["single_participant_frames"] == 3
    assert counts["nan_heading"] == 2 and counts["matched"] == 5
    assert shard.num_graphs == 5 and len(shard.edge_attr) == 0  # b is unmatched: no edge with a


def _road_rows(category: str | None = None) -> pd.DataFrame:
    f = np.arange(1, 21)
    parts = [
        rows("follower", f, x=10 + f, y=0.0, speed=10.0),
        rows("leader", f, x=30 + f, y=0.0, speed=10.0),
        rows("beside", f, x=20 + f, y=3.5, speed=10.0),
    ]
    if category is None:
        return pd.concat(parts, ignore_index=True)
    kinds = {"follower": "focal", "leader": "scored", "beside": category}
    return pd.concat([d.assign(track_category=kinds[d.track_id[0]]) for d in parts], ignore_index=True)


def test_target_roles_come_from_the_track_category_and_round_trip(tmp_path, two_lane_road):
    from sgpred.scene.reader import frame_block
    from sgpred.scene.tensors import TARGET_ROLES

    shard, _ = build_scene_graphs(
        _road_rows("fragment"), two_lane_road, BuildParams(), dataset="av", scene="s"
    )
    assert shard.target_role is not None and shard.target_role.dtype == torch.int8
    role = {
        shard.track_ids[t]: TARGET_ROLES[r]
        for t, r in zip(shard.track.tolist(), shard.target_role.tolist(), strict=True)
    }
    assert role == {"follower": "focal", "leader": "scored", "beside": "none"}
    shard.save(tmp_path / "s.pt")
    back = GraphShard.load(tmp_path / "s.pt")
    assert torch.equal(back.target_role, shard.target_role)
    block = frame_block(back, 5, 9)
    assert torch.equal(block.target_role, shard.target_role[int(shard.node_ptr[4]) : int(shard.node_ptr[9])])
    assert torch.equal(back.graph(0).target_role, shard.target_role[:3])


def test_without_a_track_category_a_shard_has_no_target_role(tmp_path, two_lane_road):
    """Tracks without categories (INTERACTION, PandaSet, or all null) write the shard as before."""
    for df in (_road_rows(), _road_rows().assign(track_category=None)):
        shard, _ = build_scene_graphs(df, two_lane_road, BuildParams(), dataset="test", scene="s1")
        assert shard.target_role is None and "target_role" not in shard.to_dict()
        assert torch.equal(shard.roles(), torch.zeros(shard.x.shape[0], dtype=torch.int8))
        shard.save(tmp_path / "s1.pt")
        assert GraphShard.load(tmp_path / "s1.pt").target_role is None


def test_a_target_role_of_the_wrong_length_is_refused(tmp_path, two_lane_road):
    from sgpred.errors import SchemaError
    from sgpred.scene.reader import read_scene_shard

    shard, _ = build_scene_graphs(_road_rows("scored"), two_lane_road, BuildParams(), dataset="av", scene="s")
    shard.target_role = shard.target_role[:-1]
    (tmp_path / "shards").mkdir()
    shard.save(tmp_path / "shards" / "s.pt")
    with pytest.raises(SchemaError, match="target_role does not have node_ptr"):
        read_scene_shard(tmp_path, "s")


# ------------------------------------------------------------------------------------------- CLI


def run_cli(*args, cwd: Path) -> subprocess.CompletedProcess:
    env = {"SGPRED_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin", "HOME": str(cwd)}
    return subprocess.run([*SGPRED, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def synth_ws(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("ws")
    for args in (
        ("-w", "ws", "synth", "interaction", "--duration", "30"),
        ("-w", "ws", "convert", "interaction", "ws/synth/interaction"),
    ):
        r = run_cli(*args, cwd=ws)
        assert r.returncode == 0, r.stderr
    return ws


def test_cli_end_to_end_on_the_synthetic_scenario(synth_ws):
    r = run_cli("-w", "ws", "build-graphs", "--force", cwd=synth_ws)
    assert r.returncode == 0, r.stderr
    assert "graphs / s" in r.stdout and "vehicles on a lane" in r.stdout
    graphs = synth_ws / "ws" / "graphs"
    index, shards = load_graphs(graphs)
    assert len(index) > 100 and set(index.columns) >= {
        "dataset",
        "scene",
        "frame",
        "shard",
        "graph",
        "nodes",
        "edges",
        "labelled",
        "split",
    }
    shard = next(iter(shards.values()))
    assert (index["edges"].sum()) == shard.edge_attr.shape[0]
    assert torch.isfinite(shard.edge_attr).all() and torch.isfinite(shard.x).all()
    lon = shard.edge_attr[:, 0] == 1
    assert lon.sum() > 0 and (shard.edge_attr[lon, BUILTIN_FEATURES.index("dist")] > 0).all()
    # IDM leaders: on the main road, the nearest vehicle ahead in the same lane within 45 m is heard
    # through a lon edge whose distance is the gap along the road
    found = checked = 0
    for g in range(0, shard.num_graphs, 5):
        d = shard.graph(g)
        pos, head = d.pos.numpy().astype(float), shard.heading[shard.node_slice(g)].numpy()
        main = (np.abs(head) < 0.05) & (pos[:, 1] > 998.5) & (pos[:, 1] < 1005) & (pos[:, 0] < 1050)
        ei = d.edge_index.numpy()
        attr = d.edge_attr.numpy()
        for i in np.flatnonzero(main):
            same = (
                main
                & (np.abs(pos[:, 1] - pos[i, 1]) < 0.8)
                & (pos[:, 0] > pos[i, 0])
                & (pos[:, 0] - pos[i, 0] < 45)
            )
            if not same.any():
                continue
            j = np.flatnonzero(same)[np.argmin(pos[same, 0])]
            checked += 1
            hit = (ei[0] == i) & (ei[1] == j) & (attr[:, 0] == 1)
            if hit.any():
                found += 1
                assert attr[hit, BUILTIN_FEATURES.index("dist")][0] == pytest.approx(
                    pos[j, 0] - pos[i, 0], abs=1.5
                )
    assert checked > 50 and found == checked
    # second run skips
    r = run_cli("-w", "ws", "build-graphs", cwd=synth_ws)
    assert r.returncode == 0 and "skipped" in r.stdout


def write_tracks(folder: Path, df: pd.DataFrame, map_path: str | None, location: str) -> None:
    """A one-scene track folder; NaN headings are kept as NaN values (the column is non-null)."""
    import pyarrow as pa

    df = df.assign(location=location)
    heading = df["heading"].to_numpy(np.float64)
    table = to_table(df.assign(heading=np.nan_to_num(heading)))
    k = table.schema.get_field_index("heading")
    table = table.set_column(k, table.schema.field(k), pa.array(heading, from_pandas=False))
    write_scene(table, folder)
    write_scenes_table(
        [{"dataset": "test", "scene": "s1", "location": location, "map_path": map_path, "source": "test",
          "split": None, "tracks": int(df.track_id.nunique()), "rows": len(df), "frames": int(df.frame.nunique())}],
        folder,
    )  # fmt: skip


def test_cli_bad_maps_exit_1_one_line_and_no_output(tmp_path):
    df = pd.concat(
        [rows("a", np.arange(1, 30), x=np.arange(1, 30) * 1.0, y=0.0, speed=10.0)], ignore_index=True
    )
    missing = tmp_path / "maps" / "Nowhere.osm"
    write_tracks(tmp_path / "t-missing", df, str(missing), "Nowhere")
    r = run_cli("build-graphs", "--tracks", "t-missing", "--out", "g1", cwd=tmp_path)
    assert r.returncode == 1 and "Nowhere.osm" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "g1").exists()

    broken = tmp_path / "maps" / "Broken.osm"
    broken.parent.mkdir(parents=True, exist_ok=True)
    broken.write_text("<osm><node id='1' lat='x'")
    write_tracks(tmp_path / "t-broken", df, str(broken), "Broken")
    r = run_cli("build-graphs", "--tracks", "t-broken", "--out", "g2", cwd=tmp_path)
    assert r.returncode == 1 and "Broken.osm" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "g2").exists()

    # asked to continue without: lanes inferred from the tracks, a counted warning
    r = run_cli("build-graphs", "--tracks", "t-missing", "--out", "g3", "--allow-missing-maps", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "lanes inferred" in r.stderr and (tmp_path / "g3" / "index.parquet").exists()
    assert (tmp_path / "g3" / "lanes" / "s1.npz").exists()  # the inferred lanes, for `sgpred render`


def test_cli_nan_heading_and_single_participant_are_warnings(tmp_path, synth_ws):
    from sgpred.tracks import read_scenes, read_tracks

    src = synth_ws / "ws" / "tracks"
    df = read_tracks(src)
    scenes = read_scenes(src)
    first = df.frame.min()
    df = df[df.frame < first + 100].copy()
    car = df.index[df.agent_type == "car"][:3]
    df.loc[car, "heading"] = np.nan
    lone = df[df.frame == first + 50].iloc[:1].assign(frame=first + 500, timestamp_ms=100 * (first + 500))
    df = pd.concat([df, lone.assign(track_id="lone")], ignore_index=True)
    df = df.assign(dataset="test", scene="s1")
    write_tracks(tmp_path / "t", df, scenes.map_path.iloc[0], scenes.location.iloc[0])
    r = run_cli("build-graphs", "--tracks", "t", "--out", "g", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "3 vehicle rows with a NaN heading" in r.stderr and "Traceback" not in r.stderr
    assert "frames with one participant" in r.stderr
    index, _ = load_graphs(tmp_path / "g")
    lone_graph = index[index.frame == first + 500]
    assert len(lone_graph) == 1 and lone_graph.nodes.iloc[0] == 1 and lone_graph.edges.iloc[0] == 0
    r = run_cli(
        "build-graphs", "--node-features", "type,bogus", "--tracks", "t", "--out", "g", "-f", cwd=tmp_path
    )
    assert r.returncode == 2 and "bogus" in r.stderr


# ------------------------------------------------------------------------------------- real data

LOCATIONS = ["DR_USA_Roundabout_FT", "DR_USA_Intersection_MA", "DR_USA_Intersection_EP0", "DR_DEU_Merging_MT"]


@pytest.fixture(scope="module")
def real_tracks(interaction_root, tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("real")
    r = run_cli("-w", str(ws), "convert", "interaction", str(interaction_root / "recorded_trackfiles"),
                "--maps", str(interaction_root / "maps"), cwd=ws)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return ws / "tracks"


@pytest.mark.realdata
def test_real_recordings_matching_and_edge_counts(real_tracks, tmp_path):
    from sgpred.scene.build import _map_lanes
    from sgpred.tracks import read_scene, read_scenes

    scenes = read_scenes(real_tracks)
    report = {}
    for loc in LOCATIONS:
        row = scenes[scenes.location == loc].iloc[0]
        df = read_scene(real_tracks, row.dataset, row.scene)
        df = df[df.frame < df.frame.min() + 300]
        lanes = _map_lanes(Path(row.map_path), tmp_path / "lanes")
        shard, c = build_scene_graphs(df, lanes, BuildParams(), dataset=row.dataset, scene=row.scene)
        share = c["matched"] / c["vehicles"]
        report[loc] = (share, c["edges"] / c["rows"], c["rows"] / c["graphs"])
        assert torch.isfinite(shard.edge_attr).all()
        assert share > 0.9, (loc, share)
        assert 0.5 < c["edges"] / c["rows"] < 8.0, (loc, report[loc])
    print({k: tuple(round(x, 3) for x in v) for k, v in report.items()})
    # the paper's INTERACTION figures: about 5 vehicles per scene and about 2 relations per object
    mean_edges_per_node = sum(v[1] for v in report.values()) / len(report)
    mean_nodes_per_graph = sum(v[2] for v in report.values()) / len(report)
    assert 1.0 < mean_edges_per_node < 4.0, report
    assert 3.0 < mean_nodes_per_graph < 10.0, report


# ------------------------------------------------------------------------------------------- API


def test_api_build_graphs_done_then_skipped(tmp_path):
    from sgpred import api

    f = np.arange(1, 31)
    df = pd.concat(
        [rows("a", f, x=f * 1.0, y=0.0, speed=10.0), rows("b", f, x=f * 1.0 + 15, y=0.0, speed=10.0)],
        ignore_index=True,
    )
    write_tracks(tmp_path / "t", df, None, "")  # no map, no location: lanes inferred from the tracks
    events = []
    res = api.build_graphs(
        workspace=tmp_path / "ws",
        tracks=tmp_path / "t",
        node_features="type, speed,heading",
        progress=lambda task, done, total, status="": events.append((task, done, total)),
    )
    assert res.status == "done" and res.stage == "build-graphs"
    assert res.output == tmp_path / "ws" / "graphs" and (res.output / "index.parquet").exists()
    assert res.counts["scenes"] == 1 and res.counts["graphs"] == 30 and res.counts["nodes"] == 60
    assert set(res.counts) >= {"edges", "edges_lon", "edges_lat", "edges_int", "labelled", "by_location"}
    assert res.elapsed_s > 0 and events[0] == ("build-graphs", 0, 1) and events[-1] == ("build-graphs", 1, 1)
    index, shards = load_graphs(res.output)
    assert len(index) == 30 and next(iter(shards.values())).node_features[-2:] == [
        "heading_sin",
        "heading_cos",
    ]
    # the same options as a sequence: unchanged, so skipped, with the manifest's counts
    again = api.build_graphs(
        workspace=tmp_path / "ws", tracks=tmp_path / "t", node_features=["type", "speed", "heading"]
    )
    assert again.status == "skipped" and again.skipped and again.counts["graphs"] == 30 and not again.warnings
    assert (
        api.build_graphs(workspace=tmp_path / "ws", tracks=tmp_path / "t", node_features="type,speed").status
        == "done"
    )


def test_build_params_are_checked_by_key_and_their_manifest_dict_is_unchanged():
    from sgpred.cli import error_text
    from sgpred.errors import OptionError

    assert BuildParams().for_datasets(["interaction", "argoverse2"]).to_dict() == {
        "max_distance": 50.0,
        "lat_change_only": False,
        "delta_frames": 10,
        "node_features": ["type", "speed"],
        "allow_missing_maps": False,
        "fork_tolerance": 3.0,
        "slack": 10.0,
        "match_types": ["bicycle", "bus", "car", "motorcycle", "truck"],
    }
    assert BuildParams(max_distance=80, node_features="type,speed").to_dict()["max_distance"] == 80.0
    assert BuildParams(node_features=" type , lanes").node_features == ("type", "lanes")
    cases = {
        "repeats a group: type,speed,type": dict(node_features="type,speed,type"),
        "needs at least one group": dict(node_features=" , "),
        "has an unknown group 'bogus'": dict(node_features=("type", "bogus")),
        "must be positive": dict(max_distance=0.0),
        "must be at least 1": dict(delta_frames=0),
        "must be true or false": dict(lat_change_only=1),
    }
    for message, kwargs in cases.items():
        with pytest.raises(OptionError, match=message) as err:
            BuildParams(**kwargs)
        assert err.value.key == next(iter(kwargs))
    with pytest.raises(OptionError) as err:
        BuildParams(node_features="type,type")
    assert error_text(err.value) == "--node-features repeats a group: type,type"


def test_the_map_fingerprint_follows_the_argoverse2_lane_builder(tmp_path, monkeypatch):
    """A new vector-map builder (its CODE_VERSION) rebuilds AV2 graphs; a Lanelet2 map's fingerprint does not
    depend on it."""
    from types import SimpleNamespace

    from sgpred.lanes import argoverse2_map
    from sgpred.scene.build import map_fingerprints

    av2, osm = tmp_path / "log_map_archive_x.json", tmp_path / "m.osm"
    av2.write_text("{}")
    osm.write_text("<osm/>")
    jobs_av2, jobs_osm = [SimpleNamespace(map_path=str(av2))], [SimpleNamespace(map_path=str(osm))]
    before = map_fingerprints(jobs_av2), map_fingerprints(jobs_osm)
    monkeypatch.setattr(argoverse2_map, "CODE_VERSION", argoverse2_map.CODE_VERSION + 1)
    assert map_fingerprints(jobs_av2) != before[0] and map_fingerprints(jobs_osm) == before[1]
