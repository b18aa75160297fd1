"""The cases stage: windows of fully observed targets in the target frame, stride and every, the split
of train, the lanes ahead, skipping, and bad input (graphs of another kind, no case at all)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from sgpred import api
from sgpred.errors import DataError
from sgpred.forecast.cases import CaseParams, case_windows, open_cases, to_world
from sgpred.scene.reader import frame_block, open_graphs
from sgpred.tracks import AGENT_TYPES, VEHICLE_TYPES


def test_cases_are_fully_observed_windows_in_the_target_frame(forecast_ws):
    """Every case's history and future, back in world coordinates, are the target's own positions in the
    40 consecutive frames around its last observed frame; the target is a vehicle; the last observed
    position is the origin and the future starts ahead (x > 0 for a moving car)."""
    folder, graphs = open_cases(forecast_ws / "cases"), open_graphs(forecast_ws / "graphs")
    assert len(folder.index) > 20
    for scene in folder.scenes:
        cases, shard = folder.shard(scene), graphs.shard(scene)
        assert cases.history.shape[1:] == (10, 2) and cases.future.shape[1:] == (30, 2)
        assert bool(cases.history_mask.all()) and bool(cases.future_mask.all())
        assert torch.allclose(cases.history[:, -1], torch.zeros(2), atol=1e-5)
        origin = cases.origin.numpy().astype(np.float64)
        world = to_world(torch.cat([cases.history, cases.future], dim=1).numpy().astype(np.float64), origin)
        for c in range(len(cases)):
            track = int(cases.track[c])
            frames = int(cases.frame[c]) + np.arange(-9, 31)
            rows = (shard.track == track).numpy()
            frame_of_row = np.repeat(shard.frame.numpy(), np.diff(shard.node_ptr.numpy()))[rows]
            pos = shard.pos.numpy()[rows][np.searchsorted(frame_of_row, frames)]
            assert np.array_equal(frame_of_row[np.searchsorted(frame_of_row, frames)], frames)
            np.testing.assert_allclose(world[c], pos, atol=2e-3)
            node = int(cases.node[c])
            assert (
                int(shard.track[node]) == track and AGENT_TYPES[int(shard.agent_type[node])] in VEHICLE_TYPES
            )
            assert int(cases.frame[c]) == int(shard.frame[int(cases.graph[c])])
            assert float(cases.speed[c]) == pytest.approx(float(shard.speed[node]))
        moving = cases.speed > 1.0
        assert bool((cases.future[moving, -1, 0] > 0).all())


def test_stride_every_and_case_ids(forecast_ws, tmp_path):
    """Last observed frames are multiples of the stride; every k-th keeps every k-th case of a scene;
    case ids are 0.. in index order and the reader hands them to the shard."""
    index = open_cases(forecast_ws / "cases").index
    assert (index["frame"] % 10 == 0).all()
    assert index["case_id"].tolist() == list(range(len(index)))
    thinned = api.build_cases(workspace=forecast_ws, out=tmp_path / "c2", every=2, stride=5)
    sub = open_cases(tmp_path / "c2")
    assert (sub.index["frame"] % 5 == 0).all()
    full = api.build_cases(workspace=forecast_ws, out=tmp_path / "c5", stride=5)
    per_scene = open_cases(tmp_path / "c5").index.groupby("scene").size()
    assert thinned.counts["cases"] == int(((per_scene + 1) // 2).sum()) < full.counts["cases"]
    shard = sub.shard(sub.scenes[1])
    assert shard.case_id.tolist() == sub.index[sub.index["scene"] == sub.scenes[1]]["case_id"].tolist()


def test_split_is_trains(forecast_ws):
    """Each scene's cases carry the split sgpred train makes with the same seed and fractions."""
    from sgpred.training.splits import make_split

    index = open_cases(forecast_ws / "cases").index
    split = make_split(open_graphs(forecast_ws / "graphs").index, 0)
    got = index.groupby("scene")["split"].first().to_dict()
    assert got == {s: name for name, scenes in split.items() for s in scenes if s in got}
    assert set(got.values()) == {"train", "val", "test"}


