"""One training run with its progress reported: what ``train_stage`` runs for a lone run, and what each
unit of a sweep (sgpred.training.sweep) runs in its worker.

The loop's hooks become the tasks of sgpred.training.stage's docstring: ``train <run name>`` counting
epochs and ``batches`` counting the batches of the current epoch.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

from sgpred.results import ProgressCallback, StageResult, no_progress
from sgpred.training.config import TrainConfig
from sgpred.training.devices import load_warning
from sgpred.training.loop import Callbacks, train
from sgpred.workspace import log

BATCH_TASK = "batches"


def progress_callbacks(progress: ProgressCallback, *, warn_load: bool = False) -> Callbacks:
    """The loop's hooks reported as an epoch task and a batch task (see the module docstring);
    ``warn_load``: warn at the start when the machine's load says the run's threads are oversubscribed."""
    seen: dict[str, Any] = {"task": "train", "epochs": None, "batches": None, "metrics": None}

    def on_start(info: dict) -> None:
        if warn_load:
            _warn_load()
        seen.update(task=f"train {info['name']}", epochs=info["epochs"], batches=info["batches"])
        seen["metrics"] = info.get("metrics", ("L1", "L1"))
        status = f"{info['train_samples']} train / {info['val_samples']} val samples"
        progress(seen["task"], info["start_epoch"], info["epochs"], status)
        progress(BATCH_TASK, 0, info["batches"])

    def on_batch(done: int, total: int) -> None:
        progress(BATCH_TASK, done, total)

    def on_epoch(row: dict) -> None:
        progress(BATCH_TASK, 0, seen["batches"])
        train_name, val_name = seen.get("metrics") or ("L1", "L1")
        status = (
            f"train {train_name} {row['train_l1']:.4f}  val {val_name} {row['val_l1']:.4f}  lr {row['lr']:.1e}  "
            f"time {row['time_s']:.1f} s"
        )
        progress(seen["task"], row["epoch"], seen["epochs"], status)

    return Callbacks(on_start=on_start, on_batch=on_batch, on_epoch=on_epoch)


def _warn_load() -> None:
    """The load warning for a run about to train with the process's torch threads (set by the loop)."""
    message = load_warning(torch.get_num_threads())
    if message:
        log.warning(message)


def train_one(
    cfg: TrainConfig,
    graphs: Path,
    runs: Path,
    *,
    resume: bool = False,
    force: bool = False,
    progress: ProgressCallback | None = None,
    warn_load: bool = False,
) -> StageResult:
    """Train (or resume, or skip) the run of ``cfg`` (resolved) in ``runs``; its ``StageResult``."""
    start = time.perf_counter()
    result = train(
        cfg,
        graphs,
        runs,
        resume=resume,
        force=force,
        callbacks=progress_callbacks(progress or no_progress, warn_load=warn_load),
    )
    return StageResult(
        stage="train",
        status="skipped" if result.status == "skipped" else "done",
        output=result.run_dir,
        counts=result.summary,
        elapsed_s=time.perf_counter() - start,
        info={"run": result.status, "name": result.run_dir.name},
    )
