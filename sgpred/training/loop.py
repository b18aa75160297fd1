"""The training loop: the paper's protocol, run folders, checkpoints, exact resume.

``train`` runs the steps: prepare (graphs, dataset, target, split, identity) -> check the run folder
(new, resume or skip; sgpred.training.run_folder describes the folder) -> set up (samples, model,
optimizer, restore last.pt or start fresh, batching, config.json) -> epochs (train, validate, record in
the ``TrainState``, checkpoint) until the maximum or early stop -> finish (summary, manifest).

All ``.pt`` files are dicts of tensors and plain values, loadable with torch.load(weights_only=True).
Protocol: Adam, ReduceLROnPlateau(factor, patience) on the validation L1, early stop after ``patience``
epochs without improvement, gradient norm clipped, L1 loss = mean over the labelled target nodes of
a batch. Each epoch's sample order comes from ``EpochSampler`` (shuffled chunks of consecutive targets
for the recurrent model, plain shuffling for single step). Validation L1 sums over all nodes of the split (not a mean of batch means).

Under several ranks (torchrun, or ``--nproc``: sgpred.training.distributed) the same steps run on every
rank, each on its slice of every global batch, with DDP summing the gradients; rank 0 alone decides
whether the run is new, resumed or skipped, writes the folder and reports progress. A one-process run
takes none of those paths (``Training.group`` is None).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch

from sgpred import __version__
from sgpred.errors import DataError, OptionError, TrainingDiverged
from sgpred.forecast.train_cases import forecast_split, open_run_cases
from sgpred.io import check_writable, save_torch, write_json
from sgpred.models import build_model, is_forecast_model, model_config
from sgpred.scene.reader import GraphsFolder, open_graphs, select_dataset
from sgpred.scene.targets import parse_target
from sgpred.scene.tensors import torch_load_problem
from sgpred.training import distributed, protocols
from sgpred.training.config import TrainConfig, auto_batch_chunk, auto_batch_size, identity
from sgpred.training.data import (
    Samples,
    apply_run_labels,
    load_flat,
    make_samples,
    resolve_target,
    run_label_columns,
)
from sgpred.training.devices import auto_threads, pick_device
from sgpred.training.flatstore import sequential_reads
from sgpred.training.run_folder import (
    DIVERGED,
    EventLog,
    RunStart,
    check_event_log,
    check_existing,
    final_metrics,
    finished_summary,
    model_config_of,
    plot_loss,
    portable_config,
    recorded_threads,
    start_fresh,
    write_diverged,
    write_manifest,
    write_metrics,
)
from sgpred.training.sampler import EpochSampler, rank_share
from sgpred.training.splits import make_split, split_method, time_gap
from sgpred.workspace import output_lock

CHECKPOINT_FORMAT = 1
FORECAST_CHUNK = 8  # a forecast run's default sampler chunk: about one frame's cases (INTERACTION)


def set_determinism(seed: int, device: torch.device, threads: int = 0) -> int:
    """Seed torch, force deterministic kernels, fix the CPU thread count (0: auto_threads()).

    The thread count is part of determinism on CPU (reduction order): it is recorded in the run, and
    a resumed run keeps the count it started with.

    Deterministic mode would also fill every new tensor with NaN, a debugging aid that makes reads of
    uninitialised memory visible; that costs a fill per allocation (about 85 per recurrent step,
    6% of a default Recurrent15 step on 2 cores) and changes no result of code that writes what it
    allocates, as sgpred's does (a test trains with the fill on and off and compares bit for bit).
    So it is switched off; the kernels stay deterministic. ``train`` restores the caller's settings.
    """
    n = threads or auto_threads()
    torch.set_num_threads(n)
    torch.manual_seed(seed)
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)  # scatter has no deterministic CUDA kernel
    else:
        torch.use_deterministic_algorithms(True)
    torch.utils.deterministic.fill_uninitialized_memory = False
    return n


def determinism_settings() -> tuple[int, bool, bool]:
    """The process's (threads, deterministic algorithms, NaN fill), for restoring them afterwards."""
    return (
        torch.get_num_threads(),
        torch.are_deterministic_algorithms_enabled(),
        torch.utils.deterministic.fill_uninitialized_memory,
    )


def restore_determinism(saved: tuple[int, bool, bool]) -> None:
    torch.set_num_threads(saved[0])
    torch.use_deterministic_algorithms(saved[1])
    torch.utils.deterministic.fill_uninitialized_memory = saved[2]


