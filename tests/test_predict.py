"""Public predictions of a trained run: ``api.predict`` (a DataFrame) and ``sgpred predict RUN --out FILE``
(Parquet, CSV, ``-``), on synthetic graphs, and their refusals (one line, nothing half-written)."""

from __future__ import annotations

import json
import shutil
from io import StringIO
from pathlib import Path

import pandas as pd
import pytest
import torch

from sgpred import api
from sgpred.errors import DataError, OptionError, UsageError
from sgpred.io import read_json, write_json
from sgpred.tracks import AGENT_TYPES

KEYS = ["dataset", "scene", "frame", "track", "type", "is_ego", "pred", "label"]


def _with_label_columns(shard):
    """``shard`` with two label columns, a@1s (its y) and a@2s (twice y), as build-graphs --horizons."""
    shard.targets = ["a@1s", "a@2s"]
    shard.y_targets = torch.stack([shard.y, 2 * shard.y], dim=1)
    shard.y_targets_mask = torch.stack([shard.y_mask, shard.y_mask], dim=1)
    return shard


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Graphs with label columns, a Single Step run, a Recurrent3 run and a two-output run."""
    from sgpred.scene.tensors import FORMAT_VERSION
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    ws = tmp_path_factory.mktemp("predict")
    shards = [
        _with_label_columns(make_shard(f"scene{k}", 40, seed=k, dataset="interaction")) for k in range(6)
    ]
    info = {
        "format_version": FORMAT_VERSION,
        "node_features": list(shards[0].node_features),
        "edge_features": list(shards[0].edge_features),
        "targets": {"horizons": [1.0, 2.0], "lateral": False, "names": ["a@1s", "a@2s"]},
    }
    write_graphs_folder(ws / "graphs", shards, info=info)
    fast = dict(epochs=1, threads=1, device="cpu")
    api.train(workspace=ws, **fast)
    api.train(workspace=ws, model="recurrent", seq=3, **fast)
    api.train(workspace=ws, horizon="all", **fast)
    return ws


@pytest.fixture
def ws(workspace: Path, tmp_path: Path) -> Path:
    """A private copy, so a test can break it."""
    copy = tmp_path / "ws"
    shutil.copytree(workspace, copy)
    for config in (copy / "runs").glob("*/config.json"):
        cfg = read_json(config)
        cfg["graphs"]["path"] = str(copy / "graphs")
        write_json(config, cfg)
    return copy


def _one_error_line(code: int, err: str, expected_code: int = 1) -> str:
    assert code == expected_code, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------------------------------- the API


@pytest.mark.parametrize("run", ["single", "recurrent3"], ids=["single-frames", "recurrent"])
def test_predict_gives_one_row_per_predicted_node_with_public_names(workspace, run):
    from sgpred.training.predict import load_run_split, predict_run

    table = api.predict(run, workspace=workspace)
    assert list(table.columns) == KEYS
    internal = predict_run(workspace / "runs" / run)  # the one prediction path eval uses
    assert len(table) == len(internal) > 0
    assert table["pred"].tolist() == internal["pred"].tolist()
    assert table["track"].tolist() == internal["track_id"].tolist()
    assert set(table["type"]) <= set(AGENT_TYPES) and set(table["scene"]) <= set(
        load_run_split(workspace / "runs" / run)["test"]
    )
    assert table["label"].notna().all() and table.attrs["run"] == run and table.attrs["warnings"] == []


def test_other_splits_and_a_run_folder(workspace):
    from sgpred.training.predict import load_run_split

    run = workspace / "runs" / "single"
    split = load_run_split(run)
    val = api.predict(run, split="val")  # a folder, no workspace needed
    assert set(val["scene"]) == set(split["val"])
    every = api.predict("single", workspace=workspace, split="all")
    assert set(every["scene"]) == {s for part in split.values() for s in part}
    with pytest.raises(OptionError) as err:
        api.predict("single", workspace=workspace, split="validation")
    assert err.value.key == "split"


def test_a_multi_output_run_has_a_pred_and_label_column_per_output(workspace):
    table = api.predict("single-hall", workspace=workspace)
    assert list(table.columns) == [*KEYS, "pred:a@1s", "label:a@1s", "pred:a@2s", "label:a@2s"]
    assert table["pred"].tolist() == table["pred:a@1s"].tolist()  # the primary column
    assert table["label:a@2s"].tolist() == pytest.approx((2 * table["label:a@1s"]).tolist())


def test_refusals_name_the_problem(ws):
    with pytest.raises(DataError, match=r"no such run.*runs there: recurrent3, single, single-hall"):
        api.predict("singel", workspace=ws)
    metrics = read_json(ws / "runs" / "recurrent3" / "metrics.json")
    metrics["summary"] = {"finished": False, "epochs_run": 1}
    write_json(ws / "runs" / "recurrent3" / "metrics.json", metrics)
    with pytest.raises(UsageError, match=r"unfinished \(epoch 1 of at most 1\).*--include-unfinished"):
        api.predict("recurrent3", workspace=ws)
    table = api.predict("recurrent3", workspace=ws, include_unfinished=True)
    assert len(table) > 0 and "best.pt so far" in table.attrs["warnings"][0]
    (ws / "runs" / "single" / "best.pt").unlink()
    with pytest.raises(DataError, match="no checkpoint"):
        api.predict("single", workspace=ws)


# ------------------------------------------------------------------------------------------- the CLI


@pytest.mark.parametrize("suffix", [".parquet", ".csv"], ids=["parquet", "csv"])
def test_cli_writes_the_table_by_suffix(workspace, tmp_path, sgpred_cli, suffix):
    out = tmp_path / "sub" / f"preds{suffix}"
    code, stdout, err = sgpred_cli("-w", workspace, "predict", "single", "--out", out)
    assert code == 0, err
    back = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out, dtype={"track": str})
    table = api.predict("single", workspace=workspace)
    assert list(back.columns) == KEYS and len(back) == len(table)
    assert back["pred"].tolist() == pytest.approx(table["pred"].tolist())
    assert back["track"].tolist() == table["track"].tolist()
    assert "rows (predicted nodes)" in stdout and f"{len(table):,}" in stdout  # the summary


def test_cli_dash_is_csv_alone_on_stdout_and_json_is_one_object(workspace, tmp_path, sgpred_cli):
    code, stdout, err = sgpred_cli("-w", workspace, "predict", "recurrent3", "--out", "-", "--split", "val")
    assert code == 0, err
    back = pd.read_csv(StringIO(stdout), dtype={"track": str})
    assert list(back.columns) == KEYS and len(back) == len(
        api.predict("recurrent3", workspace=workspace, split="val")
    )
    out = tmp_path / "p.parquet"
    code, stdout, err = sgpred_cli("-w", workspace, "--json", "predict", "single", "--out", out)
    assert code == 0, err
    obj = json.loads(stdout)
    assert (
        obj["stage"] == "predict"
        and obj["output"] == str(out)
        and obj["counts"]["rows"] == len(pd.read_parquet(out))
    )
    assert obj["info"]["columns"] == KEYS and obj["info"]["split"] == "test"
    code, _, err = sgpred_cli("-w", workspace, "--json", "predict", "single", "--out", "-")
    assert "--json" in _one_error_line(code, err, expected_code=2)


def test_cli_default_file_is_in_the_workspace(ws, sgpred_cli):
    code, _, err = sgpred_cli("-w", ws, "predict", "single", "--split", "val")
    assert code == 0, err
    assert len(pd.read_parquet(ws / "predictions" / "single-val.parquet")) > 0


def test_cli_errors_are_one_line_and_leave_the_old_file(ws, tmp_path, sgpred_cli):
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    out = tmp_path / "keep.csv"
    out.write_text("old")
    cases = {
        "unknown run": (("predict", "nope", "--out", out), 1, "no such run"),
        "bad suffix": (("predict", "single", "--out", tmp_path / "p.xlsx"), 2, ".parquet or .csv"),
        "bad split": (("predict", "single", "--out", out, "--split", "dev"), 2, "split"),
        "a baseline": (("predict", "baseline-zero-interaction", "--out", out), 2, "is a baseline"),
    }
    api.baselines(workspace=ws)
    shard = make_shard("scene0", 40, dataset="interaction")
    shard.node_features = [*shard.node_features[:-1], "speed_kmh"]
    cases["another layout"] = (
        ("predict", "single", "--out", out, "--graphs", write_graphs_folder(tmp_path / "layout", [shard])),
        1,
        "node_features",
    )
    some = write_graphs_folder(tmp_path / "some", [make_shard("scene0", 40, dataset="interaction")])
    cases["some of its scenes"] = (
        ("predict", "single", "--out", out, "--graphs", some),
        1,
        "neither its own",
    )
    foreign = write_graphs_folder(tmp_path / "other", [make_shard("elsewhere", 40, dataset="interaction")])
    cases["other data, not all"] = (("predict", "single", "--out", out, "--graphs", foreign), 2, "split all")
    (tmp_path / "a-file").write_text("x")
    cases["unwritable"] = (
        ("predict", "single", "--out", tmp_path / "a-file" / "p.csv"),
        1,
        "cannot be written",
    )
    for name, (args, expected, words) in cases.items():
        code, _, err = sgpred_cli("-w", ws, *args)
        assert words in _one_error_line(code, err, expected), name
        assert out.read_text() == "old", name
    assert not list(tmp_path.glob(".keep.csv.tmp-*"))


def test_cli_predicts_all_scenes_of_other_data(ws, tmp_path, sgpred_cli):
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    shards = [
        _with_label_columns(make_shard(f"far{k}", 40, seed=10 + k, dataset="interaction")) for k in range(2)
    ]
    info = json.loads((ws / "graphs" / "manifest.json").read_text())["info"]
    other = write_graphs_folder(tmp_path / "other", shards, info=info)
    out = tmp_path / "other.parquet"
    code, _, err = sgpred_cli(
        "-w", ws, "predict", "single", "--graphs", other, "--split", "all", "--out", out
    )
    assert code == 0, err
    assert set(pd.read_parquet(out)["scene"]) == {"far0", "far1"}
    assert "not the build run single was trained on" in " ".join(err.split())