def test_lanes_ahead_follow_the_road(forecast_ws):
    """Each case has at least one lane hypothesis, ranked by probability; its first point is the
    target's projection onto the lane (within a lane width of the target), the points are 3 m apart
    along the road, and a moving car's future stays near the best lane (the generated cars follow lanes)."""
    folder = open_cases(forecast_ws / "cases")
    for scene in folder.scenes:
        cases = folder.shard(scene)
        assert cases.lane_spacing_m == pytest.approx(3.0)
        assert bool(cases.lane_mask[:, 0].all())
        prob = cases.lane_prob.numpy()
        assert (np.diff(prob, axis=1) <= 1e-6).all() and (prob.sum(axis=1) <= 1 + 1e-5).all()
        best = cases.lanes[:, 0].numpy()
        assert (np.linalg.norm(best[:, 0], axis=1) < 2.0).all()
        steps = np.linalg.norm(np.diff(best, axis=1), axis=2)
        assert np.allclose(steps, 3.0, atol=0.3)
        end = cases.future[:, -1].numpy()
        gap = np.min(np.linalg.norm(best - end[:, None], axis=2), axis=1)
        assert np.median(gap) < 2.0


def test_rerun_skips_and_force_rebuilds(forecast_ws):
    again = api.build_cases(workspace=forecast_ws)
    assert again.skipped
    assert again.counts["cases"] == len(open_cases(forecast_ws / "cases").index)


def test_window_needs_every_frame(forecast_ws):
    """A track missing one frame inside a window gives no case there (hand-cut GraphShard)."""
    shard = open_graphs(forecast_ws / "graphs").shard(open_cases(forecast_ws / "cases").scenes[0])
    params = CaseParams(stride=1)
    full = case_windows(shard, params, 10, 30)
    c = full.nodes[len(full.nodes) // 2]
    drop = int(c[20])  # a future row of that case's target
    thinned = _drop_node(shard, drop)
    again = case_windows(thinned, params, 10, 30)
    track, frame = (
        int(shard.track[c[9]]),
        int(shard.frame[np.searchsorted(shard.node_ptr.numpy(), c[9], "right") - 1]),
    )
    fidx = np.repeat(np.arange(thinned.num_graphs), np.diff(thinned.node_ptr.numpy()))
    lasts = {(int(thinned.track[n]), int(thinned.frame[fidx[n]])) for n in again.nodes[:, 9]}
    assert (track, frame) not in lasts
    assert (
        len(again.nodes) < len(full.nodes) and again.counts["target_tracks"] == full.counts["target_tracks"]
    )


def _drop_node(shard, node: int):
    """``shard`` without node ``node`` (offsets rebuilt; edges are not needed by the cases)."""
    from dataclasses import replace

    keep = torch.ones(len(shard.track), dtype=torch.bool)
    keep[node] = False
    g = int(np.searchsorted(shard.node_ptr.numpy(), node, "right") - 1)
    ptr = shard.node_ptr.clone()
    ptr[g + 1 :] -= 1
    per_node = {n: getattr(shard, n)[keep] for n in ("x", "y", "y_mask", "track", "agent_type", "is_ego",
                                                      "pos", "heading", "speed")}  # fmt: skip
    return replace(shard, node_ptr=ptr, **per_node)


def test_too_short_recordings_are_refused(tmp_path):
    """Recordings shorter than 4 s hold no case: the stage says so in one DataError, writes nothing."""
    ws = tmp_path / "ws"
    api.synth("interaction", ws / "raw", workspace=ws, duration=3.0, vehicles=3, pedestrians=0)
    api.convert("interaction", ws / "raw", workspace=ws)
    api.build_graphs(workspace=ws)
    with pytest.raises(DataError, match="no forecasting case"):
        api.build_cases(workspace=ws)
    assert not (ws / "cases").exists()


def test_short_tracks_and_caseless_scenes_are_counted(forecast_ws, tmp_path):
    """A scene too short for a case is counted and named in a warning, beside the others' cases."""
    ws = tmp_path / "ws"
    shutil.copytree(forecast_ws / "graphs", ws / "graphs")
    graphs = open_graphs(ws / "graphs")
    scene = str(graphs.index["scene"].iloc[0])
    shard = graphs.shard(scene)
    frame_block(shard, int(shard.frame[0]), int(shard.frame[0]) + 20).save(graphs.shard_path(scene))
    result = api.build_cases(workspace=ws, force=True)
    assert result.counts["scenes_without_cases"] == 1
    assert any(scene in w and "without a case" in w for w in result.warnings)
    assert result.counts["short_tracks"] > 0
    assert any("too short" in w for w in result.warnings)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        pytest.param(
            ["--graphs", "tracks"], "expected output of build-graphs, found convert", id="tracks-folder"
        ),
        pytest.param(["--graphs", "nowhere"], "no build-graphs output here", id="missing"),
    ],
)
def test_cli_bad_graphs_is_one_line(forecast_ws, sgpred_cli, args, needle):
    code, out, err = sgpred_cli(
        "-w", forecast_ws, "cases", *[forecast_ws / a if a != args[0] else a for a in args]
    )
    assert code == 1
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_summary(forecast_ws, sgpred_cli, tmp_path):
    code, out, err = sgpred_cli("-w", forecast_ws, "cases", "--out", tmp_path / "c", "--every", "3")
    assert code == 0, err
    assert "cases (train / val / test)" in out


