"""PandaSet -> track table: conventions, ego, velocities against the generator's truth, range cut, real frame."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sgpred.datasets import pandaset as ps
from sgpred.errors import DataError
from sgpred.synth.pandaset import SynthConfig, simulate_pandaset, write_sequence
from sgpred.tracks import AGENT_TYPES, to_table, wrap_angle


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("ps")
    seq = simulate_pandaset(SynthConfig(seed=3))
    return write_sequence(seq, root), seq


@pytest.fixture(scope="module")
def converted(synth):
    path, seq = synth
    df, res = ps.convert_sequence(path, ps.ConvertOptions(max_range=math.inf))
    truth = seq.truth.rename(columns={"uuid": "track_id"})
    m = df.merge(truth, on=["track_id", "frame"], suffixes=("", "_t"))
    assert len(m) == len(df)
    return df, res, m


def test_schema_and_scene(converted):
    df, res, _ = converted
    to_table(df)  # fits TRACK_SCHEMA
    assert set(df["dataset"]) == {"pandaset"} and set(df["scene"]) == {"pandaset_001"}
    assert set(df["location"]) == {""}
    assert res.scene["frames"] == 80 and res.scene["rows"] == len(df)
    assert not df.duplicated(["track_id", "frame"]).any()


def test_label_mapping_is_valid():
    assert set(ps.LABEL_TYPES.values()) <= set(AGENT_TYPES)
    assert not set(ps.LABEL_TYPES) & ps.STATIC_LABELS


def test_heading_length_width(converted, synth):
    df, _, m = converted
    main = m[~m["duplicate"]]
    assert np.abs(wrap_angle(main["heading"] - main["heading_t"])).max() < 1e-9
    # length = dimensions.y, width = dimensions.x: check against the raw pickle of frame 0
    raw = synth[1].frames[0].set_index("uuid")
    f0 = df[(df["frame"] == 0) & ~df["is_ego"]].set_index("track_id")
    assert np.allclose(f0["length"], raw.loc[f0.index, "dimensions.y"])
    assert np.allclose(f0["width"], raw.loc[f0.index, "dimensions.x"])
    assert np.allclose(f0["heading"], wrap_angle(raw.loc[f0.index, "yaw"] + np.pi / 2))
    assert df["heading"].between(-np.pi, np.pi, inclusive="right").all()


def test_ego_track(converted, synth):
    df, _, m = converted
    ego = m[m["track_id"] == "ego"].sort_values("frame")
    assert len(ego) == 80 and ego["is_ego"].all() and (df["is_ego"] == (df["track_id"] == "ego")).all()
    assert np.abs(wrap_angle(ego["heading"] - ego["heading_t"])).max() < 1e-9
    assert np.allclose(ego[["x", "y"]], ego[["x_t", "y_t"]])
    assert (ego["length"] == ps.EGO_LENGTH).all() and (ego["width"] == ps.EGO_WIDTH).all()
    assert set(ego["agent_type"]) == {"car"} and set(ego["motion_state"]) <= {"moving", "stopped"}
    ts = np.rint(synth[1].timestamps * 1000).astype(np.int64)
    assert (ego["timestamp_ms"].to_numpy() == ts).all()


def test_velocity_accuracy(converted):
    """Bound reached on this sequence (2 cm position noise, defaults order 2 / 1 Hz): RMSE <= 0.2 m/s,
    99th percentile <= 0.6 m/s, and <= 0.6 m/s everywhere at least 5 frames from a run's ends."""
    _, _, m = converted
    err = np.hypot(m["vx"] - m["vx_t"], m["vy"] - m["vy_t"])
    pos = m.groupby("track_id").cumcount()
    n = m.groupby("track_id")["frame"].transform("size")
    inner = np.minimum(pos, n - 1 - pos) >= 5
    assert np.sqrt((err**2).mean()) < 0.2
    assert err.quantile(0.99) < 0.6
    assert err[inner].max() < 0.6
    assert np.allclose(m["speed"], np.hypot(m["vx"], m["vy"]))