def masked_l1(pred: torch.Tensor, batch) -> tuple[torch.Tensor, int]:
    """L1 over the batch's labelled target nodes; a multi-output batch (``y_multi``): over the
    labelled entries of all K columns of those nodes -> (mean, entries)."""
    if batch.y_multi is not None:
        err = (pred - batch.y_multi).abs()[batch.target][batch.y_multi_mask[batch.target]]
        return err.mean(), int(err.numel())
    err = (pred - batch.y).abs()[batch.target]
    return err.mean(), int(err.numel())


def train_step(
    model: torch.nn.Module, batch, opt: torch.optim.Optimizer, clip: float
) -> tuple[torch.Tensor, int]:
    """One optimiser step on ``batch``: L1 loss (a model's own ``training_loss``: the forecaster's),
    backward, gradient-norm clipping, step -> (loss, nodes or cases)."""
    own_loss = getattr(model, "training_loss", None)
    loss, n = own_loss(batch) if own_loss is not None else masked_l1(model(batch), batch)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
    opt.step()
    return loss, n


@torch.no_grad()
def evaluate(model: torch.nn.Module, samples: Samples, batch_size: int) -> dict[str, float]:
    """L1 and MSE summed over every labelled target node of ``samples`` (then divided once).

    ``batch_size`` counts graphs (a recurrent sample of T frames is T graphs), bounding memory.
    A multi-output run: the mean over its columns of each column's L1 and MSE. Forecast cases
    (sgpred.forecast.model_data): ``l1`` is their minADE_K (m)."""
    if not isinstance(samples, Samples):  # forecast cases
        return samples.evaluate(model, batch_size)
    if samples.flat.y_multi is not None:
        abs_k, sq_k, count_k = column_error_sums(model, samples, batch_size)
        n = count_k.clamp(min=1)
        return {"l1": float((abs_k / n).mean()), "mse": float((sq_k / n).mean()), "nodes": int(count_k.max())}
    abs_sum, sq_sum, count = error_sums(model, samples, batch_size)
    return {"l1": abs_sum / max(count, 1), "mse": sq_sum / max(count, 1), "nodes": count}


def baseline_l1(train_s: Samples, val_s: Samples) -> dict[str, float]:
    """The validation L1 of the constant baselines fitted on the training split (Zero: no acceleration;
    Mean (train): the mean training label), drawn as reference lines on loss.png; {} for a
    multi-output run, a forecast run (its validation metric is minADE in metres, not an L1 of
    accelerations) or a split without labelled target nodes."""
    if not isinstance(train_s, Samples) or not isinstance(val_s, Samples):
        return {}
    if train_s.flat.y_multi is not None or not len(train_s) or not len(val_s):
        return {}
    train, val = train_s.target_labels().double(), val_s.target_labels().double()
    if not len(train) or not len(val):
        return {}
    mean = float(train.mean())
    return {"Zero": float(val.abs().mean()), "Mean (train)": float((val - mean).abs().mean())}


