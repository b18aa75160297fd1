"""The synthetic INTERACTION recording: lanelet2 map topology, tracks on the map, determinism, IDM behaviour."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

from sgpred.datasets import interaction as ia
from sgpred.synth.interaction import PEDESTRIAN_HEADER, VEHICLE_HEADER, fmt, generate_interaction
from sgpred.synth.interaction_map import LOCATION, X_MERGE, Y_BORDER_L, Y_BORDER_R, Y_LEFT, Y_RIGHT


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return generate_interaction(tmp_path_factory.mktemp("synth") / "a", seed=0)


@pytest.fixture(scope="module")
def lmap(synth):
    from lanelet2.io import Origin, load
    from lanelet2.projection import UtmProjector

    return load(str(synth.map_path), UtmProjector(Origin(0.0, 0.0)))


@pytest.fixture(scope="module")
def tracks(synth):
    veh = pd.read_csv(synth.vehicle_file)
    ped = pd.read_csv(synth.pedestrian_file)
    return veh, ped


def test_layout_is_the_interaction_one(synth):
    assert synth.map_path == synth.root / "maps" / f"{LOCATION}.osm"
    assert synth.vehicle_file == synth.root / "recorded_trackfiles" / LOCATION / "vehicle_tracks_000.csv"
    assert synth.vehicle_file.read_text().splitlines()[0] == VEHICLE_HEADER
    assert synth.pedestrian_file.read_text().splitlines()[0] == PEDESTRIAN_HEADER
    assert 'generator="lanelet2"' in synth.map_path.read_text()[:200]
    assert fmt(np.array([1000.0, 2.5, -0.0001, 4.51, 1013.99149])) == ["1000", "2.5", "0", "4.51", "1013.991"]


def test_map_loads_with_utm_origin_0_0_at_interaction_coordinates(synth, lmap):
    ll = lmap.laneletLayer[synth.lanelets["main_right_2"]]
    centre = np.array([(p.x, p.y) for p in ll.centerline])
    np.testing.assert_allclose(centre[[0, -1]], [[X_MERGE, Y_RIGHT], [1040.0, Y_RIGHT]], atol=1e-5)
    right = np.array([(p.x, p.y) for p in ll.rightBound])
    np.testing.assert_allclose(right[:, 1], Y_BORDER_R, atol=1e-5)
    assert len(lmap.laneletLayer) == len(synth.lanelets) == 13


def test_routing_graph_has_successors_lane_changes_merge_and_crossing(synth, lmap):
    from lanelet2.routing import RoutingGraph
    from lanelet2.traffic_rules import Locations, Participants, create

    graph = RoutingGraph(lmap, create(Locations.Germany, Participants.Vehicle))
    assert graph.checkValidity() == []
    ids = synth.lanelets
    name = {v: k for k, v in ids.items()}
    ll = {k: lmap.laneletLayer[v] for k, v in ids.items()}

    def names(lanelets) -> set[str]:
        return {name[x.id] for x in lanelets}

    for side in ("right", "left"):
        assert names(graph.following(ll[f"main_{side}_1"])) == {f"main_{side}_2"}
        assert names(graph.following(ll[f"main_{side}_2"])) == {f"main_{side}_3"}
    for k in (1, 2, 3):  # dashed middle line: lane changes both ways
        assert graph.left(ll[f"main_right_{k}"]).id == ids[f"main_left_{k}"]
        assert graph.right(ll[f"main_left_{k}"]).id == ids[f"main_right_{k}"]
    # the merge: the ramp and the right lane both lead into main_right_2 and conflict with each other
    assert names(graph.following(ll["ramp"])) == {"main_right_2"}
    assert names(graph.previous(ll["main_right_2"])) == {"main_right_1", "ramp"}
    assert "main_right_1" in names(graph.conflicting(ll["ramp"]))
    # the crossing road
    assert names(graph.following(ll["crossing_1"])) == {"crossing_2"}
    assert names(graph.following(ll["crossing_2"])) == {"crossing_3"}
    assert {"main_right_3", "main_left_3"} <= names(graph.conflicting(ll["crossing_2"]))
    assert not names(graph.conflicting(ll["main_right_2"]))


def test_tracks_lie_on_the_lanelets(lmap, tracks):
    polys = [shapely.Polygon([(p.x, p.y) for p in ll.polygon2d()]) for ll in lmap.laneletLayer]
    area = shapely.union_all(polys).buffer(1e-3)
    for df in tracks:
        inside = shapely.contains_xy(area, df.x.to_numpy(), df.y.to_numpy())
        assert inside.mean() > 0.95, inside.mean()


def test_same_seed_same_bytes_other_seed_other_traffic(synth, tmp_path):
    again = generate_interaction(tmp_path / "b", seed=0)
    other = generate_interaction(tmp_path / "c", seed=1)
    for name in ("map_path", "vehicle_file", "pedestrian_file"):
        assert getattr(again, name).read_bytes() == getattr(synth, name).read_bytes(), name
    assert other.vehicle_file.read_bytes() != synth.vehicle_file.read_bytes()
    assert other.map_path.read_bytes() == synth.map_path.read_bytes()  # the map does not depend on the seed


def test_frames_timestamps_and_sizes(synth, tracks):
    veh, ped = tracks
    assert synth.vehicles == veh.track_id.nunique() >= 20 and synth.pedestrians == ped.track_id.nunique() == 4
    for df in (veh, ped):
        assert df.frame_id.min() >= 1 and df.frame_id.max() <= 600
        assert (df.timestamp_ms == 100 * df.frame_id).all()
        assert (df.groupby("track_id").frame_id.diff().dropna() == 1).all()  # contiguous tracks
    assert (veh.groupby("track_id")[["length", "width"]].nunique() == 1).all().all()
    assert ped.track_id.str.fullmatch(r"P\d+").all() and (ped.agent_type == "pedestrian/bicycle").all()
    # pedestrians stand at the curb, then cross the whole road (late ones may still be on it at the end)
    assert ((ped.vx == 0) & (ped.vy == 0)).sum() > 10
    crossed = ped.groupby("track_id").y.agg(lambda y: y.min() < Y_BORDER_R and y.max() > Y_BORDER_L)
    assert crossed.sum() >= 2


def test_no_two_vehicles_overlap(tracks):
    veh, _ = tracks
    c, s = np.cos(veh.psi_rad.to_numpy()), np.sin(veh.psi_rad.to_numpy())
    hl, hw = veh.length.to_numpy() / 2, veh.width.to_numpy() / 2
    x, y = veh.x.to_numpy(), veh.y.to_numpy()
    corners = np.stack(
        [
            np.column_stack([x + a * hl * c - b * hw * s, y + a * hl * s + b * hw * c])
            for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))
        ],
        axis=1,
    )
    boxes = shapely.polygons(corners)
    frames = veh.frame_id.to_numpy()
    for f in np.unique(frames):
        idx = np.flatnonzero(frames == f)
        i, j = np.triu_indices(len(idx), k=1)
        assert not shapely.intersects(boxes[idx[i]], boxes[idx[j]]).any(), f"vehicles overlap in frame {f}"


def _leaders(veh: pd.DataFrame) -> pd.DataFrame:
    """Main-lane rows with their acceleration, bumper gap to the vehicle ahead (inf: none) and closing speed."""
    veh = veh.sort_values(["track_id", "frame_id"]).copy()
    veh["speed"] = np.hypot(veh.vx, veh.vy)
    veh["acc"] = veh.groupby("track_id").speed.shift(-1).sub(veh.speed) / 0.1
    on_lane = veh[(np.abs(veh.y - Y_RIGHT) < 0.05) | (np.abs(veh.y - Y_LEFT) < 0.05)]
    parts = []
    for _, g in on_lane.groupby(["frame_id", np.round(on_lane.y)]):
        g = g.sort_values("x")
        x, half, v = g.x.to_numpy(), g.length.to_numpy() / 2, g.speed.to_numpy()
        gap = np.append((x[1:] - half[1:]) - (x[:-1] + half[:-1]), np.inf)
        dv = np.append(v[:-1] - v[1:], np.nan)
        parts.append(pd.DataFrame({"x": x, "acc": g.acc.to_numpy(), "gap": gap, "dv": dv}))
    return pd.concat(parts).dropna(subset=["acc"])


@pytest.mark.parametrize("seed", [0, 5])
def test_idm_acceleration_depends_on_the_leader(tmp_path, seed):
    res = generate_interaction(tmp_path, seed=seed)
    veh = pd.read_csv(res.vehicle_file)
    rows = _leaders(veh)
    closing = rows[(rows.dv > 1.0) & (rows.gap < 25)]
    free = rows[(rows.gap > 80) & (rows.x < 960)]
    assert len(closing) > 30 and len(free) > 30
    assert closing.acc.mean() < -0.3  # closing in on a slower leader: brake
    assert free.acc.mean() > closing.acc.mean() + 0.5  # nobody ahead: no such braking
    near = rows[rows.gap < 50]
    assert np.corrcoef(near.acc, near.dv)[0, 1] < -0.1  # the faster you approach, the harder you brake
    assert (np.hypot(veh.vx, veh.vy) < 0.5).sum() > 20  # stop-and-go: some vehicles come to a stop


def test_converts_like_a_real_recording(synth, tmp_path):
    plan = ia.discover(synth.root)
    assert plan.maps == {LOCATION: str(synth.map_path.resolve())}
    (result,) = [ia.convert_job(job) for job in ia.with_out(plan.jobs, tmp_path)]
    assert result.rows_in == result.rows_out == synth.vehicle_rows + synth.pedestrian_rows
    assert result.scenes[0].scene == f"{LOCATION}_000"
    assert result.scenes[0].tracks == synth.vehicles + synth.pedestrians


def test_rejects_nonsense_sizes(tmp_path):
    with pytest.raises(ValueError):
        generate_interaction(Path(tmp_path), duration_s=0)


def test_no_pedestrians_writes_no_pedestrian_file_and_converts(tmp_path, sgpred_cli):
    """--pedestrians 0: no header-only pedestrian CSV (convert refuses those), and the recording converts."""
    out = generate_interaction(tmp_path / "raw", seed=0, pedestrians=0, duration_s=10.0)
    assert out.pedestrian_file is None and out.pedestrian_rows == 0
    assert not list((tmp_path / "raw").rglob("pedestrian_tracks_*.csv"))
    code, out_text, err = sgpred_cli("-w", tmp_path / "ws", "convert", "interaction", tmp_path / "raw")
    assert code == 0, err
