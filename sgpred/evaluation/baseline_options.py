"""The options of baselines, declared once (``sgpred.options.option``): the ``baselines`` command's flags
and the API's keywords come from these fields; the split's (``target``, ``every``, ``fractions``,
``split_by``, ``seed``) are train's (``option_as``: ``sgpred.training.config.TrainConfig``'s defaults and
checks), since the baselines are fitted on the split and target nodes ``train`` uses. Kept apart from
``sgpred.evaluation.stage`` (the executor, run folders) so that ``sgpred --help`` reads them cheaply."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_str, option, option_as, validate_options
from sgpred.training.config import TrainConfig


def _check_datasets(value: Any, path: str | Path | None) -> None:
    if not isinstance(value, tuple):
        raise OptionError("datasets", f"must be dataset names, not {type(value).__name__} {value!r}")
    for dataset in value:
        check_str("datasets", dataset, path=path)


@dataclass(frozen=True)
class BaselinesOptions:
    """How the baselines choose their nodes (as ``sgpred train`` does: the split's options are train's,
    ``option_as``), declared once (``sgpred.options.option``) and checked when made.

    ``like``: a run folder or a run name in the runs folder whose split, dataset and target selection
    are copied (then ``datasets``, ``target``, ``every`` and ``fractions`` are not used). ``datasets``
    and ``like`` may be given as any sequence of names and a ``Path``; ``fractions`` as text.
    """

    # no panel: the command's own --dataset (repeatable, one name each) gives it
    datasets: tuple[str, ...] = option((), "Only these datasets (default: all).", check=_check_datasets)
    target: str = option_as(
        TrainConfig,
        "target",
        "auto: ego for PandaSet, all otherwise (as train).",
        default_text=None,
        panel=OPTIONS_PANEL,
    )
    every: int = option_as(
        TrainConfig, "every", "Keep every K-th target frame (as train --every).", panel=OPTIONS_PANEL
    )
    fractions: tuple[float, ...] = option_as(
        TrainConfig, "fractions", "Train,val,test shares (as train).", panel=OPTIONS_PANEL
    )
    split_by: str = option_as(  # "time": as train --split-by (folders then end in -time)
        TrainConfig, "split_by", "As train; folders then end in -time.", panel=OPTIONS_PANEL
    )
    like: str | None = option(
        None, "Copy the split, dataset and target selection of this run.", panel=OPTIONS_PANEL
    )
    seed: int = option_as(
        TrainConfig, "seed", "Split seed (default: the global --seed).", panel=OPTIONS_PANEL
    )

    def __post_init__(self) -> None:
        """The one check of every option; ``datasets`` a tuple, ``like`` text, ``fractions`` three floats."""
        from sgpred.training.splits import parse_fractions  # lazy: keeps pandas off sgpred --help

        if isinstance(self.datasets, list):  # the command's --dataset
            object.__setattr__(self, "datasets", tuple(self.datasets))
        if isinstance(self.like, Path):
            object.__setattr__(self, "like", str(self.like))
        if isinstance(self.fractions, str):
            object.__setattr__(self, "fractions", parse_fractions(self.fractions))
        validate_options(self)
        fractions = tuple(float(f) for f in self.fractions)
        if self.like is None and fractions[2] == 0:
            raise OptionError(
                "fractions", f"{list(fractions)} leave the test split empty; the baselines are scored on it"
            )
        object.__setattr__(self, "fractions", fractions)
