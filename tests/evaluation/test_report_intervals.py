"""The L1 interval over test scenes in every report format (``build_rows(bootstrap=B)``, eval's
``--bootstrap`` / ``--ci``): per row, per seed group, per type; off, the reports exactly as before."""

from __future__ import annotations

import csv
import io
import json
import sys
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
from sgpred.evaluation.run_results import RunResult
from sgpred.evaluation.uncertainty import l1_interval

sys.path.insert(0, str(Path(__file__).parent))
from test_report import GOLDEN, _results  # noqa: E402  (the one-scene reports of test_report)

REFS = {"zero": {"interaction": 0.0}, "mean-train": {"interaction": 0.25}, "mean": {"interaction": 0.75}}
SCENES = 8


def _preds(offset: float, seed: int = 0) -> pd.DataFrame:
    """SCENES scenes of 30 nodes (two types, an ego); the model's error differs per scene."""
    rng = np.random.default_rng(seed)
    n = SCENES * 30
    scene = np.repeat(np.arange(SCENES), 30)
    label = rng.normal(0, 1, n)
    return pd.DataFrame(
        {
            "dataset": "interaction",
            "scene": [f"s{s}" for s in scene],
            "frame": np.tile(np.arange(30), SCENES),
            "track_id": [str(i) for i in range(n)],
            "agent_type": np.where(np.arange(n) % 3 == 0, "pedestrian", "car"),
            "is_ego": np.arange(n) % 30 == 0,
            "pred": label + offset + rng.normal(0, 0.4, SCENES)[scene] + rng.normal(0, 0.2, n),
            "label": label,
        }
    )


def _config(seed: int) -> dict:
    train = {"model": "single", "seq": 1, "lr": 1e-3, "seed": seed, "name": f"single-seed{seed}"}
    return {"train": train, "graphs": {"fingerprint": "g1"}}


def _results_many(seeds: int = 1) -> list[RunResult]:
    base = _preds(0.0).assign(pred=0.0)
    models = [
        RunResult(
            f"single-seed{k}", "Single Step", "model", _preds(0.3 + 0.1 * k, k), refs=REFS, config=_config(k)
        )
        for k in range(seeds)
    ]
    return [
        *models,
        RunResult("baseline-zero-interaction", "Zero", "baseline", base, 0.0, "zero", REFS["zero"]),
    ]


def test_every_row_gets_its_interval_over_the_test_scenes():
    results = _results_many()
    rows = build_rows(results, bootstrap=300)
    for row, r in zip(rows, results, strict=True):
        assert row.l1_ci is not None and row.l1_ci.scenes == SCENES and row.l1_ci.resamples == 300
        assert row.l1_ci == l1_interval([r.preds], n=300)
        assert row.l1_ci.lo < row.l1 < row.l1_ci.hi
    text = format_table(rows)
    header = text.splitlines()[1]
    assert header.split()[:5] == ["Model", "Dataset", "L1", "L1", "95%"]
    cell = f"[{rows[0].l1_ci.lo:.3f}, {rows[0].l1_ci.hi:.3f}]"
    assert cell in text.splitlines()[3]
    assert "percentile bootstrap over the test scenes" in text and "B = 300" in text


def test_the_level_is_the_one_asked():
    rows95, rows80 = (build_rows(_results_many(), bootstrap=300, level=lv) for lv in (0.95, 0.8))
    ci95, ci80 = rows95[0].l1_ci, rows80[0].l1_ci
    assert ci95 is not None and ci80 is not None
    assert ci95.lo < ci80.lo < ci80.hi < ci95.hi
    assert "L1 80% CI" in format_table(rows80) and "L1 80% CI" in format_markdown(rows80)


def test_markdown_csv_json_carry_the_interval():
    rows = build_rows(_results_many(), bootstrap=200)
    ci = rows[0].l1_ci
    assert ci is not None
    md = format_markdown(rows)
    assert "| L1 | L1 95% CI | MSE |" in md and f"[{ci.lo:.3f}, {ci.hi:.3f}]" in md and "B = 200" in md
    first = next(csv.DictReader(io.StringIO(format_csv(rows))))
    assert float(first["l1_ci_lo"]) == ci.lo and float(first["l1_ci_hi"]) == ci.hi
    assert (
        first["ci_level"] == "0.95" and first["ci_resamples"] == "200" and first["ci_scenes"] == str(SCENES)
    )
    body = json.loads(format_json(rows))
    assert body["interval"]["resamples"] == 200 and "scenes" in body["interval"]["note"]
    assert body["rows"][0]["l1_ci_lo"] == ci.lo and body["rows"] == rows_as_dicts(rows)


