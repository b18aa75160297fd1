"""Predictions of a trained run, for evaluation: one row per labelled target node of a split.

``predict_run(run_dir)`` reloads the run's resolved config and best checkpoint, rebuilds the same samples
(split from the run's split.json, target / every / seq / stride from its config) and returns a DataFrame::

    dataset, scene, frame, track_id, agent_type, is_ego, pred, label

Refuses, with one clear line: a run folder without a checkpoint, graphs of another format version or
feature layout than the run was trained on, a split that is empty or has no sample long enough.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, SchemaError, UsageError
from sgpred.io import read_json
from sgpred.models import model_from_checkpoint
from sgpred.scene.targets import parse_target
from sgpred.training.baseline_kinds import BY_KEY
from sgpred.training.config import train_config_of
from sgpred.training.devices import pick_device
from sgpred.training.relations import keep_relations, kept_types, parse_relations
from sgpred.workspace import recorded_path

PREDICTION_COLUMNS = ("dataset", "scene", "frame", "track_id", "agent_type", "is_ego", "pred", "label")


RUN_CONFIG_KEYS = ("train", "model_config", "graphs", "target_resolved")


def load_run_config(run_dir: str | Path, *, baseline: bool = False) -> dict[str, Any]:
    """The config.json of a run folder: a training run's resolved config (train options, model config,
    graphs layout, split method), or with ``baseline`` a stored baseline's (``sgpred.evaluation.baselines``).
    The graphs' path is this machine's: a relative one (a movable workspace) is joined to the run folder."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        hint = "not a run folder" if baseline else "not a training run"
        suffix = "" if baseline else "; train one with `sgpred train`"
        raise DataError(f"{hint} (no config.json){suffix}", path=run_dir)
    try:
        cfg = read_json(path)
    except ValueError as exc:
        raise SchemaError(f"unreadable run config: {exc}", path=path) from exc
    if baseline:
        if cfg.get("kind") != "baseline" or cfg.get("model") not in BY_KEY:
            raise SchemaError("not a baseline run (config kind/model)", path=path)
        if isinstance(cfg.get("graphs"), str):
            cfg["graphs"] = str(recorded_path(cfg["graphs"], run_dir))
        return cfg
    for key in RUN_CONFIG_KEYS:
        if key not in cfg:
            raise DataError(f"run config lacks {key!r}", path=path, key=key)
    graphs = cfg.get("graphs")
    if isinstance(graphs, dict) and isinstance(graphs.get("path"), str):  # relative to the run folder
        graphs["path"] = str(recorded_path(graphs["path"], run_dir))
    return cfg


def load_run_split(run_dir: str | Path) -> dict[str, list[str]]:
    """The scene split of a run folder, model or baseline (``split.json``: part name -> scene ids)."""
    path = Path(run_dir) / "split.json"
    if not path.exists():
        raise DataError("run has no split.json", path=run_dir)
    data = read_json(path)
    if isinstance(data, dict) and "scenes" in data and isinstance(data["scenes"], dict):
        data = data["scenes"]  # tolerate {"scenes": {...}, ...} wrappers
    if not isinstance(data, dict) or not all(isinstance(v, list) for v in data.values()):
        raise SchemaError("split.json is not a mapping of split name to scene list", path=path)
    return {str(k): [str(s) for s in v] for k, v in data.items()}


def load_model(run_dir: str | Path, device: str = "cpu"):
    """The run's model with its best weights, in eval mode."""
    from sgpred.training.loop import load_checkpoint  # lazy: keeps torch out of this module's import

    model = model_from_checkpoint(load_checkpoint(Path(run_dir) / "best.pt"))
    return model.to(device).eval()


PREDICT_BATCH = 512
"""Graphs per prediction batch (a recurrent sample of T frames counts T). Fixed: the last bits of a
prediction depend on its batch (on the CPU the convolution leaves out input columns that are zero across
the batch, sgpred.models.layers._live_columns), and eval's cache and reports stay comparable only with
one batching. 512 graphs run faster per sample than training's batches (measured: benchmarks/bench_eval.py)."""


