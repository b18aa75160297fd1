"""The models, one registry: the paper's Single Step GNN and recurrent GNN + LSTM, and the trajectory
forecaster (sgpred.models.forecast), which reuses the recurrent one's encoder.

``MODELS`` holds one ``ModelSpec`` per model: its ``--model`` name, the display name of its runs in
reports, its typed config (``ModelConfig`` or a subclass), whether it is a forecast model, whether it
reads sequences (``--seq``), and the class that builds it (``"module:Class"``, imported when built, so
that this module stays light: ``sgpred --help`` and the config checks import no torch). Training
(``training.config``, the default run name), the reports (``evaluation.run_results``, Table 1's order),
the CLI's ``--model`` choice and the run-folder checks (``training.run_folder.is_forecast_run``) read it.

Checkpoints hold ``state_dict`` and the config as a plain dict only (never pickled classes)::

    config = model_config("single", node_dim, edge_dim)  # a ModelConfig; config.to_dict() is stored
    model = build_model(config)                         # its class, imported now
    pred = model(batch)                  # batch: sgpred.training.data.Batch -> (nodes of the last step,)
                                         # or (nodes, outputs) for config.outputs > 1
    model = model_from_checkpoint(torch.load("best.pt", weights_only=True))  # the one way back
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from sgpred.datasets import load_plugins
from sgpred.errors import OptionError, UsageError
from sgpred.options import check_choice

if TYPE_CHECKING:
    import torch

# what a forecast model's config holds besides the graph encoder's keys (sgpred.models.forecast)
FORECAST_KEYS = ("node_columns", "observed", "horizon", "modes", "period_s")
CONV_KINDS = ("nnconv", "gatv2", "pyg-nnconv")


@dataclass(frozen=True)
class ModelConfig:
    """What a graph model is rebuilt from (``to_dict``: the plain dict of config.json and checkpoints).

    ``outputs``: the values phi predicts per node (a multi-output run's label columns, ``train
    --horizon all`` / ``--lateral``); recorded only when not 1, so the paper's models keep their config."""

    model: str
    node_dim: int
    edge_dim: int
    hidden: int = 64
    edge_hidden: int = 32
    phi_hidden: int = 128
    steps: int = 1
    conv: str = "nnconv"
    edge_data: bool = True
    heads: int = 1
    outputs: int = 1

    def __post_init__(self) -> None:
        check_choice("conv", self.conv, CONV_KINDS)
        if self.steps < 1:
            raise OptionError("steps", f"must be at least 1, got {self.steps}")
        if self.outputs < 1:
            raise OptionError("outputs", f"must be at least 1, got {self.outputs}")
        for name in (
            "node_dim",
            "edge_dim",
            "hidden",
            "edge_hidden",
            "phi_hidden",
            "steps",
            "heads",
            "outputs",
        ):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "edge_data", bool(self.edge_data))

    def to_dict(self) -> dict[str, Any]:
        """The stored form (its keys in the order runs have always recorded them)."""
        return {
            **({"outputs": self.outputs} if self.outputs != 1 else {}),
            "model": self.model,
            "node_dim": self.node_dim,
            "edge_dim": self.edge_dim,
            "hidden": self.hidden,
            "edge_hidden": self.edge_hidden,
            "phi_hidden": self.phi_hidden,
            "steps": self.steps,
            "conv": self.conv,
            "edge_data": self.edge_data,
            "heads": self.heads,
        }

    @staticmethod
    def from_dict(config: Mapping[str, Any]) -> ModelConfig:
        """The typed config of a stored dict (config.json's or a checkpoint's ``model_config``), of its
        model's ``config_type``: the one place a stored model config turns typed again."""
        config_type = get_model(str(config.get("model"))).config_type
        names = {f.name for f in fields(config_type)}
        return config_type(**{key: value for key, value in config.items() if key in names})


@dataclass(frozen=True)
class ForecastModelConfig(ModelConfig):
    """The forecaster's config: the graph encoder's, plus its cases' shape (``node_columns`` the
    place-free node columns kept, ``observed`` H, ``horizon`` T, ``modes`` K, ``period_s``)."""

    node_columns: list[int] = field(default_factory=list)
    observed: int = 0
    horizon: int = 0
    modes: int = 0
    period_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), **{key: getattr(self, key) for key in FORECAST_KEYS}}


