"""The train stage behind ``sgpred.api.train``: options -> a validated TrainConfig -> the training loop
-> a ``StageResult``, with the loop's hooks reported to a ``ProgressCallback``.

Progress: the task ``train <run name>`` counts epochs (done = epochs finished, total = the maximum; status
"N train / M val samples" at the start, then after each epoch
"train L1 0.5123  val L1 0.4987  lr 1.0e-03  time 12.3 s", the epoch's wall time last), the task
``batches`` counts the batches of the current epoch.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sgpred.results import ProgressCallback, StageResult, no_progress
from sgpred.training.config import TrainConfig, build_config
from sgpred.training.loop import Callbacks, train
from sgpred.workspace import Workspace

BATCH_TASK = "batches"


def progress_callbacks(progress: ProgressCallback) -> Callbacks:
    """The loop's hooks reported as an epoch task and a batch task (see the module docstring)."""
    seen: dict[str, Any] = {"task": "train", "epochs": None, "batches": None}

    def on_start(info: dict) -> None:
        seen.update(task=f"train {info['name']}", epochs=info["epochs"], batches=info["batches"])
        status = f"{info['train_samples']} train / {info['val_samples']} val samples"
        progress(seen["task"], info["start_epoch"], info["epochs"], status)
        progress(BATCH_TASK, 0, info["batches"])

    def on_batch(done: int, total: int) -> None:
        progress(BATCH_TASK, done, total)

    def on_epoch(row: dict) -> None:
        progress(BATCH_TASK, 0, seen["batches"])
        status = (
            f"train L1 {row['train_l1']:.4f}  val L1 {row['val_l1']:.4f}  lr {row['lr']:.1e}  "
            f"time {row['time_s']:.1f} s"
        )
        progress(seen["task"], row["epoch"], seen["epochs"], status)

    return Callbacks(on_start=on_start, on_batch=on_batch, on_epoch=on_epoch)


def train_stage(
    config: TrainConfig | None = None,
    *,
    workspace: str | Path | Workspace | None = None,
    graphs: str | Path | None = None,
    runs: str | Path | None = None,
    config_file: str | Path | None = None,
    resume: bool = False,
    force: bool = False,
    progress: ProgressCallback | None = None,
    options: Mapping[str, Any] | None = None,
) -> StageResult:
    """Train (or resume, or skip) one run; see ``sgpred.api.train``."""
    start = time.perf_counter()
    ws = Workspace.of(workspace)
    cfg = build_config(config_file, base=config, **dict(options or {}))
    result = train(
        cfg,
        Path(graphs) if graphs is not None else ws.graphs,
        Path(runs) if runs is not None else ws.runs,
        resume=resume,
        force=force,
        callbacks=progress_callbacks(progress or no_progress),
    )
    return StageResult(
        stage="train",
        status="skipped" if result.status == "skipped" else "done",
        output=result.run_dir,
        counts=result.summary,
        elapsed_s=time.perf_counter() - start,
        info={"run": result.status, "name": result.run_dir.name},
    )
