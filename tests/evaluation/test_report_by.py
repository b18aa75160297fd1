"""eval --by type | location | scene: rows per group with their scene-bootstrap intervals in every report,
where a location comes from (sgpred.evaluation.locations), the few-scenes caveat on intervals, and the
note on other data naming its locations."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgpred.evaluation.ablation import format_text as format_ablation
from sgpred.evaluation.locations import add_locations, index_locations, location_from_scene_id
from sgpred.evaluation.other_data import summarise
from sgpred.evaluation.report import (
    build_rows,
    format_csv,
    format_json,
    format_markdown,
    format_table,
    interval_warning,
)
from sgpred.evaluation.run_results import RunResult
from sgpred.evaluation.targets import format_horizons
from sgpred.evaluation.uncertainty import FEW_MARK, FEW_SCENES, l1_interval

REFS = {"zero": {"interaction": 0.0}, "mean-train": {"interaction": 0.25}}
SCENES = {"DR_A": 4, "DR_B": 12}  # DR_A: fewer than FEW_SCENES scenes, DR_B: enough


@pytest.mark.parametrize(
    ("scene", "location"),
    [
        ("DR_USA_Roundabout_FT_012", "DR_USA_Roundabout_FT"),
        ("DR_CHN_Merging_ZS0_val_case7", "DR_CHN_Merging_ZS0"),
        ("pandaset_001", "pandaset"),
        ("0b86f508-b2e9-4b8a-9a4e-25b8b9ad2e3f", "0b86f508-b2e9-4b8a-9a4e-25b8b9ad2e3f"),
    ],
    ids=["interaction-recording", "interaction-v12-case", "pandaset", "argoverse2-uuid"],
)
def test_a_scene_id_names_its_location(scene: str, location: str):
    assert location_from_scene_id(scene) == location


def test_the_graphs_index_location_wins_over_the_scene_id():
    index = pd.DataFrame(
        {
            "scene": ["uuid-1", "uuid-1", "uuid-2", "pandaset_001"],
            "location": ["PIT", "PIT", "MIA", ""],  # Argoverse 2 cities; PandaSet records none
        }
    )
    known = index_locations(index)
    assert known == {"uuid-1": "PIT", "uuid-2": "MIA", "pandaset_001": "pandaset"}
    preds = pd.DataFrame({"scene": ["uuid-2", "uuid-1", "DR_X_003"]})
    add_locations(preds, known)
    assert preds["location"].tolist() == ["MIA", "PIT", "DR_X"]
    assert index_locations(index.drop(columns="location")) == {s: s for s in ("uuid-1", "uuid-2")} | {
        "pandaset_001": "pandaset"
    }


def _preds(offset: float, seed: int = 0) -> pd.DataFrame:
    """Scenes of 30 nodes at two locations (SCENES), the model's error differing per scene."""
    rng = np.random.default_rng(seed)
    names = [f"{loc}_{k:03d}" for loc, count in SCENES.items() for k in range(count)]
    scene = np.repeat(np.arange(len(names)), 30)
    n = len(scene)
    label = rng.normal(0, 1, n)
    return pd.DataFrame(
        {
            "dataset": "interaction",
            "scene": np.asarray(names)[scene],
            "frame": np.tile(np.arange(30), len(names)),
            "track_id": [str(i) for i in range(n)],
            "agent_type": np.where(np.arange(n) % 3 == 0, "pedestrian", "car"),
            "is_ego": np.arange(n) % 30 == 0,
            "pred": label + offset + rng.normal(0, 0.4, len(names))[scene] + rng.normal(0, 0.2, n),
            "label": label,
        }
    )


def _results() -> list[RunResult]:
    config = {"train": {"model": "single", "seq": 1, "seed": 0, "name": "single"}, "graphs": {}}
    model = RunResult("single", "Single Step", "model", _preds(0.3), refs=REFS, config=config)
    zero = RunResult("baseline-zero-interaction", "Zero", "baseline", _preds(0.0).assign(pred=0.0))
    zero.baseline, zero.constant = "zero", REFS["zero"]
    return [model, zero]


def _groups_of(preds: pd.DataFrame) -> dict[str, np.ndarray]:
    scenes = preds["scene"].to_numpy()
    out = {"all": np.ones(len(preds), bool)}
    out |= {f"location:{loc}": np.char.startswith(scenes.astype(str), loc) for loc in SCENES}
    return out | {f"scene:{s}": scenes == s for s in sorted(set(scenes))}


