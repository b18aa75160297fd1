"""Sweeps: one ``train`` over several seeds or a small grid of options, each combination its own run
folder, the runs side by side on the executor (``workers`` at a time: serial, process pool or Ray).

What is swept: ``seeds`` (``--seeds 0,1,2``) and the ``[sweep]`` table of a config file (or the API's
``sweep=`` mapping), which lists values per option (``seed = [0, 1, 2]``, ``lr = [1e-3, 3e-4]``); every
combination is one run. Its name is the run's name (``--name``, else the default name of its options)
with ``-<key><value>`` for each swept option that name does not already show, and ``-seed<k>`` last:
``single-seed0``, ``recurrent5-lr3e-4-seed1``, ``my-run-lr1e-3-seed2``.

Scheduling: ``workers`` runs side by side (``-j``), or, when it is None (the user did not say), as many
as keep the usable cores busy without oversubscribing them (``auto_slots``: one per core, fewer when
``threads`` asks for more cores per run, one on a GPU or the serial engine). The runs wait in one queue:
a slot whose run finished takes the next, so runs of different lengths keep every slot busy.

Core shares: runs side by side must not starve each other, so unless ``threads`` is given each of N
concurrent runs takes cores / N threads (at least 1, at most what a lone run takes; on Ray the CPUs of
its task); a resumed run keeps the count it started with. A run is deterministic for its seed and thread
count: it writes the same metrics and weights as the same run trained alone with that count (tested).
The count changes the weights (a float sum split over threads rounds differently), so a chosen schedule
pins it from the whole sweep, not from the runs left: a run gets the same threads whichever slot it
runs in and whichever runs were already finished.

A finished run is skipped and, with ``resume``, an interrupted one continues (one not started yet
starts). A run that fails does not stop the others: the sweep then raises one ``SweepError`` naming it,
whose ``result`` holds every run's outcome.
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import sgpred.executor
from sgpred.errors import OptionError, SgpredError, UsageError
from sgpred.executor import RayEngine, SerialExecutor, default_engine
from sgpred.options import number_text
from sgpred.results import ProgressCallback, StageResult, no_progress
from sgpred.training.config import (
    OPTION_NAMES,
    SHORT_KEYS,
    SHOWN_BY_DEFAULT_NAME,
    SWEEP_TABLE,
    TrainConfig,
    build_config,
    load_config_data,
    read_config_file,
)
from sgpred.training.devices import MAX_AUTO_THREADS, auto_threads, available_cores, load_warning
from sgpred.training.run_folder import check_existing, finished_summary, recorded_threads
from sgpred.workspace import log

SWEEP_TASK = "sweep"


class SweepError(SgpredError):
    """Some runs of a sweep failed (named in the message; the others' folders are complete). ``result``
    holds every run's outcome; the exit code is the first failure's."""

    def __init__(self, message: str, result: StageResult, exit_code: int = 1):
        super().__init__(message)
        self.result = result
        self.exit_code = exit_code


# ------------------------------------------------------------------------------------------- the grid


def parse_seeds(value: str | Sequence[int]) -> list[int]:
    """``"0,1,2"`` (or a sequence of integers) -> [0, 1, 2]; OptionError "seeds" otherwise."""
    if isinstance(value, str):
        try:
            seeds: list[Any] = [int(part) for part in value.split(",") if part.strip()]
        except ValueError:
            raise OptionError(
                "seeds", f"must be integers separated by commas, e.g. 0,1,2; got {value!r}"
            ) from None
    else:
        seeds = list(value)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise OptionError("seeds", f"must be one or more integers >= 0, got {value!r}")
    if len(set(seeds)) != len(seeds):
        raise OptionError("seeds", f"lists a seed twice: {value!r}")
    return seeds


def read_sweep(path: str | Path) -> dict[str, list[Any]]:
    """The ``[sweep]`` table of a config file, checked ({} when the file has none)."""
    table = load_config_data(path).get(SWEEP_TABLE)
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise OptionError(SWEEP_TABLE, "must be a table of option = [values]", path=path)
    return check_sweep(table, path=path)


def check_sweep(sweep: Mapping[str, Any], *, path: str | Path | None = None) -> dict[str, list[Any]]:
    """``sweep`` with option names as TrainConfig spells them (``batch-size``, ``seeds`` accepted), each
    a known option other than ``name`` with a non-empty list of distinct values."""
    out: dict[str, list[Any]] = {}
    for raw_key, values in sweep.items():
        key = str(raw_key).replace("-", "_")
        key = "seed" if key == "seeds" else key
        if key not in OPTION_NAMES or key == "name":
            known = ", ".join(sorted(OPTION_NAMES - {"name"}))
            raise OptionError(key, f"cannot be swept; sweep one of: {known}", path=path)
        if not isinstance(values, list | tuple) or not values:
            raise OptionError(key, f"a sweep needs a list of values, got {values!r}", path=path)
        if len({repr(v) for v in values}) != len(values):
            raise OptionError(key, f"lists a value twice: {list(values)!r}", path=path)
        out[key] = list(values)
    return out


def sweep_spec(
    config_file: str | Path | None,
    sweep: Mapping[str, Any] | None,
    seeds: str | Sequence[int] | None,
    options: Mapping[str, Any],
) -> dict[str, list[Any]]:
    """What to sweep: the config file's ``[sweep]`` table, then ``sweep``, then ``seeds`` ({}: one run).

    A swept option's values replace its single value (the file's, or the global ``--seed``), but an
    option given once in ``options`` beside the same option swept is refused as ambiguous (``seed``
    only beside ``seeds``: the CLI always passes its global ``--seed``)."""
    grid = read_sweep(config_file) if config_file is not None else {}
    grid.update(check_sweep(sweep or {}))
    if seeds is not None:
        if options.get("seed") is not None:
            raise OptionError("seeds", "is given beside a single seed; give one of the two")
        grid["seed"] = parse_seeds(seeds)
    both = sorted(k for k in grid if k != "seed" and options.get(k) is not None)
    if both:
        raise OptionError(both[0], "is swept and given as one value; give one of the two")
    return grid


def combinations(sweep: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the swept values, in the table's order with the seed varying fastest."""
    keys = [k for k in sweep if k != "seed"] + (["seed"] if "seed" in sweep else [])
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(sweep[k] for k in keys))]


