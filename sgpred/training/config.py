"""Training configuration: defaults = the paper's protocol, then a config file, then command-line flags."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from sgpred.errors import DataError, UsageError

# The default batch size is chosen from the size of the training split (docs/training.md has the
# measurements on the real INTERACTION graphs): LARGE when the split has at least AUTO_LARGE_FROM samples
# (then >= 64 optimizer steps per epoch), else SMALL. Both reached batch size 1's validation L1 within
# noise; on a small split (every 10th frame) 128 under-trained the recurrent model, so it gets 32 there.
AUTO_BATCH_SMALL = 32
AUTO_BATCH_LARGE = 128
AUTO_LARGE_FROM = 64 * AUTO_BATCH_LARGE
DEFAULT_BATCH_SIZE = AUTO_BATCH_LARGE  # what a full INTERACTION-sized training split gets


def auto_batch_size(train_samples: int) -> int:
    return AUTO_BATCH_LARGE if train_samples >= AUTO_LARGE_FROM else AUTO_BATCH_SMALL


# The sampler's default chunk of consecutive target frames (sgpred.training.sampler): recurrent
# samples of nearby targets share frames, whose convolution a batch then computes once. Chunks are
# used where neighbouring targets share at least half of their frames (every <= seq * stride / 2);
# otherwise (single step, or thinned targets such as --every 10 with --seq 5) they would only make
# batches more correlated, so samples are shuffled plainly. Windows of 15 or more target spacings
# (Recurrent15 on every frame) get chunks of 16: measured to reach the same validation and test error
# as 8 within run-to-run noise on both split seeds, and about 9% faster; 32 was measurably worse.
# Shorter windows keep 8 (validated for Recurrent5). docs/training.md has the measurements.
DEFAULT_BATCH_CHUNK = 8
LONG_WINDOW_CHUNK = 16
LONG_WINDOW = 15  # seq * stride / every, in target spacings


def auto_batch_chunk(seq: int, stride: int = 1, every: int = 1) -> int:
    if seq <= 1 or 2 * every > seq * stride:
        return 1
    return LONG_WINDOW_CHUNK if seq * stride >= LONG_WINDOW * every else DEFAULT_BATCH_CHUNK


DEFAULT_SEQ = 5


@dataclass
class TrainConfig:
    """Everything that defines a training run. ``None`` means "derive": seq (1 or 5), name."""

    model: str = "single"
    seq: int | None = None
    stride: int = 1
    edge_data: bool = True
    steps: int = 1
    conv: str = "nnconv"
    hidden: int = 64
    edge_hidden: int = 32
    phi_hidden: int = 128
    heads: int = 1
    batch_size: int | None = None  # None: auto_batch_size(training samples)
    batch_chunk: int | None = None  # None: auto_batch_chunk(seq)
    epochs: int = 200
    lr: float = 1e-3
    patience: int = 25
    lr_patience: int = 10
    lr_factor: float = 0.1
    clip: float = 1.0
    every: int = 1
    target: str = "auto"
    dataset: str | None = None
    normalize: bool = True
    fractions: list[float] = field(default_factory=lambda: [0.7, 0.15, 0.15])
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    eval_batch_size: int = 512  # graphs per evaluation batch
    name: str | None = None

    def resolved(self) -> TrainConfig:
        """Fill the derived fields and check ranges (UsageError on nonsense)."""
        from sgpred.models import MODEL_KINDS

        c = TrainConfig(**asdict(self))
        if c.model not in MODEL_KINDS:
            raise UsageError(f"--model must be one of {', '.join(MODEL_KINDS)}, not {c.model!r}")
        if c.seq is None:
            c.seq = 1 if c.model == "single" else DEFAULT_SEQ
        if c.model == "single" and c.seq != 1:
            raise UsageError("--seq applies to --model recurrent only")
        keys = ("seq", "stride", "steps", "batch_size", "batch_chunk", "epochs", "every", "eval_batch_size")
        for key in keys + ("hidden",):
            if getattr(c, key) is not None and getattr(c, key) < 1:
                raise UsageError(f"--{key.replace('_', '-')} must be at least 1, got {getattr(c, key)}")
        if c.lr <= 0:
            raise UsageError(f"--lr must be positive, got {c.lr}")
        if c.device not in ("auto", "cpu", "cuda"):
            raise UsageError(f"--device must be auto, cpu or cuda, not {c.device!r}")
        if c.target not in ("auto", "all", "ego"):
            raise UsageError(f"--target must be all, ego or auto, not {c.target!r}")
        c.fractions = [float(f) for f in c.fractions]
        return c

    def default_name(self) -> str:
        """``single``, ``single-noedge``, ``recurrent5``; non-default options and --dataset are appended."""
        name = "single" if self.model == "single" else f"recurrent{self.seq}"
        if not self.edge_data:
            name += "-noedge"
        if self.conv != "nnconv":
            name += f"-{self.conv}"
        if self.steps != 1:
            name += f"-steps{self.steps}"
        if self.stride != 1:
            name += f"-stride{self.stride}"
        if self.every != 1:
            name += f"-every{self.every}"
        if self.batch_size is not None:
            name += f"-bs{self.batch_size}"
        if self.batch_chunk is not None:
            name += f"-chunk{self.batch_chunk}"
        if self.target not in ("auto",):
            name += f"-{self.target}"
        if self.dataset:  # an explicit --dataset (a workspace with several datasets)
            name += f"-{self.dataset}"
        return name

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# Fields that do not change what is learned (they are recorded, but a run may resume with other values).
RUNTIME_FIELDS = frozenset({"device", "threads", "eval_batch_size", "name"})


def identity(config: dict[str, Any]) -> str:
    """A short hash of the fields that define what a run learns (for skip / resume checks).

    ``batch_chunk`` is left out when it resolves to 1 (plain shuffling), so runs made before the
    option existed keep their identity."""
    body = {k: v for k, v in config.items() if k not in RUNTIME_FIELDS}
    if "batch_chunk" in body:
        chunk = body.pop("batch_chunk")
        if chunk is None:
            chunk = auto_batch_chunk(
                int(body.get("seq") or 1), int(body.get("stride") or 1), int(body.get("every") or 1)
            )
        if chunk != 1:
            body["batch_chunk"] = chunk
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A JSON or TOML file of TrainConfig keys (``batch-size`` and ``batch_size`` both accepted)."""
    path = Path(path)
    if not path.exists():
        raise DataError("config file not found", path=path)
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            data = tomllib.loads(path.read_text())
        else:
            data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"unreadable config file: {exc}", path=path) from exc
    if not isinstance(data, dict):
        raise DataError("config file must hold a table/object of options", path=path)
    data = {str(k).replace("-", "_"): v for k, v in data.items()}
    if "no_edge_data" in data:
        data["edge_data"] = not bool(data.pop("no_edge_data"))
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise DataError(f"unknown option(s) {unknown}; known: {sorted(known)}", path=path, key=unknown[0])
    return data


def build_config(file: str | Path | None = None, **overrides: Any) -> TrainConfig:
    """Defaults, then ``file``, then the ``overrides`` that are not None."""
    values: dict[str, Any] = {}
    if file is not None:
        values.update(read_config_file(file))
    values.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return TrainConfig(**values).resolved()
    except TypeError as exc:
        raise UsageError(f"bad training option: {exc}") from exc
