"""Predictions of a trained run, for evaluation: one row per labelled target node of a split.

``predict_run(run_dir)`` reloads the run's resolved config and best checkpoint, rebuilds the same samples
(split from the run's split.json, target / every / seq / stride from its config) and returns a DataFrame::

    dataset, scene, frame, track_id, agent_type, is_ego, pred, label

Refuses, with one clear line: a run folder without a checkpoint, graphs of another format version or
feature layout than the run was trained on, a split that is empty or has no sample long enough.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, SchemaError, UsageError
from sgpred.io import read_json

PREDICTION_COLUMNS = ("dataset", "scene", "frame", "track_id", "agent_type", "is_ego", "pred", "label")


RUN_CONFIG_KEYS = ("train", "model_config", "graphs", "target_resolved")


def load_run_config(run_dir: str | Path, *, baseline: bool = False) -> dict[str, Any]:
    """The config.json of a run folder: a training run's resolved config (train options, model config,
    graphs layout, split method), or with ``baseline`` a stored baseline's (``sgpred.evaluation.baselines``)."""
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
        from sgpred.evaluation.baselines import BY_KEY

        if cfg.get("kind") != "baseline" or cfg.get("model") not in BY_KEY:
            raise SchemaError("not a baseline run (config kind/model)", path=path)
        return cfg
    for key in RUN_CONFIG_KEYS:
        if key not in cfg:
            raise DataError(f"run config lacks {key!r}", path=path, key=key)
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
    from sgpred.models import build_model
    from sgpred.training.loop import load_checkpoint

    ck = load_checkpoint(Path(run_dir) / "best.pt")
    model = build_model(ck["model_config"])
    model.load_state_dict(ck["model"])
    return model.to(device).eval()


def predict_run(
    run_dir: str | Path,
    graphs_dir: str | Path | None = None,
    split: str = "test",
    device: str = "cpu",
    *,
    batch_size: int = 512,
    stats: dict | None = None,
) -> pd.DataFrame:
    """Predictions of the run's best checkpoint on ``split`` (train / val / test / all).

    ``graphs_dir``: defaults to the graphs the run was trained on. ``stats``: if given, filled with
    graphs (target frames), nodes and seconds, for throughput reports.
    """
    import torch

    from sgpred.scene.reader import check_same_layout, open_graphs, select_scenes
    from sgpred.training.data import agent_type_names
    from sgpred.training.loop import pick_device, predict_samples, samples_for

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    if not (run_dir / "best.pt").exists():
        raise DataError("run has no checkpoint (best.pt); it has not finished an epoch", path=run_dir)
    graphs_dir = Path(graphs_dir) if graphs_dir is not None else Path(cfg["graphs"]["path"])
    folder = open_graphs(graphs_dir)
    check_same_layout(folder, cfg["graphs"], what=f"run {run_dir.name}")
    splits = load_run_split(run_dir)
    if split == "all":
        scenes = sorted({s for name in ("train", "val", "test") for s in splits.get(name, [])})
    elif split in ("train", "val", "test"):
        scenes = list(splits.get(split, []))
    else:
        raise UsageError(f"split must be train, val, test or all, not {split!r}")
    if not scenes:
        raise DataError(f"the run's {split} split is empty", path=run_dir / "split.json")
    scenes = select_scenes(folder, scenes, source=run_dir / "split.json")
    dev = pick_device(device)
    model = load_model(run_dir, str(dev))
    t0 = time.perf_counter()
    samples = samples_for(folder, scenes, cfg["train"], cfg["target_resolved"], split).to(dev)
    with torch.inference_mode():
        nodes, pred = predict_samples(model, samples, batch_size)
    elapsed = time.perf_counter() - t0
    flat = samples.flat.to("cpu")
    nodes_np = nodes.numpy()
    graph_of_node = np.repeat(np.arange(flat.num_graphs), (flat.node_ptr[1:] - flat.node_ptr[:-1]).numpy())
    g = graph_of_node[nodes_np]
    scene_idx = flat.graph_scene.numpy()[g]
    df = pd.DataFrame(
        {
            "dataset": np.array(flat.datasets, dtype=object)[scene_idx],
            "scene": np.array(flat.scenes, dtype=object)[scene_idx],
            "frame": flat.frame.numpy()[g],
            "track_id": np.array(flat.track_names, dtype=object)[flat.track.numpy()[nodes_np]],
            "agent_type": agent_type_names(flat.agent_type.numpy()[nodes_np]),
            "is_ego": flat.is_ego.numpy()[nodes_np],
            "pred": pred.numpy().astype(np.float64),
            "label": flat.y.numpy()[nodes_np].astype(np.float64),
        }
    )
    if stats is not None:
        stats.update(
            graphs=len(samples) * samples.seq_len, samples=len(samples), nodes=len(df), seconds=elapsed
        )
    return df
