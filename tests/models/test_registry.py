"""The model registry: typed configs stored as the dicts runs have always recorded, display names, the
default run names, and the one "is this a forecast run" check (whichever key a run's config.json has)."""

from __future__ import annotations

import json

import pytest

import sgpred.models as models
from sgpred.errors import OptionError, UsageError
from sgpred.evaluation.run_results import display_model_name
from sgpred.models import (
    ForecastModelConfig,
    ModelConfig,
    ModelSpec,
    build_model,
    model_config,
    model_from_checkpoint,
    register,
)
from sgpred.training.config import TrainConfig
from sgpred.training.run_folder import config_model, is_forecast_run

FORECAST = {"node_columns": [0, 2], "observed": 10, "horizon": 30, "modes": 6, "period_s": 0.1}


def test_the_stored_config_keeps_its_keys_and_order():
    assert list(model_config("single", 5, 5).to_dict()) == [
        "model", "node_dim", "edge_dim", "hidden", "edge_hidden", "phi_hidden", "steps", "conv",
        "edge_data", "heads",
    ]  # fmt: skip
    assert list(model_config("recurrent", 5, 5, outputs=3).to_dict())[0] == "outputs"
    built = model_config("forecast", 5, 5, forecast=FORECAST)
    assert isinstance(built, ForecastModelConfig) and built.modes == 6
    stored = built.to_dict()
    assert list(stored)[-5:] == list(FORECAST) and stored["node_columns"] == [0, 2]
    assert ModelConfig.from_dict(stored) == built  # the stored dict reads back to the same typed config


def test_a_checkpoint_turns_back_into_the_same_model(tmp_path):
    import torch

    config = model_config("recurrent", 3, 5, hidden=8, outputs=2)
    model = build_model(config)
    torch.save({"model": model.state_dict(), "model_config": config.to_dict()}, tmp_path / "best.pt")
    again = model_from_checkpoint(torch.load(tmp_path / "best.pt", weights_only=True))
    assert again.config == config
    for name, tensor in model.state_dict().items():
        assert torch.equal(again.state_dict()[name], tensor), name


@pytest.mark.parametrize(
    "model, kwargs, key",
    [
        pytest.param("lstm", {}, "model", id="unknown-model"),
        pytest.param("single", {"conv": "gcn"}, "conv", id="unknown-conv"),
        pytest.param("single", {"steps": 0}, "steps", id="no-steps"),
        pytest.param("single", {"outputs": 0}, "outputs", id="no-outputs"),
    ],
)
def test_a_bad_model_config_is_an_option_error(model, kwargs, key):
    with pytest.raises(OptionError) as err:
        model_config(model, 5, 5, **kwargs)
    assert err.value.key == key


@pytest.mark.parametrize(
    "train, display, run_name",
    [
        pytest.param({"model": "single", "seq": 1}, "Single Step", "single", id="single"),
        pytest.param({"model": "recurrent", "seq": 15}, "Recurrent15", "recurrent15", id="recurrent"),
        pytest.param(
            {"model": "recurrent", "seq": 5, "stride": 2},
            "Recurrent5 (stride 2)",
            "recurrent5",
            id="recurrent-stride",
        ),  # fmt: skip
        pytest.param({"model": "forecast", "seq": None}, "forecast", "forecast", id="forecast"),
    ],
)
def test_display_and_run_names_come_from_the_registry(train, display, run_name):
    assert display_model_name(TrainConfig(**train)) == display
    options = {k: v for k, v in train.items() if v is not None and not (k == "seq" and v == 1)}
    assert TrainConfig(**options).resolved().default_name().startswith(run_name)


def test_a_registered_model_is_trainable_by_name(monkeypatch):
    monkeypatch.setattr(models, "MODELS", dict(models.MODELS))
    register(ModelSpec("tiny", "Tiny GNN", "sgpred.models.single:SingleStep"))
    assert display_model_name(TrainConfig(model="tiny")) == "Tiny GNN"
    assert TrainConfig(model="tiny").resolved().default_name() == "tiny"
    assert type(build_model(model_config("tiny", 3, 5, hidden=4))).__name__ == "SingleStep"
    with pytest.raises(UsageError, match="already registered"):
        register(ModelSpec("tiny", "Other", "m:C"))


@pytest.mark.parametrize(
    "config, forecast",
    [
        pytest.param({"train": {"model": "forecast"}}, True, id="train-model-only"),
        pytest.param({"model_config": {"model": "forecast"}}, True, id="model-config-only"),
        pytest.param(
            {"train": {"model": "recurrent"}, "model_config": {"model": "recurrent"}}, False, id="recurrent"
        ),  # fmt: skip
        pytest.param({"kind": "baseline", "baseline": "zero"}, False, id="baseline"),
    ],
)
def test_one_forecast_run_check_reads_either_key(tmp_path, config, forecast):
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert is_forecast_run(tmp_path) is forecast
    assert (config_model(config) == "forecast") is forecast


def test_an_unreadable_run_is_no_forecast_run(tmp_path):
    assert not is_forecast_run(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    assert not is_forecast_run(tmp_path)