class FlatCache:
    """The flat graphs of the splits read last, kept for the next calls on the same scenes: the models
    and baselines of one eval that share a split read it once (``predict_run``, ``target_nodes``).

    At most ``capacity`` splits (the least recently used goes first, before the next is read), so
    memory stays bounded; eval keeps two (the test splits of two datasets, whose baselines it scores
    before their models)."""

    def __init__(self, capacity: int = 1) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._flats: dict[tuple, Any] = {}  # oldest first
        self._folders: dict[tuple, Any] = {}
        self.reads = 0  # splits read (not taken from the cache), for tests and benchmarks

    def open(self, root: str | Path) -> Any:
        """``open_graphs(root)``, opened once while its manifest and index files are unchanged."""
        from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

        path = Path(root).resolve()
        try:
            stamp = tuple((st.st_size, st.st_mtime_ns) for st in (p.stat() for p in _folder_files(path)))
        except OSError:  # not a graphs folder: open_graphs says what is wrong
            return open_graphs(root)
        key = (str(path), stamp)
        with self._lock:
            if key not in self._folders:
                self._folders = {key: open_graphs(root)}  # the last folder only
            return self._folders[key]

    def load(self, folder: Any, scenes: Sequence[str]) -> Any:
        """``load_flat(folder, scenes)``, or the same object again for the same graphs and scenes."""
        from sgpred.training.data import load_flat  # lazy: keeps torch out of this module's import

        key = (str(Path(folder.root).resolve()), folder.fingerprint, tuple(scenes))
        with self._lock:
            flat = self._flats.pop(key, None)
            if flat is None:
                while len(self._flats) >= max(1, self.capacity):  # free before reading the next
                    self._flats.pop(next(iter(self._flats)))
                flat = load_flat(folder, list(scenes))
                self.reads += 1
            self._flats[key] = flat  # the most recent last
            return flat

    def clear(self) -> None:
        with self._lock:
            self._flats = {}
            self._folders = {}


def _folder_files(root: Path) -> tuple[Path, Path]:
    return root / "manifest.json", root / "index.parquet"


@functools.cache
def _string_dtype() -> Any:
    """The dtype pandas gives a column of Python strings (Arrow-backed ``str`` since pandas 3)."""
    return pd.DataFrame({"s": np.array(["s"], dtype=object)})["s"].dtype


def string_column(values: Sequence[str], codes: np.ndarray) -> Any:
    """``values[codes]`` as the column pandas makes of those strings: taken in Arrow where pandas keeps
    strings there (5x faster at a million rows than converting an object array; the same column)."""
    dtype = _string_dtype()
    if getattr(dtype, "storage", None) != "pyarrow" or not all(isinstance(v, str) for v in values):
        return np.asarray(values, dtype=object)[codes]
    import pyarrow as pa

    taken = pa.array(list(values), type=pa.large_string()).take(pa.array(codes, type=pa.int64()))
    return pd.array(taken, dtype=dtype)


def node_columns(flat: Any, node: np.ndarray, columns: Sequence[str] | None = None) -> dict[str, Any]:
    """The key and label columns (KEY: dataset, scene, frame, track_id, agent_type, is_ego, label) of
    flat nodes ``node``, in that order; ``columns``: only these (e.g. dataset and label for a mean)."""
    from sgpred.tracks import AGENT_TYPES  # lazy: keeps pyarrow out of this module's import

    want = set(NODE_COLUMNS if columns is None else columns)
    graph = np.searchsorted(flat.node_ptr.numpy(), node, side="right") - 1
    scene = flat.graph_scene.numpy()[graph]
    makers = {
        "dataset": lambda: string_column(flat.datasets, scene),
        "scene": lambda: string_column(flat.scenes, scene),
        "frame": lambda: flat.frame.numpy()[graph].astype(np.int64),
        "track_id": lambda: string_column(flat.track_names, flat.track.numpy()[node]),
        "agent_type": lambda: string_column(  # codes past AGENT_TYPES read "unknown"
            (*AGENT_TYPES, "unknown"), np.clip(flat.agent_type.numpy()[node], 0, len(AGENT_TYPES))
        ),
        "is_ego": lambda: flat.is_ego.numpy()[node].astype(bool),
        "label": lambda: flat.y.numpy()[node].astype(np.float64),
    }
    return {name: makers[name]() for name in NODE_COLUMNS if name in want}


NODE_COLUMNS = ("dataset", "scene", "frame", "track_id", "agent_type", "is_ego", "label")
TARGET_PRED, TARGET_LABEL = "pred:", "label:"  # prefixes of a run's per-target columns


def target_columns(flat: Any, nodes: Any, pred: Any, labels: dict | None) -> dict[str, np.ndarray]:
    """A run with label columns (config.json ``labels``: ``train --horizon`` / ``--lateral``): per
    column ``pred:<name>`` and ``label:<name>`` (NaN where that column has no label), and ``pred``, the
    primary column's prediction; {} for the paper's single output."""
    if not labels:
        return {}
    names, primary = list(labels["columns"]), labels["primary"]
    node = nodes.numpy()
    p = pred.numpy().astype(np.float64).reshape(len(node), -1)
    if flat.y_multi is not None:
        y, m = flat.y_multi.numpy()[node].astype(np.float64), flat.y_multi_mask.numpy()[node]
    else:
        y, m = flat.y.numpy()[node].astype(np.float64)[:, None], flat.y_mask.numpy()[node][:, None]
    out: dict[str, np.ndarray] = {"pred": p[:, names.index(primary)]}
    for k, name in enumerate(names):
        out[TARGET_PRED + name] = p[:, k]
        out[TARGET_LABEL + name] = np.where(m[:, k], y[:, k], np.nan)
    return out


