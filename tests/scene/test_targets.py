"""Label columns beyond the paper's (build-graphs --horizons / --lateral, sgpred.scene.targets): values on
hand-made tracks, frames per horizon, the shards and manifest they add, and the defaults left unchanged."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from sgpred.errors import OptionError
from sgpred.scene.build import BuildParams, build_scene_graphs, labels, manifest_info, prepare_rows
from sgpred.scene.targets import horizon_frames, parse_horizons, scene_targets, target_names
from sgpred.scene.tensors import LABEL_FIELDS


def track(tid, t, x, y, vx, vy, heading, period_ms=100):
    n = len(t)
    return pd.DataFrame(
        {
            "track_id": tid,
            "frame": np.arange(n),
            "timestamp_ms": np.arange(n) * period_ms,
            "agent_type": "car",
            "x": x,
            "y": y,
            "heading": heading,
            "vx": vx,
            "vy": vy,
            "speed": np.hypot(vx, vy),
            "length": 4.5,
            "width": 1.8,
            "is_ego": False,
        }
    )


def constant_acceleration(v0=10.0, a=1.5, seconds=6.0, period_ms=100):
    t = np.arange(int(seconds * 1000 / period_ms) + 1) * period_ms / 1000.0
    v = v0 + a * t
    return track("c", t, v0 * t + a * t**2 / 2, 0.0 * t, v, 0.0 * t, 0.0 * t, period_ms), v0, a


def test_constant_acceleration_labels_are_exact_at_every_horizon():
    df, v0, a = constant_acceleration()
    df, _ = prepare_rows(df)
    t = scene_targets(df, (0.5, 1.0, 2.0, 3.0), lateral=True)
    assert t.names == target_names((0.5, 1, 2, 3), True) and t.period_ms == 100.0
    first = df.index[df["frame"] == 0][0]
    for h in (0.5, 1.0, 2.0, 3.0):
        k = int(h * 10)
        for name in (f"a@{h:g}s", f"a_lon@{h:g}s"):
            col = t.names.index(name)
            assert t.mask[: len(df) - k, col].all() and not t.mask[len(df) - k :, col].any()
            np.testing.assert_allclose(t.values[t.mask[:, col], col], a, rtol=1e-5)
        lat = t.names.index(f"a_lat@{h:g}s")
        np.testing.assert_allclose(t.values[:, lat], 0.0, atol=1e-6)
    # the recorded future in the participant's frame: v0 tau + a tau^2 / 2 along, 0 across
    tau = np.arange(1, 31) / 10.0
    np.testing.assert_allclose(t.future[first, :, 0], v0 * tau + a * tau**2 / 2, rtol=1e-5)
    np.testing.assert_allclose(t.future[first, :, 1], 0.0, atol=1e-5)
    assert t.future_mask[first].all() and not t.future_mask[len(df) - 1].any()


def test_turning_at_constant_speed_has_a_lateral_component_of_v2_over_r():
    v, r, h = 10.0, 40.0, 0.5
    w = v / r
    t = np.arange(0, 81) / 10.0
    theta = w * t  # counter-clockwise on a circle round the origin
    df = track("turn", t, r * np.cos(theta), r * np.sin(theta), -v * np.sin(theta), v * np.cos(theta),
               theta + np.pi / 2)  # fmt: skip
    df, _ = prepare_rows(df)
    out = scene_targets(df, (h,), lateral=True)
    m = out.mask[:, 0]
    np.testing.assert_allclose(out.values[m, 0], 0.0, atol=1e-9)  # speed unchanged: a@h = 0
    lat = out.values[m, out.names.index("a_lat@0.5s")]
    np.testing.assert_allclose(lat, v**2 / r, rtol=0.01)  # centripetal, to the left
    lon = out.values[m, out.names.index("a_lon@0.5s")]
    np.testing.assert_allclose(lon, v * (np.cos(w * h) - 1) / h, rtol=1e-6)  # why a_lon != a in a turn


def test_heading_unknown_falls_back_to_the_velocity_direction():
    df, _, a = constant_acceleration()
    df["heading"] = np.nan
    df, _ = prepare_rows(df)
    t = scene_targets(df, (1.0,), lateral=True)
    col = t.names.index("a_lon@1s")
    np.testing.assert_allclose(t.values[t.mask[:, col], col], a, rtol=1e-5)


def test_frames_per_horizon_from_the_frame_period():
    assert horizon_frames([0.5, 1, 2, 3], 100.0) == [5, 10, 20, 30]
    assert horizon_frames([1, 2], 40.0) == [25, 50]  # 25 Hz
    with pytest.raises(OptionError) as exc:
        horizon_frames([0.25], 100.0)
    assert exc.value.key == "horizons"
    df, _, _ = constant_acceleration(period_ms=40)
    df, _ = prepare_rows(df)
    t = scene_targets(df, (1.0,), lateral=False)
    assert t.period_ms == 40.0 and t.mask[:, 0].sum() == len(df) - 25


def test_parse_horizons_refuses_bad_values():
    assert parse_horizons("2, 0.5,1") == (0.5, 1.0, 2.0)
    for bad in ("0", "-1", "x", "1,1", True):
        with pytest.raises(OptionError) as exc:
            parse_horizons(bad)
        assert exc.value.key == "horizons"


@pytest.fixture
def road(make_lanes):
    return make_lanes([[(0, 0), (400, 0)]])


def test_shards_get_the_label_columns_and_a_at_1s_is_y(road):
    df, _, _ = constant_acceleration()
    other, _, _ = constant_acceleration(v0=5.0, a=-0.5)
    df = pd.concat([df, other.assign(track_id="d", y=0.5)], ignore_index=True)
    df["dataset"], df["scene"], df["location"] = "test", "s1", ""
    shard, counts = build_scene_graphs(
        df, road, BuildParams(horizons=(1, 2), lateral=True), dataset="t", scene="s"
    )
    assert shard.targets == ["a@1s", "a@2s", "a_lon@1s", "a_lat@1s", "a_lon@2s", "a_lat@2s"]
    assert shard.y_targets.shape == (len(df), 6) and shard.future.shape == (len(df), 20, 2)
    assert torch.equal(shard.y_targets[:, 0], shard.y) and torch.equal(
        shard.y_targets_mask[:, 0], shard.y_mask
    )
    assert counts["frame_period_ms"] == 100.0 and counts["labelled_a@2s"] == 2 * (61 - 20)
    with pytest.raises(OptionError):
        build_scene_graphs(df, road, BuildParams(horizons=(0.25,)), dataset="t", scene="s")


def test_defaults_write_no_label_columns(road):
    df, _, _ = constant_acceleration()
    df["dataset"], df["scene"], df["location"] = "test", "s1", ""
    shard, counts = build_scene_graphs(df, road, BuildParams(), dataset="t", scene="s")
    assert not set(shard.to_dict()) & set(LABEL_FIELDS)
    assert not [k for k in counts if k.startswith("labelled_") or k == "frame_period_ms"]
    params = BuildParams().to_dict()
    assert "horizons" not in params and "lateral" not in params
    assert "targets" not in manifest_info(BuildParams())
    y, mask = labels(prepare_rows(df)[0], 10)
    assert torch.equal(shard.y, torch.from_numpy(y.astype(np.float32)))


def test_the_build_stage_records_the_columns_and_refuses_a_bad_horizon(tmp_path):
    from sgpred import api
    from sgpred.scene.reader import open_graphs
    from sgpred.training.data import load_flat

    ws = tmp_path / "ws"
    api.synth("interaction", ws / "raw", workspace=ws, duration=6.0, vehicles=3, pedestrians=0)
    api.convert("interaction", ws / "raw", workspace=ws)
    with pytest.raises(OptionError) as exc:
        api.build_graphs(workspace=ws, horizons="0.25")
    assert exc.value.key == "horizons"
    api.build_graphs(workspace=ws, out=ws / "plain")
    api.build_graphs(workspace=ws, horizons="1,2", lateral=True)
    folder = open_graphs(ws / "graphs")
    assert folder.target_names == ["a@1s", "a@2s", "a_lon@1s", "a_lat@1s", "a_lon@2s", "a_lat@2s"]
    assert folder.targets["frame_period_ms"] == 100.0 and folder.targets["lateral"] is True
    scenes = folder.index["scene"].unique().tolist()
    mapped, ram = load_flat(folder, scenes, store=True), load_flat(folder, scenes, store=False)
    assert mapped.targets == ram.targets == folder.target_names
    assert torch.equal(mapped.y_targets, ram.y_targets) and torch.equal(
        mapped.y_targets_mask, ram.y_targets_mask
    )
    plain = open_graphs(ws / "plain")  # the store of graphs without columns holds none
    flat = load_flat(plain, scenes, store=True)
    assert flat.targets is None and flat.y_targets is None
    assert not list((ws / "cache" / "flat").glob("plain-*/y_targets*"))