def test_rows_per_location_and_per_scene_with_their_own_intervals():
    results = _results()
    rows = build_rows(results, by=["location", "scene"], bootstrap=200)
    preds = results[0].preds
    masks = _groups_of(preds)
    model_rows = [r for r in rows if r.model == "Single Step"]
    assert [r.group for r in model_rows] == list(masks)
    label = preds["label"].to_numpy()
    best = {  # the better of Zero and Mean (train) on the group's nodes
        g: min(float(np.abs(label[m]).mean()), float(np.abs(0.25 - label[m]).mean()))
        for g, m in masks.items()
    }
    for row in model_rows:
        part = preds[masks[row.group]]
        assert row.n == len(part)
        assert row.l1 == pytest.approx(float(np.abs(part["pred"] - part["label"]).mean()))
        assert row.l1_ci == l1_interval([part], n=200)  # the scene bootstrap over the group's scenes
        assert row.l1_improvement_pct == pytest.approx((best[row.group] - row.l1) / best[row.group] * 100)
    by_group = {r.group: r for r in model_rows}
    assert by_group["location:DR_A"].l1_ci.scenes == 4 and by_group["location:DR_B"].l1_ci.scenes == 12
    assert by_group["scene:DR_A_000"].l1_ci.degenerate  # one scene: "1 scene", no interval


def test_by_type_is_by_type():
    results = _results()
    assert build_rows(results, by_type=True, bootstrap=50) == build_rows(results, by=["type"], bootstrap=50)


def test_every_table_format_has_the_location_rows():
    rows = build_rows(_results(), by=["location"], bootstrap=100)
    assert "location:DR_B" in format_table(rows) and "Group" in format_table(rows).splitlines()[1]
    assert "| Single Step | INTERACTION | location:DR_A |" in format_markdown(rows)
    table = list(csv.DictReader(io.StringIO(format_csv(rows))))
    assert [r["group"] for r in table if r["model"] == "Single Step"] == [
        "all",
        "location:DR_A",
        "location:DR_B",
    ]
    body = json.loads(format_json(rows))
    located = [r for r in body["rows"] if r["group"] == "location:DR_B"]
    assert located and all(r["ci_scenes"] == 12 and r["l1_ci_lo"] < r["l1"] < r["l1_ci_hi"] for r in located)


def test_the_ablation_and_horizons_reports_have_a_table_or_rows_per_location():
    results = _results()
    rows = build_rows(results, by=["location"], bootstrap=100)
    text = format_ablation(rows, results=results)
    assert (
        "Single Step, INTERACTION [location:DR_A]" in text
        and "Baselines, INTERACTION [location:DR_B]" in text
    )
    horizons = format_horizons(results=results, by=("location",), bootstrap=100)
    assert "| Model | Group | Target |" in horizons
    assert "| location:DR_A | a@1s |" in horizons and "| location:DR_B | a@1s |" in horizons


# ------------------------------------------------------------------------------------ few scenes caveat


def test_an_interval_over_few_scenes_is_marked_in_every_format():
    rows = build_rows(_results(), by=["location"], bootstrap=100)
    few = next(r for r in rows if r.model == "Single Step" and r.group == "location:DR_A")
    enough = next(r for r in rows if r.model == "Single Step" and r.group == "location:DR_B")
    assert few.l1_ci.few_scenes and not enough.l1_ci.few_scenes and FEW_SCENES == 10
    table = format_table(rows)
    assert [line for line in table.splitlines() if "location:DR_A" in line][0].count(FEW_MARK) == 1
    assert FEW_MARK not in [line for line in table.splitlines() if "location:DR_B" in line][0]
    assert f"{FEW_MARK} from only 4 test scenes (fewer than 10)" in table
    assert f"{FEW_MARK} from only 4 test scenes" in format_markdown(rows)
    csv_rows = {(r["model"], r["group"]): r for r in csv.DictReader(io.StringIO(format_csv(rows)))}
    assert csv_rows[("Single Step", "location:DR_A")]["ci_few_scenes"] == "True"
    assert csv_rows[("Single Step", "location:DR_B")]["ci_few_scenes"] == "False"
    body = json.loads(format_json(rows))
    assert body["interval"]["few_scenes"] == 10 and "fewer than 10" in body["interval"]["few_scenes_note"]
    assert FEW_MARK in format_ablation(rows, results=_results())
    assert "fewer than 10 test scenes (as few as 4)" in (interval_warning(rows) or "")


def test_no_caveat_with_enough_scenes():
    rows = build_rows(_results(), bootstrap=100)  # 16 scenes
    assert FEW_MARK not in format_table(rows) and interval_warning(rows) is None
    assert json.loads(format_json(rows))["interval"]["few_scenes_note"] is None


# ------------------------------------------------------------------------------ the note on other data


@pytest.mark.parametrize(
    ("locations", "expected"),
    [
        (4, "4 scenes (L0, L1, L2, L3)"),
        (5, "5 scenes (L0, L1, L2, L3, L4)"),  # not "+1 more": the fifth is named
        (6, "6 scenes (L0, L1, L2, L3, +2 more)"),
    ],
    ids=["four", "five-all-named", "six-two-elided"],
)
def test_the_note_names_a_fifth_location_instead_of_one_more(locations: int, expected: str):
    assert summarise([f"L{k}_000" for k in range(locations)]) == expected