def value_label(value: Any) -> str:
    """A swept value as a folder name shows it: 3e-4, 0.5, 128, gatv2, on/off, 0.7_0.15_0.15."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return number_text(value)
    if isinstance(value, list | tuple):
        return "_".join(value_label(v) for v in value)
    return str(value)


def run_name(cfg: TrainConfig, combo: Mapping[str, Any], named: bool) -> str:
    """The run folder of one combination (see the module docstring); ``named``: the user gave --name."""
    name = cfg.name if named and cfg.name else cfg.default_name()
    for key, value in combo.items():
        if key == "seed" or (not named and key in SHOWN_BY_DEFAULT_NAME):
            continue
        name += f"-{SHORT_KEYS.get(key, key)}{value_label(value)}"
    if "seed" in combo:
        name += f"-seed{combo['seed']}"
    return name


@dataclass(frozen=True)
class SweepUnit:
    """One run of a sweep, as a worker gets it (plain values only)."""

    config: TrainConfig  # resolved, named
    graphs: str
    runs: str
    resume: bool
    force: bool
    concurrent: int = 1  # runs side by side (1: it has the machine to itself)

    @property
    def unit_name(self) -> str:
        return f"run {self.config.name}"


def plan_sweep(
    sweep: Mapping[str, Sequence[Any]],
    *,
    base: TrainConfig | None,
    config_file: str | Path | None,
    options: Mapping[str, Any],
    graphs: str | Path | None = None,
) -> list[TrainConfig]:
    """The resolved, named config of every combination (all validated before anything runs); ``graphs``
    the training graphs (their frame period turns a ``seq`` in seconds into scenes)."""
    named = options.get("name") is not None or (base is not None and base.name is not None)
    named = named or (config_file is not None and read_config_file(config_file).get("name") is not None)
    from_file = set(read_sweep(config_file)) if config_file is not None else set()
    configs: dict[str, TrainConfig] = {}
    for combo in combinations(sweep):
        try:
            cfg = build_config(config_file, base=base, graphs=graphs, **{**options, **combo})
        except OptionError as exc:  # a swept value: named as the sweep table's
            if exc.key in from_file and exc.path is None:
                raise OptionError(
                    str(exc.key), f"{exc.message} (in [{SWEEP_TABLE}])", path=config_file
                ) from None
            raise
        name = run_name(cfg, combo, named)
        if name in configs:
            raise UsageError(
                f"two combinations of the sweep would share the run folder {name}; sweep fewer options"
            )
        configs[name] = replace(cfg, name=name)
    return list(configs.values())


# ------------------------------------------------------------------------------------- core shares


def ray_task_cpus() -> int | None:
    """In a Ray task: the CPUs Ray gave it; None elsewhere."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return None
    try:
        cpus = ray.get_runtime_context().get_assigned_resources().get("CPU")
    except Exception:  # the driver, or a Ray without a runtime context
        return None
    return max(1, int(cpus)) if cpus else None


