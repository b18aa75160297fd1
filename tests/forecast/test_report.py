"""eval --report forecast: the baselines alone, the formats and --json's metric names, the per-location
rows, forecast runs (a stand-in loader) and their relation ablation, a run of another model refused,
and the submission file (layout, world coordinates, atomic, bad paths)."""

from __future__ import annotations

import csv
import io
import json
import shutil
import sys
import types
import zipfile

import numpy as np
import pandas as pd
import pytest

from sgpred import api
from sgpred.forecast.baselines import ConstantVelocity
from sgpred.forecast.cases import open_cases, to_world
from sgpred.forecast.metrics import Forecast


def test_baselines_alone_table(forecast_ws):
    """No runs at all: the three baselines, K = 6 and K = 1 each, on the test split's cases."""
    result = api.evaluate(workspace=forecast_ws, report="forecast", bootstrap=50)
    test_cases = (open_cases(forecast_ws / "cases").index["split"] == "test").sum()
    assert result.counts["cases"] == test_cases and result.counts["baselines"] == 3
    text = result.info["text"]
    for title in ("constant velocity", "constant velocity along the lane", "constant acceleration"):
        assert title in text
    rows = result.info["rows"]
    assert [r["run"] for r in rows] == ["baseline-cv", "baseline-cv-lane", "baseline-ca"]
    for r in rows:
        assert {"minADE_6", "minFDE_6", "MR_6", "minADE_1", "minFDE_1", "MR_1", "FDE_6@1s"} <= set(r)
        assert r["cases"] == test_cases and 0 <= r["MR_6"] <= 1
        assert r["minFDE_6"] <= r["minFDE_1"] + 1e-9
    # the single-mode baselines: K = 1 is K = 6
    cv = rows[0]
    assert cv["minFDE_6"] == pytest.approx(cv["minFDE_1"])


def test_all_split_has_interval_and_per_location_rows(forecast_ws, tmp_path):
    """Scored on every scene (4 recordings, one location): intervals over the scenes, ordered."""
    result = api.evaluate(workspace=forecast_ws, report="forecast-json", split="all", bootstrap=200,
                          out=tmp_path / "f.json")  # fmt: skip
    body = json.loads((tmp_path / "f.json").read_text())
    assert body["split"] == "all" and body["scenes"] == 4
    for r in body["rows"]:
        lo, hi = r["minFDE_6_ci"]
        assert lo <= r["minFDE_6"] <= hi
    assert result.info["rows"] == body["rows"]


def test_per_location_rows(forecast_ws, tmp_path, monkeypatch):
    """Cases of two locations (the index's location of two scenes renamed): a row per location and
    predictor beside the "all" rows, their cases adding up."""
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(forecast_ws, ws)
    path = ws / "cases" / "index.parquet"
    index = pd.read_parquet(path)
    scenes = index["scene"].unique()
    index.loc[index["scene"].isin(scenes[:2]), "location"] = "ELSEWHERE"
    index.to_parquet(path, index=False)
    from sgpred.forecast.stage import ensure_cases

    monkeypatch.setattr("sgpred.forecast.stage.ensure_cases", lambda *a, **k: _keep(ensure_cases, ws))
    rows = api.evaluate(workspace=ws, report="forecast", split="all", bootstrap=0).info["rows"]
    for run in ("baseline-cv", "baseline-cv-lane", "baseline-ca"):
        mine = [r for r in rows if r["run"] == run]
        assert {r["location"] for r in mine} == {"all", "ELSEWHERE", "SYN_Merge_Crossing"}
        total = next(r["cases"] for r in mine if r["location"] == "all")
        assert sum(r["cases"] for r in mine if r["location"] != "all") == total


def _keep(ensure, ws):
    """The cases folder as it is (its index edited by the test; the stage would call it changed)."""
    from sgpred.results import StageResult

    return StageResult("cases", "skipped", ws / "cases")


@pytest.mark.parametrize(
    ("report", "check"),
    [
        pytest.param(
            "forecast-markdown", lambda t: t.startswith("### Forecasting") and "| model |" in t, id="markdown"
        ),
        pytest.param(
            "forecast-csv", lambda t: t.splitlines()[0].startswith("model,run,kind,location,K,"), id="csv"
        ),
        pytest.param("forecast-json", lambda t: json.loads(t)["report"] == "forecast", id="json"),
    ],
)
def test_file_formats_go_to_reports(forecast_ws, report, check):
    result = api.evaluate(workspace=forecast_ws, report=report, bootstrap=20)
    path = result.info["report_path"]
    assert path.parent == forecast_ws / "reports" and path.name.startswith("forecast.")
    assert check(path.read_text())


def test_cli_json_summary_carries_the_metric_names(forecast_ws, sgpred_cli):
    code, out, err = sgpred_cli(
        "--json", "-w", forecast_ws, "eval", "--report", "forecast", "--bootstrap", "10"
    )
    assert code == 0, err
    body = json.loads(out.strip().splitlines()[-1])
    row = body["info"]["rows"][1]
    assert row["run"] == "baseline-cv-lane" and isinstance(row["minADE_6"], float)
    assert {"minFDE_6", "MR_6", "minADE_1", "minFDE_1"} <= set(row)