# ------------------------------------------------------------------------------------- eval end to end


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Generated graphs whose index names two locations, and a one-epoch Single Step run."""
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    ws = tmp_path_factory.mktemp("ws")
    locations = {f"scene{k:02d}": "north" if k % 2 else "south" for k in range(20)}
    make_graphs_folder(ws / "graphs", scenes=20, frames=12, dataset="interaction", locations=locations)
    train(TrainConfig(epochs=1, threads=1), ws / "graphs", ws / "runs")
    return ws


def test_eval_by_location_and_the_by_type_alias(workspace: Path, sgpred_cli):
    code, out, err = sgpred_cli("-w", workspace, "eval", "--by", "location", "--report", "json", "--out", "-")
    assert code == 0, err
    body = json.loads(out)
    groups = {r["group"] for r in body["rows"] if r["model"] == "Single Step"}
    assert {"location:north", "location:south"} <= groups and "all" in groups
    code, out, err = sgpred_cli("-w", workspace, "--json", "eval", "--by-type", "--by", "scene")
    assert code == 0, err
    result = json.loads(out)
    groups = {r["group"] for r in result["info"]["rows"]}
    assert "type:car" in groups and any(g.startswith("scene:scene") for g in groups)
    code, _, err = sgpred_cli("-w", workspace, "eval", "--by", "city")
    assert code == 2 and err.strip() == "error: --by must be one of type, location, scene, not 'city'"


def test_eval_warns_of_intervals_over_few_scenes(workspace: Path, sgpred_cli):
    code, out, err = sgpred_cli("-w", workspace, "--json", "eval", "--by", "location")
    assert code == 0, err
    result = json.loads(out)
    test_scenes = len(json.loads((workspace / "runs" / "single" / "split.json").read_text())["test"])
    assert 2 <= test_scenes < FEW_SCENES  # 15% of 20 scenes
    assert any(f"fewer than {FEW_SCENES} test scenes" in w for w in result["warnings"]), result["warnings"]
    assert FEW_MARK in result["info"]["table"]


def test_the_lateral_report_has_rows_per_location(monkeypatch):
    """lateral_rows per group: each group's metrics are those of its nodes alone (the futures come from
    graphs built with --lateral; here made up, one recorded step per 100 ms)."""
    from sgpred.evaluation import targets

    model = _results()[0]
    n = len(model.preds)
    rng = np.random.default_rng(1)
    fut = targets.Futures(
        speed=rng.uniform(0, 10, n), future=rng.normal(0, 1, (n, 10, 2)), future_mask=np.ones((n, 10), bool),
        labels={"label:a_lon@1s": rng.normal(0, 1, n), "label:a_lat@1s": rng.normal(0, 1, n)}, period_ms=100.0,
    )  # fmt: skip
    monkeypatch.setattr(targets, "_graphs_of", lambda r, graphs: ("graphs", 100.0))
    monkeypatch.setattr(targets.FutureTables, "align", lambda self, graphs, preds, period: fut)
    plain = targets.lateral_rows([model], boot=targets.Resampling(0))
    grouped = targets.lateral_rows([model], boot=targets.Resampling(0), by=("location",))
    assert [row[1] for row in grouped] == [
        "all",
        "all",
        "location:DR_A",
        "location:DR_A",
        "location:DR_B",
        "location:DR_B",
    ]
    assert [row[:1] + row[2:] for row in grouped[:2]] == plain  # "all": the rows without --by
    in_a = model.preds["scene"].str.startswith("DR_A").to_numpy()
    lon = model.preds["pred"].to_numpy()
    alone = targets.lateral_metrics(model.preds[in_a].reset_index(drop=True), targets.Futures(
        fut.speed[in_a], fut.future[in_a], fut.future_mask[in_a], {k: v[in_a] for k, v in fut.labels.items()}, 100.0,
    ), 1.0, lon[in_a], np.zeros(in_a.sum()))  # fmt: skip
    assert grouped[2][3] == f"{alone['l1_lon']:.3f}" and grouped[2][-2] == str(int(in_a.sum()))
    text = targets.format_lateral(results=[model], by=("location",), bootstrap=50)
    assert "| Model | Group | h (s) |" in text and f"{FEW_MARK} from only 4 test scenes" in text


def test_seed_siblings_by_location_average_their_seeds_per_location():
    def seed_run(k: int) -> RunResult:
        config = {"train": {"model": "single", "seq": 1, "seed": k, "name": f"single-seed{k}"}, "graphs": {}}
        return RunResult(
            f"single-seed{k}", "Single Step", "model", _preds(0.3 + 0.1 * k, k), refs=REFS, config=config
        )

    runs = [seed_run(0), seed_run(1)]
    rows = build_rows(runs, by=["location"], bootstrap=50)
    located = {r.group: r for r in rows}
    assert set(located) == {"all", "location:DR_A", "location:DR_B"}
    row = located["location:DR_B"]
    assert row.seeds == (0, 1)
    singles = [build_rows([r], by=["location"])[2].l1 for r in runs]
    assert row.l1 == pytest.approx(np.mean(singles))
