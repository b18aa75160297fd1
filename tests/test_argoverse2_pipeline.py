"""Argoverse 2 end to end: the real scenario's graphs (relations, lane matching, target roles) and a
fast pipeline on generated scenarios (synth -> convert -> build-graphs -> train --target focal -> eval)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sgpred import api
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import TARGET_ROLES
from sgpred.tracks import AGENT_TYPES

REAL_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
FOCAL, SCORED = "138951", "139344"


@pytest.fixture(scope="module")
def real_ws(shared_data, tmp_path_factory):
    """A workspace with the real scenario converted and built."""
    ws = tmp_path_factory.mktemp("av2-real-graphs")
    api.convert("argoverse2", shared_data / "argoverse2", workspace=ws)
    result = api.build_graphs(workspace=ws, node_features=("type", "speed", "lanes"))
    return ws, result


@pytest.fixture(scope="module")
def real_shard(real_ws):
    from sgpred.scene.reader import open_graphs

    return open_graphs(real_ws[0] / "graphs").shard(REAL_ID)


def frame_edges(shard, frame: int) -> dict[tuple[str, str], tuple[str, float]]:
    """(hearer, heard) track ids -> (relation, dist) of the strongest edge of one frame's graph."""
    [g] = (shard.frame == frame).nonzero()[0].tolist()
    ns, es = shard.node_slice(g), shard.edge_slice(g)
    tid = [shard.track_ids[t] for t in shard.track[ns].tolist()]
    out: dict[tuple[str, str], tuple[str, float]] = {}
    best: dict[tuple[str, str], float] = {}
    for (i, j), a in zip(shard.edge_index[:, es].T.tolist(), shard.edge_attr[es].numpy(), strict=True):
        key, prob = (tid[i], tid[j]), float(a[BUILTIN_FEATURES.index("prob")])
        if prob > best.get(key, -1.0):
            best[key] = prob
            out[key] = (BUILTIN_FEATURES[int(np.argmax(a[:3]))], float(a[BUILTIN_FEATURES.index("dist")]))
    return out


def test_real_followers_on_a_lane_get_lon(real_shard):
    """Frame 50: 139417 queues 7.5 m behind 139509 in the northbound lane (both stopped)."""
    edges = frame_edges(real_shard, 50)
    relation, dist = edges[("139417", "139509")]
    assert relation == "lon" and dist == pytest.approx(7.5, abs=0.3)
    assert edges.get(("139509", "139417"), ("", 0.0))[0] != "lon"  # the leader does not hear its follower
    assert edges[("AV", "139509")][0] == "lon" and edges[("139208", "AV")][0] == "lon"  # the ego's queue


def test_real_crossing_routes_at_the_intersection_get_int(real_shard):
    """139613 waits on the western road at the junction whose lanes cross the northbound queue."""
    edges = frame_edges(real_shard, 50)
    for other in ("139509", "139417", "AV"):
        assert edges[("139613", other)][0] == "int" and edges[(other, "139613")][0] == "int"
    n_int = sum(rel == "int" for rel, _ in edges.values())
    assert n_int >= 8 and all(rel != "int" for (i, j), (rel, _) in edges.items() if "139613" not in (i, j))


def test_real_vehicle_rows_on_a_vehicle_lane(real_ws, real_shard):
    """Measured: 1,336 of the 1,774 car rows (75.3%) lie on a vehicle lane; the focal track and the ego in
    every frame, with lane types as before them (cars match vehicle and bus lanes only). The 142 bicycle
    rows are riderless parked bicycles, on no lane."""
    counts = real_ws[1].counts
    assert (counts["vehicles"], counts["matched"]) == (1774 + 142, 1336)
    lanes = real_shard.x[:, real_shard.node_features.index("lane_matches")]
    car = real_shard.agent_type == 0  # AGENT_TYPES[0] == "car"
    share = float((lanes[car] > 0).float().mean())
    assert share >= 0.74, share
    for track in (FOCAL, "AV"):
        nodes = real_shard.track == real_shard.track_ids.index(track)
        assert int(nodes.sum()) == 110 and bool((lanes[nodes] > 0).all())


