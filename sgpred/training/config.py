"""Training configuration: defaults = the paper's protocol, then a config file, then options (flags).

``build_config(file, **options)`` merges them and returns a resolved ``TrainConfig``; ``validate`` is the
one place that checks the values, naming the key (and the file, for a value read from one).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from sgpred.errors import DataError, OptionError
from sgpred.options import check_bool, check_choice, check_float, check_int, check_str
from sgpred.training.relations import name_suffix, parse_relations

# The default batch size is chosen from the size of the training split (docs/training.md has the
# measurements on the real INTERACTION graphs): LARGE when the split has at least AUTO_LARGE_FROM samples
# (then >= 64 optimizer steps per epoch), else SMALL. Both reached batch size 1's validation L1 within
# noise; on a small split (every 10th frame) 128 under-trained the recurrent model, so it gets 32 there.
AUTO_BATCH_SMALL = 32
AUTO_BATCH_LARGE = 128
AUTO_LARGE_FROM = 64 * AUTO_BATCH_LARGE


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
DEVICES = ("auto", "cpu", "cuda")
# auto: ego for PandaSet, all otherwise; focal / scored: Argoverse 2's focal track / scored tracks
# (focal included), from the graphs' target roles (sgpred.training.data.target_mask)
TARGETS = ("auto", "all", "ego", "focal", "scored")
LOGS = ("tensorboard",)  # experiment logs written beside metrics.csv (--log)
# the epochs' sample order (sgpred.training.sampler): random (shuffled samples or chunks), block
SAMPLE_ORDERS = ("random", "block")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run. ``None`` means "derive": seq (1 or 5), name.

    ``resolved()`` validates every field (the one place that does) and fills the derived ones.
    """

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
    split_by: str = "scene"  # "time": blocks of frames of every scene (sgpred.training.splits)
    log: str | None = None  # "tensorboard": event files beside metrics.csv (recorded, not in the identity)
    order: str = "random"  # "block": block-shuffled samples, for stores larger than memory (training.sampler)
    relations: str | list[str] | None = None  # edge types kept (sgpred.training.relations); None: all
    # the label columns of graphs built with --horizons / --lateral (sgpred.scene.targets) to train on:
    # None the paper's y; "2" the column a@2s; "all" every horizon, one output each (multi-output)
    horizon: str | None = None
    lateral: bool = False  # predict a_lon@h and a_lat@h (two outputs per horizon)

    def resolved(self, origins: Mapping[str, str | Path] | None = None) -> TrainConfig:
        """Validated (OptionError naming the key) with the derived fields filled.

        ``origins`` maps the keys that came from a config file to that file, which errors then name."""
        validate(self, origins or {})
        seq: int | None = self.seq if self.seq is not None else 1 if self.model == "single" else DEFAULT_SEQ
        if self.model == "forecast":
            seq = None  # the cases' observed frames (sgpred.forecast.train_cases)
        relations = parse_relations(self.relations)  # canonical: None (all), "none", "lon,int"
        horizon = None if self.horizon is None else horizon_option(self.horizon)  # "2", "0.5", "all"
        return replace(
            self, seq=seq, fractions=[float(f) for f in self.fractions], relations=relations, horizon=horizon
        )

    def default_name(self) -> str:
        """``single``, ``single-noedge``, ``recurrent5``; non-default options and --dataset are appended."""
        name = {"single": "single", "forecast": "forecast"}.get(self.model, f"recurrent{self.seq}")
        if not self.edge_data:
            name += "-noedge"
        if self.relations is not None:  # -noedges, -rel-lon-int (sgpred.training.relations)
            name += name_suffix(parse_relations(self.relations))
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
        if self.split_by != "scene":
            name += f"-{self.split_by}"
        if self.order != "random":
            name += f"-{self.order}"
        if self.horizon is not None:  # -h2s, -hall (sgpred.scene.targets' label columns)
            name += "-hall" if self.horizon == HORIZON_ALL else f"-h{horizon_option(self.horizon)}s"
        if self.lateral:
            name += "-lateral"
        return name

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values; the LATER_FIELDS only where they differ from their defaults."""
        out = asdict(self)
        for key, default in LATER_FIELDS.items():
            if out[key] == default:
                del out[key]
        return out


# Fields that do not change what is learned (they are recorded, but a run may resume with other values).
RUNTIME_FIELDS = frozenset({"device", "threads", "eval_batch_size", "name", "log"})
# Fields added after runs existed, with their defaults: left out of to_dict() (config.json, identity)
# while at the default, so that the runs made before them keep their config and identity.
LATER_FIELDS: dict[str, Any] = {
    "split_by": "scene",
    "log": None,
    "relations": None,
    "order": "random",
    "horizon": None,
    "lateral": False,
}
HORIZON_ALL = "all"


def horizon_option(value: Any, path: str | Path | None = None) -> str:
    """``horizon`` as its canonical string: "all", or seconds as the graphs' column names write them
    (2 -> "2", "0.5s" -> "0.5"); an OptionError for anything else."""
    import math

    if isinstance(value, str) and value.strip().lower() == HORIZON_ALL:
        return HORIZON_ALL
    try:
        seconds = math.nan if isinstance(value, bool) else float(str(value).strip().removesuffix("s"))
    except ValueError:
        seconds = math.nan
    if not math.isfinite(seconds) or seconds <= 0:
        raise OptionError("horizon", f"must be seconds (e.g. 2) or all, not {value!r}", path=path)
    return f"{seconds:g}"


def identity(config: dict[str, Any]) -> str:
    """A short hash of the fields that define what a run learns (for skip / resume checks).

    ``batch_chunk`` is left out when it resolves to 1 (plain shuffling), and the LATER_FIELDS at their
    defaults, so runs made before these options existed keep their identity. ``epochs`` is part of it;
    ``grown_epochs`` tells a run that differs only by a larger maximum."""
    body = {k: v for k, v in config.items() if k not in RUNTIME_FIELDS}
    for key, default in LATER_FIELDS.items():
        if key in body and body[key] == default:
            del body[key]
    if "batch_chunk" in body:
        chunk = body.pop("batch_chunk")
        if chunk is None:
            chunk = auto_batch_chunk(
                int(body.get("seq") or 1), int(body.get("stride") or 1), int(body.get("every") or 1)
            )
        if chunk != 1:
            body["batch_chunk"] = chunk
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:16]


def grown_epochs(config: dict[str, Any], old: dict[str, Any]) -> bool:
    """Whether ``config`` (what ``identity`` hashes) is the run of config.json ``old`` with only a larger
    maximum of epochs: the identity it would have with the old maximum is the old identity."""
    epochs = old.get("train", {}).get("epochs") if isinstance(old.get("train"), dict) else None
    if isinstance(epochs, bool) or not isinstance(epochs, int) or not epochs < config.get("epochs", 0):
        return False
    return identity({**config, "epochs": epochs}) == old.get("identity")


# Integer fields and their least value; the optional ones may also be None (derived).
_INTS = {
    "stride": 1,
    "steps": 1,
    "hidden": 1,
    "edge_hidden": 1,
    "phi_hidden": 1,
    "heads": 1,
    "epochs": 1,
    "patience": 0,
    "lr_patience": 0,
    "every": 1,
    "seed": 0,
    "threads": 0,
    "eval_batch_size": 1,
}
_OPTIONAL_INTS = {"seq": 1, "batch_size": 1, "batch_chunk": 1}


def validate(cfg: TrainConfig, origins: Mapping[str, str | Path]) -> None:
    """Check every field's type and range (strict: a bool is no integer, NaN no number, a string is
    never parsed); OptionError names the key and, via ``origins``, the config file it came from.

    Numbers are checked, not converted, so a run configured with ``clip = 1`` keeps its identity."""
    from sgpred.models import CONV_KINDS, MODEL_KINDS  # lazy: keeps torch off sgpred --help
    from sgpred.training.splits import SPLIT_BY, check_fractions  # lazy: keeps pandas off sgpred --help

    def at(key: str) -> str | Path | None:
        return origins.get(key)

    check_choice("model", cfg.model, MODEL_KINDS, path=at("model"))
    for key, least in _INTS.items():
        check_int(key, getattr(cfg, key), minimum=least, path=at(key))
    for key, least in _OPTIONAL_INTS.items():
        if getattr(cfg, key) is not None:
            check_int(key, getattr(cfg, key), minimum=least, path=at(key))
    if cfg.model == "single" and cfg.seq not in (None, 1):
        raise OptionError("seq", "applies to the recurrent model only", path=at("seq"))
    if cfg.model == "forecast":
        check_forecast_options(cfg, at)
    check_float("lr", cfg.lr, positive=True, path=at("lr"))
    check_float("clip", cfg.clip, positive=True, path=at("clip"))
    if check_float("lr_factor", cfg.lr_factor, positive=True, path=at("lr_factor")) >= 1:
        raise OptionError("lr_factor", f"must be below 1, got {cfg.lr_factor:g}", path=at("lr_factor"))
    for key in ("edge_data", "normalize"):
        check_bool(key, getattr(cfg, key), path=at(key))
    check_choice("conv", cfg.conv, CONV_KINDS, path=at("conv"))
    check_choice("target", cfg.target, TARGETS, path=at("target"))
    check_choice("device", cfg.device, DEVICES, path=at("device"))
    for key in ("dataset", "name"):
        if getattr(cfg, key) is not None:
            check_str(key, getattr(cfg, key), path=at(key))
    check_fractions(cfg.fractions, path=at("fractions"))
    check_choice("split_by", cfg.split_by, SPLIT_BY, path=at("split_by"))
    if cfg.log is not None:
        check_choice("log", cfg.log, LOGS, path=at("log"))
    check_choice("order", cfg.order, SAMPLE_ORDERS, path=at("order"))
    parse_relations(cfg.relations, path=at("relations"))
    check_bool("lateral", cfg.lateral, path=at("lateral"))
    if cfg.horizon is not None:
        horizon_option(cfg.horizon, path=at("horizon"))


def check_forecast_options(cfg: TrainConfig, at: Any) -> None:
    """The options the forecast model does not take: its window is the cases' (H observed frames,
    consecutive), its targets are the cases', its cases are shuffled one by one."""
    for key, fine in (
        ("seq", None),
        ("stride", 1),
        ("horizon", None),
        ("lateral", False),
        ("order", "random"),
        ("split_by", "scene"),
        ("target", "auto"),
    ):
        if getattr(cfg, key) != fine:
            raise OptionError(key, "does not apply to the forecast model (its cases set it)", path=at(key))


