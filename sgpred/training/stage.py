"""The train stage behind ``sgpred.api.train``: options -> a validated TrainConfig -> the training loop
-> a ``StageResult``, with the loop's hooks reported to a ``ProgressCallback``.

Progress: the task ``train <run name>`` counts epochs (done = epochs finished, total = the maximum; status
"N train / M val samples" at the start, then after each epoch
"train L1 0.5123  val L1 0.4987  lr 1.0e-03  time 12.3 s", the epoch's wall time last), the task
``batches`` counts the batches of the current epoch. A sweep (several seeds, or a grid of options:
``sgpred.training.sweep``) adds the task ``sweep``, counting finished runs (status: each run's outcome);
run one at a time, its runs report their epochs and batches as above.

Before its first epoch a run warns (the ``sgpred`` logger, once) when the machine's load average plus
its threads exceed the cores (``devices.load_warning``); a sweep warns once, for all its runs.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import sgpred.forecast.stage
from sgpred.errors import UsageError
from sgpred.models import is_forecast_model
from sgpred.results import ProgressCallback, StageResult
from sgpred.training.config import TrainConfig, build_config
from sgpred.training.loop import prepare
from sgpred.training.one_run import train_one
from sgpred.training.run_folder import check_existing
from sgpred.training.sweep import plan_sweep, run_sweep, sweep_spec
from sgpred.workspace import Workspace


def train_stage(
    config: TrainConfig | None = None,
    *,
    workspace: str | Path | Workspace | None = None,
    graphs: str | Path | None = None,
    runs: str | Path | None = None,
    config_file: str | Path | None = None,
    resume: bool = False,
    force: bool = False,
    progress: ProgressCallback | None = None,
    options: Mapping[str, Any] | None = None,
    seeds: str | Sequence[int] | None = None,
    sweep: Mapping[str, Sequence[Any]] | None = None,
    workers: int | None = None,
) -> StageResult:
    """Train (or resume, or skip) one run, or each run of a sweep (``seeds``, ``sweep`` or the config
    file's ``[sweep]`` table, ``workers`` runs at a time, None: as many as keep the cores busy); see
    ``sgpred.api.train``."""
    start = time.perf_counter()
    ws = Workspace.of(workspace)
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    runs_dir = Path(runs) if runs is not None else ws.runs
    options = dict(options or {})
    grid = sweep_spec(config_file, sweep, seeds, options)
    if grid:
        configs = plan_sweep(grid, base=config, config_file=config_file, options=options, graphs=graphs_dir)
        for planned in configs[:1]:
            ensure_cases(ws, planned, graphs_dir, progress)
        return run_sweep(
            configs,
            graphs=graphs_dir,
            runs=runs_dir,
            resume=resume,
            force=force,
            workers=workers,
            sweep=grid,
            progress=progress,
        )
    cfg = build_config(config_file, base=config, graphs=graphs_dir, **options)
    ensure_cases(ws, cfg, graphs_dir, progress)
    result = train_one(
        cfg, graphs_dir, runs_dir, resume=resume, force=force, progress=progress, warn_load=True
    )
    return replace(result, elapsed_s=time.perf_counter() - start)


def ensure_cases(ws: Workspace, cfg: TrainConfig, graphs: Path, progress: ProgressCallback | None) -> None:
    """A forecast run's cases (the folder ``cases`` beside the graphs), through the cases stage: cut
    with its defaults when there are none, rebuilt with their own options when the graphs changed,
    skipped when up to date (sgpred.forecast.stage.ensure_cases, as eval does), so that build-graphs ->
    train works as it is."""
    if not is_forecast_model(cfg.model):
        return
    # read at call time: tests replace sgpred.forecast.stage.ensure_cases
    sgpred.forecast.stage.ensure_cases(ws, graphs=graphs, cases=graphs.parent / "cases", progress=progress)


def run_state(cfg: TrainConfig, graphs: Path, runs: Path) -> str:
    """What training ``cfg`` (resolved) into ``runs`` would do, as the run folder's own check decides
    (``run_folder.check_existing``): "new", "resume" (interrupted, or more epochs), "skipped" (finished
    with this configuration and graphs) or "stale" (the folder holds a run of another configuration or
    other graphs, which ``train`` refuses to replace without ``force``)."""
    run_dir = Path(runs) / (cfg.name or cfg.default_name())
    if not (run_dir / "config.json").exists():
        return "new"
    _, _, resolved, ident = prepare(cfg, Path(graphs))
    try:
        return check_existing(run_dir, resolved, resume=True, force=False, ident=ident)
    except UsageError:
        return "stale"
