"""Runs that differ only in their seed: one row of mean ± std in every report format, the per-seed rows
still there (``per_seed``; JSON both), and reports without seed siblings exactly as before."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgpred.evaluation.report import (
    build_rows,
    format_csv,
    format_json,
    format_markdown,
    format_table,
    rows_as_dicts,
)
from sgpred.evaluation.run_results import RunResult, seed_siblings

REFS = {"zero": {"interaction": 0.0}, "mean-train": {"interaction": 0.25}, "mean": {"interaction": 0.75}}
Y = np.array([1.0, -1.0, 2.0, 1.0])


def _preds(pred) -> pd.DataFrame:
    n = len(Y)
    return pd.DataFrame(
        {
            "dataset": "interaction",
            "scene": "s5",
            "frame": list(range(1, n + 1)),
            "track_id": [str(i) for i in range(n)],
            "agent_type": ["car"] * n,
            "is_ego": [False] * n,
            "pred": np.asarray(pred, dtype=float),
            "label": Y,
        }
    )


def _config(seed: int, name: str, **train) -> dict:
    """A config.json as train writes it (what matters here: train's fields and the graphs)."""
    body = {"model": "single", "seq": 1, "lr": 1e-3, "epochs": 200, "seed": seed, "name": name, "threads": 0}
    return {"train": {**body, **train}, "graphs": {"fingerprint": "g1"}}


def _model(run: str, offset: float, seed: int, model: str = "Single Step", **train) -> RunResult:
    config = _config(seed, run, **train)
    return RunResult(run, model, "model", _preds(Y + offset), refs=REFS, config=config)


def _baselines() -> list[RunResult]:
    return [
        RunResult(f"baseline-{k}-interaction", name, "baseline", _preds([c] * 4), 0.0, k, REFS[k])
        for k, name, c in (
            ("zero", "Zero", 0.0),
            ("mean", "Mean", 0.75),
            ("mean-train", "Mean (train)", 0.25),
        )
    ]


def _three_seeds() -> list[RunResult]:
    # the seeds' runs differ in their thread counts too: a field that does not change what is learned
    return [_model(f"single-seed{k}", 0.5 + 0.1 * k, k, threads=k + 1) for k in range(3)]


def test_runs_that_differ_only_in_seed_are_one_row_of_mean_and_std():
    rows = build_rows([*_three_seeds(), *_baselines()])
    assert [r.model for r in rows] == ["Single Step", "Mean", "Mean (train)", "Zero"]
    row = rows[0]
    l1, mse = np.array([0.5, 0.6, 0.7]), np.array([0.5, 0.6, 0.7]) ** 2
    assert row.aggregated and row.seeds == (0, 1, 2) and row.run == "single" and row.n == 4
    assert row.l1 == pytest.approx(l1.mean()) and row.std["l1"] == pytest.approx(l1.std(ddof=1))
    assert row.mse == pytest.approx(mse.mean()) and row.std["mse"] == pytest.approx(mse.std(ddof=1))
    assert row.fde3 == pytest.approx(l1.mean() * 4.5) and row.std["fde3"] == pytest.approx(0.45)
    impr = (1.125 - l1) / 1.125 * 100  # against Mean (train), L1 1.125 on these labels
    assert row.l1_improvement_pct == pytest.approx(impr.mean())
    assert row.std["l1_improvement_pct"] == pytest.approx(impr.std(ddof=1))
    per_seed = build_rows([*_three_seeds(), *_baselines()], seeds=False)
    assert [r.model for r in row.seed_rows] == [r.model for r in per_seed[:3]]
    assert [r.model for r in per_seed[:3]] == [f"Single Step [single-seed{k}]" for k in range(3)]
    assert [r.l1 for r in row.seed_rows] == pytest.approx([0.5, 0.6, 0.7])


def test_every_format_shows_the_spread_and_the_per_seed_rows_on_request():
    rows = build_rows([*_three_seeds(), *_baselines()])
    table = format_table(rows)
    line = next(x for x in table.splitlines() if x.startswith("Single Step "))
    assert "0.600 ± 0.100" in line and "2.700 ± 0.450" in line and line.split()[-1] == "3"
    assert "+46.7% ± 8.9" in line and table.splitlines()[1].split()[-1] == "seeds"
    assert "single-seed1" not in table and "mean ± standard deviation over the seeds" in table
    per_seed = format_table(rows, per_seed=True)
    lines = per_seed.splitlines()
    at = next(i for i, x in enumerate(lines) if x.startswith("Single Step "))
    assert [x.split("]")[0] for x in lines[at + 1 : at + 4]] == [
        f"Single Step [single-seed{k}" for k in range(3)
    ]
    assert "0.600" in lines[at + 2] and "±" not in lines[at + 2]
    markdown = format_markdown(rows)
    assert "| Single Step | INTERACTION | all | 0.600 ± 0.100 |" in markdown and "| seeds |" in markdown
    assert "single-seed2" in format_markdown(rows, per_seed=True) and "single-seed2" not in markdown
    parsed = list(csv.DictReader(io.StringIO(format_csv(rows))))
    assert len(parsed) == 4 and parsed[0]["seeds"] == "0 1 2" and parsed[1]["seeds"] == ""
    assert float(parsed[0]["l1_std"]) == pytest.approx(0.1) and parsed[0]["seed_runs"].split() == [
        "single-seed0",
        "single-seed1",
        "single-seed2",
    ]
    assert len(list(csv.DictReader(io.StringIO(format_csv(rows, per_seed=True))))) == 7
    body = json.loads(format_json(rows))
    assert body["rows"][0]["seeds"] == [0, 1, 2] and body["rows"][0]["l1_std"] == pytest.approx(0.1)
    assert [r["run"] for r in body["per_seed_rows"]][:3] == [f"single-seed{k}" for k in range(3)]
    assert body["per_seed_rows"] == rows_as_dicts(build_rows([*_three_seeds(), *_baselines()], seeds=False))


def test_runs_without_seed_siblings_report_exactly_as_before():
    other_lr = [_model("single-seed0", 0.5, 0), _model("single-lr", 0.6, 1, lr=3e-4)]  # not only the seed
    other_graphs = [_model("a", 0.5, 0), _model("b", 0.6, 1)]
    other_graphs[1].config["graphs"]["fingerprint"] = "g2"
    one_seed = [_model("x", 0.5, 0), _model("y", 0.6, 0)]  # same seed: no spread to show
    no_config = [RunResult("s0", "Single Step", "model", _preds(Y + 0.5), refs=REFS) for _ in range(2)]
    for results in (other_lr, other_graphs, one_seed, no_config, _three_seeds()[:1]):
        grouped = build_rows([*results, *_baselines()])
        plain = build_rows([*results, *_baselines()], seeds=False)
        assert grouped == plain and not any(r.aggregated for r in grouped)
        for fmt in (format_table, format_markdown, format_csv, format_json):
            assert fmt(grouped) == fmt(plain)
            assert "seeds" not in fmt(grouped) and "±" not in fmt(grouped)


def test_an_older_run_with_a_repeated_seed_stays_beside_the_seed_group():
    results = [_model("single", 0.4, 0), *_three_seeds()]  # "single" (seed 0) trained before the sweep
    siblings = seed_siblings(results)
    assert sorted(siblings) == ["single-seed0", "single-seed1", "single-seed2"]
    rows = build_rows([*results, *_baselines()])
    assert [r.model for r in rows[:2]] == ["Single Step [single]", "Single Step [single]"]  # lone, group
    assert [r.aggregated for r in rows[:2]] == [False, True] and rows[1].seeds == (0, 1, 2)
    # two groups of one model name: each its own row, told apart by the runs' stem
    every = [_model(f"single-every10-seed{k}", 0.3 + 0.1 * k, k, every=10) for k in range(2)]
    rows = build_rows([*_three_seeds(), *every, *_baselines()])
    assert [r.model for r in rows[:2]] == ["Single Step [single-every10]", "Single Step [single]"]
    assert [len(r.seeds) for r in rows[:2]] == [2, 3]


def _baseline_set(label: str, shift: float) -> list[RunResult]:
    """The three baselines of one set (``label``: "interaction", or "fit for <run>")."""
    consts = {k: {"interaction": c + shift} for k, c in (("zero", 0.0), ("mean", 0.75), ("mean-train", 0.25))}
    return [
        RunResult(
            label,
            name,
            "baseline",
            _preds([consts[k]["interaction"]] * 4),
            0.0,
            k,
            consts[k],
            set_label=label,
        )
        for k, name in (("zero", "Zero"), ("mean", "Mean"), ("mean-train", "Mean (train)"))
    ]


def test_the_baselines_of_each_seed_are_one_row_per_baseline_too():
    # a seeded split: each seed's runs were scored against their own set (stored for seed 0, fit for 1, 2)
    labels = ["interaction", "fit for single-seed1", "fit for single-seed2"]
    models = _three_seeds()
    for model, label in zip(models, labels, strict=True):
        model.set_label = label
    results = [*models, *(b for k, label in enumerate(labels) for b in _baseline_set(label, 0.1 * k))]
    rows = build_rows(results)
    assert [r.model for r in rows] == ["Single Step", "Mean", "Mean (train)", "Zero"]
    zero = rows[3]
    assert zero.run == "seeds of single" and zero.seeds == (0, 1, 2) and zero.peeks is False
    per_set = {r.run: r.l1 for r in build_rows(results, seeds=False) if r.model.startswith("Zero")}
    assert zero.l1 == pytest.approx(np.mean(list(per_set.values())))
    assert zero.std["l1"] == pytest.approx(np.std(list(per_set.values()), ddof=1))
    assert rows[1].peeks and format_table(rows).splitlines()[4].startswith("Mean*")
    assert [r.run for r in zero.seed_rows] == labels
    # a lone run scored against the stored set keeps that set in the table beside the seeds' row
    lone = _model("recurrent5", 0.3, 0, model="Recurrent5", seq=5)
    lone.set_label = "interaction"
    rows = build_rows([*results, lone])
    zeros = sorted(r.model for r in rows if r.model.startswith("Zero"))
    assert zeros == ["Zero [interaction]", "Zero [seeds of single]"]


def test_eval_groups_the_runs_of_a_seed_sweep(tmp_path: Path, sgpred_cli, monkeypatch):
    from sgpred import api
    from sgpred.synth.graphs import make_graphs_folder

    graphs = make_graphs_folder(tmp_path / "graphs", scenes=5, frames=40, seed=3)
    api.train(
        workspace=tmp_path, graphs=graphs, seeds=[0, 1], epochs=1, batch_size=16, threads=1, device="cpu"
    )
    report = api.evaluate(workspace=tmp_path, report="json", out="-", device="cpu")
    body = json.loads(report.info["text"])
    models = [r for r in body["rows"] if not r["model"].startswith(("Zero", "Mean"))]
    assert len(models) == 1 and models[0]["seeds"] == [0, 1] and models[0]["run"] == "single-bs16"
    assert models[0]["seed_runs"] == ["single-bs16-seed0", "single-bs16-seed1"]
    per_seed = [r for r in body["per_seed_rows"] if r["run"].startswith("single-bs16-seed")]
    assert models[0]["l1"] == pytest.approx(np.mean([r["l1"] for r in per_seed]))
    assert "±" in report.info["table"] and "Single Step [single-bs16-seed1]" not in report.info["table"]
    zero = [r for r in body["rows"] if r["model"].startswith("Zero")]  # each seed's own split and baselines
    assert len(zero) == 1 and zero[0]["run"] == "seeds of single-bs16" and zero[0]["seeds"] == [0, 1]
    shown = api.evaluate(workspace=tmp_path, per_seed=True, device="cpu")
    assert "Single Step [single-bs16-seed1]" in shown.info["table"]
    monkeypatch.setenv("COLUMNS", "250")
    code, out, err = sgpred_cli("-w", tmp_path, "eval", "--device", "cpu", "--per-seed")
    assert code == 0, err
    lines = [line for line in out.splitlines() if line.startswith("Single Step")]
    assert len(lines) == 3 and "±" in lines[0] and lines[2].startswith("Single Step [single-bs16-seed1]")
