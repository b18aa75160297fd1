"""A training run's folder ``runs/<name>/``: what is in it, and whether an existing one is reused.

::

    config.json     resolved TrainConfig + model config + graphs path/fingerprint/feature layout + split
    split.json      {"train": [...], "val": [...], "test": [...]} scene ids (how: config.json "split")
    best.pt         {"model", "model_config", "epoch", "val_l1"} at the best validation epoch
    last.pt         everything to continue: model, optimizer, scheduler, epoch, RNG states, history
    metrics.csv     one row per epoch: epoch, train_l1, val_l1, lr, time_s, load_s, graphs_per_s
    metrics.json    the same rows plus a summary (best epoch, finished, stop reason)
    loss.png        train and validation L1 per epoch, the Zero and Mean (train) baselines' validation L1
    manifest.json   written when the run finishes (stage "train")
    events.out.tfevents.*   with ``--log tensorboard``: the metrics rows as TensorBoard scalars;
                    hparams/ once finished: the run's hparams (its config) with its final metrics
    eval/           with ``--log tensorboard``, written by ``sgpred eval``: the test metrics as
                    scalars (at the best epoch), eval/hparams/ the hparams with them (HParams tab)

A run is identified by config.json's ``identity`` (sgpred.training.config.identity: what it learns, the
graphs and the split), not by a workspace ``Stage`` manifest: an unfinished run must stay in place to
be resumed, so it is written file by file (each atomically) rather than renamed into place at the end.

A run whose loss turned non-finite stops (sgpred.training.loop): its metrics keep the finite epochs,
with the summary's stop reason "diverged" and ``diverged`` saying where; it has no manifest, keeps the
checkpoints of its last finite epoch, and the next ``sgpred train`` of it starts afresh.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from sgpred.errors import OptionError, UsageError
from sgpred.io import atomic_path, read_json, write_json
from sgpred.models import ModelConfig, is_forecast_model
from sgpred.training.config import grown_epochs, train_config_of
from sgpred.workspace import MANIFEST, Manifest, log, output_changed, record_path

METRIC_COLUMNS = ("epoch", "train_l1", "val_l1", "lr", "time_s", "load_s", "graphs_per_s")

RunStart = Literal["new", "resume", "skipped"]

DIVERGED = "diverged"  # the stop reason of a run whose loss turned non-finite


def run_summary(run_dir: Path) -> dict[str, Any]:
    """metrics.json's summary ({} when there is none): finished, stop_reason, epochs_run, ..."""
    path = run_dir / "metrics.json"
    if not path.exists():
        return {}
    summary = read_json(path).get("summary", {})
    return summary if isinstance(summary, dict) else {}


def divergence(summary: dict[str, Any]) -> str | None:
    """How a run diverged (e.g. "train L1 became nan in epoch 3"), from its metrics summary; None when
    it did not. A run of an earlier sgpred that finished without a finite validation L1 diverged too."""
    if summary.get("stop_reason") == DIVERGED:
        return str(summary.get(DIVERGED) or "its loss became non-finite")
    best = summary.get("best_val_l1")
    if summary.get("finished") and isinstance(best, float) and not math.isfinite(best):
        epochs = summary.get("epochs_run", 0)
        return f"no finite validation L1 in its {epochs} epoch{'' if epochs == 1 else 's'}"
    return None


def check_existing(
    run_dir: Path, resolved: dict, *, resume: bool, force: bool, ident: dict | None = None
) -> RunStart:
    """-> "new", "resume" or "skipped"; UsageError when the folder holds something else.

    ``ident``: what ``resolved["identity"]`` hashes; with it, a run that differs only by a larger
    maximum of epochs (``grown_epochs``) continues with ``resume`` (an early-stopped one is skipped:
    more epochs would change nothing). A run that diverged is "new" (retrained, whatever its old
    configuration) unless ``resume``."""
    cfg_path = run_dir / "config.json"
    if force or not cfg_path.exists():
        if resume and not force:
            raise UsageError(f"nothing to resume: {run_dir} has no run")
        return "new"
    old = read_json(cfg_path)
    summary = run_summary(run_dir)
    how = divergence(summary)
    if how is not None and not resume:  # retrained, whatever its configuration (e.g. a lower --lr)
        log.warning(f"{run_dir} holds a run that diverged ({how}); training it afresh")
        return "new"
    if "train" in old and not summary.get("finished") and not (run_dir / "last.pt").exists():
        return "new"  # a run stopped before its first epoch ended: nothing in it to keep
    if old.get("identity") != resolved["identity"]:
        if ident is None or not grown_epochs(ident, old):
            raise UsageError(
                f"{run_dir} holds a run with another configuration or other graphs; "
                "use --force to overwrite it or --name for a new run"
            )
        if summary.get("finished") and summary.get("stop_reason") == "early stop":
            return "skipped"
        if resume:
            return "resume"
        raise UsageError(
            f"{run_dir} holds a run of at most {old['train']['epochs']} epochs; extend it to "
            f"{ident['epochs']} with --resume, or restart with --force"
        )
    if summary.get("finished", False):
        return "new" if _damaged(run_dir) else "skipped"
    if resume:
        return "resume"
    raise UsageError(f"{run_dir} holds an interrupted run; continue it with --resume or restart with --force")