# ------------------------------------------------------------------------------------ forecast runs


class Scaled:
    """A stand-in forecast model: constant velocity scaled by ``factor`` (1.0: constant velocity)."""

    def __init__(self, factor: float):
        self.factor = factor

    def predict(self, cases):
        fc = ConstantVelocity().predict(cases)
        return Forecast(fc.trajectories * self.factor, fc.probabilities)


def fake_run(runs, name: str, *, relations=None, edge_data=True, factor=1.0, model="forecast"):
    path = runs / name
    path.mkdir(parents=True)
    train = {"model": model, "relations": relations, "edge_data": edge_data, "seed": 0}
    config = {"train": train, "model_config": {"factor": factor}, "graphs": {}, "target_resolved": "all"}
    (path / "config.json").write_text(json.dumps(config))
    (path / "metrics.json").write_text(json.dumps({"summary": {"finished": True}}))
    return path


@pytest.fixture
def fake_loader(monkeypatch):
    """sgpred.forecast.predict.load_forecaster as forecast-model defines it, standing in here."""
    module = types.ModuleType("sgpred.forecast.predict")

    def load_forecaster(run_dir, graphs=None):
        module.graphs_read.append(graphs)
        return Scaled(json.loads((run_dir / "config.json").read_text())["model_config"]["factor"])

    module.load_forecaster = load_forecaster
    module.graphs_read = []
    monkeypatch.setitem(sys.modules, "sgpred.forecast.predict", module)
    return module


def test_forecast_runs_and_relation_ablation(forecast_ws, tmp_path, fake_loader):
    """Three forecast runs alike but for --relations / --no-edge-data make one ablation table: the
    reference (every relation) first, each variant's minFDE_6 difference to it with a paired interval;
    a run identical to constant velocity scores exactly as the baseline."""
    runs = tmp_path / "runs"
    fake_run(runs, "fc-all", factor=1.0)
    fake_run(runs, "fc-none", relations="none", factor=0.8)
    fake_run(runs, "fc-noedge", edge_data=False, factor=0.9)
    result = api.evaluate(workspace=forecast_ws, runs_dir=runs, report="forecast-json", split="all",
                          bootstrap=100, out=tmp_path / "r.json")  # fmt: skip
    body = json.loads((tmp_path / "r.json").read_text())
    by_run = {r["run"]: r for r in body["rows"] if r["location"] == "all"}
    assert by_run["fc-all"]["minFDE_6"] == pytest.approx(by_run["baseline-cv"]["minFDE_6"])
    assert result.counts["models"] == 3
    [family] = body["ablation"]
    labels = [v["label"] for v in family["variants"]]
    assert labels[0] == "all relations (reference)" and set(labels[1:]) == {"no edges", "no edge data"}
    for v in family["variants"][1:]:
        assert v["diff_minFDE_6"] == pytest.approx(
            by_run[v["run"]]["minFDE_6"] - by_run["fc-all"]["minFDE_6"]
        )
        lo, hi = v["diff_ci"]
        assert lo <= v["diff_minFDE_6"] <= hi
    text = api.evaluate(workspace=forecast_ws, runs_dir=runs, report="forecast", bootstrap=0).info["text"]
    assert "relation ablation" in text and "Forecast (fc-none)" in text


def test_runs_read_the_graphs_the_cases_are_cut_from(forecast_ws, tmp_path, fake_loader):
    """eval --graphs OTHER: the model reads OTHER's scene graphs (the scored cases'), not its own
    training graphs (which need not hold the scored scenes: leave one location out)."""
    other = tmp_path / "other-graphs"
    shutil.copytree(forecast_ws / "graphs", other)
    fake_run(tmp_path / "runs", "fc-all", factor=1.0)
    api.evaluate(workspace=forecast_ws, runs_dir=tmp_path / "runs", report="forecast", bootstrap=0,
                 graphs=other, cases=tmp_path / "other-cases")  # fmt: skip
    api.evaluate(workspace=forecast_ws, runs_dir=tmp_path / "runs", report="forecast", bootstrap=0)
    assert fake_loader.graphs_read == [other, forecast_ws / "graphs"]


def test_run_of_another_model_is_refused(forecast_ws, tmp_path, sgpred_cli):
    runs = tmp_path / "runs"
    fake_run(runs, "single-a", model="single")
    code, out, err = sgpred_cli("-w", forecast_ws, "eval", "--runs", runs, "--report", "forecast", "single-a")
    assert code == 2
    assert "single-a is a single run" in err and len(err.strip().splitlines()) == 1
    # unnamed, it is simply not a forecast run: the baselines are scored
    code, out, err = sgpred_cli("-w", forecast_ws, "eval", "--runs", runs, "--report", "forecast")
    assert code == 0, err


