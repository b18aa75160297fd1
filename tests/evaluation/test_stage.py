"""The baselines and eval stages through the Python API (sgpred.api), on generated graphs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sgpred import api
from sgpred.errors import OptionError


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Generated graphs and a one-epoch Single Step run in WORKSPACE/runs."""
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    ws = tmp_path_factory.mktemp("ws")
    make_graphs_folder(ws / "graphs", scenes=6, frames=30, dataset="interaction")
    train(TrainConfig(epochs=1, threads=1), ws / "graphs", ws / "runs")
    return ws


def test_baselines_then_evaluate(workspace: Path):
    events: list[tuple[str, int, int | None]] = []
    first = api.baselines(
        workspace=workspace, progress=lambda task, done, total, status="": events.append((task, done, total))
    )
    assert first.status == "done" and first.output == workspace / "runs"
    assert first.counts == {"datasets": 1, "folders": 3, "written": 3}
    assert first.warnings == ()  # the run's split is train's with the same seed
    (entry,) = first.info["sets"]
    assert entry.selection.dataset == "interaction" and entry.counts["test_nodes"] > 0
    assert [o.baseline.key for o in entry.outcomes] == ["zero", "mean", "mean-train"]
    assert events[0] == ("baselines", 0, 1) and events[-1] == ("baselines", 1, 1)
    again = api.baselines(workspace=workspace)
    assert again.skipped and again.counts["written"] == 0

    result = api.evaluate(workspace=workspace, report="markdown")
    assert result.status == "done"
    assert result.output == workspace / "reports" / "table1.md" == result.info["report_path"]
    assert result.output.read_text() == result.info["text"]
    assert result.info["text"].startswith("**Table 1 (test split)")
    assert result.info["table"].startswith("Table 1 (test split)")
    rows = result.info["rows"]
    assert [r["model"] for r in rows] == ["Single Step", "Mean", "Mean (train)", "Zero"]
    assert all(isinstance(r, dict) and r["n"] > 0 for r in rows)
    assert rows[0]["l1_reference"] in ("Zero", "Mean (train)")
    assert result.counts["models"] == 1 and result.counts["baselines"] == 3
    assert result.warnings == ()


def test_evaluate_to_a_file_and_the_cache(workspace: Path, tmp_path: Path):
    out = tmp_path / "t.json"
    first = api.evaluate(["single"], workspace=workspace, report="json", out=out, by_type=True)
    body = json.loads(out.read_text())
    assert body["rows"] == first.info["rows"]
    assert {"all", "type:car"} <= {r["group"] for r in body["rows"]}
    second = api.evaluate(["single"], workspace=workspace, report="table")
    assert second.counts["cached"] == 1 and second.info["report_path"] is None
    assert second.info["text"] == second.info["table"]
    third = api.evaluate(["single"], workspace=workspace, cache=False)
    assert third.counts["cached"] == 0


def test_bad_options_are_named_by_key(workspace: Path):
    for kwargs, key in [
        ({"report": "pdf"}, "report"),
        ({"reference": "mean"}, "reference"),
        ({"split": "all"}, "split"),
    ]:
        with pytest.raises(OptionError) as err:
            api.evaluate(workspace=workspace, **kwargs)
        assert err.value.key == key and "--" not in str(err.value)
    with pytest.raises(OptionError) as err:
        api.baselines(workspace=workspace, fractions=(0.5, 0.5))
    assert err.value.key == "fractions"
    with pytest.raises(OptionError) as err:
        api.baselines(workspace=workspace, fractions="a,b,c")
    assert err.value.key == "fractions"
    with pytest.raises(OptionError):
        api.baselines(workspace=workspace, every=0)


def test_baselines_refuse_an_empty_test_split_by_name(workspace: Path):
    with pytest.raises(OptionError, match="leave the test split empty") as err:
        api.baselines(workspace=workspace, fractions="0.5,0.5,0")
    assert err.value.key == "fractions"


def test_unfinished_runs_are_left_out_unless_asked_for(tmp_path: Path):
    from sgpred.errors import UsageError
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import Callbacks, train

    class Interrupt(Exception):
        pass

    def stop(row):
        raise Interrupt

    make_graphs_folder(tmp_path / "graphs", scenes=6, frames=30, dataset="interaction")
    train(TrainConfig(epochs=1, threads=1), tmp_path / "graphs", tmp_path / "runs")
    with pytest.raises(Interrupt):  # one epoch of at most 3, then interrupted
        cut = TrainConfig(epochs=3, threads=1, name="cut")
        train(cut, tmp_path / "graphs", tmp_path / "runs", callbacks=Callbacks(on_epoch=stop))
    result = api.evaluate(workspace=tmp_path)
    assert [r["model"] for r in result.info["rows"]] == ["Single Step", "Mean", "Mean (train)", "Zero"]
    (note,) = [n for n in result.warnings if n.startswith("cut ")]
    assert "unfinished (epoch 1 of at most 3)" in note and "--include-unfinished" in note
    with pytest.raises(UsageError, match="unfinished"):
        api.evaluate(["cut"], workspace=tmp_path)
    both = api.evaluate(workspace=tmp_path, include_unfinished=True)
    rows = both.info["rows"]
    assert [(r["model"], r["run"]) for r in rows[:2]] == [
        ("Single Step", "single"),
        ("Single Step (unfinished)", "cut"),
    ]


def test_report_to_standard_output_writes_no_file(workspace: Path, tmp_path: Path, monkeypatch):
    from sgpred.evaluation.stage import EvalOptions

    monkeypatch.chdir(tmp_path)
    result = api.evaluate(workspace=workspace, report="csv", out="-")
    assert result.info["stdout"] and result.info["report_path"] is None
    assert result.info["text"].startswith("model,dataset,group")
    assert list(tmp_path.iterdir()) == []
    assert EvalOptions().device == "auto"  # as train's --device
    with pytest.raises(OptionError) as err:
        api.evaluate(workspace=workspace, device="gpu")
    assert err.value.key == "device"


def test_time_split_baselines_are_stored_apart(tmp_path: Path):
    from sgpred.synth.graphs import make_graphs_folder

    make_graphs_folder(tmp_path / "graphs", scenes=1, frames=200, dataset="interaction")
    result = api.baselines(workspace=tmp_path, split_by="time")
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "baseline-mean-interaction-time",
        "baseline-mean-train-interaction-time",
        "baseline-zero-interaction-time",
    ]
    (entry,) = result.info["sets"]
    assert entry.selection.source == "time split" and entry.counts["test_nodes"] > 0
    split = json.loads((tmp_path / "runs" / "baseline-zero-interaction-time" / "split.json").read_text())
    assert all(len(v) == 1 and v[0].startswith("scene00@") for v in split.values())
    run = api.train(workspace=tmp_path, epochs=1, threads=1, split_by="time")
    assert run.status == "done"
    report = api.evaluate(workspace=tmp_path)
    assert report.warnings == ()  # the run's blocks are the stored baselines' blocks
    assert [r["model"] for r in report.info["rows"]][0] == "Single Step"
