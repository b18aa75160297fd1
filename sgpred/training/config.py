"""Training configuration: defaults = the paper's protocol, then a config file, then options (flags).

``build_config(file, **options)`` merges them and returns a resolved ``TrainConfig``; ``validate`` is the
one place that checks the values, naming the key (and the file, for a value read from one).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from sgpred.errors import DataError, OptionError, SchemaError, UsageError
from sgpred.models import CONV_KINDS, MODELS, get_model, model_names
from sgpred.options import (
    NamePart,
    check_bool,
    check_int,
    declared,
    keyed,
    option,
    validate_options,
    valued,
)
from sgpred.training.protocols import PROTOCOLS, WARMUP_PRESET_FROM_SEQ, fast_preset
from sgpred.training.relations import name_suffix, parse_relations
from sgpred.workspace import canonical_digest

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


def _fast_presets(key: str) -> str:
    """The fast presets' ``key`` per built-in model, for --help ("single 100, recurrent 30, ..."); read
    from the registry as it is at import, without loading plug-ins (one that fails is the stage's error)."""
    return ", ".join(f"{spec.name} {getattr(spec, 'fast_' + key):g}" for spec in MODELS.values())


def device_option(help: str, **spec: Any) -> Any:
    """The ``device`` option of every stage that runs a model (train, eval, predict): auto (CUDA when
    torch sees one), cpu or cuda; ``help`` and ``spec`` (its panel, ...) the stage's own."""
    return option("auto", help, choices=DEVICES, **spec)


def _registered_models() -> tuple[str, ...]:
    """The registered models, the --model choices (plug-ins included; sgpred.models is light: no torch).
    A plug-in that cannot be imported leaves the built-ins (a stage then stops on it, one line)."""
    try:
        return model_names()
    except UsageError:
        return tuple(MODELS)


DEFAULT_FRACTIONS = (0.7, 0.15, 0.15)  # train, val, test: the --fractions default, declared once

SPLIT_BY = ("scene", "time")  # how a split is cut (sgpred.training.splits)

# train --help's panels: ~35 options read by what they are about
MODEL_PANEL = "Model"
DATA_PANEL = "Data: graphs, split, targets"
OPTIMISATION_PANEL = "Optimisation"
RUN_PANEL = "Run: device, threads, seeds, processes"
OUTPUT_PANEL = "Output and logging"
HORIZON_ALL = "all"

CHUNK_HELP = (
    "Shuffle chunks of K consecutive target frames of a scene (batches then share frames, "
    "computed once); 1 = plain shuffling"
)
CHUNK_DEFAULT = (
    "16 where a sample spans at least 15 target spacings (seq*stride/every >= 15), else 8 where "
    "neighbouring targets share at least half their frames (recurrent, --every <= seq*stride/2), else 1"
)
THREADS_DEFAULT = "0"
THREADS_HELP = (
    "CPU threads (0 = the available cores, at most 4, and 1 for --batch-size 1; a resumed run keeps its "
    "count)"
)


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


def _check_relations(value: Any, path: str | Path | None) -> None:
    parse_relations(value, path=path)


def _relations_label(key: str, value: Any) -> str:  # -noedges, -rel-lon-int (sgpred.training.relations)
    return name_suffix(parse_relations(value))


def _horizon_label(key: str, value: Any) -> str:  # -h2s, -hall (sgpred.scene.targets' label columns)
    return "-hall" if value == HORIZON_ALL else f"-h{horizon_option(value)}s"


def _check_fractions(value: Any, path: str | Path | None) -> None:
    from sgpred.training.splits import check_fractions  # lazy: the splits load pandas (sgpred --help)

    check_fractions(value, path=path)


def _parse_fractions(text: str) -> list[float]:
    from sgpred.training.splits import parse_fractions  # lazy: the splits load pandas (sgpred --help)

    return parse_fractions(text)


def seq_seconds(value: Any) -> float | None:
    """The seconds of a ``seq`` given as time (``"1.5s"``); None for a count of scenes (or a bad text)."""
    if not isinstance(value, str) or not value.strip().lower().endswith("s"):
        return None
    try:
        seconds = float(value.strip()[:-1])
    except ValueError:
        return None
    return seconds if math.isfinite(seconds) and seconds > 0 else None


def _check_seq(value: Any, path: str | Path | None) -> None:
    """``seq``: a whole number of scenes (at least 1) or positive seconds with an ``s`` suffix."""
    if isinstance(value, str):
        if seq_seconds(value) is None:
            raise OptionError(
                "seq", f"must be scenes (e.g. 15) or seconds (e.g. 1.5s), not {value!r}", path=path
            )
        return
    check_int("seq", value, minimum=1, path=path)


def _parse_seq(text: str) -> int | str:
    """The command line's ``--seq``: digits are scenes, anything else is checked as seconds."""
    return int(text) if text.strip().isdigit() else text.strip()


def scenes_of_seconds(seconds: float, frame_period_s: float, stride: int = 1) -> int:
    """Scenes of the window that spans ``seconds`` at ``frame_period_s`` with ``stride`` frames between
    scenes, rounded half up (at least 1): 1.5 s is 15 scenes at 10 Hz, 38 (37.5) at 25 Hz."""
    return max(1, math.floor(seconds / (frame_period_s * stride) + 0.5 + 1e-9))


def graphs_frame_period(graphs: Path, dataset: str | None) -> float:
    """The registered frame period of the dataset a run trains on (of the graphs folder ``graphs``);
    an OptionError naming ``seq`` where the dataset is not registered."""
    from sgpred.datasets import frame_period_s  # lazy: the registry loads plug-ins
    from sgpred.scene.reader import open_graphs, select_dataset  # lazy: pandas, torch (sgpred --help)

    names = select_dataset(open_graphs(graphs), dataset).datasets
    period = frame_period_s(names[0]) if len(names) == 1 else None
    if period is None:
        raise OptionError(
            "seq", f"in seconds needs a registered dataset's frame period; the graphs hold {names}"
        )
    return period


def _check_lr_factor(value: float, path: str | Path | None) -> None:
    if value >= 1:
        raise OptionError("lr_factor", f"must be below 1, got {value:g}", path=path)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run. ``None`` means "derive": seq (1 or 5), name.

    Each field is one option, declared here once (``sgpred.options.option``): the ``train`` command's
    flag, the API keyword, the config-file key and the sweep axis are its name; its help, checks and run
    name part sit beside it. ``resolved()`` validates every field and fills the derived ones.
    The field order is config.json's key order: new fields go at the end.
    """

    model: str = option(
        "single",
        "The paper's models",
        panel=MODEL_PANEL,
        short="-m",
        choices=_registered_models,
        name=NamePart(0),
    )
    # scenes, or seconds ("1.5s"): turned into scenes at the training graphs' frame period (resolved)
    seq: int | str | None = option(
        None,
        "Recurrent: scenes per sequence (paper: 5, 10, 15), or seconds, e.g. 1.5s: the scenes that span "
        "them at the training graphs' frame period (15 at 10 Hz, 38 at 25 Hz)",
        default_text=str(DEFAULT_SEQ),
        panel=MODEL_PANEL,
        check=_check_seq,
        parse=_parse_seq,
        name=NamePart(0),
    )
    stride: int = option(
        1,
        "Recurrent: frames between the scenes of a sequence",
        panel=MODEL_PANEL,
        minimum=1,
        name=NamePart(5, keyed),
    )
    edge_data: bool = option(
        True,
        "Ablation: all edge attributes set to zero.",
        panel=MODEL_PANEL,
        name=NamePart(1, lambda key, value: "-noedge"),
        model=True,
    )
    steps: int = option(
        1, "Message-passing steps", panel=MODEL_PANEL, minimum=1, name=NamePart(4, keyed), model=True
    )
    conv: str = option(
        "nnconv",
        "nnconv (the paper's), gatv2 or pyg-nnconv (torch_geometric's NNConv, slower)",
        panel=MODEL_PANEL,
        choices=CONV_KINDS,
        name=NamePart(3, valued),
        model=True,
    )
    hidden: int = option(64, "Node embedding width", minimum=1, model=True)
    edge_hidden: int = option(32, "Edge network width", minimum=1, model=True)
    phi_hidden: int = option(128, "Output network width", minimum=1, model=True)
    heads: int = option(1, "Attention heads (gatv2)", minimum=1, model=True)
    batch_size: int | None = option(  # None: auto_batch_size(training samples)
        None,
        "Samples per batch; 1 = the paper",
        default_text=f"{AUTO_BATCH_LARGE} for >= {AUTO_LARGE_FROM} training samples, else {AUTO_BATCH_SMALL}",
        panel=OPTIMISATION_PANEL,
        short="-b",
        minimum=1,
        name=NamePart(7, keyed, short="bs"),
    )
    batch_chunk: int | None = option(  # None: auto_batch_chunk(seq)
        None,
        CHUNK_HELP,
        default_text=CHUNK_DEFAULT,
        panel=OPTIMISATION_PANEL,
        minimum=1,
        name=NamePart(8, keyed, short="chunk"),
    )
    epochs: int = option(
        200,
        "Maximum epochs; --protocol fast: the budget (unless given, the model's: "
        + _fast_presets("epochs")
        + ")",
        panel=OPTIMISATION_PANEL,
        minimum=1,
    )
    lr: float = option(
        1e-3,
        "Adam learning rate; --protocol fast: the one-cycle peak (unless given, the model's: "
        + _fast_presets("lr")
        + ")",
        panel=OPTIMISATION_PANEL,
        positive=True,
    )
    patience: int = option(
        25,
        "Early stop after this many epochs without improvement (paper)",
        panel=OPTIMISATION_PANEL,
        minimum=0,
    )
    lr_patience: int = option(10, "Epochs without improvement before the learning rate drops", minimum=0)
    lr_factor: float = option(0.1, "The learning rate's drop factor", positive=True, check=_check_lr_factor)
    clip: float = option(1.0, "Gradient norm clip", positive=True)
    every: int = option(
        1, "Keep every K-th target frame", panel=DATA_PANEL, minimum=1, name=NamePart(6, keyed)
    )
    target: str = option(
        "auto",
        "auto: ego for PandaSet, all otherwise; focal and scored: "
        "Argoverse 2's focal track and its scored tracks (the focal one included)",
        default_text="",
        panel=DATA_PANEL,
        choices=TARGETS,
        name=NamePart(9, valued),
    )
    dataset: str | None = option(
        None,
        "Train on this dataset's graphs (needed when several).",
        panel=DATA_PANEL,
        name=NamePart(10, valued),
    )
    normalize: bool = option(True, "Standardise node and edge features by the training split's statistics")
    fractions: list[float] = option(
        list(DEFAULT_FRACTIONS),
        "Train,val,test shares",
        panel=DATA_PANEL,
        check=_check_fractions,
        parse=_parse_fractions,
    )
    seed: int = option(0, "Seed (default: the global --seed).", default_text="", panel=RUN_PANEL, minimum=0)
    device: str = device_option("auto: CUDA when torch sees one", panel=RUN_PANEL, runtime=True)
    threads: int = option(
        0, THREADS_HELP, default_text=THREADS_DEFAULT, panel=RUN_PANEL, minimum=0, runtime=True
    )
    eval_batch_size: int = option(512, "Graphs per evaluation batch", minimum=1, runtime=True)
    name: str | None = option(
        None,
        "Run folder name",
        default_text="from the model, e.g. recurrent15",
        panel=OUTPUT_PANEL,
        runtime=True,
    )
    split_by: str = option(  # "time": blocks of frames of every scene (sgpred.training.splits)
        "scene",
        "scene (whole scenes per split) or time (blocks of frames of every scene, gaps between; "
        "weaker, for a single recording)",
        panel=DATA_PANEL,
        choices=SPLIT_BY,
        name=NamePart(11, valued),
        later=True,
    )
    log: str | None = option(  # event files beside metrics.csv (recorded, not in the identity)
        None,
        "tensorboard: event files beside metrics.csv (needs sgpred[tensorboard])",
        panel=OUTPUT_PANEL,
        choices=LOGS,
        later=True,
        runtime=True,
    )
    order: str = option(  # "block": block-shuffled samples, for stores larger than memory (training.sampler)
        "random",
        "block: windows of shuffled blocks of consecutive samples, for a flat store larger "
        "than memory (docs/training.md)",
        panel=OPTIMISATION_PANEL,
        choices=SAMPLE_ORDERS,
        name=NamePart(12, valued),
        later=True,
    )
    relations: str | list[str] | None = option(  # edge types kept (sgpred.training.relations); None: all
        None,
        "Ablation: keep only these edge types, e.g. lon,int (of lon, lat, int), or none for no edges "
        "at all; the others are removed from the graphs",
        default_text="all",
        panel=MODEL_PANEL,
        check=_check_relations,
        name=NamePart(2, _relations_label),
        later=True,
    )
    # the label columns of graphs built with --horizons / --lateral (sgpred.scene.targets) to train on:
    # None the paper's y; "2" the column a@2s; "all" every horizon, one output each (multi-output)
    horizon: str | None = option(
        None,
        "Train on the graphs' label column a@H (seconds, one of build-graphs --horizons) instead of "
        "the 1-s label, or all: one output per horizon",
        default_text="the paper's 1-s y",
        panel=MODEL_PANEL,
        check=lambda value, path: None if value is None else horizon_option(value, path),
        name=NamePart(13, _horizon_label, sweep_suffix=True),
        later=True,
    )
    lateral: bool = option(  # predict a_lon@h and a_lat@h (two outputs per horizon)
        False,
        "Predict the acceleration in the participant's frame: a_lon and a_lat (graphs built with "
        "--lateral; with --horizon all, every horizon x component)",
        panel=MODEL_PANEL,
        name=NamePart(14, lambda key, value: "-lateral", sweep_suffix=True),
        later=True,
    )
    protocol: str = option(  # the optimisation schedule (sgpred.training.protocols)
        "paper",
        "paper: Adam, plateau schedule, early stop (Zipfl et al.); fast: a one-cycle schedule over a "
        "fixed budget, for the same accuracy in less time (docs/training.md)",
        panel=OPTIMISATION_PANEL,
        choices=PROTOCOLS,
        name=NamePart(15, valued),
        later=True,
    )
    history_warmup: float = option(  # sgpred.training.protocols.history_length
        0.0,
        "--protocol fast, recurrent models: the share of the budget over which a training sample's "
        "history grows from its latest scene to all of --seq (cheaper epochs; validation always sees "
        "the whole history); 0: off (unless given, the model's for samples of "
        + str(WARMUP_PRESET_FROM_SEQ)
        + " scenes or more: "
        + _fast_presets("history_warmup")
        + "; else 0)",
        panel=OPTIMISATION_PANEL,
        minimum=0.0,
        maximum=1.0,
        name=NamePart(16, lambda key, value: f"-hw{value:g}"),
        later=True,
    )
    bptt: int = option(  # sgpred.models.packed_lstm.TruncatedPackedLSTM
        0,
        "--protocol fast, recurrent models: backpropagate through each participant's last K updates "
        "only (truncated backpropagation through time: cheaper steps; the forward pass and validation "
        "see the whole history); 0: through all of them",
        panel=OPTIMISATION_PANEL,
        minimum=0,
        name=NamePart(17, lambda key, value: f"-bptt{value}"),
        later=True,
    )
    # recorded, not given: the seconds ``seq`` was given in (resolved() sets it; seq holds the scenes)
    seq_seconds: float | None = option(
        None, "The seconds --seq was given in (recorded when resolved)", later=True, runtime=True
    )

    def resolved(
        self, origins: Mapping[str, str | Path] | None = None, graphs: str | Path | None = None
    ) -> TrainConfig:
        """Validated (OptionError naming the key) with the derived fields filled.

        ``origins`` maps the keys that came from a config file to that file, which errors then name.
        ``graphs``: the training graphs, whose dataset's frame period turns a ``seq`` in seconds into
        scenes (``seq_seconds`` then records the seconds)."""
        validate(self, origins or {})
        spec = get_model(self.model)
        for key in ("history_warmup", "bptt"):
            if getattr(self, key) and (self.protocol != "fast" or not spec.sequence or spec.forecast):
                raise OptionError(
                    key,
                    "applies to --protocol fast with a recurrent model (--seq) only",
                    path=(origins or {}).get(key),
                )
        seq, seconds = self.seq, self.seq_seconds
        if isinstance(seq, str):
            seconds = seq_seconds(seq)
            if graphs is None:
                raise OptionError(
                    "seq",
                    "in seconds needs the training graphs' frame period",
                    path=(origins or {}).get("seq"),
                )
            assert seconds is not None  # checked by validate
            seq = scenes_of_seconds(seconds, graphs_frame_period(Path(graphs), self.dataset), self.stride)
        seq = seq if seq is not None else DEFAULT_SEQ if spec.sequence else 1
        if spec.forecast:
            seq = None  # the cases' observed frames (sgpred.forecast.train_cases)
        relations = parse_relations(self.relations)  # canonical: None (all), "none", "lon,int"
        horizon = None if self.horizon is None else horizon_option(self.horizon)  # "2", "0.5", "all"
        return replace(
            self,
            seq=seq,
            seq_seconds=seconds,
            fractions=[float(f) for f in self.fractions],
            relations=relations,
            horizon=horizon,
        )

    def default_name(self) -> str:
        """``single``, ``single-noedge``, ``recurrent5``; then a part per option that differs from its
        default and whose declaration names it (NamePart), in the parts' order."""
        name = get_model(self.model).default_run_name(self.seq)
        for item in NAMED:
            value, part = getattr(self, item.name), item.spec.name
            if part is not None and part.label is not None and value != item.default:
                name += part.label(part.short or item.name, value)
        return name

    def model_options(self) -> dict[str, Any]:
        """The model hyper-parameters (the options declared ``model=True``), for sgpred.models."""
        return {item.name: getattr(self, item.name) for item in DECLARED if item.spec.model}

    def learned(self, *leave_out: str) -> dict[str, Any]:
        """What defines what the run learns, as config.json writes it (``to_dict``), without the
        RUNTIME_FIELDS and the keys ``leave_out``: runs that share it differ only in those."""
        return {k: v for k, v in self.to_dict().items() if k not in RUNTIME_FIELDS and k not in leave_out}

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values; the LATER_FIELDS only where they differ from their defaults."""
        out = asdict(self)
        for key, default in LATER_FIELDS.items():
            if out[key] == default:
                del out[key]
        return out


DECLARED = declared(TrainConfig)
BY_NAME = {item.name: item for item in DECLARED}
# the options the default run name shows, in its order (and so, without --name, a sweep adds no suffix)
NAMED = tuple(sorted((item for item in DECLARED if item.spec.name), key=lambda item: item.spec.name.order))  # type: ignore[union-attr]
SHOWN_BY_DEFAULT_NAME = frozenset(item.name for item in NAMED if not item.spec.name.sweep_suffix)  # type: ignore[union-attr]
SHORT_KEYS = {item.name: item.spec.name.short for item in NAMED if item.spec.name.short}  # type: ignore[union-attr]
# Fields that do not change what is learned (they are recorded, but a run may resume with other values).
RUNTIME_FIELDS = frozenset(item.name for item in DECLARED if item.spec.runtime)
# Fields added after runs existed, with their defaults: left out of to_dict() (config.json, identity)
# while at the default, so that the runs made before them keep their config and identity.
LATER_FIELDS: dict[str, Any] = {item.name: item.default for item in DECLARED if item.spec.later}


def train_config_of(config: Mapping[str, Any], path: str | Path | None = None) -> TrainConfig:
    """The TrainConfig of a run folder's config.json (read as a dict): the one loader, so code below the
    API reads typed fields, never the "train" table's keys.

    Files of earlier versions load too: a field they predate takes its default (the LATER_FIELDS are
    left out of config.json at their defaults anyway), and a key this version no longer knows is
    ignored. The values are taken as recorded (they were validated when the run was made)."""
    train = config.get("train")
    if not isinstance(train, Mapping):
        raise SchemaError("run config lacks its 'train' table", path=path, key="train")
    return TrainConfig(**{key: value for key, value in train.items() if key in OPTION_NAMES})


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
    return canonical_digest(body)


def grown_epochs(config: dict[str, Any], old: dict[str, Any]) -> bool:
    """Whether ``config`` (what ``identity`` hashes) is the run of config.json ``old`` with only a larger
    maximum of epochs: the identity it would have with the old maximum is the old identity."""
    if config.get("protocol", "paper") != "paper":  # a one-cycle schedule is laid out over its budget
        return False
    epochs = old.get("train", {}).get("epochs") if isinstance(old.get("train"), dict) else None
    if isinstance(epochs, bool) or not isinstance(epochs, int) or not epochs < config.get("epochs", 0):
        return False
    return identity({**config, "epochs": epochs}) == old.get("identity")


def validate(cfg: TrainConfig, origins: Mapping[str, str | Path]) -> None:
    """Check every field's type and range as declared (strict: a bool is no integer, NaN no number, a
    string is never parsed), then the combinations; OptionError names the key and, via ``origins``, the
    config file it came from.

    Numbers are checked, not converted, so a run configured with ``clip = 1`` keeps its identity."""
    validate_options(cfg, origins)
    spec = get_model(cfg.model)
    if not (spec.sequence or spec.forecast) and cfg.seq not in (None, 1):
        raise OptionError("seq", "applies to the recurrent model only", path=origins.get("seq"))
    if spec.forecast:
        check_forecast_options(cfg, origins.get)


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
    file: str | Path | None = None,
    *,
    base: TrainConfig | None = None,
    graphs: str | Path | None = None,
    **overrides: Any,
) -> TrainConfig:
    """``base`` (or the defaults), then ``file``, then the ``overrides`` that are not None; resolved
    (a ``seq`` in seconds at the frame period of the training ``graphs``)."""
    unknown = sorted(set(overrides) - OPTION_NAMES)
    if unknown:
        raise OptionError(unknown[0], f"is not a training option; known: {', '.join(sorted(OPTION_NAMES))}")
    if overrides.get("seq_seconds") is not None:
        raise OptionError("seq_seconds", "is recorded from a --seq in seconds, not given")
    values: dict[str, Any] = asdict(base) if base is not None else {}
    origins: dict[str, str | Path] = {}
    if file is not None:
        from_file = read_config_file(file)
        if "seq_seconds" in from_file:
            raise OptionError("seq_seconds", "is recorded from a seq in seconds, not given", path=file)
        values.update(from_file)
        origins = dict.fromkeys(from_file, Path(file))
    for key, value in overrides.items():
        if value is not None:
            values[key] = value
            origins.pop(key, None)
    if "seq" in origins or overrides.get("seq") is not None:
        values["seq_seconds"] = None  # a base's record is of its own seq; resolved() records this one's
    given = {k for k, v in values.items() if v != _DEFAULTS.get(k)}  # a base's own values
    given |= set(origins) | {k for k, v in overrides.items() if v is not None}
    return with_protocol_preset(TrainConfig(**values).resolved(origins, graphs), given)


def with_protocol_preset(cfg: TrainConfig, given: set[str]) -> TrainConfig:
    """Resolved ``cfg`` with its protocol's preset (``fast``: its model's, for its ``seq`` in scenes) in
    the options not in ``given``."""
    if cfg.protocol != "fast":
        return cfg
    preset = fast_preset(cfg.model, cfg.seq if isinstance(cfg.seq, int) else None)
    return replace(cfg, **{k: v for k, v in preset.items() if k not in given})


_DEFAULTS = asdict(TrainConfig())
