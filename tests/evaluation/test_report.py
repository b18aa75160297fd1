import csv
import io
import json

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
from sgpred.evaluation.run_results import RunResult, display_model_name

REFS = {"zero": {"interaction": 0.0}, "mean-train": {"interaction": 0.25}, "mean": {"interaction": 0.75}}
Y = [1.0, -1.0, 2.0, 1.0]


def _preds(label, pred, types=None, ego=None, frames=None, tracks=None):
    n = len(label)
    return pd.DataFrame(
        {
            "dataset": "interaction",
            "scene": "s5",
            "frame": frames or list(range(1, n + 1)),
            "track_id": tracks or [str(i) for i in range(n)],
            "agent_type": types or ["car"] * n,
            "is_ego": ego or [False] * n,
            "pred": np.array(pred, dtype=float),
            "label": np.array(label, dtype=float),
        }
    )


def _results():
    def base(key, name, c):
        return RunResult(
            f"baseline-{key}-interaction", name, "baseline", _preds(Y, [c] * 4), 0.0, key, REFS[key]
        )

    single = _preds(
        Y, [0.5, -0.5, 1.0, 1.0], types=["car", "car", "pedestrian", "car"], ego=[True] + [False] * 3
    )
    rec = _preds([2.0, 1.0], [1.5, 1.5], frames=[3, 4], tracks=["2", "3"])  # a subset of the nodes
    return [  # deliberately out of order
        base("zero", "Zero", 0.0),
        RunResult("single", "Single Step", "model", single, refs=REFS),
        base("mean", "Mean", 0.75),
        RunResult("recurrent5", "Recurrent5", "model", rec, refs=REFS),
        base("mean-train", "Mean (train)", 0.25),
    ]


GOLDEN = """\
Table 1 (test split): improvement over the better of Zero and Mean (train), per metric, on each model's nodes
Model         Dataset         L1    MSE  FDE_3  L1 impr.  MSE impr.  vs            nodes
------------  -----------  -----  -----  -----  --------  ---------  ------------  -----
Single Step   INTERACTION  0.500  0.375  2.250    +55.6%     +73.9%  Mean (train)      4
Recurrent5    INTERACTION  0.500  0.250  2.250    +60.0%     +86.2%  Mean (train)      2
Mean*         INTERACTION  0.875  1.188  3.938                                         4
Mean (train)  INTERACTION  1.125  1.438  5.062                                         4
Zero          INTERACTION  1.250  1.750  5.625                                         4
* Mean uses the test labels' mean (as the paper does): it peeks at the answers and is never the reference.
"""


def test_table_layout_golden():
    # Hand values: Single Step errors .5 .5 1 0 -> L1 .5, MSE .375, FDE_3 = .5 * 9 / 2; Mean (train) 0.25 on
    # labels 1 -1 2 1 -> L1 1.125, MSE 1.4375 (better than Zero's 1.25 / 1.75): (1.125 - .5) / 1.125 = 55.6%.
    # Recurrent5 is compared on its own two nodes: Mean (train) L1 1.25 there -> 60%.
    assert format_table(build_rows(_results())) == GOLDEN


def test_improvement_reference_can_differ_per_metric():
    y = [0.0, 0.0, 0.0, 4.0]  # Zero: L1 1, MSE 4; constant 1: L1 1.5, MSE 3
    refs = {"zero": {"interaction": 0.0}, "mean-train": {"interaction": 1.0}}
    (row,) = build_rows([RunResult("m", "Single Step", "model", _preds(y, [0, 0, 0, 2]), refs=refs)])
    assert row.l1 == 0.5 and row.mse == 1.0
    assert row.l1_reference == "Zero" and row.l1_improvement_pct == pytest.approx(50.0)
    assert row.mse_reference == "Mean (train)" and row.mse_improvement_pct == pytest.approx(200 / 3)
    assert "Zero / Mean (train)" in format_table([row])
    forced = build_rows(
        [RunResult("m", "Single Step", "model", _preds(y, [0, 0, 0, 2]), refs=refs)], reference="zero"
    )
    assert forced[0].mse_reference == "Zero" and forced[0].mse_improvement_pct == pytest.approx(75.0)


def test_mean_of_test_labels_is_never_the_reference():
    # constant 0.75 (test mean) would beat Mean (train) 0.25 here; it must not be chosen
    rows = build_rows(_results())
    assert {r.l1_reference for r in rows if r.run in ("single", "recurrent5")} == {"Mean (train)"}
    assert [r.peeks for r in rows] == [False, False, True, False, False]


def test_by_type_rows():
    rows = build_rows(_results(), by_type=True)
    single = {r.group: r for r in rows if r.run == "single"}
    assert list(single) == ["all", "type:car", "type:pedestrian", "ego", "others"]
    assert single["type:car"].n == 3 and single["type:car"].l1 == pytest.approx(1 / 3)
    # ego node: label 1, pred 0.5; Mean (train) error 0.75 -> (0.75 - 0.5) / 0.75
    assert single["ego"].l1_improvement_pct == pytest.approx(100 / 3)
    assert "type:pedestrian" in format_table(rows)


def test_markdown_csv_json_hold_the_same_rows():
    rows = build_rows(_results())
    expected = rows_as_dicts(rows)
    from_json = json.loads(format_json(rows, meta={"graphs_per_s": 1.0}))
    assert from_json["rows"] == expected and from_json["graphs_per_s"] == 1.0
    from_csv = list(csv.DictReader(io.StringIO(format_csv(rows))))
    assert [r["model"] for r in from_csv] == [r["model"] for r in expected]
    for got, want in zip(from_csv, expected, strict=True):
        assert float(got["l1"]) == pytest.approx(want["l1"]) and int(got["n"]) == want["n"]
        assert (got["l1_improvement_pct"] == "") == (want["l1_improvement_pct"] is None)
    md = format_markdown(rows).splitlines()
    table = [line for line in md if line.startswith("| ") and not line.startswith("| ---")][1:]
    assert len(table) == len(rows)
    for line, want in zip(table, expected, strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0].rstrip("\\*") == want["model"] and cells[3] == f"{want['l1']:.3f}"


def test_duplicate_names_are_told_apart_by_run():
    a = RunResult("single", "Single Step", "model", _preds(Y, Y), refs=REFS)
    b = RunResult("single-seed1", "Single Step", "model", _preds(Y, Y), refs=REFS)
    assert [r.model for r in build_rows([a, b])] == ["Single Step [single]", "Single Step [single-seed1]"]


def test_paper_model_names():
    from sgpred.training.config import TrainConfig

    assert display_model_name(TrainConfig(model="single", seq=1, conv="nnconv", steps=1)) == "Single Step"
    assert display_model_name(TrainConfig(model="single", edge_data=False)) == "Single Step (no edge data)"
    assert display_model_name(TrainConfig(model="recurrent", seq=15, stride=1)) == "Recurrent15"
    assert (
        display_model_name(TrainConfig(model="single", conv="gatv2", steps=2))
        == "Single Step (gatv2, 2 steps)"
    )