def test_real_target_roles(real_shard):
    roles = real_shard.target_role
    assert roles is not None and roles.dtype == torch.int8
    focal = real_shard.track == real_shard.track_ids.index(FOCAL)
    scored = real_shard.track == real_shard.track_ids.index(SCORED)
    assert bool((roles[focal] == TARGET_ROLES.index("focal")).all()) and int(focal.sum()) == 110
    assert bool((roles[scored] == TARGET_ROLES.index("scored")).all())
    assert int((roles > 0).sum()) == 220


def test_generated_pipeline_trains_and_evaluates_the_focal_track(tmp_path):
    ws = tmp_path / "ws"
    api.synth("argoverse2", tmp_path / "raw", workspace=ws, scenarios=4, vehicles=5)
    api.convert("argoverse2", tmp_path / "raw", workspace=ws)
    built = api.build_graphs(workspace=ws)
    assert built.counts["graphs"] > 0 and built.counts["edges_int"] > 0
    run = api.train(workspace=ws, model="single", epochs=1, target="focal", hidden=8, edge_hidden=8,
                    phi_hidden=8)  # fmt: skip
    config = json.loads((run.output / "config.json").read_text())
    assert run.output.name == "single-focal" and config["target_resolved"] == "focal"
    out = tmp_path / "table.json"
    api.evaluate([run.output], workspace=ws, report="json", out=out, device="cpu")
    rows = {r["model"]: r for r in json.loads(out.read_text())["rows"] if r["group"] == "all"}
    assert rows["Single Step"]["dataset"] == "Argoverse 2" and rows["Zero"]["dataset"] == "Argoverse 2"
    test_scenes = 2  # the val folder's scenarios: the official split is the test split
    assert rows["Single Step"]["n"] == rows["Zero"]["n"] <= test_scenes * 100  # one focal node a frame


def test_real_bicycle_rows_match_no_lane(real_shard):
    """Measured: the 142 bicycle rows (4 riderless bicycles, parked across the lanes or against a bike
    lane's direction) match no lane, with lane types as without."""
    lanes = real_shard.x[:, real_shard.node_features.index("lane_matches")]
    bicycle = real_shard.agent_type == AGENT_TYPES.index("bicycle")
    assert int(bicycle.sum()) == 142 and int((lanes[bicycle] > 0).sum()) == 0


def test_real_cyclist_on_a_bike_lane_and_a_crossing_car_get_int(shared_data):
    """On the real map: a cyclist 5 m before each crossing of a bike lane and a vehicle lane matches the
    bike lane, a car 5 m before it on the vehicle lane matches only that, and both hear each other (int)."""
    from sgpred.lanes.argoverse2_map import load_argoverse2_map
    from sgpred.lanes.graph import ConflictKind, LaneType
    from sgpred.scene.matching import MatchIndex, MatchKind
    from sgpred.scene.relations import INT, RelationIndex, RelationParams, find_relations

    lanes = load_argoverse2_map(next((shared_data / "argoverse2").rglob("log_map_archive_*.json")))
    bike = lanes.lane_type == LaneType.BIKE
    match_index, rel_index = MatchIndex(lanes), RelationIndex(lanes, RelationParams())
    crossings = 0
    for kb in np.flatnonzero(bike):
        for kv, kind, sb, sv in zip(*lanes.conflicts(kb), strict=True):
            if bike[kv] or kind != ConflictKind.CROSSING or min(sb, sv) < 6.0:
                continue
            xy, heading = zip(_on_lane(lanes, kb, sb - 5.0), _on_lane(lanes, kv, sv - 5.0), strict=True)
            m = match_index.match(
                np.array(xy), np.array(heading), kind=[MatchKind.BICYCLE, MatchKind.VEHICLE]
            )
            assert bike[m.lane[m.agent == 0]].all() and not bike[m.lane[m.agent == 1]].any()
            e = find_relations(rel_index, m)
            pairs = {(int(i), int(j)) for i, j, t in zip(e.src, e.dst, e.etype, strict=True) if t == INT}
            assert {(0, 1), (1, 0)} <= pairs, (kb, kv)
            crossings += 1
    assert crossings >= 10, crossings


