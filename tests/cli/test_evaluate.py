"""`sgpred baselines` and `sgpred eval` end to end on synthetic graphs, and their bad-input handling."""

import csv
import json
import re
import shutil
from pathlib import Path

import pytest

from sgpred.io import read_json, write_json


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Synthetic graphs and a one-epoch Single Step run (the training code's own)."""
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    ws = tmp_path_factory.mktemp("ws")
    make_graphs_folder(ws / "graphs", scenes=6, frames=40, dataset="interaction")
    train(TrainConfig(epochs=1, threads=1), ws / "graphs", ws / "runs")
    train(TrainConfig(model="recurrent", seq=3, epochs=1, threads=1), ws / "graphs", ws / "runs")
    return ws


@pytest.fixture
def ws(workspace: Path, tmp_path: Path) -> Path:
    """A private copy, so a test can break it."""
    copy = tmp_path / "ws"
    shutil.copytree(workspace, copy)
    for run in ("single", "recurrent3"):
        cfg = read_json(copy / "runs" / run / "config.json")
        cfg["graphs"]["path"] = str(copy / "graphs")
        write_json(copy / "runs" / run / "config.json", cfg)
    return copy


def _one_error_line(code: int, err: str, expected_code: int = 1) -> str:
    assert code == expected_code
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_baselines_then_eval_all_formats(ws: Path, sgpred_cli):
    code, out, _ = sgpred_cli("-w", ws, "baselines")
    assert code == 0 and "Mean (train)" in out
    assert sorted(p.name for p in (ws / "runs").iterdir() if p.name.startswith("baseline-")) == [
        "baseline-mean-interaction",
        "baseline-mean-train-interaction",
        "baseline-zero-interaction",
    ]
    code, out, _ = sgpred_cli("-w", ws, "baselines")
    assert code == 0 and "skipped" in out
    code, out, err = sgpred_cli("-w", ws, "eval", "--report", "table")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("Table 1 (test split)")
    body = lines[3 : lines.index(next(line for line in lines if line.startswith("* ")))]
    assert [re.split(r"\s{2,}", line)[0] for line in body] == [
        "Single Step",
        "Recurrent3",
        "Mean*",
        "Mean (train)",
        "Zero",
    ]
    assert "evaluation graphs/s" in out
    assert "no stored baselines" not in err  # the stored ones match train's split
    rows = {}
    for fmt, ext in [("markdown", "md"), ("csv", "csv"), ("json", "json")]:
        code, _, err = sgpred_cli("-w", ws, "eval", "--report", fmt)
        assert code == 0, err
        rows[fmt] = (ws / "reports" / f"table1.{ext}").read_text()
    data = json.loads(rows["json"])["rows"]
    assert [r["model"] for r in data] == ["Single Step", "Recurrent3", "Mean", "Mean (train)", "Zero"]
    assert [r["model"] for r in csv.DictReader(rows["csv"].splitlines())] == [r["model"] for r in data]
    assert all(f"| {r['model']}" in rows["markdown"] for r in data)
    single, rec, zero = data[0], data[1], data[4]
    assert single["n"] == zero["n"] and single["l1_reference"] in ("Zero", "Mean (train)")
    assert 0 < rec["n"] < zero["n"]  # no sample for the first frames of a scene: compared on its own nodes


def test_eval_by_type_and_named_run_with_out(ws: Path, sgpred_cli, tmp_path: Path):
    out_file = tmp_path / "t.json"
    code, out, err = sgpred_cli(
        "-w", ws, "eval", "single", "--by-type", "--report", "json", "--out", out_file
    )
    assert code == 0, err
    groups = {r["group"] for r in json.loads(out_file.read_text())["rows"]}
    assert {"all", "type:car", "others"} <= groups
    assert "no stored baselines" in err  # none stored in this copy: fit in memory, and said so


def test_run_without_checkpoint(ws: Path, sgpred_cli):
    (ws / "runs" / "recurrent3" / "best.pt").unlink()
    (ws / "reports").mkdir()
    (ws / "reports" / "table1.json").write_text("old")
    code, _, err = sgpred_cli("-w", ws, "eval", "--report", "json")
    assert "checkpoint" in _one_error_line(code, err)
    assert (ws / "reports" / "table1.json").read_text() == "old"  # nothing half-written


def test_graphs_with_another_feature_layout_or_version(ws: Path, sgpred_cli):
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    shard = make_shard("scene00", 40, dataset="interaction")
    shard.node_features = [*shard.node_features[:-1], "speed_kmh"]
    other = write_graphs_folder(ws / "other-graphs", [shard])
    code, _, err = sgpred_cli("-w", ws, "eval", "single", "--graphs", other)
    assert "node_features" in _one_error_line(code, err)
    manifest = read_json(ws / "graphs" / "manifest.json")
    manifest["info"]["format_version"] = 99
    write_json(ws / "graphs" / "manifest.json", manifest)
    code, _, err = sgpred_cli("-w", ws, "eval")
    assert "format" in _one_error_line(code, err)


def test_empty_split(ws: Path, sgpred_cli):
    split = read_json(ws / "runs" / "single" / "split.json")
    split["test"] = []
    write_json(ws / "runs" / "single" / "split.json", split)
    code, _, err = sgpred_cli("-w", ws, "eval")
    assert "empty" in _one_error_line(code, err)


def test_no_runs_at_all_and_bad_options(tmp_path: Path, sgpred_cli):
    code, _, err = sgpred_cli("-w", tmp_path, "eval")
    assert "no runs" in _one_error_line(code, err)
    code, _, err = sgpred_cli("-w", tmp_path, "eval", "nope")
    assert "no such run" in _one_error_line(code, err)
    code, _, err = sgpred_cli("-w", tmp_path, "eval", "--report", "pdf")
    assert "--report" in _one_error_line(code, err, expected_code=2)
    code, _, err = sgpred_cli("-w", tmp_path, "baselines")
    assert "build-graphs" in _one_error_line(code, err)


def test_run_on_another_split_gets_its_own_baselines(ws: Path, sgpred_cli):
    assert sgpred_cli("-w", ws, "-q", "baselines")[0] == 0
    split = read_json(ws / "runs" / "single" / "split.json")
    split["test"], split["val"] = split["val"], split["test"]
    write_json(ws / "runs" / "single" / "split.json", split)
    code, _, err = sgpred_cli("-w", ws, "eval", "--report", "json")
    assert code == 0, err
    assert "single: no stored baselines match" in " ".join(err.split())
    rows = json.loads((ws / "reports" / "table1.json").read_text())["rows"]
    by_model = {r["model"]: r for r in rows}
    assert {"Zero [interaction]", "Zero [fit for single]", "Recurrent3", "Single Step"} <= set(by_model)
    assert by_model["Single Step"]["n"] == by_model["Zero [fit for single]"]["n"]
    assert by_model["Zero [fit for single]"]["l1"] != by_model["Zero [interaction]"]["l1"]  # another test set


def test_second_eval_reuses_predictions_until_the_checkpoint_changes(ws: Path, sgpred_cli):
    import os

    import torch

    code, first, err = sgpred_cli("-w", ws, "eval", "--report", "json")
    assert code == 0, err
    table = ws / "reports" / "table1.json"
    rows = json.loads(table.read_text())["rows"]
    cached = sorted(p.name.split("-")[0] for p in (ws / "cache" / "eval").glob("*.test.parquet"))
    assert cached == ["recurrent3", "single"]
    code, second, _ = sgpred_cli("-w", ws, "eval", "--report", "json")
    assert re.search(r"runs taken from the cache\s*│\s*2", second)
    assert json.loads(table.read_text())["rows"] == rows
    best = ws / "runs" / "single" / "best.pt"
    # the cache keys checkpoints by content (a copied workspace keeps its cache), not modification time
    os.utime(best, ns=(best.stat().st_atime_ns, best.stat().st_mtime_ns + 10**9))
    code, touched, _ = sgpred_cli("-w", ws, "eval")
    assert re.search(r"runs taken from the cache\s*│\s*2", touched)
    checkpoint = torch.load(best, weights_only=True)
    checkpoint["val_l1"] = float(checkpoint["val_l1"]) + 1e-6  # new content, same weights
    torch.save(checkpoint, best)
    code, third, _ = sgpred_cli("-w", ws, "eval", "--no-cache")
    assert re.search(r"runs taken from the cache\s*│\s*0", third)
    code, fourth, _ = sgpred_cli("-w", ws, "eval")
    assert re.search(r"runs taken from the cache\s*│\s*1", fourth)  # single's checkpoint changed


def test_validation_l1_equals_the_training_loops(ws: Path, sgpred_cli):
    """Two independent aggregations of the same predictions: eval's sums and the training loop's."""
    code, _, err = sgpred_cli("-w", ws, "eval", "--split", "val", "--report", "json")
    assert code == 0, err
    rows = {r["run"]: r for r in json.loads((ws / "reports" / "table1.json").read_text())["rows"]}
    for run in ("single", "recurrent3"):
        best = read_json(ws / "runs" / run / "metrics.json")["summary"]["best_val_l1"]
        assert rows[run]["l1"] == pytest.approx(best, rel=1e-5)


def test_stale_baselines_are_skipped_with_a_note(ws: Path, sgpred_cli):
    assert sgpred_cli("-w", ws, "-q", "baselines")[0] == 0
    for cfg_path in (ws / "runs").glob("baseline-*/config.json"):
        cfg = read_json(cfg_path)
        cfg["graphs"] = str(ws / "moved-away")
        write_json(cfg_path, cfg)
    code, out, err = sgpred_cli("-w", ws, "eval")
    assert code == 0, err
    assert "baseline-zero-interaction skipped" in " ".join(err.split())
    lines = out.splitlines()
    single = next(line for line in lines if line.startswith("Single Step "))
    assert "%" in single  # still compared, with baselines fit on its split
    assert any(line.startswith("Zero ") for line in lines)


@pytest.mark.parametrize("fmt", ["table", "markdown", "csv", "json"])
def test_out_dash_writes_the_report_alone_to_standard_output(
    ws: Path, sgpred_cli, tmp_path, monkeypatch, fmt
):
    monkeypatch.chdir(tmp_path)
    code, out, err = sgpred_cli("-w", ws, "eval", "--report", fmt, "--out", "-")
    assert code == 0, err
    assert not (tmp_path / "-").exists() and not (ws / "reports").exists()
    if fmt == "json":
        assert [r["model"] for r in json.loads(out)["rows"]][:2] == ["Single Step", "Recurrent3"]
    elif fmt == "csv":
        assert [r["model"] for r in csv.DictReader(out.splitlines())][:2] == ["Single Step", "Recurrent3"]
    else:
        assert out.splitlines()[0].lstrip("*").startswith("Table 1 (test split)")
        assert "evaluation graphs/s" not in out  # no summary: standard output is the report
    assert "no stored baselines" in err  # the notes go to standard error


class _Payload:
    """A class instance pickled into a checkpoint: torch's safe loader refuses it."""


def test_a_checkpoint_holding_a_class_is_one_line_naming_it(ws: Path, sgpred_cli):
    import torch

    best = ws / "runs" / "single" / "best.pt"
    torch.save({"format": 1, "model": _Payload()}, best)
    code, _, err = sgpred_cli("-w", ws, "eval", "single", "--no-cache")
    line = _one_error_line(code, err)
    assert line.startswith(f"error: {best}: not a sgpred checkpoint") and "weights_only" not in err


def test_an_interrupted_run_is_left_out_and_marked_when_included(ws: Path, sgpred_cli):
    metrics = read_json(ws / "runs" / "recurrent3" / "metrics.json")
    metrics["summary"] = {"finished": False, "epochs_run": 1}
    write_json(ws / "runs" / "recurrent3" / "metrics.json", metrics)
    code, out, err = sgpred_cli("-w", ws, "eval")
    assert code == 0, err
    assert "recurrent3 left out: unfinished (epoch 1 of at most 1)" in " ".join(err.split())
    assert "Recurrent3" not in out
    code, out, err = sgpred_cli("-w", ws, "eval", "--include-unfinished")
    assert code == 0, err
    assert any(line.startswith("Recurrent3 (unfinished) ") for line in out.splitlines())
    code, _, err = sgpred_cli("-w", ws, "eval", "recurrent3")
    assert "--include-unfinished" in _one_error_line(code, err, expected_code=2)


def test_out_dash_beside_json_is_a_usage_error(ws: Path, sgpred_cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = sgpred_cli("--json", "-w", ws, "eval", "--report", "json", "--out", "-")
    assert code == 2 and "--json and --out - both write to standard output" in (out + err)
    assert "Traceback" not in err and not (tmp_path / "-").exists()


@pytest.mark.parametrize("report", ["table", "markdown"])
def test_out_naming_a_folder_is_refused_naming_it_before_any_prediction(ws: Path, sgpred_cli, report: str):
    folder = ws / "a-folder"
    folder.mkdir()
    code, _, err = sgpred_cli("-w", ws, "eval", "--report", report, "--out", folder)
    assert _one_error_line(code, err) == f"error: {folder}: is a folder; give a file name for this output"
    assert not (ws / "cache" / "eval").exists()  # refused before any run was predicted
    assert not [p for p in ws.iterdir() if ".tmp-" in p.name]


def test_a_read_only_workspace_s_cache_failure_says_how_to_do_without(ws: Path, sgpred_cli, monkeypatch):
    """Root ignores a folder's permissions, so the file system's refusal is simulated where the cache
    writes (its temporary folder); with --no-cache the same evaluation works."""
    import tempfile

    real = tempfile.mkdtemp
    cache = ws / "cache" / "eval"

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).is_relative_to(cache):
            raise PermissionError(13, "Permission denied", str(dir))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    code, _, err = sgpred_cli("-w", ws, "eval", "single")
    line = _one_error_line(code, err)
    assert line.startswith(f"error: {cache}: eval's prediction cache cannot be written (Permission denied)")
    assert line.endswith("`sgpred eval --no-cache` evaluates without the cache"), line
    code, out, err = sgpred_cli("-w", ws, "eval", "single", "--no-cache")
    assert code == 0 and "Single Step" in out, err