def _run_scenes(run_dir: Path, folder: Any, split: str) -> list[str]:
    """The scenes of the run's ``split`` (train / val / test / all), checked against the graphs."""
    from sgpred.scene.reader import select_scenes  # lazy: keeps torch out of this module's import

    splits = load_run_split(run_dir)
    if split == "all":
        scenes = sorted({s for name in ("train", "val", "test") for s in splits.get(name, [])})
    elif split in ("train", "val", "test"):
        scenes = list(splits.get(split, []))
    else:
        raise UsageError(f"split must be train, val, test or all, not {split!r}")
    if not scenes:
        raise DataError(f"the run's {split} split is empty", path=run_dir / "split.json")
    return select_scenes(folder, scenes, source=run_dir / "split.json")


def check_label_columns(run_dir: Path, cfg: dict[str, Any], folder: Any) -> None:
    """Refuse graphs without the label columns a run trained on (``train --horizon`` / ``--lateral``),
    in one line naming the run, the graphs and the build-graphs options that make them (the train
    options themselves were not given to the command that predicts)."""
    wanted = list(cfg.get("labels", {}).get("columns", []))
    have = list(folder.target_names or [])
    missing = [c for c in wanted if c not in have]
    if not missing:
        return
    horizons = ",".join(dict.fromkeys(f"{parse_target(c)[1]:g}" for c in wanted))
    lateral = " --lateral" if any(parse_target(c)[0] != "a" for c in wanted) else ""
    raise DataError(
        f"run {run_dir.name} predicts the label columns {', '.join(wanted)}, which these graphs lack "
        f"(they have {', '.join(have) or 'none'}); score it on graphs built with "
        f"`sgpred build-graphs --horizons {horizons}{lateral}`",
        path=folder.root,
    )


