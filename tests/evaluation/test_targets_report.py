"""eval --report horizons / lateral (sgpred.evaluation.targets) and the displacement metrics behind them:
numbers against hand-computed values on a constant-acceleration track and a Zero model."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgpred.evaluation.metrics import displacement_errors, fde, horizon_metrics, integrate_displacement
from sgpred.evaluation.report import EXTENSIONS, FORMATTERS
from sgpred.evaluation.run_results import RunResult
from sgpred.evaluation.targets import Futures, format_horizons, lateral_metrics, run_columns


def test_horizon_metrics_use_the_paper_formula_at_h():
    pred, label = np.array([1.0, -1.0, 0.5]), np.array([0.0, 0.0, 0.0])
    m = horizon_metrics(pred, label, 2.0)
    assert m.n == 3 and m.l1 == pytest.approx(2.5 / 3) and m.mse == pytest.approx(2.25 / 3)
    assert m.fde3 == pytest.approx(m.l1 * 2.0**2 / 2) == pytest.approx(fde(pred, label, 2.0).mean())


def test_integration_of_a_constant_acceleration():
    taus = np.arange(1, 11) / 10.0
    disp = integrate_displacement(np.array([10.0]), np.array([1.5]), np.array([-2.0]), taus)
    np.testing.assert_allclose(disp[0, :, 0], 10 * taus + 0.75 * taus**2)
    np.testing.assert_allclose(disp[0, :, 1], -(taus**2))


def constant_acceleration_futures(v0=10.0, a=1.5, h=1.0, nodes=4):
    """Futures of ``nodes`` participants on the constant-acceleration track (the labels are exact)."""
    taus = np.arange(1, int(h * 10) + 1) / 10.0
    future = np.broadcast_to(np.stack([v0 * taus + a * taus**2 / 2, 0 * taus], -1), (nodes, len(taus), 2))
    labels = {f"label:a_lon@{h:g}s": np.full(nodes, a), f"label:a_lat@{h:g}s": np.zeros(nodes)}
    return Futures(np.full(nodes, v0), future.copy(), np.ones((nodes, len(taus)), bool), labels, 100.0)


def test_ade_fde_of_the_exact_model_and_of_zero():
    fut = constant_acceleration_futures()
    preds = pd.DataFrame({"dataset": "d", "scene": ["s0", "s0", "s1", "s1"]})
    exact = lateral_metrics(preds, fut, 1.0, np.full(4, 1.5), np.zeros(4))
    assert exact["ade"] == pytest.approx(0, abs=1e-12) and exact["fde"] == pytest.approx(0, abs=1e-12)
    zero = lateral_metrics(preds, fut, 1.0, np.zeros(4), np.zeros(4))
    # constant velocity misses a tau^2 / 2: 0.75 m at 1 s, the mean over tau = 0.1..1 s of 0.75 tau^2
    assert zero["fde"] == pytest.approx(0.75)
    assert zero["ade"] == pytest.approx(0.75 * np.mean((np.arange(1, 11) / 10) ** 2))
    assert zero["fde_formula"] == pytest.approx(1.5 * 1.0**2 / 2)  # the formula agrees on this track
    assert zero["l1_lon"] == pytest.approx(1.5) and zero["l1_lat"] == 0 and zero["n"] == 4
    ade, fde_ = displacement_errors(np.zeros((1, 2, 2)), np.array([[[3.0, 4.0], [6.0, 8.0]]]))
    assert ade[0] == pytest.approx(7.5) and fde_[0] == pytest.approx(10.0)


def test_unrecorded_steps_leave_the_node_out():
    fut = constant_acceleration_futures()
    fut.future_mask[0, 3] = False
    preds = pd.DataFrame({"dataset": "d", "scene": ["s0"] * 4})
    assert lateral_metrics(preds, fut, 1.0, np.zeros(4), np.zeros(4))["n"] == 3


def run_result(name, preds, seed=0):
    config = {"train": {"model": "single", "seed": seed, "horizon": "all"}, "graphs": {"fingerprint": "g"}}
    return RunResult(name, "Single Step", "model", preds, config=config)


def multi_preds(offset=0.0):
    keys = pd.DataFrame({"dataset": "interaction", "scene": ["s0", "s0", "s1", "s1"], "frame": 1,
                         "track_id": ["1", "2", "1", "2"]})  # fmt: skip
    return keys.assign(
        pred=1.0 + offset, label=0.0, **{"pred:a@1s": 1.0 + offset, "label:a@1s": 0.0},
        **{"pred:a@2s": [2.0 + offset] * 4, "label:a@2s": [1.0, 1.0, 0.0, np.nan]},
    )  # fmt: skip


def test_horizons_report_numbers_and_seeds():
    table = run_columns(run_result("single-hall", multi_preds()))
    assert sorted(table) == ["a@1s", "a@2s"] and len(table["a@2s"]) == 3  # the unlabelled node left out
    text = format_horizons(results=[run_result("single-hall", multi_preds())])
    row = next(line for line in text.splitlines() if "a@2s" in line).split(" | ")
    # L1 of a@2s: |2 - 1|, |2 - 1|, |2 - 0| -> 4/3; FDE_2 = L1 * 2; Zero L1 = 2/3
    assert row[3] == "1.333" and row[6] == "2.667" and row[7] == "0.667" and row[-2] == "3"
    seeds = [run_result(f"single-hall-seed{k}", multi_preds(offset=k), seed=k) for k in (0, 1)]
    text = format_horizons(results=seeds)
    row = next(line for line in text.splitlines() if "a@1s" in line).split(" | ")
    assert row[3] == "1.500 ± 0.707" and row[-1].strip(" |") == "2"


def test_horizons_report_follows_eval_bootstrap_and_ci():
    results = [run_result("single-hall", multi_preds())]
    header = format_horizons(results=results).splitlines()[2]
    assert "L1 95% CI" in header
    assert "L1 90% CI" in format_horizons(results=results, ci=0.9).splitlines()[2]
    off = format_horizons(results=results, bootstrap=0).splitlines()
    assert "CI" not in off[2] and len(off[4].split(" | ")) == len(header.split(" | ")) - 1
    narrow = format_horizons(results=results, bootstrap=200, ci=0.5)
    assert narrow != format_horizons(results=results, bootstrap=200)


def test_reports_are_registered():
    assert EXTENSIONS["horizons"] == EXTENSIONS["lateral"] == "md"
    assert {"horizons", "lateral"} <= set(FORMATTERS)
    from sgpred.evaluation.stage import EvalOptions

    EvalOptions(report="lateral").validate()