def core_share(concurrent: int, batch_size: int | None = None, *, cores: int | None = None) -> int:
    """Threads for one of ``concurrent`` runs side by side: cores / runs (in a Ray task the CPUs it was
    given), at least 1, and at most what a lone run takes (``devices.auto_threads``: 1 at batch size 1)."""
    if batch_size == 1:
        return 1
    task = ray_task_cpus()
    share = task if task is not None else (cores or available_cores()) // max(1, concurrent)
    return max(1, min(share, MAX_AUTO_THREADS))


def auto_slots(configs: Sequence[TrainConfig], *, cores: int | None = None) -> int:
    """How many runs of a sweep go side by side when the user did not say (no ``-j``): one per usable
    core (``devices.available_cores``: the CPU affinity), ``cores // threads`` when the runs ask for
    ``threads`` each, never more than the runs; one on a GPU (the runs would share it) or the serial
    engine. Measured on 2 cores: docs/training.md, "The chosen schedule, measured"."""
    if not configs or default_engine() == "serial" or any(_on_gpu(c) for c in configs):
        return 1
    cores = cores or available_cores()
    per_run = max(c.threads or 1 for c in configs)
    return max(1, min(len(configs), cores // per_run))


def _on_gpu(cfg: TrainConfig) -> bool:
    if cfg.device in ("cpu", None):
        return False
    if cfg.device != "auto":
        return True
    import torch  # lazy: only a sweep on device auto asks

    return bool(torch.cuda.is_available())


def schedule_line(counts: Mapping[str, Any], threads: Sequence[int]) -> str:
    """How a sweep ran, in words: "2 side by side (chosen for 2 usable cores), 1 thread each"; a chosen
    schedule with fewer runs left than slots says whose share its threads are."""
    ran, slots, cores = int(counts["concurrent"]), int(counts["slots"]), int(counts["cores"])
    how = f"chosen for {cores} usable cores" if counts.get("scheduled") == "auto" else "-j"
    how += f", threads as for {slots} side by side" if slots > ran else ""
    side = "one at a time" if ran <= 1 else f"{ran} side by side"
    counted = sorted(set(t for t in threads if t))
    each = "" if not counted else f", {'/'.join(map(str, counted))} thread{'s' * (counted != [1])} each"
    return f"{side} ({how}){each}"


def unit_threads(unit: SweepUnit, run_dir: Path, resume: bool) -> int:
    """The run's thread count: the configured one; else 0 (a lone run's default) when it runs alone;
    else the count a resumed run started with, else its share of the cores."""
    if unit.config.threads:
        return unit.config.threads
    if unit.concurrent <= 1 and ray_task_cpus() is None:
        return 0
    if resume and (recorded := recorded_threads(run_dir)):
        return recorded
    return core_share(unit.concurrent, unit.config.batch_size)


# ------------------------------------------------------------------------------------------ running


def train_unit(unit: SweepUnit, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Train one run of a sweep (in a worker); its outcome as plain values. A failure is returned, not
    raised, so that the other runs go on."""
    from sgpred.training.one_run import train_one  # lazy: planning a sweep loads no torch
    from sgpred.training.run_folder import recorded_threads

    start, started_at = time.perf_counter(), time.time()
    name = str(unit.config.name)
    run_dir = Path(unit.runs) / name
    resume = unit.resume and (run_dir / "config.json").exists()  # a run not started yet starts
    try:
        cfg = replace(unit.config, threads=unit_threads(unit, run_dir, resume))
        result = train_one(
            cfg, Path(unit.graphs), Path(unit.runs), resume=resume, force=unit.force, progress=progress
        )
    except Exception as exc:
        known = isinstance(exc, SgpredError | OSError)
        return {
            "name": name,
            "status": "failed",
            "output": str(run_dir),
            "error": str(exc) if known else f"{type(exc).__name__}: {exc}",
            "exit_code": getattr(exc, "exit_code", 1) if isinstance(exc, SgpredError) else 1,
            "traceback": None if known else traceback.format_exc(),
            "elapsed_s": time.perf_counter() - start,
            "started_at": started_at,
            "finished_at": time.time(),
        }
    return {
        "name": name,
        "status": result.info["run"],
        "output": str(result.output),
        "counts": dict(result.counts),
        "threads": recorded_threads(run_dir) if (run_dir / "config.json").exists() else 0,
        "elapsed_s": time.perf_counter() - start,
        "started_at": started_at,  # wall clock (time.time()): when each slot ran what
        "finished_at": time.time(),
    }


def run_sweep(
    configs: Sequence[TrainConfig],
    *,
    graphs: Path,
    runs: Path,
    resume: bool,
    force: bool,
    workers: int | None,
    sweep: Mapping[str, Sequence[Any]],
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Train ``configs`` (``plan_sweep``'s) ``workers`` at a time, or (None) as many as ``auto_slots``
    chooses; the sweep's result (see the module docstring), or SweepError when a run failed. Finished
    runs are found first, so they take no worker; with ``workers`` given the runs left share the cores
    among themselves, a chosen schedule keeps every run's share of the whole sweep."""
    start = time.perf_counter()
    report = progress or no_progress
    outcomes = {
        c.name: o for c in configs if (o := finished_outcome(c, graphs, runs, resume=resume, force=force))
    }
    todo = [c for c in configs if c.name not in outcomes]
    slots = auto_slots(configs) if workers is None else workers
    executor = sgpred.executor.make_executor(max(1, min(slots, len(todo))))  # (tests replace it)
    pinned = workers is None and slots > 1 and bool(todo)  # a chosen schedule: the whole sweep's share
    concurrent = slots if pinned else executor.workers  # the share's denominator (SweepUnit.concurrent)
    report(SWEEP_TASK, len(outcomes), len(configs), f"{len(todo)} to train, {executor.workers} at a time")
    warning = _sweep_load_warning(todo, executor, concurrent) if todo else None
    if warning:
        log.warning(warning)
    units = [SweepUnit(cfg, str(graphs), str(runs), resume, force, concurrent) for cfg in todo]
    # serial: in this process, so each run's epochs and batches reach ``progress`` as a lone run's do
    train = partial(train_unit, progress=progress) if isinstance(executor, SerialExecutor) else train_unit
    for outcome in executor.map(train, units):
        outcomes[outcome["name"]] = outcome
        report(SWEEP_TASK, len(outcomes), len(configs), outcome_line(outcome))
    ordered = [outcomes[str(c.name)] for c in configs]
    scheduled = "-j" if workers is not None else "auto"
    schedule = (executor.workers, concurrent, scheduled)
    result = _sweep_result(ordered, runs, sweep, schedule, time.perf_counter() - start)
    failed = [o for o in ordered if o["status"] == "failed"]
    if failed:
        raise SweepError(failure_line(failed, len(ordered)), result, int(failed[0]["exit_code"]))
    return result


def finished_outcome(cfg: TrainConfig, graphs: Path, runs: Path, *, resume: bool, force: bool) -> dict | None:
    """The outcome of a run that is finished with this configuration (it would be skipped), else None
    (also when checking fails: the run's own attempt then says why)."""
    from sgpred.training.loop import prepare  # lazy: keeps pandas, torch off sgpred --help

    run_dir = runs / str(cfg.name)
    if force or not (run_dir / "metrics.json").exists():
        return None
    try:
        _, _, resolved, ident = prepare(cfg, graphs)
        if check_existing(run_dir, resolved, resume=resume, force=False, ident=ident) != "skipped":
            return None
        counts = finished_summary(run_dir)
    except (SgpredError, OSError, KeyError, ValueError):
        return None
    threads = recorded_threads(run_dir)
    return {
        "name": cfg.name,
        "status": "skipped",
        "output": str(run_dir),
        "counts": counts,
        "threads": threads,
        "elapsed_s": 0.0,
    }


def _sweep_load_warning(configs: Sequence[TrainConfig], executor: Any, concurrent: int) -> str | None:
    """``load_warning`` for the threads of the runs side by side (none for a Ray cluster's runs)."""
    cfg = configs[0]
    if isinstance(executor, RayEngine):
        if os.environ.get("RAY_ADDRESS"):
            return None  # the runs use the cluster's cores, not this machine's
        per_run = cfg.threads or 1  # a local Ray task has one CPU
    elif cfg.threads:
        per_run = cfg.threads
    else:
        per_run = core_share(concurrent, cfg.batch_size) if concurrent > 1 else auto_threads(cfg.batch_size)
    return load_warning(per_run * executor.workers, runs=executor.workers)


def outcome_line(outcome: Mapping[str, Any]) -> str:
    """One run's outcome in a few words: "single-seed0 trained: best val L1 0.4812 (34 epochs, 41 s)"."""
    if outcome["status"] == "failed":
        return f"{outcome['name']} failed: {outcome['error']}"
    c = outcome["counts"]
    return (
        f"{outcome['name']} {outcome['status']}: best val L1 {float(c.get('best_val_l1', math.nan)):.4f} "
        f"({c.get('epochs_run', 0)} epochs, {float(c.get('train_time_s', 0.0)):.0f} s)"
    )


def failure_line(failed: Sequence[Mapping[str, Any]], total: int) -> str:
    """The sweep's one error line: the first failed run and its error, and how many more failed."""
    first = failed[0]
    line = f"run {first['name']} of the sweep failed: {first['error']}"
    if len(failed) > 1:
        line += f"; {len(failed) - 1} more of {total} failed: {', '.join(o['name'] for o in failed[1:])}"
    return line + "; the other runs' folders are complete"


def _sweep_result(
    outcomes: list[dict[str, Any]],
    runs: Path,
    sweep: Mapping[str, Sequence[Any]],
    schedule: tuple[int, int, str],
    elapsed: float,
) -> StageResult:
    """``schedule``: the runs that went side by side, the slots their threads are the share of, and
    who chose (-j, auto)."""
    statuses = [o["status"] for o in outcomes]
    concurrent, slots, scheduled = schedule
    counts: dict[str, Any] = {"runs": len(outcomes), "concurrent": concurrent}
    counts.update({s: statuses.count(s) for s in ("trained", "resumed", "skipped", "failed")})
    counts.update(slots=slots, scheduled=scheduled, cores=available_cores())
    line = schedule_line(counts, [int(o.get("threads") or 0) for o in outcomes])
    return StageResult(
        stage="train",
        status="skipped" if all(s == "skipped" for s in statuses) else "done",
        output=runs,
        counts=counts,
        elapsed_s=elapsed,
        info={
            "run": "sweep",
            "sweep": {k: list(v) for k, v in sweep.items()},
            "runs": outcomes,
            "schedule": line,
        },
    )
