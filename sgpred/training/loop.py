"""The training loop: the paper's protocol, run folders, checkpoints, exact resume.

Run folder ``runs/<name>/``::

    config.json     resolved TrainConfig + model config + graphs path/fingerprint/feature layout + split
    split.json      {"train": [...], "val": [...], "test": [...]} scene ids (how: config.json "split")
    best.pt         {"model", "model_config", "epoch", "val_l1"} at the best validation epoch
    last.pt         everything to continue: model, optimizer, scheduler, epoch, RNG states, history
    metrics.csv     one row per epoch: epoch, train_l1, val_l1, lr, time_s, load_s, graphs_per_s
    metrics.json    the same rows plus a summary (best epoch, finished, stop reason)
    loss.png        train and validation L1 per epoch
    manifest.json   written when the run finishes (stage "train")

All ``.pt`` files are dicts of tensors and plain values, loadable with torch.load(weights_only=True).
Protocol: Adam, ReduceLROnPlateau(factor, patience) on the validation L1, early stop after ``patience``
epochs without improvement, gradient norm clipped, L1 loss = mean over the labelled target nodes of
a batch. Each epoch's sample order comes from ``EpochSampler`` (shuffled chunks of consecutive targets
for the recurrent model, plain shuffling for single step). Validation L1 sums over all nodes of the split (not a mean of batch means).
"""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from sgpred import __version__
from sgpred.errors import DataError, UsageError
from sgpred.io import atomic_path, read_json, write_json
from sgpred.models import build_model, model_config
from sgpred.training.config import TrainConfig, auto_batch_chunk, auto_batch_size, identity
from sgpred.training.data import (
    GraphsFolder,
    Samples,
    load_flat,
    make_samples,
    open_graphs,
    resolve_target,
)
from sgpred.training.sampler import EpochSampler
from sgpred.training.splits import make_split, split_method

CHECKPOINT_FORMAT = 1
METRIC_COLUMNS = ("epoch", "train_l1", "val_l1", "lr", "time_s", "load_s", "graphs_per_s")


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda asked for, but torch sees no CUDA device")
    return torch.device(name)


MAX_AUTO_THREADS = 4


def auto_threads(batch_size: int | None = None) -> int:
    """The CPU threads a run gets by default: the cores this process may use, at most MAX_AUTO_THREADS;
    one for batch size 1, whose tensors are too small to split.

    Measured on 2 idle cores (docs/training.md): two threads train the default batch sizes 1.3-1.6x
    faster than one; batch size 1 was at best as fast (within 6%) and, interleaved in one process, 8-15%
    slower. More than 2 threads were not measured; the cap is a guess that the matrices here (about a
    thousand rows) gain little from more. Several trainings sharing the cores should each get
    ``--threads 1``: oversubscribed threads wait for each other.
    """
    if batch_size == 1:
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_AUTO_THREADS))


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


def select_dataset(folder: GraphsFolder, dataset: str | None) -> GraphsFolder:
    """Keep one dataset's graphs: the named one, or the only one present."""
    have = folder.datasets
    if dataset is None:
        if len(have) > 1:
            raise UsageError(f"the graphs hold several datasets ({', '.join(have)}); pick one with --dataset")
        return folder
    if dataset not in have:
        raise UsageError(f"--dataset {dataset!r} is not in the graphs (they hold {', '.join(have)})")
    index = folder.index[folder.index["dataset"] == dataset].reset_index(drop=True)
    return GraphsFolder(
        folder.root,
        folder.fingerprint,
        folder.format_version,
        folder.node_features,
        folder.edge_features,
        index,
    )


def masked_l1(pred: torch.Tensor, batch) -> tuple[torch.Tensor, int]:
    err = (pred - batch.y).abs()[batch.target]
    return err.mean(), int(err.numel())


def train_step(
    model: torch.nn.Module, batch, opt: torch.optim.Optimizer, clip: float
) -> tuple[torch.Tensor, int]:
    """One optimiser step on ``batch``: L1 loss, backward, gradient-norm clipping, step -> (loss, nodes)."""
    loss, n = masked_l1(model(batch), batch)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
    opt.step()
    return loss, n


