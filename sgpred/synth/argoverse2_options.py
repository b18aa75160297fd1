"""The options of ``synth argoverse2``, declared once (``sgpred.options.option``): the command's flags,
their help and ``[default: ...]`` and ``api.synth("argoverse2", ...)``'s keywords come from these fields.
Kept apart from ``sgpred.synth.argoverse2`` (numpy, pyarrow) so that ``sgpred --help`` reads them
cheaply."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_int, option, validate_options
from sgpred.synth.interaction_options import SEED_HELP

SPLIT_NAMES = ("train", "val", "test")
MAX_VEHICLES = 40  # per scenario (the main road holds no more)


def check_splits(splits: Sequence[str] | str) -> tuple[str, ...]:
    """Split folder names from a sequence or a comma-separated string; each train / val / test, once."""
    names = (
        tuple(p.strip() for p in splits.split(",") if p.strip()) if isinstance(splits, str) else tuple(splits)
    )
    bad = [p for p in names if not isinstance(p, str) or p not in SPLIT_NAMES]
    if bad or len(set(names)) != len(names):
        raise OptionError("splits", f"must be distinct names of {', '.join(SPLIT_NAMES)}, not {splits!r}")
    return names


@dataclass(frozen=True)
class StageOptions:
    """The options of ``synth argoverse2`` (``sgpred.api.synth("argoverse2", ...)``), checked on creation.

    ``scenarios`` to write, dealt in turn into the ``splits`` folders (a comma-separated string is
    accepted; empty: all straight under OUT); ``vehicles`` on the main road of each scenario.
    """

    seed: int = option(0, SEED_HELP, default_text="", panel=OPTIONS_PANEL)  # the command: the global --seed
    scenarios: int = option(4, "How many scenarios.", minimum=1, click_range=True, panel=OPTIONS_PANEL)
    splits: tuple[str, ...] = option(
        ("train", "val"),
        "Split folders the scenarios are dealt into, in turn (empty: none).",
        check=lambda value, path: check_splits(value),
        panel=OPTIONS_PANEL,
    )
    vehicles: int = (
        option(  # at most MAX_VEHICLES: the library's check (the command line's is click's minimum)
            8, "Vehicles on the main road of each scenario.", minimum=1, click_range=True, panel=OPTIONS_PANEL
        )
    )

    def __post_init__(self) -> None:
        """The declaration's checks, then the cap on ``vehicles``; ``splits`` becomes a tuple of names."""
        validate_options(self)
        check_int("vehicles", self.vehicles, maximum=MAX_VEHICLES)
        object.__setattr__(self, "splits", check_splits(self.splits))

    def params(self) -> dict[str, Any]:
        """The stage's manifest parameters (what makes a rerun skip itself)."""
        return {
            "seed": self.seed,
            "scenarios": self.scenarios,
            "splits": list(self.splits),
            "vehicles": self.vehicles,
        }
