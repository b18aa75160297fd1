"""The pipeline file (``sgpred.toml``): the stages of a workspace and their parameters, read and checked.

A TOML file with one table per stage, in the order they run (docs/pipeline.md)::

    [synth]                       # optional: generate the raw data (sgpred.api.synth's options)
    dataset = "interaction"
    recordings = 3
    [convert]                     # dataset and root (default: the synth output), the adapter's options
    dataset = "interaction"
    [dedup]                       # optional (present, even empty: dedup runs and build-graphs reads it)
    [build-graphs]                # optional table; api.build_graphs's options
    max-distance = 50
    [baselines]                   # optional
    [[train]]                     # one table per run (TrainConfig keys), each with an optional [train.sweep]
    model = "single"
    epochs = 5
    [eval]                        # optional; api.evaluate's options
    report = "markdown"

Keys are spelled with dashes or underscores; relative paths are relative to the file's folder; the
top-level key ``workspace`` names the workspace (default: the session's). An unknown table or key is an
``OptionError`` naming the file and the key (exit 2). ``sgpred.api.run_pipeline`` brings the stages up
to date through the API; what reruns is each stage's own decision (its manifest), this module only reads
the file and says why a stage ran (``explain``).
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sgpred.errors import DataError, OptionError, UsageError
from sgpred.results import StageResult
from sgpred.training.config import SWEEP_TABLE, config_table, load_config_data
from sgpred.training.sweep import check_sweep
from sgpred.workspace import Manifest

PIPELINE_FILE = "sgpred.toml"
STAGES = ("synth", "convert", "dedup", "build-graphs", "baselines", "train", "eval")
# api keywords a pipeline file does not set: where stages read and write is the workspace's layout, how
# they run is the command line's (-j, --executor), and what reruns is the manifests' decision
NOT_IN_FILE = frozenset(
    {
        "workspace",
        "progress",
        "executor",
        "workers",
        "force",
        "out",
        "input",
        "tracks",
        "graphs",
        "runs",
        "runs_dir",
        "config",
        "config_file",
        "resume",
        "nproc",
        "seeds",
        "sweep",
        "options",
    }
)
PATH_KEYS = frozenset({"root", "maps", "split", "like"})  # values resolved against the file's folder
KEEP_AS_WORD = frozenset({"auto", "none"})  # split = "auto" is a word, not a file


@dataclass(frozen=True)
class TrainRun:
    """One ``[[train]]`` table: TrainConfig options and the values of its ``[train.sweep]`` (may be empty)."""

    options: dict[str, Any]
    sweep: dict[str, list[Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Pipeline:
    """A pipeline file, read: the stages it names (a stage's keyword options; absent: not run)."""

    path: Path
    workspace: Path | None
    stages: dict[str, dict[str, Any]]
    train: tuple[TrainRun, ...] = ()

    def has(self, stage: str) -> bool:
        return stage == "build-graphs" or stage in self.stages or (stage == "train" and bool(self.train))

    def options(self, stage: str) -> dict[str, Any]:
        return dict(self.stages.get(stage, {}))


def find_pipeline_file(file: str | Path | None, workspace: Path) -> Path:
    """``file``, or WORKSPACE/sgpred.toml; a UsageError (exit 2) when neither exists."""
    path = Path(file) if file is not None else workspace / PIPELINE_FILE
    if not path.is_file():
        hint = "" if file is not None else "; write one (docs/pipeline.md) or give it as `sgpred run FILE`"
        raise UsageError(f"no pipeline file here{hint}", path=path)
    return path


def read_pipeline(path: str | Path, signatures: Mapping[str, Callable[..., Any]]) -> Pipeline:
    """Read and check a pipeline file; ``signatures``: the API function of each stage (its keywords are
    the keys a stage table may hold, besides those a function takes as ``**options``)."""
    path = Path(path)
    data = load_config_data(path)
    workspace = data.pop("workspace", None)
    if workspace is not None and not isinstance(workspace, str):
        raise OptionError("workspace", "must be a folder (text)", path=path)
    tables = {str(k).replace("_", "-"): v for k, v in data.items()}
    unknown = sorted(set(tables) - set(STAGES))
    if unknown:
        raise OptionError(unknown[0], f"is not a stage; the tables are: {', '.join(STAGES)}", path=path)
    stages: dict[str, dict[str, Any]] = {}
    for name, table in tables.items():
        if name == "train":
            continue
        if not isinstance(table, dict):
            raise OptionError(name, "must be a table ([name])", path=path)
        stages[name] = _stage_table(name, table, signatures[name], path)
    base = path.parent
    return Pipeline(
        path=path,
        workspace=None if workspace is None else _resolve(base, workspace),
        stages=stages,
        train=_train_runs(tables.get("train"), path),
    )


def _stage_table(stage: str, table: Mapping[str, Any], function: Callable[..., Any], path: Path) -> dict:
    """A stage table's keys as the API function's keywords (dashes to underscores), checked."""
    params = inspect.signature(function).parameters
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    known = {n for n, p in params.items() if p.kind is not inspect.Parameter.VAR_KEYWORD} - NOT_IN_FILE
    out: dict[str, Any] = {}
    for raw, value in table.items():
        key = str(raw).replace("-", "_")
        if key not in known and (not open_ended or key in NOT_IN_FILE):
            names = ", ".join(sorted(k.replace("_", "-") for k in known))
            raise OptionError(f"{stage}.{raw}", f"is not an option of this stage; known: {names}", path=path)
        if key in PATH_KEYS and isinstance(value, str) and value not in KEEP_AS_WORD:
            value = str(_resolve(path.parent, value))
        out[key] = value
    return out


def _train_runs(value: Any, path: Path) -> tuple[TrainRun, ...]:
    """The ``[[train]]`` tables (or one ``[train]`` table), each checked as a train config file is."""
    if value is None:
        return ()
    tables = [value] if isinstance(value, dict) else value
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise OptionError("train", "must be tables of training options ([[train]])", path=path)
    runs = []
    for table in tables:
        sweep = table.get(SWEEP_TABLE, {})
        if not isinstance(sweep, dict):
            raise OptionError(f"train.{SWEEP_TABLE}", "must be a table of option = [values]", path=path)
        runs.append(TrainRun(config_table(table, path), check_sweep(sweep, path=path)))
    return tuple(runs)


def _resolve(base: Path, value: str) -> Path:
    path = Path(value).expanduser()
    return path if path.is_absolute() else base / path


# --- why a stage ran ------------------------------------------------------------------------------------


def explain(before: Manifest | None, after: Manifest | None, status: str) -> str:
    """Why a manifest stage ran or skipped, from its manifest before and after the call (the decision
    was the stage's own: this only names what differs)."""
    if status == "skipped":
        return "up to date (parameters, inputs and files unchanged)"
    if before is None:
        return "no output yet"
    if after is None:
        return "rebuilt"
    changed = sorted(
        k for k in {*before.params, *after.params} if before.params.get(k) != after.params.get(k)
    )
    if changed:
        return "parameters changed: " + ", ".join(changed)
    inputs = sorted(k for k in {*before.inputs, *after.inputs} if before.inputs.get(k) != after.inputs.get(k))
    if inputs:
        return "input changed: " + ", ".join(inputs) + " (an earlier stage reran)"
    if before.version != after.version:
        return f"sgpred version changed ({before.version} -> {after.version})"
    return "its output files had changed since they were written"


TRAIN_REASONS = {
    "new": "no finished run yet",
    "resume": "an interrupted run, resumed",
    "stale": "configuration or graphs changed (an earlier stage reran); retrained",
    "skipped": "finished with this configuration and graphs",
}


@contextlib.contextmanager
def file_errors(path: Path, stage: str) -> Iterator[None]:
    """An option error of a stage called with the file's values names the file and the stage's key
    (``sgpred.toml [build-graphs.max_distance]: ...``), not a command-line flag."""
    try:
        yield
    except OptionError as exc:
        if exc.path is not None:
            raise
        raise OptionError(f"{stage}.{exc.key}", exc.message, path=path) from None


def _manifest(folder: Path) -> Manifest | None:
    try:
        return Manifest.load(folder)
    except DataError:
        return None


def manifest_stage(folder: Path, call: Callable[[], StageResult]) -> tuple[StageResult, str]:
    """``call()`` (a stage writing ``folder``), and why it ran or skipped (``explain``)."""
    before = _manifest(folder)
    result = call()
    return result, explain(before, _manifest(folder), result.status)