def _on_lane(lanes, k: int, s: float) -> tuple[np.ndarray, float]:
    """The point at arc length s on lane k's centerline and the lane's heading there."""
    line, arc = lanes.centerline(k), lanes.arc[lanes.point_ptr[k] : lanes.point_ptr[k + 1]]
    j = int(np.clip(np.searchsorted(arc, s) - 1, 0, len(line) - 2))
    d = line[j + 1] - line[j]
    t = (s - arc[j]) / max(arc[j + 1] - arc[j], 1e-9)
    return line[j] + t * d, float(np.arctan2(d[1], d[0]))


def test_real_render_marks_the_focal_track(real_ws, tmp_path):
    """The real scenario's PNG outlines the focal track 138951 in the focal colour and captions it
    "focal 138951"; its SVG holds the legend entry; the viewer's page carries the roles too."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Polygon

    from sgpred.render import (
        ROLE_OUTLINE,
        DrawOptions,
        _extent,
        _figure,
        draw_background,
        draw_graph,
        load_scene_view,
    )
    from sgpred.viewer import scene_data

    ws, _ = real_ws
    view = load_scene_view(ws / "graphs", REAL_ID, tracks_dir=ws / "tracks")
    g = view.graph_of_frame(50)
    options = DrawOptions.of(around=FOCAL, radius=40)
    fig, ax = _figure()
    extent = _extent(view, [g], options)
    draw_background(ax, view, extent)
    artists = draw_graph(ax, view, g, extent, options)
    ns = view.shard.node_slice(g)
    ids = [view.shard.track_ids[int(t)] for t in view.shard.track[ns]]
    boxes = [a for a in artists if isinstance(a, Polygon)]
    focal = boxes[ids.index(FOCAL)]
    assert focal.get_edgecolor()[:3] == to_rgb(ROLE_OUTLINE["focal"][0])
    assert f"focal {FOCAL}" in [t.get_text() for t in ax.texts]
    assert {"focal", "scored"} <= {t.get_text() for t in ax.get_legend().get_texts()}
    plt.close(fig)
    frame = scene_data(view, [g])["frames"][0]["nodes"]
    assert frame["role"][ids.index(FOCAL)] == "focal" and frame["role"][ids.index(SCORED)] == "scored"


@pytest.fixture
def generated_av2(tmp_path):
    """Two generated scenarios (raw folder, workspace), not yet converted."""
    raw = tmp_path / "raw"
    api.synth("argoverse2", raw, scenarios=2, vehicles=3)
    return raw, tmp_path / "ws"


def test_a_missing_map_says_where_argoverse2_looks_for_it(generated_av2, sgpred_cli):
    raw, ws = generated_av2
    missing = sorted(raw.rglob("log_map_archive_*.json"))[0]
    missing.unlink()
    api.convert("argoverse2", raw, workspace=ws)
    code, _, err = sgpred_cli("-w", ws, "build-graphs")
    assert code == 1 and f"scene {missing.parent.name} has no map" in err, err
    assert "put its log_map_archive_<scenario id>.json beside its scenario file and convert again" in err
    assert "--maps" not in err  # an option `convert argoverse2` does not have


def test_a_map_point_that_is_not_finite_names_its_lane(generated_av2, sgpred_cli):
    raw, ws = generated_av2
    map_file = sorted(raw.rglob("log_map_archive_*.json"))[0]
    doc = json.loads(map_file.read_text())
    segments = doc["lane_segments"]
    lane = next(iter(segments.values())) if isinstance(segments, dict) else segments[0]
    lane["centerline"][1]["x"] = float("nan")
    map_file.write_text(json.dumps(doc))
    api.convert("argoverse2", raw, workspace=ws)
    code, _, err = sgpred_cli("-w", ws, "build-graphs")
    assert code == 1 and err.startswith(f"error: {map_file} [lane {lane['id']} centerline]: "), err
    assert "non-finite point" in err, err