def test_filter_beats_plain_differences(synth):
    path, seq = synth
    truth = seq.truth.rename(columns={"uuid": "track_id"})

    def rmse(df):
        m = df.merge(truth, on=["track_id", "frame"], suffixes=("", "_t"))
        return float(np.sqrt(((m["vx"] - m["vx_t"]) ** 2 + (m["vy"] - m["vy_t"]) ** 2).mean()))

    filtered, _ = ps.convert_sequence(path, ps.ConvertOptions(max_range=math.inf))
    t = seq.timestamps
    plain = filtered.copy()
    for _, g in plain.groupby("track_id"):
        v = np.gradient(g[["x", "y"]].to_numpy(), t[g["frame"]], axis=0)
        plain.loc[g.index, ["vx", "vy"]] = v
    assert rmse(filtered) < 0.6 * rmse(plain)


def test_short_tracks_fall_back(tmp_path):
    seq = write_sequence(simulate_pandaset(SynthConfig(seed=1, n_frames=8)), tmp_path)
    df, res = ps.convert_sequence(seq, ps.ConvertOptions(max_range=math.inf))
    assert res.filtered_runs == 0 and res.short_runs == res.tracks > 0
    assert np.isfinite(df[["vx", "vy"]]).all().all()


def test_range_cut(synth, converted):
    path, _ = synth
    full, _, _ = converted
    df, res = ps.convert_sequence(path, ps.ConvertOptions())
    ego = full[full["is_ego"]].set_index("frame")[["x", "y"]]
    d = np.hypot(
        df["x"] - ego.loc[df["frame"], "x"].to_numpy(), df["y"] - ego.loc[df["frame"], "y"].to_numpy()
    )
    assert d.max() <= 80.0
    dfull = np.hypot(
        full["x"] - ego.loc[full["frame"], "x"].to_numpy(), full["y"] - ego.loc[full["frame"], "y"].to_numpy()
    )
    assert res.dropped_range == int((dfull > 80.0).sum()) > 0
    assert len(df) == len(full) - res.dropped_range
    # velocities were computed before the cut: the kept rows are unchanged
    k = full.merge(df, on=["track_id", "frame"], suffixes=("", "_cut"))
    assert np.allclose(k["vx"], k["vx_cut"])


def test_static_classes(synth):
    path, seq = synth
    df, res = ps.convert_sequence(path, ps.ConvertOptions(max_range=math.inf))
    n_static = sum(int(f["label"].isin(ps.STATIC_LABELS).sum()) for f in seq.frames)
    assert res.dropped_static == n_static > 0
    kept, res2 = ps.convert_sequence(path, ps.ConvertOptions(max_range=math.inf, keep_static=True))
    assert res2.dropped_static == 0 and len(kept) == len(df) + n_static


def test_motion_sensor_sibling(converted, synth):
    df, _, _ = converted
    assert set(df["motion_state"].dropna()) <= {"parked", "stopped", "moving"}
    peds = df[df["agent_type"] == "pedestrian"]
    assert len(peds) and peds["motion_state"].isna().all()
    obj = df[~df["is_ego"]]
    assert set(obj["sensor_id"].astype(int)) == {-1, 0, 1}
    fwd = obj[obj["sensor_id"] == 1]
    assert fwd["sibling_id"].notna().all()
    assert obj.loc[obj["sensor_id"] == -1, "sibling_id"].isna().all()


def test_plain_pkl_is_read(tmp_path):
    seq = write_sequence(simulate_pandaset(SynthConfig(seed=2, n_frames=12)), tmp_path, gzip=False)
    df, res = ps.convert_sequence(seq, ps.ConvertOptions())
    assert res.frames == 12 and len(df) > 12


def test_discover_sequences(tmp_path, synth):
    path, _ = synth
    assert ps.discover_sequences(path.parent)[0] == [path]
    assert ps.discover_sequences(path)[0] == [path]
    with pytest.raises(DataError, match="no PandaSet sequences"):
        ps.discover_sequences(tmp_path)