def predict_run(
    run_dir: str | Path,
    graphs_dir: str | Path | None = None,
    split: str = "test",
    device: str = "cpu",
    *,
    batch_size: int = PREDICT_BATCH,
    stats: dict | None = None,
    flats: FlatCache | None = None,
    scenes: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Predictions of the run's best checkpoint on ``split`` (train / val / test / all).

    ``scenes``: these scenes of ``graphs_dir`` instead of the run's split (eval on other data; ``split``
    then only names them).

    ``graphs_dir``: defaults to the graphs the run was trained on. ``stats``: if given, filled with
    graphs (target frames x sequence length), samples, nodes, seconds (building the samples and running
    the model: the prediction's own time), model_seconds (the model alone) and load_seconds (reading
    the split), for throughput reports. ``flats``: a ``FlatCache`` shared with other calls (eval).
    """
    per_run = None if stats is None else [stats]
    run = Path(run_dir)
    return predict_runs(
        [run], graphs_dir, split, device, batch_size=batch_size, stats=per_run, flats=flats, scenes=scenes
    )[0]


def sample_key(run_dir: str | Path, cfg: dict[str, Any], graphs_dir: str | Path, split: str) -> tuple:
    """What a run's prediction samples are made of: its graphs, the scenes of ``split``, the sample
    options (seq, stride, every, target) and the edge types and label columns it reads. Runs with equal
    keys (the seeds of a sweep on one split) predict on the very same batches: ``predict_runs`` scores
    them in one pass."""
    train, parts = train_config_of(cfg, Path(run_dir) / "config.json"), load_run_split(run_dir)
    names = ("train", "val", "test") if split == "all" else (split,)
    scenes = sorted({s for n in names for s in parts.get(n, [])}) if split == "all" else parts.get(split, [])
    return (
        str(Path(graphs_dir).resolve()),
        tuple(scenes),
        int(train.seq or 1),
        train.stride,
        train.every,
        repr(cfg["target_resolved"]),
        tuple(kept_types(parse_relations(train.relations))),
        repr(train.horizon),
        bool(train.lateral),
        repr(cfg.get("labels")),
    )


def predict_runs(
    run_dirs: Sequence[Path],
    graphs_dir: str | Path | None = None,
    split: str = "test",
    device: str = "cpu",
    *,
    batch_size: int = PREDICT_BATCH,
    stats: Sequence[dict] | None = None,
    flats: FlatCache | None = None,
    scenes: Sequence[str] | None = None,
) -> list[pd.DataFrame]:
    """``predict_run`` of each run, in one pass: runs of one ``sample_key`` (the seeds of a sweep) share
    the split's samples, each batch is cut out once and every model predicts it, and the key columns are
    built once; each run's table is the one ``predict_run`` gives it alone, bit for bit (the same batches
    through the same model). ``stats``: one dict per run; the shared work (the samples, the batches) is
    split evenly among the runs' ``seconds``."""
    import torch

    from sgpred.scene.reader import check_same_layout  # lazy: keeps torch out of this module's import
    from sgpred.training.data import (  # lazy: keeps torch out of this module's import
        Samples,
        apply_run_labels,
        make_samples,
    )

    runs = [Path(r) for r in run_dirs]
    cfgs = [load_run_config(r) for r in runs]
    for run in runs:
        if not (run / "best.pt").exists():
            raise DataError("run has no checkpoint (best.pt); it has not finished an epoch", path=run)
    graphs_dir = Path(graphs_dir) if graphs_dir is not None else Path(cfgs[0]["graphs"]["path"])
    if len(runs) > 1:
        keys = {sample_key(r, c, graphs_dir, split) for r, c in zip(runs, cfgs, strict=True)}
        if len(keys) > 1:
            raise UsageError("predict_runs scores runs of one sample_key in one pass; these differ")
    flats = flats or FlatCache()
    folder = flats.open(graphs_dir)
    for run, cfg in zip(runs, cfgs, strict=True):
        check_same_layout(folder, cfg["graphs"], what=f"run {run.name}")
        check_label_columns(run, cfg, folder)
    cfg = cfgs[0]
    train = train_config_of(cfg, runs[0] / "config.json")
    if scenes is None:
        scenes = _run_scenes(runs[0], folder, split)
    else:
        from sgpred.scene.reader import select_scenes  # lazy: keeps torch out of this module's import

        scenes = select_scenes(folder, list(scenes), source=graphs_dir)
    dev = pick_device(device)
    models = [load_model(run, str(dev)) for run in runs]
    t_load = time.perf_counter()
    flat = keep_relations(flats.load(folder, scenes), train.relations)  # the run's edge types
    flat = apply_run_labels(flat, train)  # --horizon / --lateral: the run's label columns
    t0 = time.perf_counter()
    samples = make_samples(
        flat,
        seq=int(train.seq or 1),
        stride=train.stride,
        every=train.every,
        target=cfg["target_resolved"],
        split=split,
    )
    if dev.type != "cpu":  # a copy on the device: the cached flat stays on the CPU
        samples = Samples(replace(flat), samples.seq, samples.target_mask).to(dev)
    with torch.inference_mode():
        nodes, preds, model_seconds = _predict_batches(models, samples, batch_size)
    t_end = time.perf_counter()
    shared = (t_end - t0 - sum(model_seconds)) / len(runs)
    columns = node_columns(flat, nodes.numpy())
    tables = []
    for k, pred in enumerate(preds):
        extra = target_columns(flat, nodes, pred, cfgs[k].get("labels"))
        own = {**columns, "pred": extra.pop("pred", None) if extra else pred.numpy().astype(np.float64)}
        tables.append(pd.DataFrame({name: own[name] for name in PREDICTION_COLUMNS} | extra))
        if stats is not None:
            stats[k].update(
                graphs=len(samples) * samples.seq_len,
                samples=len(samples),
                nodes=len(tables[-1]),
                seconds=shared + model_seconds[k],
                model_seconds=model_seconds[k],
                load_seconds=t0 - t_load,
            )
    return tables


def _predict_batches(
    models: Sequence[Any], samples: Any, batch_size: int
) -> tuple[Any, list[Any], list[float]]:
    """(flat node ids, each model's predictions, each model's seconds) of the labelled target nodes of
    every sample's last frame, each batch (consecutive samples, ``batch_size`` graphs at most, as
    ``loop.predict_samples`` cuts them) cut once for all models."""
    import torch

    nodes: list[Any] = []
    preds: list[list[Any]] = [[] for _ in models]
    seconds = [0.0] * len(models)
    rows = torch.arange(len(samples), device=samples.seq.device)
    for chunk in rows.split(max(1, batch_size // samples.seq_len)):
        batch = samples.batch(chunk)
        nodes.append(batch.last_nodes[batch.target])
        for k, model in enumerate(models):
            start = time.perf_counter()
            preds[k].append(model(batch)[batch.target])
            seconds[k] += time.perf_counter() - start
    return torch.cat(nodes).cpu(), [torch.cat(p).cpu() for p in preds], seconds
