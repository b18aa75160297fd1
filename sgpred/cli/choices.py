"""The values of the CLI's choice options, as enums: ``--help`` then shows them (``[single|recurrent]``),
shell completion offers them and click refuses any other value in one line (exit 2).

They repeat the library's tuples (``sgpred.training.config.TARGETS``, ...) because importing those
modules would slow ``sgpred --help`` (the choices of train, dedup, eval, predict, render and export
are enums made from their declared options, ``sgpred.cli.config_options``); tests/cli/test_options.py
checks that
each enum still equals its library tuple. A command passes ``choice_value(option)`` (the plain string) on.
"""

from __future__ import annotations

from enum import Enum, StrEnum
from typing import Any


class Target(StrEnum):
    auto = "auto"
    all = "all"
    ego = "ego"
    focal = "focal"
    scored = "scored"


class SplitBy(StrEnum):
    scene = "scene"
    time = "time"


class CaseTargets(StrEnum):
    auto = "auto"
    vehicles = "vehicles"
    focal = "focal"
    scored = "scored"


def choice_value(value: Any) -> Any:
    """An enum option's plain string (None and other values as they are), for the library."""
    return value.value if isinstance(value, Enum) else value
