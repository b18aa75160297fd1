"""The values of the CLI's choice options, as enums: ``--help`` then shows them (``[single|recurrent]``),
shell completion offers them and click refuses any other value in one line (exit 2).

They repeat the library's tuples (``sgpred.training.config.DEVICES``, ...) because importing those
modules would slow ``sgpred --help``; tests/cli/test_options.py checks that each enum still equals its
library tuple. The models are the exception: ``ModelKind`` is made from the registry ``sgpred.models``
(a light module), so a registered model is a ``--model`` value without a change here. A command passes ``choice_value(option)`` (the plain string) on.
"""

from __future__ import annotations

from enum import Enum, StrEnum
from typing import TYPE_CHECKING, Any

from sgpred.errors import UsageError
from sgpred.models import MODELS, model_names


def _model_names() -> tuple[str, ...]:
    """The registered models (plug-ins included; sgpred.models is light: no torch). A plug-in that cannot
    be imported leaves the others (``sgpred convert`` warns of it once, a stage then stops on it)."""
    try:
        return model_names()
    except UsageError:
        return tuple(MODELS)


if TYPE_CHECKING:  # for mypy a plain StrEnum; its members are the registry's

    class ModelKind(StrEnum):
        pass

else:
    ModelKind = StrEnum("ModelKind", {name: name for name in _model_names()})


class ConvKind(StrEnum):
    nnconv = "nnconv"
    gatv2 = "gatv2"
    pyg_nnconv = "pyg-nnconv"


class SampleOrder(StrEnum):
    random = "random"
    block = "block"


class Target(StrEnum):
    auto = "auto"
    all = "all"
    ego = "ego"
    focal = "focal"
    scored = "scored"


class Device(StrEnum):
    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


class SplitBy(StrEnum):
    scene = "scene"
    time = "time"


class EventLogKind(StrEnum):
    tensorboard = "tensorboard"


class EvalSplit(StrEnum):
    auto = "auto"
    train = "train"
    val = "val"
    test = "test"
    all = "all"


class PredictSplit(StrEnum):
    train = "train"
    val = "val"
    test = "test"
    all = "all"


class Report(StrEnum):
    table = "table"
    markdown = "markdown"
    csv = "csv"
    json = "json"
    horizons = "horizons"
    lateral = "lateral"
    ablation = "ablation"
    ablation_markdown = "ablation-markdown"
    ablation_csv = "ablation-csv"
    ablation_json = "ablation-json"
    forecast = "forecast"
    forecast_markdown = "forecast-markdown"
    forecast_csv = "forecast-csv"
    forecast_json = "forecast-json"


class CaseTargets(StrEnum):
    auto = "auto"
    vehicles = "vehicles"
    focal = "focal"
    scored = "scored"


class Reference(StrEnum):
    auto = "auto"
    zero = "zero"
    mean_train = "mean-train"


class GroupBy(StrEnum):
    type = "type"
    location = "location"
    scene = "scene"


class ExportFormat(StrEnum):
    graphml = "graphml"
    json = "json"


def choice_value(value: Any) -> Any:
    """An enum option's plain string (None and other values as they are), for the library."""
    return value.value if isinstance(value, Enum) else value
