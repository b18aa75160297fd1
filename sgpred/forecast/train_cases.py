"""What ``train --model forecast`` reads: the workspace's cases, checked against the graphs, per split.

A forecast run splits scenes as every run does (its seed and fractions, split.json); each split's
samples are the cases of its scenes (sgpred.forecast.model_data joins them to their graph windows).
The cases are an input like the graphs: their fingerprint is part of the run's identity.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import DataError
from sgpred.forecast.cases import open_cases
from sgpred.forecast.model_data import ForecastSamples, forecast_samples
from sgpred.models.forecast import place_free_columns
from sgpred.scene.reader import GraphsFolder
from sgpred.training.data import load_flat
from sgpred.workspace import Manifest

if TYPE_CHECKING:
    from sgpred.training.config import TrainConfig

DEFAULT_MODES = 6  # K, the trajectories per case (INTERPRET and Argoverse 2 score up to 6)


@dataclass(frozen=True)
class RunCases:
    """A cases folder as a forecast run sees it."""

    path: Path
    fingerprint: str
    model_keys: dict[str, Any]  # the model config's FORECAST_KEYS (sgpred.models)


def open_run_cases(path: Path, folder: GraphsFolder) -> RunCases:
    """The cases at ``path`` (sgpred cases' output) for graphs ``folder``: H, T and the period from
    its first scene's shard; refused (one line) when they were cut from other graphs."""
    cases = open_cases(path)
    if not cases.scenes:
        raise DataError("the cases folder holds no case; build the cases from more data", path=path)
    manifest = Manifest.load(path)
    if manifest is not None and manifest.inputs.get("graphs", folder.fingerprint) != folder.fingerprint:
        raise DataError(
            "these cases were cut from other graphs; rebuild with `sgpred cases --force`", path=path
        )
    first = cases.shard(cases.scenes[0])
    keys = {
        "node_columns": place_free_columns(folder.node_features),
        "observed": int(first.observed),
        "horizon": int(first.horizon),
        "modes": DEFAULT_MODES,
        "period_s": float(first.period_s),
    }
    return RunCases(path=Path(path), fingerprint=cases.fingerprint, model_keys=keys)


def forecast_split(
    folder: GraphsFolder, scenes: list[str], cfg: TrainConfig, cases_path: Path, split: str
) -> ForecastSamples:
    """The cases of the split's ``scenes`` (those that have cases) with their graphs loaded (the run's
    ``relations``); ``every`` thins the cases as it thins the other models' target frames."""
    cases = open_cases(cases_path)
    have = set(cases.scenes)
    chosen = [s for s in scenes if s in have]
    if not chosen:
        raise DataError(f"the {split} split has no forecast cases (scenes {len(scenes)})", path=cases.root)
    flat = load_flat(folder, chosen, relations=cfg.relations)
    shards = [cases.shard(s) for s in chosen]
    return forecast_samples(flat, shards, every=cfg.every, split=split)
