"""`sgpred train` end to end on synthetic graphs: bad options and configs refused before anything is
written, --fractions, --split-by time, --log, extending a finished run, refused shards."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

from sgpred.synth.graphs import make_graphs_folder

FAST = ("--epochs", "1", "--threads", "1", "--batch-size", "16")


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=30, seed=3)


def _one_error_line(code: int, err: str, expected_code: int) -> str:
    assert code == expected_code, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return " ".join(lines[0].split())


@pytest.mark.parametrize(
    "args, config, key",
    [
        (("--lr", "nan"), None, "--lr"),
        (("--threads", "-1"), None, "--threads"),
        ((), "batch_size = true\n", "[batch_size]"),
        ((), 'epochs = "ten"\n', "[epochs]"),
    ],
)
def test_bad_options_are_refused_before_anything_is_written(graphs, tmp_path, sgpred_cli, args, config, key):
    extra: tuple = ()
    if config is not None:
        path = tmp_path / "train.toml"
        path.write_text(config)
        extra = ("--config", path)
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--name", "r", *args, *extra)
    line = _one_error_line(code, err, 2)
    assert key in line and (config is None or str(tmp_path / "train.toml") in line)
    assert not (tmp_path / "runs").exists()  # no config.json, no split.json: nothing to refuse later
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--name", "r", *FAST)
    assert code == 0, err
    assert (tmp_path / "runs" / "r" / "manifest.json").exists()


def test_fractions_and_a_time_split_of_a_single_recording(tmp_path, sgpred_cli):
    from sgpred.scene.reader import parse_part

    one = make_graphs_folder(tmp_path / "one", scenes=1, frames=200, seed=1)
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", one, *FAST)
    assert "--split-by time" in _one_error_line(code, err, 1)  # one scene cannot be split by scene
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", one, "--fractions", "0.7,0.3", *FAST)
    assert "--fractions" in _one_error_line(code, err, 2)
    assert not (tmp_path / "runs").exists()
    code, out, err = sgpred_cli(
        "-w", tmp_path, "train", "--graphs", one, "--split-by", "time", "--fractions", "0.6,0.2,0.2", *FAST
    )
    assert code == 0, err
    run = tmp_path / "runs" / "single-bs16-time"
    config = json.loads((run / "config.json").read_text())
    assert config["train"]["fractions"] == [0.6, 0.2, 0.2] and config["split"]["method"] == "time"
    blocks = [parse_part(v[0])[1] for v in json.loads((run / "split.json").read_text()).values()]
    (t0, t1), (v0, v1), (s0, s1) = blocks
    gap = config["split"]["gap_frames"]
    assert gap >= 15 + 10 and v0 - t1 > gap and s0 - v1 > gap and t0 == 1 and s1 == 200


def test_resume_extends_a_finished_run_to_more_epochs(graphs, tmp_path, sgpred_cli):
    common = ("-w", tmp_path, "train", "--graphs", graphs, "--threads", "1", "--batch-size", "16")
    assert sgpred_cli(*common, "--epochs", "1")[0] == 0
    code, _, err = sgpred_cli(*common, "--epochs", "2")
    assert "extend it to 2 with --resume" in _one_error_line(code, err, 2)
    code, out, err = sgpred_cli(*common, "--epochs", "2", "--resume")
    assert code == 0 and "(resumed)" in out, err
    metrics = json.loads((tmp_path / "runs" / "single-bs16" / "metrics.json").read_text())
    assert [r["epoch"] for r in metrics["epochs"]] == [1, 2] and metrics["summary"]["finished"]


def test_log_tensorboard_needs_its_package(graphs, tmp_path, sgpred_cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--log", "tensorboard", *FAST)
    assert "pip install 'sgpred[tensorboard]'" in _one_error_line(code, err, 2)
    assert not (tmp_path / "runs").exists()
    monkeypatch.undo()
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--log", "csv", *FAST)
    assert "--log" in _one_error_line(code, err, 2)


class _Payload:
    """A class instance pickled into a shard: torch's safe loader refuses it."""


def test_a_shard_holding_a_class_is_one_line_naming_it(tmp_path, sgpred_cli):
    bad = make_graphs_folder(tmp_path / "bad", scenes=3, frames=30)
    shards = sorted((bad / "shards").glob("*.pt"))
    for shard in shards:
        torch.save({"format_version": 1, "x": _Payload()}, shard)
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", bad, *FAST)
    line = _one_error_line(code, err, 1)
    assert any(line.startswith(f"error: {shard}: not a sgpred shard") for shard in shards), line
    assert "rebuild with `sgpred build-graphs --force`" in line
    assert "weights_only" not in err
