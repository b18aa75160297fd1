"""train --model forecast: the chain from graphs (cases cut on demand), determinism, options, refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from sgpred import api
from sgpred.errors import OptionError

QUICK = {"epochs": 2, "threads": 1, "hidden": 16, "phi_hidden": 32}


@pytest.fixture(scope="module")
def graphs_ws(forecast_ws, tmp_path_factory) -> Path:
    """forecast_ws without its cases and runs (train must cut the cases itself)."""
    ws = tmp_path_factory.mktemp("train-forecast") / "ws"
    shutil.copytree(forecast_ws, ws, ignore=shutil.ignore_patterns("cases", "runs", "reports"))
    return ws


@pytest.fixture(scope="module")
def trained(graphs_ws) -> Path:
    result = api.train(workspace=graphs_ws, model="forecast", **QUICK)
    assert result.status == "done"
    return result.output


def test_train_cuts_the_cases_and_records_minade_as_val(graphs_ws, trained) -> None:
    assert (graphs_ws / "cases" / "manifest.json").exists()
    config = json.loads((trained / "config.json").read_text())
    assert config["model_config"]["model"] == "forecast"
    assert config["model_config"]["observed"] == 10 and config["model_config"]["horizon"] == 30
    assert config["cases"]["fingerprint"]
    rows = (trained / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + QUICK["epochs"]
    best = torch.load(trained / "best.pt", weights_only=True)
    assert 0 < best["val_l1"] < 10  # minADE_6 in metres on the validation cases
    assert (trained / "loss.png").exists()  # without the L1 baselines of the other models' samples


def test_same_seed_same_weights(graphs_ws, trained) -> None:
    again = api.train(workspace=graphs_ws, model="forecast", name="forecast-again", **QUICK).output
    a = torch.load(trained / "best.pt", weights_only=True)["model"]
    b = torch.load(again / "best.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_rerun_skips(graphs_ws, trained) -> None:
    assert api.train(workspace=graphs_ws, model="forecast", **QUICK).status == "skipped"


@pytest.mark.parametrize(
    "options, suffix",
    [({"relations": "none"}, "-noedges"), ({"edge_data": False}, "-noedge")],
    ids=["no-relations", "no-edge-data"],
)
def test_graph_options_apply(graphs_ws, options, suffix) -> None:
    result = api.train(workspace=graphs_ws, model="forecast", **QUICK, **options)
    assert result.output.name == f"forecast{suffix}"
    config = json.loads((result.output / "config.json").read_text())
    assert config["model_config"]["edge_data"] is options.get("edge_data", True)


@pytest.mark.parametrize(
    "key, value", [("seq", 5), ("stride", 2), ("horizon", "2")], ids=["seq", "stride", "horizon"]
)
def test_options_the_cases_set_are_refused(graphs_ws, key, value) -> None:
    with pytest.raises(OptionError, match=key):
        api.train(workspace=graphs_ws, model="forecast", **QUICK, **{key: value})


def _cases(ws: Path, scene_index: int = 0):
    from sgpred.forecast.cases import open_cases

    folder = open_cases(ws / "cases")
    return folder.shard(folder.scenes[scene_index])


def test_predictions_follow_the_contract_in_any_batching(graphs_ws, trained) -> None:
    from sgpred.forecast.predict import load_forecaster

    cases = _cases(graphs_ws)
    whole = load_forecaster(trained).predict(cases)
    c = len(cases.frame)
    assert whole.trajectories.shape == (c, 6, 30, 2) and whole.probabilities.shape == (c, 6)
    assert whole.trajectories.dtype == np.float32 and whole.probabilities.dtype == np.float32
    assert np.allclose(whole.probabilities.sum(1), 1, atol=1e-5)
    assert (np.diff(whole.probabilities, axis=1) <= 0).all()  # most probable first
    small = load_forecaster(trained, batch_size=3).predict(cases)
    assert np.allclose(small.trajectories, whole.trajectories, atol=1e-4)
    assert np.allclose(small.probabilities, whole.probabilities, atol=1e-5)


def test_load_forecaster_refuses_a_run_of_another_model(tmp_path) -> None:
    from sgpred.errors import DataError
    from sgpred.forecast.predict import load_forecaster

    run = tmp_path / "single"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"model_config": {"model": "single"}}))
    with pytest.raises(DataError, match="not a forecast run"):
        load_forecaster(run)


def test_render_draws_the_forecast_of_a_frame(graphs_ws, trained, sgpred_cli) -> None:
    cases = _cases(graphs_ws)
    frame = int(cases.frame[0])
    out = graphs_ws / "renders" / "forecast.png"
    plain = api.render(cases.scene, frame, workspace=graphs_ws, out=graphs_ws / "renders" / "plain.png")
    result = api.render(cases.scene, frame, workspace=graphs_ws, out=out, forecast=trained.name)
    assert result.output == out and out.stat().st_size > 0
    assert out.read_bytes() != plain.output.read_bytes()  # something more was drawn
    code, _, err = sgpred_cli(
        "-w", str(graphs_ws), "render", cases.scene, str(frame + 1), "--forecast", trained.name
    )
    assert code == 1 and "no forecast case at frame" in err and len(err.strip().splitlines()) == 1
    code, _, err = sgpred_cli("-w", str(graphs_ws), "render", cases.scene, str(frame), "--forecast", "nope")
    assert code == 1 and "no run 'nope'" in err


def test_chain_with_default_options_through_the_cli(forecast_ws, tmp_path, sgpred_cli) -> None:
    """build-graphs (the fixture) -> train --model forecast -> eval --report forecast, no cases step."""
    ws = tmp_path / "ws"
    shutil.copytree(forecast_ws, ws, ignore=shutil.ignore_patterns("cases", "runs", "reports"))
    code, _, err = sgpred_cli("-w", str(ws), "train", "--model", "forecast", "--epochs", "2")
    assert code == 0, err
    code, out, err = sgpred_cli("-w", str(ws), "--json", "eval", "--report", "forecast")
    assert code == 0, err
    rows = json.loads(out)["info"]["rows"]
    model_rows = [r for r in rows if r["kind"] == "model" and r["run"] == "forecast"]
    assert model_rows and all(0 < r["minADE_6"] <= r["minADE_1"] for r in model_rows)


def test_table1_eval_leaves_forecast_runs_to_their_report(graphs_ws, trained, sgpred_cli) -> None:
    code, _, err = sgpred_cli("-w", str(graphs_ws), "eval", trained.name)
    assert code == 2 and "is a forecast run" in err and "--report forecast" in err
    assert len(err.strip().splitlines()) == 1


def test_every_keeps_every_kth_case_frame(graphs_ws, trained) -> None:
    from sgpred.forecast.cases import open_cases
    from sgpred.forecast.model_data import forecast_samples
    from sgpred.scene.reader import open_graphs
    from sgpred.training.data import load_flat

    cases = open_cases(graphs_ws / "cases")
    scene = cases.scenes[0]
    shard = cases.shard(scene)
    flat = load_flat(open_graphs(graphs_ws / "graphs"), [scene], store=False)
    frames = sorted(set(shard.frame.tolist()))
    kept = forecast_samples(flat, [shard], every=2)
    kept_frames = set(flat.frame[kept.windows.seq[kept.case_window, -1]].tolist())
    assert kept_frames == set(frames[::2])
    assert len(kept) == int(sum((shard.frame == f).sum() for f in frames[::2]))


def test_progress_names_the_forecast_metrics(graphs_ws) -> None:
    statuses: list[str] = []

    def progress(task, done, total, status=None):
        if status and task.startswith("train"):
            statuses.append(status)

    api.train(workspace=graphs_ws, model="forecast", name="forecast-progress", progress=progress, **QUICK)
    assert "val minADE_6" in statuses[-1] and "train loss" in statuses[-1]


def test_the_summary_names_the_validation_metric(graphs_ws, trained, sgpred_cli) -> None:
    args = ("train", "--model", "forecast", "--epochs", "1", "--threads", "1", "--name", "forecast-cli")
    code, out, err = sgpred_cli("-w", str(graphs_ws), *args)
    assert code == 0, err
    assert "best val minADE_6 (m)" in out and "m/s²" not in out


def test_a_finished_run_resumes_to_more_epochs(graphs_ws) -> None:
    options = {**QUICK, "epochs": 1, "name": "forecast-grow"}
    api.train(workspace=graphs_ws, model="forecast", **options)
    grown = api.train(workspace=graphs_ws, model="forecast", resume=True, **{**options, "epochs": 2})
    assert grown.info["run"] == "resumed" and grown.counts["epochs_run"] == 2
    assert len((grown.output / "metrics.csv").read_text().splitlines()) == 3


def test_predict_gives_a_forecast_runs_modes_in_world_coordinates(graphs_ws, trained, sgpred_cli) -> None:
    """api.predict / sgpred predict of a forecast run: one row per case, mode and step; mode 1 the most
    probable; the label the recorded future in world coordinates (the cases' own, turned back)."""
    from sgpred.forecast.cases import open_cases, to_world

    table = api.predict(trained, workspace=graphs_ws)
    folder = open_cases(graphs_ws / "cases")
    scenes = folder.split_scenes("test")
    cases = {s: folder.shard(s) for s in scenes}
    n_cases, horizon = sum(len(c) for c in cases.values()), next(iter(cases.values())).horizon
    assert len(table) == n_cases * 6 * horizon
    assert list(table.columns[:8]) == [
        "dataset",
        "scene",
        "frame",
        "track",
        "case_id",
        "mode",
        "probability",
        "step",
    ]
    per_mode = table[table["step"] == 1].pivot(index="case_id", columns="mode", values="probability")
    assert np.allclose(per_mode.sum(axis=1), 1.0, atol=1e-5)
    assert (per_mode.diff(axis=1).iloc[:, 1:] <= 1e-7).all().all()  # most probable first
    shard = cases[scenes[0]]
    truth = to_world(shard.future.numpy().astype(np.float64), shard.origin.numpy().astype(np.float64))
    first = table[
        (table["scene"] == scenes[0]) & (table["case_id"] == int(shard.case_id[0])) & (table["mode"] == 1)
    ]
    assert np.allclose(first[["label_x", "label_y"]].to_numpy(), truth[0], atol=1e-6)
    assert (first["future_frame"] - first["frame"]).tolist() == list(range(1, horizon + 1))
    code, _, err = sgpred_cli("-w", graphs_ws, "predict", trained.name, "--out", graphs_ws / "fc.parquet")
    assert code == 0, err
    assert len(pd.read_parquet(graphs_ws / "fc.parquet")) == len(table)
