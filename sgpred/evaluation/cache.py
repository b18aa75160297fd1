"""A cache of model predictions, so that asking eval for another report format does not rerun the models.

One entry per (run folder, split): ``<run>-<hash of its path>.<split>.parquet`` (the prediction table)
and ``.json`` beside it (the key and the timing of the run that made it); the path hash keeps runs of the
same name in different workspaces apart. The key covers everything the predictions depend on:
the checkpoint and config files (size, modification time), the split file's content, the graphs' stage
fingerprint and manifest / index files, the split name, the device and the sgpred version. Any change makes a miss.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pandas as pd

from sgpred import __version__
from sgpred.errors import DataError, DiskFullError, SgpredError
from sgpred.io import atomic_path, read_json, write_json
from sgpred.workspace import file_stamp, fingerprint


def _stat(path: Path) -> str:
    """Size and content (not modification time): a workspace copied whole keeps its cache entries."""
    return file_stamp(path)


def prediction_key(run_dir: Path, graphs_dir: Path, split: str, device: str) -> str | None:
    """The cache key of a run's predictions, or None when an input is missing (then never cached)."""
    try:
        body = {
            "best": _stat(run_dir / "best.pt"),
            "config": _stat(run_dir / "config.json"),
            "split_file": hashlib.sha256((run_dir / "split.json").read_bytes()).hexdigest(),
            "graphs": fingerprint(graphs_dir),
            "graphs_files": [_stat(graphs_dir / n) for n in ("manifest.json", "index.parquet")],
            "split": split,
            "device": device,
            "version": __version__,
        }
    except (OSError, SgpredError):  # missing input: predict_run will say what is wrong
        return None
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:20]


def _stem(cache_dir: Path, run_dir: Path, split: str) -> str:
    # the run's place relative to the cache (WORKSPACE/runs/x from WORKSPACE/cache/...), so a workspace
    # moved or copied whole finds its entries; the key says whether an entry is still right
    where = os.path.relpath(os.path.abspath(run_dir), os.path.abspath(cache_dir))
    tag = hashlib.sha256(where.encode()).hexdigest()[:8]
    return f"{Path(run_dir).name}-{tag}.{split}"


def load(cache_dir: Path, run_dir: Path, split: str, key: str) -> tuple[pd.DataFrame, dict] | None:
    meta_path = cache_dir / f"{_stem(cache_dir, run_dir, split)}.json"
    data_path = cache_dir / f"{_stem(cache_dir, run_dir, split)}.parquet"
    if not (meta_path.exists() and data_path.exists()):
        return None
    try:
        meta = read_json(meta_path)
        if meta.get("key") != key:
            return None
        return pd.read_parquet(data_path), meta
    except Exception:  # a damaged cache entry is a miss, never an error
        return None


NO_CACHE = "`sgpred eval --no-cache` evaluates without the cache"


def save(cache_dir: Path, run_dir: Path, split: str, key: str, preds: pd.DataFrame, meta: dict) -> Path:
    """Store a run's predictions (atomically: a reader sees the old entry or the new one); the table's path.

    A cache that cannot be written (a read-only workspace, a full disk) is one error that names it and
    says how to evaluate without it."""
    path = cache_dir / f"{_stem(cache_dir, run_dir, split)}.parquet"
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            preds.to_parquet(tmp, index=False)
        write_json(cache_dir / f"{_stem(cache_dir, run_dir, split)}.json", {"key": key, **meta})
    except DiskFullError as exc:
        raise DiskFullError(f"{exc.message}; {NO_CACHE}", path=exc.path) from exc
    except OSError as exc:
        raise DataError(
            f"eval's prediction cache cannot be written ({exc.strerror or exc}); {NO_CACHE}", path=cache_dir
        ) from exc
    return path
