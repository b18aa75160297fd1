"""Scoring forecast predictors on a split's cases: the baselines, and the finished forecast runs.

Every predictor (``predict(cases) -> Forecast``, :mod:`sgpred.forecast.metrics`) is scored on the same
cases: those of the cases folder's split (test by default), so the rows of a report, and the paired
differences of the ablation, compare like with like. A forecast run is loaded with
``sgpred.forecast.predict.load_forecaster(run_dir)``; a named run of another model is refused.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, UsageError
from sgpred.evaluation.evaluate import unfinished_epochs
from sgpred.forecast.baselines import BASELINES
from sgpred.forecast.cases import CasesFolder, CaseShard
from sgpred.forecast.metrics import Forecast, case_metrics
from sgpred.models import is_forecast_model
from sgpred.training.predict import load_run_config
from sgpred.training.run_folder import config_model

SPLITS = ("test", "val", "train", "all")


@dataclass
class Entry:
    """One predictor to score: a baseline (``run_dir`` None) or a forecast run."""

    name: str  # the baseline's key (cv, cv-lane, ca) or the run's folder name
    title: str  # what the report calls it
    kind: str  # "baseline" or "model"
    predictor: Any
    run_dir: Path | None = None
    config: dict[str, Any] = field(default_factory=dict)


@dataclass
class Scored:
    """An entry's per-case metrics (one row per case: case_id, dataset, scene, location, metrics)."""

    entry: Entry
    table: pd.DataFrame
    seconds: float  # prediction time

    @property
    def cases_per_s(self) -> float:
        return len(self.table) / self.seconds if self.seconds > 0 else float("nan")


def baseline_entries() -> list[Entry]:
    return [Entry(f"baseline-{k}", cls.title, "baseline", cls()) for k, cls in BASELINES.items()]


def run_model(run_dir: Path) -> str:
    """The model a run folder trained (``training.run_folder.config_model`` of its checked config)."""
    return config_model(load_run_config(run_dir))


def run_entry(run_dir: Path, graphs: Path | None = None) -> Entry:
    """The Entry of a forecast run (its predictor loaded), reading the scene graphs of ``graphs``: the
    folder the scored cases were cut from (eval --graphs OTHER), not the one the run trained on."""
    try:
        from sgpred.forecast.predict import load_forecaster  # type: ignore[import-not-found,unused-ignore]  # lazy: keeps torch out of this module's import
    except ImportError as exc:
        raise UsageError(
            "this sgpred cannot load forecast runs (no forecasting model)", path=run_dir
        ) from exc
    return Entry(run_dir.name, f"Forecast ({run_dir.name})", "model", load_forecaster(run_dir, graphs=graphs), run_dir,
                 load_run_config(run_dir))  # fmt: skip


def forecast_runs(
    runs_dir: Path, names: Sequence[str], *, include_unfinished: bool = False
) -> tuple[list[Path], list[str]]:
    """The forecast run folders to score and notes: the named ones (a run of another model is a
    UsageError), else every finished forecast run in ``runs_dir`` (unfinished ones: a note)."""
    notes: list[str] = []
    if names:
        out = []
        for name in names:
            path = Path(name) if (Path(name) / "config.json").exists() else runs_dir / name
            if not (path / "config.json").exists():
                raise DataError("no such run (no config.json)", path=path)
            model = run_model(path)
            if not is_forecast_model(model):
                raise UsageError(f"run {path.name} is a {model} run; --report forecast scores forecast runs "
                                 "(`sgpred train --model forecast`) and the forecast baselines", path=path)  # fmt: skip
            out.append(path)
        return out, notes
    found = []
    if runs_dir.is_dir():
        for path in sorted(p for p in runs_dir.iterdir() if (p / "config.json").exists()):
            if path.name.startswith("baseline-") or not is_forecast_model(run_model(path)):
                continue
            where = unfinished_epochs(path, load_run_config(path))
            if where is not None and not include_unfinished:
                notes.append(f"{path.name} left out: unfinished ({where})")
                continue
            found.append(path)
    return found, notes


def split_scenes(folder: CasesFolder, split: str) -> list[str]:
    """The scenes whose cases are scored: the split's (test by default), or every scene (all)."""
    if split not in SPLITS:
        raise UsageError(f"--split must be one of {', '.join(SPLITS)} for --report forecast, not {split!r}")
    scenes = folder.scenes if split == "all" else folder.split_scenes(split)
    if not scenes:
        raise DataError(f"the cases have no {split} split", path=folder.root / "index.parquet")
    return scenes


def check_forecast(forecast: Forecast, cases: CaseShard, name: str) -> None:
    """Refuse a predictor's output of the wrong shape for these cases."""
    t = np.asarray(forecast.trajectories)
    if t.shape[0] != len(cases) or t.shape[2] != cases.horizon:
        raise DataError(f"{name} predicted {t.shape} for {len(cases)} cases of {cases.horizon} steps",
                        path=cases.scene)  # fmt: skip


def score_entry(entry: Entry, shards: dict[str, CaseShard], index: pd.DataFrame) -> Scored:
    """Every case of ``shards`` scored for one predictor (``index``: the cases index, for locations)."""
    parts, seconds = [], 0.0
    for scene, cases in shards.items():
        start = time.perf_counter()
        forecast = entry.predictor.predict(cases)
        seconds += time.perf_counter() - start
        check_forecast(forecast, cases, entry.name)
        metrics = case_metrics(
            forecast,
            cases.future.numpy(),
            cases.future_mask.numpy(),
            cases.speed.numpy(),
            period_s=cases.period_s,
            argoverse2=cases.dataset == "argoverse2",
        )
        rows = index[index["scene"] == scene]
        parts.append(pd.DataFrame({
            "case_id": rows["case_id"].to_numpy(), "dataset": cases.dataset, "scene": scene,
            "location": rows["location"].astype(str).to_numpy(), **metrics,
        }))  # fmt: skip
    return Scored(entry, pd.concat(parts, ignore_index=True), seconds)


def load_shards(folder: CasesFolder, scenes: Sequence[str]) -> dict[str, CaseShard]:
    return {scene: folder.shard(scene) for scene in scenes}
