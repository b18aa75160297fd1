"""The paper's models: Single Step GNN and the recurrent GNN + LSTM, built from a plain config dict;
and the trajectory forecaster (sgpred.models.forecast), which reuses the recurrent one's encoder.

Checkpoints hold ``state_dict`` and this config only (never pickled classes)::

    model = build_model(config)          # config: {"model": "single" | "recurrent" | "forecast", ...}
    pred = model(batch)                  # batch: sgpred.training.data.Batch -> (nodes of the last step,)
                                         # or (nodes, outputs) for config["outputs"] > 1
"""

from __future__ import annotations

from typing import Any

import torch

from sgpred.errors import OptionError
from sgpred.models.forecast import ForecastModel
from sgpred.models.recurrent import Recurrent
from sgpred.models.single import SingleStep
from sgpred.options import check_choice

MODEL_KINDS = ("single", "recurrent", "forecast")
# what a forecast model's config holds besides the graph encoder's keys (sgpred.models.forecast)
FORECAST_KEYS = ("node_columns", "observed", "horizon", "modes", "period_s")
CONV_KINDS = ("nnconv", "gatv2", "pyg-nnconv")


def model_config(
    model: str,
    node_dim: int,
    edge_dim: int,
    *,
    hidden: int = 64,
    edge_hidden: int = 32,
    phi_hidden: int = 128,
    steps: int = 1,
    conv: str = "nnconv",
    edge_data: bool = True,
    heads: int = 1,
    outputs: int = 1,
    forecast: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The plain dict a model is rebuilt from (stored in config.json and every checkpoint).

    ``outputs``: the values phi predicts per node (a multi-output run's label columns, ``train
    --horizon all`` / ``--lateral``); recorded only when not 1, so the paper's models keep their config.
    ``forecast``: the FORECAST_KEYS of a forecast model (its cases' H, T, K; the kept node columns)."""
    check_choice("model", model, MODEL_KINDS)
    check_choice("conv", conv, CONV_KINDS)
    if steps < 1:
        raise OptionError("steps", f"must be at least 1, got {steps}")
    if outputs < 1:
        raise OptionError("outputs", f"must be at least 1, got {outputs}")
    return {
        **({"outputs": int(outputs)} if outputs != 1 else {}),
        "model": model,
        "node_dim": int(node_dim),
        "edge_dim": int(edge_dim),
        "hidden": int(hidden),
        "edge_hidden": int(edge_hidden),
        "phi_hidden": int(phi_hidden),
        "steps": int(steps),
        "conv": conv,
        "edge_data": bool(edge_data),
        "heads": int(heads),
        **({key: (forecast or {})[key] for key in FORECAST_KEYS} if model == "forecast" else {}),
    }


def build_model(config: dict[str, Any]) -> torch.nn.Module:
    if config["model"] == "single":
        return SingleStep(config)
    if config["model"] == "forecast":
        return ForecastModel(config)

    return Recurrent(config)