@torch.no_grad()
def evaluate(model: torch.nn.Module, samples: Samples, batch_size: int) -> dict[str, float]:
    """L1 and MSE summed over every labelled target node of ``samples`` (then divided once).

    ``batch_size`` counts graphs (a recurrent sample of T frames is T graphs), bounding memory."""
    model.eval()
    abs_sum = sq_sum = 0.0
    count = 0
    rows = torch.arange(len(samples), device=samples.seq.device)
    for chunk in rows.split(max(1, batch_size // samples.seq_len)):
        batch = samples.batch(chunk)
        err = (model(batch) - batch.y)[batch.target]
        abs_sum += float(err.abs().sum())
        sq_sum += float((err * err).sum())
        count += int(err.numel())
    return {"l1": abs_sum / max(count, 1), "mse": sq_sum / max(count, 1), "nodes": count}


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


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise DataError("run has no checkpoint; train it first (`sgpred train`)", path=path)
    try:
        data = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:
        raise DataError(f"unreadable checkpoint: {exc}", path=path) from exc
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise DataError("not an sgpred checkpoint of this version", path=path)
    return data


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


@dataclass
class TrainResult:
    run_dir: Path
    status: str  # "trained", "resumed", "skipped"
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class Callbacks:
    """Hooks for the CLI's progress display (library code never prints)."""

    on_start: Callable[[dict], None] | None = None  # {"name", "epochs", "start_epoch", "batches"}
    on_batch: Callable[[int, int], None] | None = None  # (batches done, batches per epoch)
    on_epoch: Callable[[dict], None] | None = None  # the metrics row


def prepare(cfg: TrainConfig, graphs_dir: Path) -> tuple[GraphsFolder, dict, dict]:
    """Open the graphs, choose the dataset, target and split; returns (folder, split, resolved config)."""
    folder = select_dataset(open_graphs(graphs_dir), cfg.dataset)
    target = resolve_target(cfg.target, folder.datasets)
    split = make_split(folder.index, cfg.seed, cfg.fractions)
    mcfg = model_config(
        cfg.model,
        len(folder.node_features),
        len(folder.edge_features),
        hidden=cfg.hidden,
        edge_hidden=cfg.edge_hidden,
        phi_hidden=cfg.phi_hidden,
        steps=cfg.steps,
        conv=cfg.conv,
        edge_data=cfg.edge_data,
        heads=cfg.heads,
    )
    resolved = {
        "train": cfg.to_dict(),
        "target_resolved": target,
        "dataset_resolved": folder.datasets,
        "model_config": mcfg,
        "graphs": {
            "path": str(Path(graphs_dir).resolve()),
            "fingerprint": folder.fingerprint,
            **folder.layout(),
        },
        "split_method": split_method(folder.index),
        "split": {
            "method": split_method(folder.index),
            "seed": cfg.seed,
            "fractions": cfg.fractions,
            "scenes": {k: len(v) for k, v in split.items()},
        },
        "sgpred_version": __version__,
    }
    ident = dict(resolved["train"])
    ident.update(graphs_fingerprint=folder.fingerprint, layout=folder.layout(), split=split)
    resolved["identity"] = identity(ident)
    return folder, split, resolved


def samples_for(folder: GraphsFolder, scenes: list[str], train_cfg: dict, target: str, split: str) -> Samples:
    flat = load_flat(folder, scenes)
    return make_samples(
        flat,
        seq=int(train_cfg["seq"]),
        stride=int(train_cfg["stride"]),
        every=int(train_cfg["every"]),
        target=target,
        split=split,
    )


def train(
    cfg: TrainConfig,
    graphs_dir: str | Path,
    runs_dir: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    callbacks: Callbacks | None = None,
) -> TrainResult:
    """Train (or resume, or skip) the run ``runs_dir/<name>``; see the module docstring."""
    cb = callbacks or Callbacks()
    cfg = cfg.resolved()
    folder, split, resolved = prepare(cfg, Path(graphs_dir))
    name = cfg.name or cfg.default_name()
    resolved["train"]["name"] = name
    run_dir = Path(runs_dir) / name
    status = _check_existing(run_dir, resolved, resume=resume, force=force)
    if status == "skipped":
        return TrainResult(run_dir, "skipped", read_json(run_dir / "metrics.json")["summary"])

    device = pick_device(cfg.device)
    saved = determinism_settings()
    try:
        threads = cfg.threads or (_recorded_threads(run_dir) if status == "resume" else 0)
        threads = set_determinism(cfg.seed, device, threads or auto_threads(cfg.batch_size))
        return _train(cfg, folder, split, resolved, run_dir, status, device, threads, cb)
    finally:  # the process (a demo, a notebook) gets its own settings back
        restore_determinism(saved)


def _train(cfg, folder, split, resolved, run_dir, status, device, threads, cb) -> TrainResult:
    name = run_dir.name
    resolved["runtime"] = {"device": str(device), "threads": threads, "torch": torch.__version__}
    target = resolved["target_resolved"]
    t_load = time.perf_counter()
    train_s = samples_for(folder, split["train"], resolved["train"], target, "train")
    val_s = samples_for(folder, split["val"], resolved["train"], target, "val")
    load_time = time.perf_counter() - t_load

    model = build_model(resolved["model_config"])
    if cfg.normalize:
        model.encoder.fit_normalization(train_s.flat.x, train_s.flat.edge_attr)
    model.to(device)
    train_s.to(device)
    val_s.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, fused=True)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="min", factor=cfg.lr_factor, patience=cfg.lr_patience
    )
    shuffle = torch.Generator().manual_seed(cfg.seed)
    state = {"epoch": 0, "best_val": math.inf, "best_epoch": 0, "since_best": 0, "history": []}

    if status == "resume":
        ck = load_checkpoint(run_dir / "last.pt")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        shuffle.set_state(ck["rng_shuffle"])
        torch.set_rng_state(ck["rng_torch"])
        state = {k: ck[k] for k in state}
    else:
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        write_json(
            run_dir / "split.json",
            {k: split[k] for k in ("train", "val", "test")},
        )
    batch_size = cfg.batch_size or auto_batch_size(len(train_s))
    resolved["batch_size_resolved"] = batch_size
    batch_chunk = cfg.batch_chunk or auto_batch_chunk(train_s.seq_len, cfg.stride, cfg.every)
    resolved["batch_chunk_resolved"] = batch_chunk
    sampler = EpochSampler(train_s, batch_chunk)
    write_json(run_dir / "config.json", resolved)
    n_batches = math.ceil(len(train_s) / batch_size)
    if cb.on_start:
        cb.on_start(
            {
                "name": name,
                "epochs": cfg.epochs,
                "start_epoch": state["epoch"],
                "batches": n_batches,
                "train_samples": len(train_s),
                "val_samples": len(val_s),
            }
        )
    stop_reason = "max epochs"
    train_time = 0.0
    graphs_seen = 0
    t_run = time.perf_counter()
    while state["epoch"] < cfg.epochs:
        if state["since_best"] >= cfg.patience:
            stop_reason = "early stop"
            break
        epoch = state["epoch"] + 1
        lr = opt.param_groups[0]["lr"]
        model.train()
        t0 = time.perf_counter()
        t_batches = 0.0
        abs_sum, count = 0.0, 0
        perm = sampler.epoch(shuffle).to(device)
        for k, rows in enumerate(perm.split(batch_size)):
            tb = time.perf_counter()
            batch = train_s.batch(rows)
            t_batches += time.perf_counter() - tb
            loss, n = train_step(model, batch, opt, cfg.clip)
            abs_sum += float(loss.detach()) * n
            count += n
            if cb.on_batch and (k % 20 == 0 or k == n_batches - 1):
                cb.on_batch(k + 1, n_batches)
        epoch_time = time.perf_counter() - t0
        val = evaluate(model, val_s, cfg.eval_batch_size)
        sched.step(val["l1"])
        train_time += epoch_time
        graphs_seen += len(train_s) * train_s.seq_len
        row = {
            "epoch": epoch,
            "train_l1": abs_sum / max(count, 1),
            "val_l1": val["l1"],
            "lr": lr,
            "time_s": time.perf_counter() - t0,
            "load_s": t_batches,
            "graphs_per_s": len(train_s) * train_s.seq_len / max(epoch_time, 1e-9),
        }
        state["history"].append(row)
        state["epoch"] = epoch
        if val["l1"] < state["best_val"]:
            state.update(best_val=val["l1"], best_epoch=epoch, since_best=0)
            save_checkpoint(
                run_dir / "best.pt",
                {
                    "format": CHECKPOINT_FORMAT,
                    "model": model.state_dict(),
                    "model_config": resolved["model_config"],
                    "epoch": epoch,
                    "val_l1": val["l1"],
                },
            )
        else:
            state["since_best"] += 1
        save_checkpoint(
            run_dir / "last.pt",
            {
                "format": CHECKPOINT_FORMAT,
                "model": model.state_dict(),
                "model_config": resolved["model_config"],
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "rng_shuffle": shuffle.get_state(),
                "rng_torch": torch.get_rng_state(),
                **state,
            },
        )
        summary = _summary(
            state, stop_reason="running", finished=False, train_time=train_time, graphs=graphs_seen
        )
        write_metrics(run_dir, state["history"], summary)
        if epoch % 10 == 0:
            plot_loss(run_dir, state["history"], name)
        if cb.on_epoch:
            cb.on_epoch(row)
    else:
        if state["since_best"] >= cfg.patience:
            stop_reason = "early stop"
    summary = _summary(
        state, stop_reason=stop_reason, finished=True, train_time=train_time, graphs=graphs_seen
    )
    summary.update(
        batch_size=batch_size,
        batch_chunk=batch_chunk,
        load_s=load_time,
        wall_s=time.perf_counter() - t_run,
        train_samples=len(train_s),
        val_samples=len(val_s),
        device=str(device),
    )
    write_metrics(run_dir, state["history"], summary)
    plot_loss(run_dir, state["history"], name)
    _write_manifest(run_dir, resolved, summary)
    return TrainResult(run_dir, "resumed" if status == "resume" else "trained", summary)


def _summary(state: dict, *, stop_reason: str, finished: bool, train_time: float, graphs: int) -> dict:
    return {
        "finished": finished,
        "stop_reason": stop_reason,
        "epochs_run": state["epoch"],
        "best_epoch": state["best_epoch"],
        "best_val_l1": state["best_val"],
        "train_time_s": train_time,
        "train_graphs_per_s": graphs / train_time if train_time > 0 else 0.0,
    }


def _recorded_threads(run_dir: Path) -> int:
    """The thread count an interrupted run was started with (0 when it did not record one)."""
    return int(read_json(run_dir / "config.json").get("runtime", {}).get("threads", 0))


def _check_existing(run_dir: Path, resolved: dict, *, resume: bool, force: bool) -> str:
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


def _write_manifest(run_dir: Path, resolved: dict, summary: dict) -> None:
    from sgpred.workspace import Manifest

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
