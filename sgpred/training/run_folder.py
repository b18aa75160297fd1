"""A training run's folder ``runs/<name>/``: what is in it, and whether an existing one is reused.

::

    config.json     resolved TrainConfig + model config + graphs path/fingerprint/feature layout + split
    split.json      {"train": [...], "val": [...], "test": [...]} scene ids (how: config.json "split")
    best.pt         {"model", "model_config", "epoch", "val_l1"} at the best validation epoch
    last.pt         everything to continue: model, optimizer, scheduler, epoch, RNG states, history
    metrics.csv     one row per epoch: epoch, train_l1, val_l1, lr, time_s, load_s, graphs_per_s
    metrics.json    the same rows plus a summary (best epoch, finished, stop reason)
    loss.png        train and validation L1 per epoch
    manifest.json   written when the run finishes (stage "train")

A run is identified by config.json's ``identity`` (sgpred.training.config.identity: what it learns, the
graphs and the split), not by a workspace ``Stage`` manifest: an unfinished run must stay in place to
be resumed, so it is written file by file (each atomically) rather than renamed into place at the end.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any, Literal

from sgpred import __version__
from sgpred.errors import UsageError
from sgpred.io import atomic_path, read_json, write_json
from sgpred.workspace import Manifest

METRIC_COLUMNS = ("epoch", "train_l1", "val_l1", "lr", "time_s", "load_s", "graphs_per_s")

RunStart = Literal["new", "resume", "skipped"]


def check_existing(run_dir: Path, resolved: dict, *, resume: bool, force: bool) -> RunStart:
    """-> "new", "resume" or "skipped"; UsageError when the folder holds something else."""
    cfg_path = run_dir / "config.json"
    if force or not cfg_path.exists():
        if resume and not force:
            raise UsageError(f"nothing to resume: {run_dir} has no run")
        return "new"
    old = read_json(cfg_path)
    same = old.get("identity") == resolved["identity"]
    metrics = run_dir / "metrics.json"
    finished = metrics.exists() and read_json(metrics).get("summary", {}).get("finished", False)
    if not same:
        raise UsageError(
            f"{run_dir} holds a run with another configuration or other graphs; "
            "use --force to overwrite it or --name for a new run"
        )
    if finished:
        return "skipped"
    if not (run_dir / "last.pt").exists():
        return "new"
    if resume:
        return "resume"
    raise UsageError(f"{run_dir} holds an interrupted run; continue it with --resume or restart with --force")


def finished_summary(run_dir: Path) -> dict[str, Any]:
    """The summary a finished run wrote to metrics.json."""
    return read_json(run_dir / "metrics.json")["summary"]


def recorded_threads(run_dir: Path) -> int:
    """The thread count an interrupted run was started with (0 when it did not record one)."""
    return int(read_json(run_dir / "config.json").get("runtime", {}).get("threads", 0))


def start_fresh(run_dir: Path, split: dict[str, list[str]]) -> None:
    """An empty run folder (a previous run's files removed) holding the split."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    write_json(run_dir / "split.json", {k: split[k] for k in ("train", "val", "test")})


def write_metrics(run_dir: Path, history: list[dict], summary: dict) -> None:
    lines = [",".join(METRIC_COLUMNS)]
    for row in history:
        lines.append(
            ",".join(f"{row[c]:.6g}" if isinstance(row[c], float) else str(row[c]) for c in METRIC_COLUMNS)
        )
    with atomic_path(run_dir / "metrics.csv") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    write_json(run_dir / "metrics.json", {"epochs": history, "summary": summary})


def plot_loss(run_dir: Path, history: list[dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = [r["epoch"] for r in history]
    ax.plot(epochs, [r["train_l1"] for r in history], label="train L1")
    ax.plot(epochs, [r["val_l1"] for r in history], label="validation L1")
    if history:
        best = min(history, key=lambda r: r["val_l1"])
        ax.axvline(best["epoch"], color="grey", linestyle=":", label=f"best (epoch {best['epoch']})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("L1 (m/s²)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    with atomic_path(run_dir / "loss.png") as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def write_manifest(run_dir: Path, resolved: dict, summary: dict) -> None:
    """The workspace manifest of a finished run (stage "train", fingerprint = the run's identity)."""
    manifest = Manifest(
        stage="train",
        version=__version__,
        params=resolved["train"],
        inputs={"graphs": resolved["graphs"]["fingerprint"]},
        counts={"epochs": summary["epochs_run"], "train_samples": summary.get("train_samples", 0)},
        info={"model_config": resolved["model_config"], "best_val_l1": summary["best_val_l1"]},
        created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        duration_s=round(summary.get("wall_s", 0.0), 3),
        fingerprint=resolved["identity"],
    )
    write_json(run_dir / "manifest.json", manifest.to_dict())
