"""The run folders of a workspace, listed and compared (``sgpred runs list`` / ``sgpred runs diff``).

A run folder is a model run (``sgpred train``: config.json with ``train``, metrics.json) or a stored
baseline (``sgpred baselines``: config.json with ``kind = "baseline"``). Its parameters are what its
config.json says it was made with (a model's TrainConfig, the graphs' fingerprint and resolved target;
a baseline's selection and constant), its metrics what metrics.json records (a model's training summary,
a baseline's test metrics per group); both flattened to ``a.b`` keys so two runs compare side by side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sgpred.errors import DataError
from sgpred.io import read_json
from sgpred.models import find_model
from sgpred.results import flatten

FINISHED, UNFINISHED, DIVERGED, FITTED = "finished", "unfinished", "diverged", "fitted"


@dataclass(frozen=True)
class RunRow:
    """One line of ``runs list``."""

    name: str
    kind: str  # model / baseline
    model: str
    status: str  # finished / unfinished / diverged (a non-finite validation L1) / fitted (a baseline)
    epochs: int | None
    best_val_l1: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_folders(runs_dir: str | Path) -> list[Path]:
    """The run folders under ``runs_dir`` (those holding a config.json), by name."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        raise DataError("no runs folder here; train a run first (`sgpred train`)", path=runs_dir)
    return [p for p in sorted(runs_dir.iterdir()) if p.is_dir() and (p / "config.json").is_file()]


def _json(path: Path) -> dict[str, Any]:
    """A run file's object ({} when absent); a DataError naming it when unreadable."""
    if not path.exists():
        return {}
    try:
        data = read_json(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"unreadable run file ({exc})", path=path) from exc
    if not isinstance(data, dict):
        raise DataError("unreadable run file (not an object)", path=path)
    return data


def _table(obj: Mapping[str, Any], key: str) -> dict[str, Any]:
    """``obj[key]`` when it is an object, else {} (a run file of an older or damaged run)."""
    value = obj.get(key)
    return value if isinstance(value, dict) else {}


def _finite(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def run_row(run_dir: Path) -> RunRow:
    """The ``runs list`` line of one run folder."""
    config, metrics = _json(run_dir / "config.json"), _json(run_dir / "metrics.json")
    if config.get("kind") == "baseline":
        return RunRow(run_dir.name, "baseline", str(config.get("model", "?")), FITTED, None, None)
    train, summary = _table(config, "train"), _table(metrics, "summary")
    epochs_of = metrics.get("epochs")
    history: list[Any] = epochs_of if isinstance(epochs_of, list) else []
    vals = [_finite(r.get("val_l1")) for r in history if isinstance(r, dict)]
    best = _finite(summary.get("best_val_l1"))
    if any(v is not None and not math.isfinite(v) for v in vals) or (best is not None and math.isnan(best)):
        status = DIVERGED
    else:
        status = FINISHED if summary.get("finished") else UNFINISHED
    epochs = summary.get("epochs_run", len(history))
    model = str(train.get("model", "?"))
    spec = find_model(model)
    if spec is not None and spec.sequence and train.get("seq") is not None:
        model = spec.default_run_name(train["seq"])  # recurrent5
    return RunRow(
        run_dir.name,
        "model",
        model,
        status,
        int(epochs) if isinstance(epochs, int) else None,
        best if best is not None and math.isfinite(best) else None,
    )


def list_runs(runs_dir: str | Path) -> list[RunRow]:
    return [run_row(p) for p in run_folders(runs_dir)]


def run_parameters(run_dir: Path) -> dict[str, Any]:
    """What a run was made with, flattened (``train.lr``, ``graphs.fingerprint``, ``constant.y``)."""
    config = _json(run_dir / "config.json")
    if not config:
        raise DataError("not a run folder (no config.json)", path=run_dir)
    if config.get("kind") == "baseline":
        return flatten({k: v for k, v in config.items() if k not in ("kind", "graphs")})
    graphs = _table(config, "graphs")
    body = {
        "train": config.get("train", {}),
        "target_resolved": config.get("target_resolved"),
        "dataset_resolved": config.get("dataset_resolved"),
        "graphs": {"fingerprint": graphs.get("fingerprint")},
        "split_method": config.get("split_method"),
    }
    return flatten(body)


def run_metrics(run_dir: Path) -> dict[str, Any]:
    """What a run measured, flattened: a model's training summary, a baseline's test metrics."""
    metrics = _json(run_dir / "metrics.json")
    if "summary" in metrics and isinstance(metrics["summary"], dict):
        return flatten(metrics["summary"])
    return flatten({k: v for k, v in metrics.items() if k != "epochs"})


@dataclass(frozen=True)
class DiffRow:
    section: str  # params / metrics
    key: str
    a: Any
    b: Any

    @property
    def differs(self) -> bool:
        return self.a != self.b

    def to_dict(self) -> dict[str, Any]:
        return {"section": self.section, "key": self.key, "a": self.a, "b": self.b, "differs": self.differs}


MISSING = None  # a key one run has and the other not shows as null / "-"


def diff_runs(a: Path, b: Path, *, everything: bool = False) -> list[DiffRow]:
    """Parameters, then metrics, of runs ``a`` and ``b`` side by side; only the keys that differ unless
    ``everything``."""
    rows = []
    for section, read in (("params", run_parameters), ("metrics", run_metrics)):
        left, right = read(a), read(b)
        for key in sorted({*left, *right}):
            row = DiffRow(section, key, left.get(key, MISSING), right.get(key, MISSING))
            if everything or row.differs:
                rows.append(row)
    return rows


def find_run(name: str | Path, runs_dir: Path) -> Path:
    """A run given by name (in ``runs_dir``) or as a folder; a DataError when there is no such run."""
    path = Path(name)
    candidate = path if path.is_dir() and (path / "config.json").is_file() else runs_dir / str(name)
    if not (candidate / "config.json").is_file():
        raise DataError("no such run (no config.json)", path=candidate)
    return candidate