def test_faulty_boxes_and_speeds_are_dropped_and_counted(tmp_path):
    seq = write_sequence(simulate_pandaset(SynthConfig(seed=2, n_frames=12)), tmp_path)
    _, clean = ps.convert_sequence(seq, ps.ConvertOptions(max_range=math.inf, keep_static=True))
    frame = seq / "annotations" / "cuboids" / "03.pkl.gz"
    df = pd.read_pickle(frame)
    faults = [("position.x", np.nan), ("position.y", 1e308), ("dimensions.x", 0.0), ("dimensions.y", 60.0),
              ("yaw", np.inf), ("position.x", -2e7)]  # fmt: skip
    for i, (column, value) in enumerate(faults):
        df.loc[i, column] = value
    df.to_pickle(frame)
    hop = seq / "annotations" / "cuboids" / "07.pkl.gz"  # one object jumps 1 km: > 150 m/s
    df7 = pd.read_pickle(hop)
    df7.loc[0, "position.x"] += 1000.0
    df7.to_pickle(hop)
    out, res = ps.convert_sequence(seq, ps.ConvertOptions(max_range=math.inf, keep_static=True))
    assert res.cuboids_in == clean.cuboids_in
    boxes = dict(res.dropped)
    fast = boxes.pop("velocity_out_of_range")
    assert boxes == {"nan_position": 1, "position_out_of_range": 2, "bad_size": 2, "nan_heading": 1}
    assert 1 <= fast <= 12 and len(out) == clean.rows - 6 - fast
    assert res.first_dropped["bad_size"] == f"{frame} row 2 (uuid {df['uuid'].iloc[2]})"
    assert res.first_dropped["velocity_out_of_range"].endswith(f".pkl.gz (track {df7['uuid'].iloc[0]})")
    assert np.isfinite(out[["x", "y", "vx", "vy", "length", "width", "heading"]].to_numpy()).all()
    assert out["speed"].max() <= 150.0
    summary = ps.ADAPTER.summarize(ps.ADAPTER.discover(seq, ps.ConvertOptions()), ps.ConvertOptions(), [res])
    assert summary.counts["dropped_invalid"] == 6 + fast
    assert f"pandaset_001: dropped 2 row(s): bad_size (first at {frame} row 2" in "\n".join(summary.warnings)


def test_non_numeric_box_and_far_ego_pose_are_errors(tmp_path):
    seq = write_sequence(simulate_pandaset(SynthConfig(seed=2, n_frames=12)), tmp_path)
    frame = seq / "annotations" / "cuboids" / "04.pkl.gz"
    df = pd.read_pickle(frame)
    df["position.x"] = df["position.x"].astype(object)
    df.loc[2, "position.x"] = "abc"
    df.to_pickle(frame)
    with pytest.raises(DataError, match="non-numeric position.x") as err:
        ps.convert_sequence(seq, ps.ConvertOptions())
    assert err.value.key == "row 2" and err.value.path == str(frame)
    import json

    poses_file = seq / "lidar" / "poses.json"
    poses = json.loads(poses_file.read_text())
    poses[5]["position"]["x"] = 3e7
    poses_file.write_text(json.dumps(poses))
    with pytest.raises(DataError, match="ego pose beyond 1e.07 m") as err:
        ps.read_poses(seq)
    assert err.value.key == 5


def test_folders_without_annotations_are_skipped_with_a_warning(tmp_path, synth):
    path, _ = synth
    root = tmp_path / "root"
    root.mkdir()
    (root / "001").symlink_to(path, target_is_directory=True)  # symlinked sequences are found
    (root / "002" / "lidar").mkdir(parents=True)
    (root / "003").mkdir()
    (root / ".cache").mkdir()
    assert ps.discover_sequences(root) == ([root / "001"], [root / "002", root / "003"])
    plan = ps.ADAPTER.discover(root, ps.ConvertOptions())
    assert plan.units == (root / "001",)
    assert plan.warnings == (
        f"skipped 2 folder(s) in {root} without annotations/cuboids/ (no labels to convert): 002, 003",
    )
    assert ps.ADAPTER.discover(path, ps.ConvertOptions()).warnings == ()


def test_real_frame(pandaset_root):
    seq = pandaset_root / "001"
    df, res = ps.convert_sequence(seq, ps.ConvertOptions(keep_static=True, max_range=math.inf))
    assert res.cuboids_in == 151 and len(df) == 152  # + the ego
    ego = df[df["is_ego"]].iloc[0]
    # The pose quaternion's +y axis is forward: the forward lidar's cuboids lie ahead along the heading.
    fwd = df[df["sensor_id"] == 1]
    bearing = np.arctan2(fwd["y"] - ego["y"], fwd["x"] - ego["x"]) - ego["heading"]
    assert (np.cos(bearing) > np.cos(np.radians(40))).all()
    assert set(df["agent_type"]) <= set(AGENT_TYPES)
    default, res2 = ps.convert_sequence(seq, ps.ConvertOptions())
    assert res2.dropped_static == 23 and res2.dropped_range > 0
    assert (default["frame"] == 0).all() and (default["vx"] == 0).all()  # one frame: velocity 0