def test_a_seed_group_row_resamples_its_seeds_together():
    results = _results_many(seeds=3)
    rows = build_rows(results, bootstrap=400)
    group = rows[0]
    assert group.seeds == (0, 1, 2) and group.l1_ci is not None
    assert group.l1_ci == l1_interval([r.preds for r in results[:3]], n=400)
    assert group.l1_ci != l1_interval([results[0].preds], n=400)
    for seed_row, r in zip(group.seed_rows, results[:3], strict=True):
        assert seed_row.l1_ci == l1_interval([r.preds], n=400)
    table = format_table(rows, per_seed=True)
    for row in (group, *group.seed_rows):
        assert row.l1_ci is not None and f"[{row.l1_ci.lo:.3f}, {row.l1_ci.hi:.3f}]" in table
    per_seed = json.loads(format_json(rows))["per_seed_rows"]
    assert [r["l1_ci_lo"] for r in per_seed[:3]] == [s.l1_ci.lo for s in group.seed_rows]


def test_the_rows_by_type_use_their_group_s_nodes():
    results = _results_many()
    rows = build_rows(results, bootstrap=200, by_type=True)
    preds = results[0].preds
    masks = {
        "all": np.ones(len(preds), bool),
        "type:car": preds["agent_type"].to_numpy() == "car",
        "type:pedestrian": preds["agent_type"].to_numpy() == "pedestrian",
        "ego": preds["is_ego"].to_numpy(),
        "others": ~preds["is_ego"].to_numpy(),
    }
    model_rows = [r for r in rows if r.model == "Single Step"]
    assert [r.group for r in model_rows] == list(masks)
    for row in model_rows:
        assert row.l1_ci == l1_interval([preds[masks[row.group]]], n=200)
    assert "L1 95% CI" in format_table(rows, by_type=True)


def test_one_scene_says_so():
    rows = build_rows(_results(), bootstrap=100)
    assert all(r.l1_ci is not None and r.l1_ci.degenerate for r in rows)
    assert format_table(rows).splitlines()[3].split()[4:6] == ["1", "scene"]
    assert json.loads(format_json(rows))["rows"][0]["l1_ci_lo"] is None


def test_bootstrap_off_gives_the_reports_of_before():
    rows = build_rows(_results(), bootstrap=0)
    assert all(r.l1_ci is None for r in rows)
    assert format_table(rows) == GOLDEN
    assert format_markdown(rows) == format_markdown(build_rows(_results()))
    assert "CI" not in format_markdown(rows) and "bootstrap" not in format_markdown(rows)
    assert "l1_ci" not in format_csv(rows).splitlines()[0]
    body = json.loads(format_json(rows))
    assert "interval" not in body and "l1_ci_lo" not in body["rows"][0]
    assert "CI" not in format_table(build_rows(_results_many(seeds=2)), per_seed=True)


# ------------------------------------------------------------------------------- eval --bootstrap / --ci


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Generated graphs (enough scenes for several test scenes) and a one-epoch Single Step run."""
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    ws = tmp_path_factory.mktemp("ws")
    make_graphs_folder(ws / "graphs", scenes=20, frames=12, dataset="interaction")
    train(TrainConfig(epochs=1, threads=1), ws / "graphs", ws / "runs")
    return ws


def test_eval_shows_the_interval_by_default_and_not_with_bootstrap_0(workspace: Path):
    from sgpred import api

    on = api.evaluate(workspace=workspace, device="cpu", report="json", out="-")
    body = json.loads(on.info["text"])
    assert body["interval"] == {**body["interval"], "level": 0.95, "resamples": 1000}
    assert all(r["ci_scenes"] >= 2 and r["l1_ci_lo"] <= r["l1"] <= r["l1_ci_hi"] for r in body["rows"])
    assert "L1 95% CI" in on.info["table"]
    off = api.evaluate(workspace=workspace, device="cpu", bootstrap=0)
    assert "CI" not in off.info["table"] and "l1_ci_lo" not in off.info["rows"][0]
    assert off.info["table"] == format_table(build_rows(off.info["evaluation"].results))
    few = api.evaluate(workspace=workspace, device="cpu", bootstrap=50, ci=0.5)
    assert few.info["rows"][0]["ci_resamples"] == 50 and few.info["rows"][0]["ci_level"] == 0.5
    assert few.info["rows"][0]["l1_ci_hi"] - few.info["rows"][0]["l1_ci_lo"] < (
        body["rows"][0]["l1_ci_hi"] - body["rows"][0]["l1_ci_lo"]
    )


def test_cli_bootstrap_and_ci(workspace: Path, sgpred_cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")
    code, out, err = sgpred_cli(
        "-w", workspace, "eval", "--device", "cpu", "--ci", "0.9", "--bootstrap", "200"
    )
    assert code == 0, err
    assert "L1 90% CI" in out and "B = 200" in out
    code, out, err = sgpred_cli("-w", workspace, "eval", "--device", "cpu", "--bootstrap", "0")
    assert code == 0, err
    assert "CI" not in out and "bootstrap" not in out


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--bootstrap", "-1"], "--bootstrap must be at least 0"),
        (["--ci", "1.5"], "--ci must be between 0 and 1"),
    ],
)
def test_cli_refuses_a_bad_bootstrap_or_level_in_one_line(tmp_path: Path, sgpred_cli, args, flag):
    code, _, err = sgpred_cli("-w", tmp_path, "eval", *args)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and flag in lines[0] and "Traceback" not in err
