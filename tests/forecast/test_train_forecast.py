"""train --model forecast: the chain from graphs (cases cut on demand), determinism, options, refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from sgpred import api
from sgpred.errors import OptionError

QUICK = {"epochs": 2, "threads": 1, "hidden": 16, "phi_hidden": 32}


@pytest.fixture(scope="module")
def graphs_ws(forecast_ws, tmp_path_factory) -> Path:
    """forecast_ws without its cases and runs (train must cut the cases itself)."""
    ws = tmp_path_factory.mktemp("train-forecast") / "ws"
    shutil.copytree(forecast_ws, ws, ignore=shutil.ignore_patterns("cases", "runs", "reports"))
    return ws


@pytest.fixture(scope="module")
def trained(graphs_ws) -> Path:
    result = api.train(workspace=graphs_ws, model="forecast", **QUICK)
    assert result.status == "done"
    return result.output


def test_train_cuts_the_cases_and_records_minade_as_val(graphs_ws, trained) -> None:
    assert (graphs_ws / "cases" / "manifest.json").exists()
    config = json.loads((trained / "config.json").read_text())
    assert config["model_config"]["model"] == "forecast"
    assert config["model_config"]["observed"] == 10 and config["model_config"]["horizon"] == 30
    assert config["cases"]["fingerprint"]
    rows = (trained / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + QUICK["epochs"]
    best = torch.load(trained / "best.pt", weights_only=True)
    assert 0 < best["val_l1"] < 10  # minADE_6 in metres on the validation cases


def test_same_seed_same_weights(graphs_ws, trained) -> None:
    again = api.train(workspace=graphs_ws, model="forecast", name="forecast-again", **QUICK).output
    a = torch.load(trained / "best.pt", weights_only=True)["model"]
    b = torch.load(again / "best.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_rerun_skips(graphs_ws, trained) -> None:
    assert api.train(workspace=graphs_ws, model="forecast", **QUICK).status == "skipped"


@pytest.mark.parametrize(
    "options, suffix",
    [({"relations": "none"}, "-noedges"), ({"edge_data": False}, "-noedge")],
    ids=["no-relations", "no-edge-data"],
)
def test_graph_options_apply(graphs_ws, options, suffix) -> None:
    result = api.train(workspace=graphs_ws, model="forecast", **QUICK, **options)
    assert result.output.name == f"forecast{suffix}"
    config = json.loads((result.output / "config.json").read_text())
    assert config["model_config"]["edge_data"] is options.get("edge_data", True)


@pytest.mark.parametrize(
    "key, value", [("seq", 5), ("stride", 2), ("horizon", "2")], ids=["seq", "stride", "horizon"]
)
def test_options_the_cases_set_are_refused(graphs_ws, key, value) -> None:
    with pytest.raises(OptionError, match=key):
        api.train(workspace=graphs_ws, model="forecast", **QUICK, **{key: value})
