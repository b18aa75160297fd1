"""`sgpred train`: the paper's models and training protocol on the workspace's graphs (``sgpred.api.train``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, keyword, parameter_panels
from sgpred.training.config import (
    DATA_PANEL,
    MODEL_PANEL,
    OPTIMISATION_PANEL,
    OUTPUT_PANEL,
    RUN_PANEL,
    TrainConfig,
)

if TYPE_CHECKING:
    from sgpred.cli._common import AppState
    from sgpred.results import StageResult

HELP = """Train a model on the scene graphs (the paper's protocol by default).

Examples:

  sgpred train --model single

  sgpred train --model single --no-edge-data

  sgpred train --model single --relations lon,int   (the lat edges removed: run single-rel-lon-int)

  sgpred train --model recurrent --seq 15

  sgpred train --config my.toml --lr 3e-4 --name my-run

  sgpred train --split-by time --fractions 0.6,0.2,0.2   (a single recording)

  sgpred train --model recurrent --seeds 0,1,2   (recurrent5-seed0, ...: one per core side by side)

  sgpred -j 1 train --model recurrent --seeds 0,1,2   (the three one after the other)

  sgpred train --nproc 2   (one run, DDP on two local processes; several machines: torchrun, docs/cluster.md)

Each run is a folder runs/<name>/ (config, split, best.pt/last.pt, metrics.csv/json, loss.png).
An interrupted run continues with --resume; a finished run with the same config is skipped; --resume
with a larger --epochs extends a finished one.

A sweep (--seeds, or a [sweep] table of values per option in the --config file, e.g. lr = [1e-3, 3e-4])
trains one run per combination, -j of them side by side (--executor process or ray; without -j as
many as keep the usable cores busy, one per core), each with its share of the cores unless --threads
is given; the summary says how they were scheduled.
"""


# the options of the command that are not TrainConfig fields (the runs' folders, the sweep, processes)
EXTRA = (
    keyword(
        "graphs",
        Annotated[
            Path | None,
            typer.Option(
                "--graphs", help="Graphs folder  [default: WORKSPACE/graphs]", rich_help_panel=DATA_PANEL
            ),
        ],
    ),
    keyword(
        "seeds",
        Annotated[
            str | None,
            typer.Option(
                "--seeds",
                help="A sweep: one run per seed, e.g. 0,1,2 (runs <name>-seed<k>; -j side by side)",
                rich_help_panel=RUN_PANEL,
            ),
        ],
    ),
    keyword(
        "nproc",
        Annotated[
            int | None,
            typer.Option(
                "--nproc",
                help="Train one run on N local processes with DDP (gloo on the CPU, one GPU each with CUDA); "
                "--batch-size is the global batch, threads default to cores / N (docs/cluster.md)  [default: 1]",
                rich_help_panel=RUN_PANEL,
            ),
        ],
    ),
    keyword(
        "config",
        Annotated[
            Path | None,
            typer.Option(
                "--config",
                "-c",
                help="JSON or TOML file of options; flags override it.",
                rich_help_panel=RUN_PANEL,
            ),
        ],
    ),
    keyword(
        "resume",
        Annotated[
            bool,
            typer.Option(
                "--resume",
                help="Continue an interrupted run from its last.pt (or extend one to a larger --epochs).",
                rich_help_panel=RUN_PANEL,
            ),
        ],
        False,
    ),
    keyword(
        "force",
        Annotated[
            bool,
            typer.Option(
                "--force",
                "-f",
                help="Retrain even if a finished run with this config exists.",
                rich_help_panel=RUN_PANEL,
            ),
        ],
        False,
    ),
    keyword(
        "runs",
        Annotated[
            Path | None,
            typer.Option(
                "--runs", help="Runs folder  [default: WORKSPACE/runs]", rich_help_panel=OUTPUT_PANEL
            ),
        ],
    ),
)


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(train_command)


def train_command(ctx: typer.Context, **given: Any) -> None:
    """Its options are TrainConfig's declared ones (sgpred.cli.config_options) and EXTRA."""
    from sgpred.cli._common import state

    st = state(ctx)
    options = config_values(TrainConfig, given)
    if given["seeds"] is None or options["seed"] is not None:  # (--seed beside --seeds: refused by the API)
        options["seed"] = st.seed_or_global(options["seed"])  # its own --seed, else the global one
    paths = dict(
        workspace=st.workspace, graphs=given["graphs"], runs=given["runs"], config_file=given["config"]
    )
    sweep = dict(seeds=given["seeds"], workers=st.workers if _given(ctx, "workers") else None)
    ranks = {} if given["nproc"] is None else {"nproc": given["nproc"]}
    result = _run(st, paths, options | sweep | ranks, resume=given["resume"], force=given["force"])
    if result.info.get("rank"):  # torchrun's ranks other than 0 print nothing: rank 0 shows the run
        raise SystemExit(0)
    _show(result)


def _given(ctx: typer.Context, global_option: str) -> bool:
    """Whether the command line (or its environment) set ``global_option`` rather than its default (by
    the source's name: typer may vendor its own click, whose ParameterSource is another enum)."""
    source = ctx.find_root().get_parameter_source(global_option)
    return source is not None and source.name != "DEFAULT"


PANEL_ORDER = (MODEL_PANEL, DATA_PANEL, OPTIMISATION_PANEL, RUN_PANEL, OUTPUT_PANEL)
train_command.__signature__ = command_signature(TrainConfig, *EXTRA, panels=PANEL_ORDER)  # type: ignore[attr-defined]
PANELS = parameter_panels(train_command.__signature__)  # type: ignore[attr-defined]  # (tests read them)


def _run(
    st: AppState, paths: dict[str, Any], options: dict[str, Any], *, resume: bool, force: bool
) -> StageResult:
    """``sgpred.api.train`` with progress bars; Ctrl-C or SIGTERM says what last.pt holds (exit 130/143)."""
    from sgpred import api, interrupts
    from sgpred.cli._common import progress_callback
    from sgpred.training.sweep import SWEEP_TASK, SweepError

    epochs: list[int] = []  # the epoch task's reports: the first is the start, later ones finished epochs
    swept: list[int] = []  # the sweep task's reports (a sweep only)

    try:
        with progress_callback(st) as bars:

            def progress(task: str, done: int, total: int | None, status: str = "") -> None:
                if task.startswith("train "):
                    epochs.append(done)
                elif task == SWEEP_TASK:
                    swept.append(done)
                bars(task, done, total, status)

            return api.train(resume=resume, force=force, progress=progress, **paths, **options)
    except SweepError as exc:  # the runs' table, then the one error line naming the failed run
        _show(exc.result)
        raise
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: say what is kept (main prints it, exit 130/143)
        finished = epochs[-1] if len(epochs) > 1 else 0
        raise interrupts.Interrupted(
            "interrupted; finished runs are kept: continue the sweep with the same command and --resume"
            if swept
            else f"interrupted; last.pt holds epoch {finished}: continue with the same command and --resume"
            if finished
            else "interrupted before the first epoch ended; nothing to resume",
            interrupts.exit_code(exc),
        ) from None


def _show(result: StageResult) -> None:
    """The summary table (after a note when the run was already finished); a sweep's table of runs."""
    from sgpred.cli._common import console, record_result, summary

    if result.info.get("run") == "sweep":
        _show_sweep(result)
        return
    s = result.counts
    if result.skipped:
        console.print(
            f"train: {result.output} is finished with this configuration, skipped; use --force to retrain"
        )
    summary(
        f"train {result.output.name} ({result.info['run']})",
        {
            "run folder": str(result.output),
            "epochs run": s.get("epochs_run", 0),
            "stopped by": s.get("stop_reason", ""),
            "best epoch": s.get("best_epoch", 0),
            f"best val {s.get('val_metric', 'L1 (m/s²)')}": float(s.get("best_val_l1", float("nan"))),
            "train samples": s.get("train_samples", 0),
            "batch size": s.get("batch_size", 0),
            "training time (s)": float(s.get("train_time_s", 0.0)),
            "graphs/s": float(s.get("train_graphs_per_s", 0.0)),
            "device": s.get("device", ""),
        },
    )
    record_result(result)  # for --json and -v


def _show_sweep(result: StageResult) -> None:
    """One row per run of a sweep: name, what happened, epochs, best validation L1, training time."""
    from rich.table import Table

    from sgpred.cli._common import console, record_result

    c = result.counts
    done = ", ".join(f"{c[k]} {k}" for k in ("trained", "resumed", "skipped", "failed") if c.get(k))
    title = f"train: sweep of {c['runs']} runs ({done}), {result.info.get('schedule', '')}"
    table = Table(title=title.rstrip(", "), title_justify="left")
    table.add_column("run", no_wrap=True)
    for column in ("status", "epochs", "best val L1", "time (s)", "threads"):
        table.add_column(column, justify="left" if column == "status" else "right")
    for run in result.info["runs"]:
        s = run.get("counts", {})
        best = s.get("best_val_l1")
        time_s = s.get("train_time_s")
        table.add_row(
            run["name"],
            run["status"],
            str(s.get("epochs_run", "")),
            "" if best is None else f"{float(best):.4f}",
            "" if time_s is None else f"{float(time_s):,.1f}",
            str(run.get("threads") or ""),
        )
    console.print(table)
    record_result(result)