# ------------------------------------------------------------------------------------------- submission


class Oracle:
    """Predicts the ground truth as mode 1 and a copy 1 m to the left as mode 2."""

    def predict(self, cases):
        fut = cases.future.numpy()
        left = fut + np.array([0.0, 1.0], np.float32)
        return Forecast(
            np.stack([fut, left], axis=1), np.tile([0.7, 0.3], (len(cases), 1)).astype(np.float32)
        )


def test_submission_layout_and_world_coordinates(forecast_ws, tmp_path, monkeypatch):
    """The INTERPRET layout: one <scenario>_sub.csv per location, header case_id, frame_id,
    timestamp_ms, track_id, agent_role, agent_type, x1, y1, ..., x6, y6; 30 rows per case with the
    predicted frames; the oracle's mode 1 is the recorded world position, modes 3..6 repeat mode 1."""
    from sgpred.forecast import scoring

    monkeypatch.setattr(
        scoring, "baseline_entries", lambda: [scoring.Entry("oracle", "oracle", "baseline", Oracle())]
    )
    zpath = tmp_path / "out" / "sub.zip"
    result = api.evaluate(workspace=forecast_ws, report="forecast", bootstrap=0, submission=zpath)
    assert result.info["submission"]["predictor"] == "oracle"
    with zipfile.ZipFile(zpath) as zf:
        assert zf.namelist() == ["SYN_Merge_Crossing_sub.csv"]
        text = zf.read("SYN_Merge_Crossing_sub.csv").decode()
    header = next(csv.reader(io.StringIO(text)))
    assert header[:6] == ["case_id", "frame_id", "timestamp_ms", "track_id", "agent_role", "agent_type"]
    assert header[6:] == [f"{a}{m}" for m in range(1, 7) for a in "xy"]
    table = pd.read_csv(io.StringIO(text), dtype={"track_id": str})
    folder = open_cases(forecast_ws / "cases")
    test = folder.index[folder.index["split"] == "test"]
    assert len(table) == 30 * len(test) and set(table["case_id"]) == set(test["case_id"])
    scene = test["scene"].iloc[0]
    cases = folder.shard(scene)
    world = to_world(cases.future.numpy().astype(np.float64), cases.origin.numpy().astype(np.float64))
    first = table[table["case_id"] == int(cases.case_id[0])]
    np.testing.assert_allclose(first[["x1", "y1"]].to_numpy(), world[0], atol=2e-3)
    assert first["frame_id"].tolist() == list(int(cases.frame[0]) + np.arange(1, 31))
    assert first["timestamp_ms"].tolist() == list(int(cases.timestamp_ms[0]) + 100 * np.arange(1, 31))
    assert (first["track_id"] == cases.track_ids[int(cases.track[0])]).all()
    assert np.allclose(first[["x6", "y6"]].to_numpy(), first[["x1", "y1"]].to_numpy())
    assert not np.allclose(first[["x2", "y2"]].to_numpy(), first[["x1", "y1"]].to_numpy())


def test_submission_of_names_the_predictor(forecast_ws, tmp_path):
    result = api.evaluate(workspace=forecast_ws, report="forecast", bootstrap=0, submission=tmp_path / "s.zip",
                          submission_of="ca")  # fmt: skip
    assert result.info["submission"]["predictor"] == "baseline-ca"


@pytest.mark.parametrize(
    "where",
    [pytest.param("folder", id="a-folder"), pytest.param("under-a-file", id="parent-is-a-file")],
)
def test_submission_path_that_cannot_be_written(forecast_ws, tmp_path, sgpred_cli, where):
    """One line, exit 1, and nothing written (the report either)."""
    (tmp_path / "afile").write_text("x")
    target = tmp_path if where == "folder" else tmp_path / "afile" / "sub.zip"
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = sgpred_cli("-w", forecast_ws, "eval", "--report", "forecast-csv", "--out",
                                tmp_path / "r.csv", "--submission", target)  # fmt: skip
    assert code == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_submission_needs_the_forecast_report(forecast_ws, sgpred_cli, tmp_path):
    code, out, err = sgpred_cli("-w", forecast_ws, "eval", "--submission", tmp_path / "s.zip")
    assert code == 2 and "--report forecast" in err


def test_chain_builds_the_cases_itself(tmp_path, sgpred_cli):
    """build-graphs -> eval --report forecast with default options: eval cuts the cases first."""
    ws = tmp_path / "ws"
    api.synth("interaction", ws / "raw", workspace=ws, duration=10.0, vehicles=5, pedestrians=0, recordings=3)
    api.convert("interaction", ws / "raw", workspace=ws)
    api.build_graphs(workspace=ws)
    code, out, err = sgpred_cli("-w", ws, "eval", "--report", "forecast", "--bootstrap", "10")
    assert code == 0, err
    assert (ws / "cases" / "manifest.json").exists() and "constant velocity along the lane" in out
    again = api.build_cases(workspace=ws)
    assert again.skipped