@torch.no_grad()
def column_error_sums(
    model: torch.nn.Module, samples: Samples, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(K,) float64 summed absolute and squared errors and (K,) labelled entries per column of a
    multi-output run's samples."""
    model.eval()
    k = samples.flat.y_multi.shape[1] if samples.flat.y_multi is not None else 1
    sums = torch.zeros(3, k, dtype=torch.float64)
    rows = torch.arange(len(samples), device=samples.seq.device)
    for chunk in rows.split(max(1, batch_size // samples.seq_len)):
        batch = samples.batch(chunk)
        assert batch.y_multi is not None and batch.y_multi_mask is not None
        valid = batch.y_multi_mask[batch.target].double()
        err = (model(batch) - batch.y_multi)[batch.target].double() * valid
        sums += torch.stack([err.abs().sum(0), (err * err).sum(0), valid.sum(0)]).cpu()
    return sums[0], sums[1], sums[2]


@torch.no_grad()
def error_sums(
    model: torch.nn.Module, samples: Samples, batch_size: int, rows: torch.Tensor | None = None
) -> tuple[float, float, int]:
    """(summed absolute error, summed squared error, nodes) over the labelled target nodes of the
    samples ``rows`` (default: all), in chunks of ``batch_size`` graphs."""
    model.eval()
    abs_sum = sq_sum = 0.0
    count = 0
    if rows is None:
        rows = torch.arange(len(samples), device=samples.seq.device)
    for chunk in rows.split(max(1, batch_size // samples.seq_len)):
        batch = samples.batch(chunk)
        err = (model(batch) - batch.y)[batch.target]
        abs_sum += float(err.abs().sum())
        sq_sum += float((err * err).sum())
        count += int(err.numel())
    return abs_sum, sq_sum, count


@torch.no_grad()
def predict_samples(
    model: torch.nn.Module, samples: Samples, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """(flat node ids, predictions) of the labelled target nodes of every sample's last frame."""
    model.eval()
    nodes, preds = [], []
    rows = torch.arange(len(samples), device=samples.seq.device)
    for chunk in rows.split(max(1, batch_size // samples.seq_len)):
        batch = samples.batch(chunk)
        pred = model(batch)
        nodes.append(batch.last_nodes[batch.target])
        preds.append(pred[batch.target])
    return torch.cat(nodes).cpu(), torch.cat(preds).cpu()


RETRAIN = "retrain with `sgpred train --force`"


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A best.pt / last.pt, read with torch's safe loader; anything else is one DataError naming it."""
    if not path.exists():
        raise DataError("run has no checkpoint; train it first (`sgpred train`)", path=path)
    try:
        data = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # never torch's multi-line advice to load with weights_only=False
        raise DataError(f"not a sgpred checkpoint ({torch_load_problem(exc)}); {RETRAIN}", path=path) from exc
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise DataError(f"not an sgpred checkpoint of this version; {RETRAIN}", path=path)
    return data


@dataclass
class TrainResult:
    run_dir: Path
    status: str  # "trained", "resumed", "skipped"
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class Callbacks:
    """Hooks into the loop (library code never prints); sgpred.training.stage turns them into progress."""

    on_start: Callable[[dict], None] | None = None  # {"name", "epochs", "start_epoch", "batches"}
    on_batch: Callable[[int, int], None] | None = None  # (batches done, batches per epoch)
    on_epoch: Callable[[dict], None] | None = None  # the metrics row


def sample_window(cfg: TrainConfig) -> int:
    """Frames one sample spans: (seq - 1) * stride + 1."""
    return (int(cfg.seq or 1) - 1) * cfg.stride + 1


def prepare(
    cfg: TrainConfig, graphs_dir: Path, cases_dir: Path | None = None
) -> tuple[GraphsFolder, dict, dict, dict]:
    """Open the graphs (and a forecast run's cases, default the graphs' sibling ``cases``), choose the
    dataset, target and split; returns (folder, split, resolved config, what the identity hashes). The
    resolved config is config.json's content with its ``model_config`` a typed ``ModelConfig``
    (``run_folder.portable_config`` stores its ``to_dict``)."""
    folder = select_dataset(open_graphs(graphs_dir), cfg.dataset)
    cases = None
    if is_forecast_model(cfg.model):
        cases = open_run_cases(cases_dir or Path(graphs_dir).parent / "cases", folder)
    target = resolve_target(cfg.target, folder.datasets)
    labels = run_label_columns(cfg.horizon, cfg.lateral, folder.target_names)
    gap = time_gap(sample_window(cfg), label_frames(folder, labels)) if cfg.split_by == "time" else 0
    split = make_split(folder.index, cfg.seed, cfg.fractions, by=cfg.split_by, gap=gap)
    method = split_method(folder.index, cfg.split_by)
    mcfg = model_config(
        cfg.model,
        len(folder.node_features),
        len(folder.edge_features),
        **cfg.model_options(),
        outputs=len(labels[0]) if labels else 1,
        forecast=None if cases is None else cases.model_keys,
    )
    resolved: dict[str, Any] = {
        "train": cfg.to_dict(),
        "target_resolved": target,
        "dataset_resolved": folder.datasets,
        "model_config": mcfg,
        "graphs": {
            "path": str(Path(graphs_dir).resolve()),
            "fingerprint": folder.fingerprint,
            **folder.layout(),
        },
        "split_method": method,
        "split": {
            "method": method,
            "seed": cfg.seed,
            "fractions": cfg.fractions,
            "scenes": {k: len(v) for k, v in split.items()},
            **({"gap_frames": gap} if cfg.split_by == "time" else {}),
        },
        "sgpred_version": __version__,
    }
    if labels is not None:  # the label columns of --horizon / --lateral (absent for the paper's y)
        resolved["labels"] = {"columns": labels[0], "primary": labels[1]}
    ident = dict(resolved["train"])
    ident.update(graphs_fingerprint=folder.fingerprint, layout=folder.layout(), split=split)
    if cases is not None:  # a forecast run: its cases are an input like the graphs
        resolved["cases"] = {"path": str(cases.path.resolve()), "fingerprint": cases.fingerprint}
        ident.update(cases_fingerprint=cases.fingerprint)
    resolved["identity"] = identity(ident)
    return folder, split, resolved, ident


def label_frames(folder: GraphsFolder, labels: tuple[list[str], str] | None) -> int:
    """Frames the run's labels look ahead: the paper's label horizon, or the longest of its label
    columns (``--horizon``: a time split's gap must cover it, else train labels see the val block)."""
    period = folder.targets.get("frame_period_ms")
    if labels is None or isinstance(period, bool) or not isinstance(period, int | float) or period <= 0:
        return folder.label_horizon

    return max(round(parse_target(c)[1] * 1000.0 / period) for c in labels[0])


def samples_for(
    folder: GraphsFolder,
    scenes: list[str],
    cfg: TrainConfig,
    target: str,
    split: str,
    cases_path: str | Path | None = None,
) -> Samples:
    """The samples of ``scenes`` as run ``cfg`` sees them (a forecast run: its cases at ``cases_path``)."""
    if is_forecast_model(cfg.model):  # the split's cases joined to their graphs
        if cases_path is None:
            raise DataError("a forecast run's samples need its cases folder", key="cases")
        return forecast_split(folder, scenes, cfg, Path(cases_path), split)  # type: ignore[return-value]
    flat = load_flat(folder, scenes, relations=cfg.relations)
    flat = apply_run_labels(flat, cfg)  # --horizon / --lateral: the label columns it trains on
    return make_samples(
        flat, seq=int(cfg.seq or 1), stride=cfg.stride, every=cfg.every, target=target, split=split
    )


@dataclass
class TrainState:
    """What the epochs change besides the weights; saved in last.pt (these keys, in this order)."""

    epoch: int = 0  # epochs finished
    best_val: float = math.inf
    best_epoch: int = 0
    since_best: int = 0  # epochs without improvement
    history: list[dict] = field(default_factory=list)  # the metrics rows

    @classmethod
    def from_checkpoint(cls, ck: dict[str, Any]) -> TrainState:
        return cls(**{f.name: ck[f.name] for f in fields(cls)})

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def record(self, row: dict) -> bool:
        """Append an epoch's row; True when its validation L1 is the best so far."""
        self.history.append(row)
        self.epoch = row["epoch"]
        if row["val_l1"] < self.best_val:
            self.best_val, self.best_epoch, self.since_best = row["val_l1"], row["epoch"], 0
            return True
        self.since_best += 1
        return False

    def stop_reason(self, patience: int | None) -> str:
        """Why the epochs ended; ``patience`` None: no early stop (a fixed budget)."""
        return "early stop" if patience is not None and self.since_best >= patience else "max epochs"

    def summary(self, *, stop_reason: str, finished: bool, train_time: float, graphs: int) -> dict[str, Any]:
        return {
            "finished": finished,
            "stop_reason": stop_reason,
            "epochs_run": self.epoch,
            "best_epoch": self.best_epoch,
            "best_val_l1": self.best_val,
            "train_time_s": train_time,
            "train_graphs_per_s": graphs / train_time if train_time > 0 else 0.0,
        }


@dataclass
class Training:
    """One run in progress: its folder and resolved config, data, model, optimizer and state."""

    cfg: TrainConfig
    run_dir: Path
    resolved: dict[str, Any]  # what config.json holds (its model config typed: portable_config stores it)
    device: torch.device
    train_s: Samples
    val_s: Samples
    model: torch.nn.Module
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler | torch.optim.lr_scheduler.ReduceLROnPlateau
    shuffle: torch.Generator  # the epochs' sample order
    state: TrainState = field(default_factory=TrainState)
    batch_size: int = 0
    batch_chunk: int = 0
    sampler: EpochSampler | None = None
    load_s: float = 0.0  # seconds to load the samples
    t_run: float = 0.0  # perf_counter() when the epochs began
    train_time: float = 0.0  # seconds in training steps, this process
    graphs_seen: int = 0  # graphs trained on, this process
    group: distributed.Group | None = None  # the ranks (None: one process)
    ddp: torch.nn.Module | None = None  # the model in DDP, for the training steps of a rank
    target_counts: torch.Tensor | None = None  # (S,) target nodes per training sample (with a group)
    baselines: dict[str, float] = field(default_factory=dict)  # name -> validation L1 (baseline_l1)

    @property
    def writes(self) -> bool:
        """Whether this process writes the run folder (rank 0, or the one process)."""
        return self.group is None or self.group.writes

    @property
    def num_batches(self) -> int:
        return math.ceil(len(self.train_s) / self.batch_size)


def train(
    cfg: TrainConfig,
    graphs_dir: str | Path,
    runs_dir: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    callbacks: Callbacks | None = None,
    cases: str | Path | None = None,
) -> TrainResult:
    """Train (or resume, or skip) the run ``runs_dir/<name>``; see the module docstring. ``cases``: a
    forecast run's cases folder (default: ``cases`` beside the graphs folder)."""
    cb = callbacks or Callbacks()
    group = distributed.current()
    if group is not None and not group.writes:
        cb = Callbacks()  # progress is rank 0's
    cfg = cfg.resolved(graphs=graphs_dir)
    if cfg.log is not None:
        check_event_log(cfg.log)  # before anything is written
    folder, split, resolved, ident = prepare(cfg, Path(graphs_dir), None if cases is None else Path(cases))
    if group is not None and len(resolved.get("labels", {}).get("columns", ())) > 1:
        raise OptionError("horizon", "a multi-output run (several label columns) trains in one process only")
    if group is not None and is_forecast_model(cfg.model):
        raise OptionError("nproc", "the forecast model trains in one process only")
    name = cfg.name or cfg.default_name()
    cfg = replace(cfg, name=name)
    resolved["train"] = cfg.to_dict()
    run_dir = Path(runs_dir) / name
    writer = group is None or group.writes  # rank 0 (or the one process)
    if writer:
        check_writable(run_dir, folder=True)  # before any work (the flat store is written on loading)
    # one writer per run folder: a second process waits (or fails, --no-wait)
    with output_lock(run_dir) if writer else nullcontext():
        return _train_run(
            cfg, folder, split, resolved, ident, run_dir, resume=resume, force=force, cb=cb, group=group
        )


def _train_run(
    cfg: TrainConfig,
    folder: GraphsFolder,
    split: dict[str, list[str]],
    resolved: dict[str, Any],
    ident: dict[str, Any],
    run_dir: Path,
    *,
    resume: bool,
    force: bool,
    cb: Callbacks,
    group: distributed.Group | None = None,
) -> TrainResult:
    """Start, resume or skip the run in ``run_dir`` (its lock held) and train it to its end."""
    start, recorded = _start(run_dir, resolved, ident, resume=resume, force=force, cfg=cfg, group=group)
    if start == "skipped":
        return TrainResult(run_dir, "skipped", finished_summary(run_dir))

    device = pick_device(cfg.device) if group is None else group.device(cfg.device)
    saved = determinism_settings()
    try:
        threads = cfg.threads or recorded
        default = auto_threads(cfg.batch_size) if group is None else group.threads(cfg.batch_size)
        threads = set_determinism(cfg.seed, device, threads or default)
        resolved["runtime"] = {"device": str(device), "threads": threads, "torch": torch.__version__}
        if group is not None:
            resolved["runtime"]["world_size"] = group.world
        run = _set_up(cfg, folder, split, resolved, run_dir, device, resume=start == "resume", group=group)
        _run_epochs(run, cb)
        summary = _finish(run)
        if group is not None:
            group.settle()  # the others return once rank 0 has written the finished run
        return TrainResult(run_dir, "resumed" if start == "resume" else "trained", summary)
    finally:  # the process (a demo, a notebook) gets its own settings back
        restore_determinism(saved)


def _start(
    run_dir: Path,
    resolved: dict[str, Any],
    ident: dict[str, Any],
    *,
    resume: bool,
    force: bool,
    cfg: TrainConfig,
    group: distributed.Group | None,
) -> tuple[RunStart, int]:
    """(new / resume / skipped, the thread count a resumed run recorded when none is asked for):
    decided by rank 0 (or the one process); the other ranks get it at the first meeting point."""
    if group is not None and not group.writes:
        return group.settle()
    start = check_existing(run_dir, resolved, resume=resume, force=force, ident=ident)
    recorded = recorded_threads(run_dir) if start == "resume" and not cfg.threads else 0
    return (start, recorded) if group is None else group.settle((start, recorded))


def _set_up(
    cfg: TrainConfig,
    folder: GraphsFolder,
    split: dict[str, list[str]],
    resolved: dict[str, Any],
    run_dir: Path,
    device: torch.device,
    *,
    resume: bool,
    group: distributed.Group | None = None,
) -> Training:
    """Load the samples, build the model and optimizer, restore last.pt or start a fresh folder,
    choose the batching, and write config.json (rank 0); with ranks, meet them and join DDP."""
    t_load = time.perf_counter()
    target = resolved["target_resolved"]
    cases = resolved["cases"]["path"] if "cases" in resolved else None  # a forecast run reads its cases
    train_s = samples_for(folder, split["train"], cfg, target, "train", cases)
    val_s = samples_for(folder, split["val"], cfg, target, "val", cases)
    load_s = time.perf_counter() - t_load
    run = _build(cfg, run_dir, resolved, device, train_s, val_s)
    run.load_s = load_s
    if group is None or group.writes:  # the writer draws loss.png
        run.baselines = baseline_l1(train_s, val_s)
    if resume:
        _restore(run, load_checkpoint(run_dir / "last.pt"))  # every rank reads it
    elif group is None or group.writes:
        start_fresh(run_dir, split)
    _choose_batching(run)
    if group is None:
        write_json(run_dir / "config.json", portable_config(resolved, run_dir))
        return run
    if group.writes:
        write_json(run_dir / "config.json", portable_config(resolved, run_dir))
    group.settle()  # every rank is set up (else all stop here with the error)
    group.in_epochs = True
    run.group, run.ddp = group, group.wrap(run.model)
    run.target_counts = distributed.target_counts(run.train_s)
    return run


def _build(
    cfg: TrainConfig,
    run_dir: Path,
    resolved: dict[str, Any],
    device: torch.device,
    train_s: Samples,
    val_s: Samples,
) -> Training:
    """A fresh model (normalisation fitted on the training split), optimizer, scheduler and shuffle."""
    model = build_model(model_config_of(resolved))
    protocols.configure_backward(model, cfg, train_s.seq_len)
    if cfg.normalize:
        fit = getattr(model, "fit_normalization", None) or model.encoder.fit_normalization
        with sequential_reads(train_s.flat):  # a mapped store read front to back
            fit(train_s.flat.x, train_s.flat.edge_attr)
    model.to(device)
    train_s.to(device)
    val_s.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, fused=True)
    batch_size = cfg.batch_size or auto_batch_size(len(train_s))  # the scheduler's steps need it
    sched = protocols.make_scheduler(cfg, opt, math.ceil(len(train_s) / batch_size))
    shuffle = torch.Generator().manual_seed(cfg.seed)
    return Training(
        cfg, run_dir, resolved, device, train_s, val_s, model, opt, sched, shuffle, batch_size=batch_size
    )


def _restore(run: Training, ck: dict[str, Any]) -> None:
    """Continue exactly where last.pt left off: weights, optimizer, scheduler, RNG states, epochs."""
    run.model.load_state_dict(ck["model"])
    run.opt.load_state_dict(ck["optimizer"])
    run.sched.load_state_dict(ck["scheduler"])
    run.shuffle.set_state(ck["rng_shuffle"])
    torch.set_rng_state(ck["rng_torch"])
    run.state = TrainState.from_checkpoint(ck)


def _choose_batching(run: Training) -> None:
    """Record the batch size (chosen in _build) and choose the sampler chunk (the configured one, or
    the default for this split)."""
    cfg, train_s = run.cfg, run.train_s
    run.resolved["batch_size_resolved"] = run.batch_size
    # forecast cases: chunks of consecutive cases (those of one frame share its window)
    chunk = (
        FORECAST_CHUNK
        if is_forecast_model(cfg.model)
        else auto_batch_chunk(train_s.seq_len, cfg.stride, cfg.every)
    )
    run.batch_chunk = cfg.batch_chunk or chunk
    run.resolved["batch_chunk_resolved"] = run.batch_chunk
    run.sampler = EpochSampler(train_s, run.batch_chunk, cfg.order)


def _run_epochs(run: Training, cb: Callbacks) -> None:
    """Epochs until the maximum, or (the paper protocol) until ``patience`` epochs brought no improvement."""
    if cb.on_start:
        cb.on_start(
            {
                "name": run.run_dir.name,
                "epochs": run.cfg.epochs,
                "start_epoch": run.state.epoch,
                "batches": run.num_batches,
                "train_samples": len(run.train_s),
                "val_samples": len(run.val_s),
                # what train_l1 / val_l1 hold: the forecaster's loss and validation minADE_6 (m)
                "metrics": ("loss", "minADE_6") if is_forecast_model(run.cfg.model) else ("L1", "L1"),
            }
        )
    run.t_run = time.perf_counter()
    log = EventLog(run.run_dir, run.cfg.log if run.writes else None, first_epoch=run.state.epoch + 1)
    try:
        while run.state.epoch < run.cfg.epochs and not _patience_spent(run):
            row = _epoch(run, cb)
            improved = run.state.record(row)
            if run.writes:
                _checkpoint(run, improved)
            log.epoch(row)
            if cb.on_epoch:
                cb.on_epoch(row)
    finally:
        log.close()
    if run.group is not None:
        run.group.in_epochs = False  # every rank stopped at the same epoch: they meet again


def _patience_spent(run: Training) -> bool:
    """Whether the paper's early stop ends the run (a fast run's one-cycle budget runs to its end)."""
    return protocols.stops_early(run.cfg.protocol) and run.state.since_best >= run.cfg.patience


def _epoch(run: Training, cb: Callbacks) -> dict[str, Any]:
    """Train one epoch, validate, step the scheduler -> the epoch's metrics row."""
    epoch = run.state.epoch + 1
    lr = run.opt.param_groups[0]["lr"]
    (run.ddp or run.model).train()
    t0 = time.perf_counter()
    t_batches = 0.0
    abs_sum: float = 0.0
    count: float = 0  # target nodes (a float once summed over the ranks)
    n_batches = run.num_batches
    assert run.sampler is not None  # _choose_batching made it
    perm = run.sampler.epoch(run.shuffle).to(run.device)
    per_batch = protocols.per_batch(run.cfg.protocol)
    samples = _training_samples(run, epoch)
    for k, rows in enumerate(perm.split(run.batch_size)):
        t_batch, step_sum, n = _step(run, samples, rows)
        if per_batch:
            run.sched.step()
        if run.group is None:  # ranks: at the epoch's end, where they all see the same sums
            _check_finite(run, "train L1", step_sum, f"epoch {epoch}, batch {k + 1} of {n_batches}")
        t_batches += t_batch
        abs_sum += step_sum
        count += n
        if cb.on_batch and (k % 20 == 0 or k == n_batches - 1):
            cb.on_batch(k + 1, n_batches)
    if run.group is not None:
        abs_sum, count = run.group.sum([abs_sum, count])
    _check_finite(run, "train L1", abs_sum, f"epoch {epoch}")
    epoch_time = time.perf_counter() - t0
    if run.group is None:
        val = evaluate(run.model, run.val_s, run.cfg.eval_batch_size)
    else:
        val = _evaluate_shared(run)
    _check_finite(run, "validation L1", val["l1"], f"epoch {epoch}")
    if not per_batch:
        run.sched.step(val["l1"])
    graphs = len(samples) * samples.seq_len
    run.train_time += epoch_time
    run.graphs_seen += graphs
    return {
        "epoch": epoch,
        "train_l1": abs_sum / max(count, 1),
        "val_l1": val["l1"],
        "lr": lr,
        "time_s": time.perf_counter() - t0,
        "load_s": t_batches,
        "graphs_per_s": graphs / max(epoch_time, 1e-9),
    }


def _training_samples(run: Training, epoch: int) -> Samples:
    """The training split as ``epoch`` trains on it: its samples' latest ``history_length`` scenes (all
    of them but in a fast run's history warm-up; forecast cases always whole)."""
    if not isinstance(run.train_s, Samples):
        return run.train_s
    return run.train_s.latest(protocols.history_length(run.cfg, epoch, run.train_s.seq_len))


def _check_finite(run: Training, what: str, value: float, where: str) -> None:
    """Stop a run whose loss turned non-finite, at once: its metrics say where (rank 0 writes them),
    its checkpoints stay those of its last finite epoch, and a TrainingDiverged says what to change."""
    if math.isfinite(value):
        return
    state = run.state
    how = f"{what} became {value} in {where}"
    if run.writes:
        summary = state.summary(
            stop_reason=DIVERGED, finished=False, train_time=run.train_time, graphs=run.graphs_seen
        )
        write_diverged(run.run_dir, state.history, {**summary, DIVERGED: how})
    kept = (
        f"last.pt (epoch {state.epoch}) and best.pt (epoch {state.best_epoch}) are kept"
        if state.epoch
        else "no epoch had finished, so it has no checkpoint"
    )
    raise TrainingDiverged(
        f"the run diverged: {how}; train it again with a lower --lr (this run's: {run.cfg.lr:g}); {kept}",
        path=run.run_dir,
    )


def _step(run: Training, samples: Samples, rows: torch.Tensor) -> tuple[float, float, int]:
    """One optimiser step on the global batch ``rows`` of ``samples`` (the training split, or its latest
    scenes in a history warm-up) -> (seconds spent building the batch, summed L1, target nodes) of this
    process's part: all of it, or this rank's slice (``rank_share``)."""
    tb = time.perf_counter()
    if run.group is None:
        batch = samples.batch(rows)
        t_batch = time.perf_counter() - tb
        loss, n = train_step(run.model, batch, run.opt, run.cfg.clip)
        return t_batch, float(loss.detach()) * n, n
    assert run.ddp is not None and run.target_counts is not None  # _set_up made them
    part, weight = rank_share(rows, run.group.rank, run.group.world)
    batch = samples.batch(part)
    t_batch = time.perf_counter() - tb
    nodes = int(run.target_counts[rows].sum())
    total, n = distributed.ddp_step(run.ddp, batch, run.opt, run.cfg.clip, nodes, weight)
    return t_batch, total, n


def _evaluate_shared(run: Training) -> dict[str, float]:
    """``evaluate`` over the ranks: each sums the errors of its block of the validation samples."""
    assert run.group is not None
    rows = run.group.share(len(run.val_s)).to(run.device)
    sums = error_sums(run.model, run.val_s, run.cfg.eval_batch_size, rows) if len(rows) else (0.0, 0.0, 0)
    abs_sum, sq_sum, count = run.group.sum(list(sums))
    return {"l1": abs_sum / max(count, 1), "mse": sq_sum / max(count, 1), "nodes": count}


def _checkpoint(run: Training, improved: bool) -> None:
    """best.pt when the epoch improved, last.pt and the metrics always, the loss plot every 10 epochs."""
    state, mcfg = run.state, model_config_of(run.resolved).to_dict()  # checkpoints hold plain dicts
    if improved:
        save_torch(
            run.run_dir / "best.pt",
            {
                "format": CHECKPOINT_FORMAT,
                "model": run.model.state_dict(),
                "model_config": mcfg,
                "epoch": state.epoch,
                "val_l1": state.best_val,
            },
        )
    save_torch(
        run.run_dir / "last.pt",
        {
            "format": CHECKPOINT_FORMAT,
            "model": run.model.state_dict(),
            "model_config": mcfg,
            "optimizer": run.opt.state_dict(),
            "scheduler": run.sched.state_dict(),
            "rng_shuffle": run.shuffle.get_state(),
            "rng_torch": torch.get_rng_state(),
            **state.to_dict(),
        },
    )
    summary = state.summary(
        stop_reason="running", finished=False, train_time=run.train_time, graphs=run.graphs_seen
    )
    write_metrics(run.run_dir, state.history, summary)
    if state.epoch % 10 == 0:
        plot_loss(run.run_dir, state.history, run.run_dir.name, run.baselines)


def _log_hparams(run: Training, summary: dict[str, Any]) -> None:
    """``--log tensorboard``: the run's config as hparams with its final metrics (eval adds the test
    metrics later, sgpred.training.run_folder.log_test_metrics)."""
    if run.cfg.log is None:
        return
    log = EventLog(run.run_dir, run.cfg.log, first_epoch=run.state.epoch + 1)
    try:
        log.hparams(run.resolved["train"], final_metrics(summary))
    finally:
        log.close()


def _finish(run: Training) -> dict[str, Any]:
    """The final summary, metrics, loss plot and manifest of a finished run."""
    state = run.state
    summary = state.summary(
        stop_reason=state.stop_reason(run.cfg.patience if protocols.stops_early(run.cfg.protocol) else None),
        finished=True,
        train_time=run.train_time,
        graphs=run.graphs_seen,
    )
    summary.update(
        batch_size=run.batch_size,
        batch_chunk=run.batch_chunk,
        load_s=run.load_s,
        wall_s=time.perf_counter() - run.t_run,
        train_samples=len(run.train_s),
        val_samples=len(run.val_s),
        device=str(run.device),
    )
    if run.group is not None:
        summary["world_size"] = run.group.world
    if is_forecast_model(run.cfg.model):  # what best_val_l1 holds (the other models: L1, m/s^2)
        summary["val_metric"] = "minADE_6 (m)"
    if run.writes:
        write_metrics(run.run_dir, state.history, summary)
        plot_loss(run.run_dir, state.history, run.run_dir.name, run.baselines)
        _log_hparams(run, summary)
        write_manifest(run.run_dir, run.resolved, summary)
    return summary