@dataclass(frozen=True)
class ModelSpec:
    """One model's entry.

    - ``name``: ``train --model`` and the configs' ``model``; ``builder``: ``"module:Class"``, a
      ``torch.nn.Module`` made from the ``config_type`` config, whose ``forward(batch)`` takes a
      ``sgpred.training.data.Batch`` (a forecast model: a ``ForecastBatch``)
    - ``display_name``: its runs in reports; ``{seq}`` is filled with the run's ``seq`` ("Recurrent5")
    - ``run_name``: the default run name (``{seq}`` likewise; empty: ``name``)
    - ``sequence``: it reads sequences of ``--seq`` scenes (``--seq``, ``--stride``); else one scene
    - ``forecast``: a trajectory forecaster, trained on forecasting cases and scored by ``eval --report
      forecast`` (sgpred.forecast), not by the acceleration reports
    - ``fast_epochs``, ``fast_lr``, ``fast_history_warmup``: ``train --protocol fast``'s budget, one-cycle
      peak and history warm-up for this model where not given (sgpred.training.protocols; measured per
      model: docs/training.md "Protocols")
    """

    name: str
    display_name: str
    builder: str
    config_type: type[ModelConfig] = ModelConfig
    sequence: bool = False
    forecast: bool = False
    run_name: str = ""
    fast_epochs: int = 30
    fast_lr: float = 1e-2
    fast_history_warmup: float = 0.0

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise OptionError("name", f"of a model must be letters, digits, - or _, not {self.name!r}")
        if ":" not in self.builder:
            raise OptionError("builder", f"of model {self.name} must be 'module:Class', not {self.builder!r}")

    def display(self, seq: Any = "?") -> str:
        return self.display_name.format(seq=seq)

    def default_run_name(self, seq: Any) -> str:
        return (self.run_name or self.name).format(seq=seq)

    def load(self) -> Any:
        """The model class (its module imported now)."""
        module, _, attribute = self.builder.partition(":")
        return getattr(importlib.import_module(module), attribute)


MODELS: dict[str, ModelSpec] = {}


def register(spec: ModelSpec, *, replace: bool = False) -> ModelSpec:
    """Add a model to the registry (a third party's needs no file of sgpred changed; from a module named
    in ``SGPRED_DATASETS``, as a dataset). A name taken is a UsageError unless ``replace``."""
    if spec.name in MODELS and not replace and MODELS[spec.name] != spec:
        raise UsageError(f"model {spec.name!r} is already registered")
    MODELS[spec.name] = spec
    return spec


# the fast presets: a one-frame model's epochs are cheap and it gains from more of them; the recurrent
# one reaches the paper protocol's accuracy in 28 epochs at a peak of 2e-2, a long history (15 scenes
# and more, protocols.WARMUP_PRESET_FROM_SEQ) growing over the first half (docs/training.md "Protocols")
register(ModelSpec("single", "Single Step", "sgpred.models.single:SingleStep", fast_epochs=100))
register(ModelSpec("recurrent", "Recurrent{seq}", "sgpred.models.recurrent:Recurrent", sequence=True,
                   run_name="recurrent{seq}", fast_epochs=28, fast_lr=2e-2, fast_history_warmup=0.5))  # fmt: skip
# the forecaster's fast preset is the first one (30 epochs at 1e-2), not tuned
register(ModelSpec("forecast", "forecast", "sgpred.models.forecast:ForecastModel", ForecastModelConfig,
                   forecast=True))  # fmt: skip


def model_specs() -> tuple[ModelSpec, ...]:
    """The registered models (plug-ins included), in registry order."""
    load_plugins()
    return tuple(MODELS.values())


def model_names() -> tuple[str, ...]:
    return tuple(spec.name for spec in model_specs())


def find_model(name: str) -> ModelSpec | None:
    """The entry of model ``name``; None when it is not registered."""
    load_plugins()
    return MODELS.get(name)


def get_model(name: str) -> ModelSpec:
    """The entry of model ``name``; OptionError ``model`` naming the known ones."""
    spec = find_model(name)
    if spec is None:
        check_choice("model", name, model_names())
    assert spec is not None
    return spec


def is_forecast_model(name: str) -> bool:
    """Whether model ``name`` is a trajectory forecaster (False for one not registered)."""
    spec = find_model(name)
    return spec is not None and spec.forecast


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
) -> ModelConfig:
    """The typed config a model is built from, of its ``config_type`` (its ``to_dict`` is what
    config.json and every checkpoint store). ``forecast``: the FORECAST_KEYS of a forecast model (its cases' H, T,
    K; the kept node columns)."""
    spec = get_model(model)
    extra = {key: (forecast or {})[key] for key in FORECAST_KEYS} if spec.forecast else {}
    return spec.config_type(
        model, node_dim, edge_dim, hidden=hidden, edge_hidden=edge_hidden, phi_hidden=phi_hidden, steps=steps,
        conv=conv, edge_data=edge_data, heads=heads, outputs=outputs, **extra,
    )  # fmt: skip


def build_model(config: ModelConfig) -> torch.nn.Module:
    """The model of a config, its class imported now (untrained weights)."""
    model: torch.nn.Module = get_model(config.model).load()(config)
    return model


def model_from_checkpoint(checkpoint: Mapping[str, Any]) -> torch.nn.Module:
    """The model of a loaded best.pt / last.pt (its stored ``model_config`` typed again, its weights)."""
    model = build_model(ModelConfig.from_dict(checkpoint["model_config"]))
    model.load_state_dict(checkpoint["model"])
    return model
