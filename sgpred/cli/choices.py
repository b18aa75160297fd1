"""The values of the CLI's choice options, as enums: ``--help`` then shows them (``[single|recurrent]``),
shell completion offers them and click refuses any other value in one line (exit 2).

They repeat the library's tuples (``sgpred.training.config.DEVICES``, ...) because importing those
modules would slow ``sgpred --help`` (train's own choices are enums made from its declared options,
``sgpred.cli.config_options``); tests/cli/test_options.py checks that each
enum still equals its library tuple. A command passes ``choice_value(option)`` (the plain string) on.
"""

from __future__ import annotations

from enum import Enum, StrEnum
from typing import Any


class Device(StrEnum):
    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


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