def _damaged(run_dir: Path) -> bool:
    """Whether a finished run's files changed since its manifest recorded them (then it is retrained;
    runs written before the record existed are trusted as before)."""
    return output_changed(run_dir, Manifest.load(run_dir)) is not None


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


def write_diverged(run_dir: Path, history: list[dict], summary: dict) -> None:
    """The metrics of a run that diverged (its finite epochs; ``summary`` says where it diverged), and no
    manifest: it is not finished."""
    write_metrics(run_dir, history, summary)
    (run_dir / MANIFEST).unlink(missing_ok=True)


BASELINE_STYLE = {"Zero": "#7f7f7f", "Mean (train)": "#bcbd22"}  # reference line colours on loss.png


def plot_loss(
    run_dir: Path, history: list[dict], title: str, baselines: dict[str, float] | None = None
) -> None:
    """loss.png: train and validation L1 per epoch (integer epoch ticks), the best epoch, a dashed
    line at each epoch whose learning rate is lower than the one before (labelled with the new rate),
    and each of ``baselines`` (name -> validation L1 of a constant baseline) as a horizontal
    dash-dotted line: what the model has to beat."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = [r["epoch"] for r in history]
    ax.plot(epochs, [r["train_l1"] for r in history], label="train L1")
    ax.plot(epochs, [r["val_l1"] for r in history], label="validation L1")
    if history:
        best = min(history, key=lambda r: r["val_l1"])
        ax.axvline(best["epoch"], color="grey", linestyle=":", label=f"best (epoch {best['epoch']})")
    rates = [(r["epoch"], r.get("lr")) for r in history]
    drops = [
        (e, lr)
        for (_, old), (e, lr) in zip(rates, rates[1:], strict=False)
        if old is not None and lr is not None and lr < old
    ]
    for k, (epoch, lr) in enumerate(drops):
        ax.axvline(epoch, color="#9467bd", linestyle="--", linewidth=0.8, label="lr drop" if k == 0 else None)
        ax.annotate(f"lr {lr:.0e}", (epoch, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -2),
                    textcoords="offset points", va="top", rotation=90, fontsize=7, color="#9467bd")  # fmt: skip
    for name, value in (baselines or {}).items():
        ax.axhline(value, color=BASELINE_STYLE.get(name, "#8c564b"), linestyle="-.", linewidth=1.0,
                   label=f"{name} baseline, val ({value:.3f})")  # fmt: skip
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel("L1 (m/s²)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(run_dir / "loss.png") as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def check_event_log(kind: str) -> None:
    """Refuse (before anything is written) an experiment log whose package is not installed."""
    if kind == "tensorboard":
        try:
            import torch.utils.tensorboard  # noqa: F401
        except ImportError as exc:
            raise OptionError(
                "log", "tensorboard needs the tensorboard package: pip install 'sgpred[tensorboard]'"
            ) from exc


class EventLog:
    """The experiment log of ``--log`` (None: none): each epoch's metrics row as TensorBoard scalars
    in event files beside metrics.csv (step = epoch), flushed every epoch so a kill keeps them.

    ``first_epoch``: the epoch this process trains first; a resumed run's later event file drops what
    an earlier one logged from there on (a killed run may have logged an epoch last.pt does not hold)."""

    SCALARS = {
        "train_l1": "loss/train_l1",
        "val_l1": "loss/val_l1",
        "lr": "lr",
        "graphs_per_s": "graphs_per_s",
    }

    def __init__(self, run_dir: Path, kind: str | None, *, first_epoch: int = 1):
        self.writer = None
        if kind == "tensorboard":
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(run_dir), purge_step=first_epoch)

    def epoch(self, row: dict[str, Any]) -> None:
        if self.writer is None:
            return
        for key, tag in self.SCALARS.items():
            self.writer.add_scalar(tag, row[key], global_step=row["epoch"])
        self.writer.add_scalar("time_s", row["time_s"], global_step=row["epoch"])
        self.writer.flush()

    def hparams(self, config: Mapping[str, Any], metrics: Mapping[str, float]) -> None:
        """The run's hyperparameters (its train config) beside its final ``metrics`` (HParams tab)."""
        if self.writer is None:
            return
        values = {f"hparam/{k}": float(v) for k, v in metrics.items() if _finite(v)}
        self.writer.add_hparams(hparam_values(config), values, run_name="hparams")  # a sub-run, as torch does
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def portable_config(resolved: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """config.json's content: ``resolved`` with its ``ModelConfig`` as the stored dict (``to_dict``) and
    the graphs' path as the run folder records it, relative when the graphs lie in the run's workspace
    (the runs folder's parent; ``sgpred.workspace.record_path``), so a workspace moved or copied whole
    scores its own graphs. ``load_run_config`` reads it back."""
    stored = {**resolved, "model_config": model_config_of(resolved).to_dict()}
    graphs = stored.get("graphs")
    if not isinstance(graphs, dict) or not isinstance(graphs.get("path"), str):
        return stored
    path = record_path(graphs["path"], run_dir, within=Path(run_dir).parent.parent)
    return {**stored, "graphs": {**graphs, "path": path}}


def model_config_of(resolved: Mapping[str, Any]) -> ModelConfig:
    """The typed model config a run's resolved config holds (sgpred.training.loop.prepare puts it there)."""
    config = resolved["model_config"]
    assert isinstance(config, ModelConfig), "a resolved run config holds its ModelConfig"
    return config


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def hparam_values(config: Mapping[str, Any]) -> dict[str, bool | int | float | str]:
    """A train config as TensorBoard hparams: numbers, strings and bools as they are, the rest
    (None, lists) as text."""
    out: dict[str, bool | int | float | str] = {}
    for key, value in sorted(config.items()):
        plain = isinstance(value, bool | int | float | str) and not (
            isinstance(value, float) and not math.isfinite(value)
        )
        out[key] = value if plain else json.dumps(value, default=str)
    return out


def final_metrics(summary: Mapping[str, Any]) -> dict[str, float]:
    """What a finished run's hparams are shown with: best validation L1, its epoch, the epochs run, the
    training time."""
    keys = {"best_val_l1": "best_val_l1", "best_epoch": "best_epoch", "epochs_run": "epochs_run",
            "train_time_s": "train_time_s"}  # fmt: skip
    return {name: float(summary[key]) for name, key in keys.items() if _finite(summary.get(key))}


def log_test_metrics(
    run_dir: Path, config: Mapping[str, Any], split: str, metrics: Mapping[str, float]
) -> Path | None:
    """eval's figures of a run trained with ``--log tensorboard`` (None otherwise, and when the package
    is missing): ``<split>/<metric>`` scalars at the run's best epoch and the hparams with them and the
    final ones, in ``run_dir/eval`` (another TensorBoard run beside the training's)."""
    train = train_config_of(config)
    if train.log != "tensorboard":
        return None
    try:
        check_event_log("tensorboard")
    except OptionError:
        return None
    summary = run_summary(run_dir)
    step = int(summary.get("best_epoch") or 0)
    log = EventLog(run_dir / "eval", "tensorboard", first_epoch=step)
    try:
        assert log.writer is not None
        for key, value in metrics.items():
            if _finite(value):
                log.writer.add_scalar(f"{split}/{key}", float(value), global_step=step)
        log.hparams(
            train.to_dict(), {**final_metrics(summary), **{f"{split}_{k}": v for k, v in metrics.items()}}
        )
    finally:
        log.close()
    return run_dir / "eval"


def write_manifest(run_dir: Path, resolved: dict, summary: dict) -> None:
    """The workspace manifest of a finished run (stage "train", fingerprint = the run's identity), as a
    stage's is made (``Manifest.of_output``) but written in place: the run folder is not renamed into
    place at the end (see the module docstring)."""
    Manifest.of_output(
        run_dir,
        "train",
        resolved["train"],
        {"graphs": resolved["graphs"]["fingerprint"]},
        fingerprint=resolved["identity"],
        counts={"epochs": summary["epochs_run"], "train_samples": summary.get("train_samples", 0)},
        info={"model_config": model_config_of(resolved).to_dict(), "best_val_l1": summary["best_val_l1"]},
        duration_s=summary.get("wall_s", 0.0),
    ).save(run_dir)


def config_model(config: Mapping[str, Any]) -> str:
    """The model a run's config.json names: ``train.model``, else ``model_config.model``; "?" for none
    (a baseline). The one reading of it, for every "which model, is it a forecast run" question."""
    train = config.get("train") or {}
    model = train.get("model") or (config.get("model_config") or {}).get("model") or config.get("model")
    return "?" if model is None else str(model)


def is_forecast_run(run_dir: str | Path) -> bool:
    """A run of a forecast model (``train --model forecast``, the registry's ``forecast`` flag): scored by
    ``eval --report forecast`` (sgpred.forecast), not by the acceleration reports. False for a folder
    whose config.json is missing or unreadable."""
    try:
        config = read_json(Path(run_dir) / "config.json")
    except (OSError, ValueError):
        return False
    return isinstance(config, dict) and is_forecast_model(config_model(config))
