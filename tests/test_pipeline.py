"""`sgpred run` (a pipeline file brings every stage up to date through the API; what reruns is each
stage's manifest's decision) and `sgpred runs list` / `runs diff`, on generated data with tiny runs."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from sgpred import api

PIPELINE = """\
[synth]
dataset = "interaction"
recordings = 3
duration = 8.0
vehicles = 5
pedestrians = 1

[convert]
dataset = "interaction"

[build-graphs]
max-distance = 50

[baselines]

[[train]]
name = "sw"
model = "single"
epochs = 1
hidden = 8
edge-hidden = 8
threads = 1
[train.sweep]
seed = [0, 1]

[eval]
report = "markdown"
"""
STAGES = [
    "synth-interaction",
    "convert",
    "build-graphs",
    "baselines",
    "train sw-seed0",
    "train sw-seed1",
    "eval",
]


def _statuses(result: api.StageResult) -> dict[str, str]:
    return {s["stage"]: s["status"] for s in result.info["steps"]}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp("pipeline") / "work"
    ws.mkdir()
    (ws / "sgpred.toml").write_text(PIPELINE)
    first = api.run_pipeline(workspace=ws)
    assert list(_statuses(first)) == STAGES
    assert set(_statuses(first).values()) == {"done"}
    return ws


def _copy(ws: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    subprocess.run(["cp", "-r", str(ws), str(copy)], check=True)
    return copy


def test_a_second_run_skips_every_stage_but_the_report(workspace: Path) -> None:
    again = api.run_pipeline(workspace=workspace)
    assert _statuses(again) == {**dict.fromkeys(STAGES, "skipped"), "eval": "done"}
    reasons = {s["stage"]: s["reason"] for s in again.info["steps"]}
    assert reasons["convert"].startswith("up to date")
    assert (workspace / "reports" / "table1.md").is_file()


def test_a_changed_parameter_reruns_its_stage_and_everything_after_it(
    workspace: Path, tmp_path: Path
) -> None:
    copy = _copy(workspace, tmp_path)
    (copy / "sgpred.toml").write_text(PIPELINE.replace("max-distance = 50", "max-distance = 30"))
    old_fingerprint = json.loads((copy / "graphs" / "manifest.json").read_text())["fingerprint"]
    result = api.run_pipeline(workspace=copy)
    statuses = _statuses(result)
    assert statuses["synth-interaction"] == statuses["convert"] == "skipped"
    assert all(statuses[s] == "done" for s in STAGES[2:])
    reasons = {s["stage"]: s["reason"] for s in result.info["steps"]}
    assert reasons["build-graphs"] == "parameters changed: max_distance"
    assert reasons["baselines"] == "fit (changed graphs or selection)"
    assert "retrained" in reasons["train sw-seed0"]
    new_fingerprint = json.loads((copy / "graphs" / "manifest.json").read_text())["fingerprint"]
    run_config = json.loads((copy / "runs" / "sw-seed0" / "config.json").read_text())
    assert new_fingerprint != old_fingerprint
    assert run_config["graphs"]["fingerprint"] == new_fingerprint  # the run was trained on the new graphs
    baseline = json.loads((copy / "runs" / "baseline-zero-interaction" / "config.json").read_text())
    assert baseline["graphs_fingerprint"] == new_fingerprint


def test_a_changed_train_option_retrains_only_that_run(workspace: Path, tmp_path: Path) -> None:
    copy = _copy(workspace, tmp_path)
    (copy / "sgpred.toml").write_text(PIPELINE.replace("seed = [0, 1]", "seed = [0, 2]"))
    statuses = _statuses(api.run_pipeline(workspace=copy))
    assert statuses["build-graphs"] == statuses["baselines"] == statuses["train sw-seed0"] == "skipped"
    assert statuses["train sw-seed2"] == "done"


def test_cli_run_prints_each_stage_and_why(workspace: Path, sgpred_cli) -> None:
    code, out, err = sgpred_cli("-w", workspace, "run", workspace / "sgpred.toml")
    assert code == 0, err
    assert "build-graphs" in out and "skipped" in out and "up to date" in out
    code, out, _ = sgpred_cli("-w", workspace, "--json", "run", "-f", workspace / "sgpred.toml")
    data = json.loads(out)
    assert data["stage"] == "run" and data["counts"]["ran"] == 1  # the report


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (PIPELINE.replace("max-distance = 50", "max-distanse = 50"), "[build-graphs.max-distanse]"),
        (PIPELINE + "\n[trian]\n", "[trian]"),
        (PIPELINE.replace("epochs = 1", "epochz = 1"), "[epochz]"),
        (PIPELINE.replace("max-distance = 50", 'max-distance = "far"'), "build-graphs.max_distance"),
    ],
    ids=["unknown-key", "unknown-table", "unknown-train-key", "bad-value"],
)
def test_a_bad_key_or_value_is_a_usage_error_naming_the_file(tmp_path: Path, sgpred_cli, text, named) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = sgpred_cli("-w", tmp_path / "ws", "run", path)
    assert code == 2
    assert str(path) in err and named in err
    assert "Traceback" not in err
    assert not (tmp_path / "ws" / "synth").exists() or named.startswith("build-graphs.max_distance")


def test_no_pipeline_file_is_a_usage_error(tmp_path: Path, sgpred_cli) -> None:
    code, _, err = sgpred_cli("-w", tmp_path, "run")
    assert code == 2 and "sgpred.toml" in err


def test_runs_list_shows_each_run(workspace: Path, sgpred_cli) -> None:
    code, out, err = sgpred_cli("-w", workspace, "--json", "runs", "list")
    assert code == 0, err
    runs = {r["name"]: r for r in json.loads(out)["info"]["runs"]}
    assert runs["sw-seed0"]["status"] == "finished" and runs["sw-seed0"]["epochs"] == 1
    assert runs["sw-seed0"]["model"] == "single" and runs["sw-seed0"]["best_val_l1"] > 0
    assert runs["baseline-zero-interaction"]["status"] == "fitted"
    code, out, _ = sgpred_cli("-w", workspace, "runs", "list")
    assert "sw-seed1" in out and "finished" in out


def test_runs_list_marks_unfinished_and_diverged_runs(workspace: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for name in ("sw-seed0", "sw-seed1"):
        shutil.copytree(workspace / "runs" / name, runs / name)
    unfinished = json.loads((runs / "sw-seed0" / "metrics.json").read_text())
    unfinished["summary"]["finished"] = False
    (runs / "sw-seed0" / "metrics.json").write_text(json.dumps(unfinished))
    diverged = (
        (runs / "sw-seed1" / "metrics.json").read_text().replace('"val_l1": 0.', '"val_l1": NaN, "x": 0.')
    )
    (runs / "sw-seed1" / "metrics.json").write_text(diverged)
    rows = {r["name"]: r["status"] for r in api.runs_list(runs_dir=runs).info["runs"]}
    assert rows == {"sw-seed0": "unfinished", "sw-seed1": "diverged"}


def test_runs_diff_shows_only_what_differs_unless_all(workspace: Path, sgpred_cli) -> None:
    code, out, err = sgpred_cli("-w", workspace, "--json", "runs", "diff", "sw-seed0", "sw-seed1")
    assert code == 0, err
    rows = json.loads(out)["info"]["rows"]
    params = {r["key"]: (r["a"], r["b"]) for r in rows if r["section"] == "params"}
    assert params == {"train.name": ("sw-seed0", "sw-seed1"), "train.seed": (0, 1)}
    assert any(r["key"] == "best_val_l1" for r in rows if r["section"] == "metrics")
    everything = api.runs_diff("sw-seed0", "sw-seed1", workspace=workspace, everything=True)
    keys = {r["key"] for r in everything.info["rows"]}
    assert {"train.lr", "train.epochs", "graphs.fingerprint"} <= keys
    assert not next(r for r in everything.info["rows"] if r["key"] == "train.lr")["differs"]
    code, out, _ = sgpred_cli("-w", workspace, "runs", "diff", "sw-seed0", "sw-seed1")
    assert "train.seed" in out and "train.lr" not in out


def test_runs_diff_of_a_missing_run_is_one_line(workspace: Path, sgpred_cli) -> None:
    code, _, err = sgpred_cli("-w", workspace, "runs", "diff", "sw-seed0", "nope")
    assert code == 1 and "no such run" in err and "Traceback" not in err


def test_the_documented_pipeline_file_reads(tmp_path: Path) -> None:
    """docs/pipeline.md's example is a valid pipeline file (every table and key known)."""
    import re

    from sgpred.pipeline import read_pipeline

    doc = (Path(__file__).resolve().parents[1] / "docs" / "pipeline.md").read_text()
    [example] = re.findall(r"^```toml\n(.*?)^```", doc, flags=re.S | re.M)
    path = tmp_path / "sgpred.toml"
    path.write_text(example)
    functions = {"synth": api.synth, "convert": api.convert, "dedup": api.dedup}
    functions.update({"build-graphs": api.build_graphs, "baselines": api.baselines, "train": api.train})
    pipe = read_pipeline(path, {**functions, "eval": api.evaluate})
    assert [r.options.get("name") for r in pipe.train] == [None, "recurrent5"]
    assert pipe.train[1].sweep == {"seed": [0, 1, 2]}
    assert pipe.stages["build-graphs"] == {"max_distance": 50, "node_features": ["type", "speed"]}