SWEEP_TABLE = "sweep"  # a config file's table of values per option, read by sgpred.training.sweep


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A JSON or TOML file of TrainConfig keys (``batch-size`` and ``batch_size`` both accepted); its
    ``[sweep]`` table, if any, is left to ``sgpred.training.sweep.read_sweep``."""
    return config_table(load_config_data(path), path)


def config_table(table: Mapping[str, Any], path: str | Path) -> dict[str, Any]:
    """A table of TrainConfig keys read from ``path`` (a config file, or a pipeline file's [[train]]),
    checked as ``read_config_file`` does: spellings normalised, unknown keys an OptionError naming it."""
    data = {str(k).replace("-", "_"): v for k, v in table.items() if k != SWEEP_TABLE}
    if "no_edge_data" in data:
        data["edge_data"] = not check_bool("no_edge_data", data.pop("no_edge_data"), path=path)
    unknown = sorted(set(data) - OPTION_NAMES)
    if unknown:
        known = sorted(OPTION_NAMES)
        raise OptionError(unknown[0], f"unknown option(s) {unknown}; known: {known}", path=path)
    return data


def load_config_data(path: str | Path) -> dict[str, Any]:
    """The table a JSON or TOML config file holds, as read (DataError for a missing or unreadable one)."""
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
    return data


OPTION_NAMES = frozenset(f.name for f in fields(TrainConfig))


def build_config(
    file: str | Path | None = None, *, base: TrainConfig | None = None, **overrides: Any
) -> TrainConfig:
    """``base`` (or the defaults), then ``file``, then the ``overrides`` that are not None; resolved."""
    unknown = sorted(set(overrides) - OPTION_NAMES)
    if unknown:
        raise OptionError(unknown[0], f"is not a training option; known: {', '.join(sorted(OPTION_NAMES))}")
    values: dict[str, Any] = asdict(base) if base is not None else {}
    origins: dict[str, str | Path] = {}
    if file is not None:
        from_file = read_config_file(file)
        values.update(from_file)
        origins = dict.fromkeys(from_file, Path(file))
    for key, value in overrides.items():
        if value is not None:
            values[key] = value
            origins.pop(key, None)
    return TrainConfig(**values).resolved(origins)