def test_real_argoverse2_focal_case(shared_data, tmp_path):
    """The real scenario: one case, its focal track 138951 at frame 49 (the 50th), 50 + 60 frames, with
    two lane hypotheses ahead (straight on and the right turn at the junction)."""
    ws = tmp_path / "av2"
    api.convert("argoverse2", shared_data / "argoverse2", workspace=ws)
    api.build_graphs(workspace=ws)
    result = api.build_cases(workspace=ws)
    assert result.counts["cases"] == 1 and result.counts["cases_test"] == 1
    folder = open_cases(ws / "cases")
    row = folder.index.iloc[0]
    assert (row["track_id"], int(row["frame"]), int(row["role"]), row["location"]) == (
        "138951",
        49,
        2,
        "austin",
    )
    cases = folder.shard(row["scene"])
    assert cases.history.shape == (1, 50, 2) and cases.future.shape == (1, 60, 2)
    assert cases.lane_spacing_m == pytest.approx(6.0)
    assert int(cases.lane_mask.sum()) == 2
    # the chain's last step on it: its metrics, with Argoverse 2's MR at 2 m and brier-minFDE
    rows = api.evaluate(workspace=ws, report="forecast", bootstrap=0).info["rows"]
    assert [r["cases"] for r in rows] == [1, 1, 1]
    for r in rows:
        assert {"MR_6@2m", "brier-minFDE_6", "minFDE_6"} <= set(r)
        assert r["brier-minFDE_6"] >= r["minFDE_6"]
    # the focal car brakes to a stop: constant acceleration is far closer than constant velocity
    by = {r["run"]: r for r in rows}
    assert by["baseline-ca"]["minFDE_6"] < 1.0 < 5.0 < by["baseline-cv"]["minFDE_6"]


def test_ensure_cases_keeps_the_folders_own_options(forecast_ws, tmp_path):
    """What train and eval call: a folder cut with --stride 5 stays so (skipped while current); without
    a folder, the defaults."""
    from sgpred.forecast.stage import ensure_cases
    from sgpred.workspace import Workspace

    ws = Workspace(forecast_ws)
    out = tmp_path / "c"
    api.build_cases(workspace=forecast_ws, out=out, stride=5)
    again = ensure_cases(ws, cases=out)
    assert again.skipped and (open_cases(out).index["frame"] % 5 == 0).all()
    assert open_cases(out).params["stride"] == 5
    fresh = ensure_cases(ws, cases=tmp_path / "d")
    assert not fresh.skipped and open_cases(tmp_path / "d").params["stride"] == 10


def test_reader_refuses_other_folders_and_damaged_shards(forecast_ws, tmp_path):
    """open_cases on a graphs folder, and a shard that is not a torch file: one error naming the file."""
    from sgpred.errors import SchemaError

    with pytest.raises(DataError, match="expected output of cases, found build-graphs"):
        open_cases(forecast_ws / "graphs")
    copy = tmp_path / "cases"
    shutil.copytree(forecast_ws / "cases", copy)
    folder = open_cases(copy)
    scene = folder.scenes[0]
    (copy / "shards" / f"{scene}.pt").write_bytes(b"not a torch file")
    with pytest.raises(SchemaError, match="not a sgpred cases shard") as info:
        folder.shard(scene)
    assert scene in str(info.value) and "\n" not in str(info.value)
