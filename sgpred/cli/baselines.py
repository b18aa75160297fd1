"""`sgpred baselines`: Zero, Mean (test labels, as the paper) and Mean (train) as run folders."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, force_parameter, keyword
from sgpred.evaluation.baseline_options import BaselinesOptions

if TYPE_CHECKING:
    from sgpred.evaluation.stage import BaselineSet

HELP = """Fit the constant baselines on the same split and target nodes as `sgpred train`.

Examples:

  sgpred baselines

  sgpred baselines --dataset interaction --every 5

  sgpred baselines --like recurrent15 --force

Per dataset, writes runs/baseline-zero-<dataset>/, runs/baseline-mean-<dataset>/ (the test labels' mean, as the paper; it peeks at the answers) and runs/baseline-mean-train-<dataset>/ (the train labels' mean).

The split is the one `sgpred train` makes with the same --seed, or a run's own with --like (folders then end in -like-<run>), so `sgpred eval` compares every model with the baselines on the very same nodes.
"""

GraphsOpt = Annotated[
    Path | None, typer.Option("--graphs", help="Graphs folder  [default: WORKSPACE/graphs]")
]
RunsOpt = Annotated[Path | None, typer.Option("--runs", help="Runs folder  [default: WORKSPACE/runs]")]
DatasetOpt = Annotated[
    list[str] | None, typer.Option("--dataset", help="Only this dataset (repeatable)  [default: all]")
]
FORCE_HELP = "Refit even if the baselines are up to date."
LEADING = (
    keyword("graphs", GraphsOpt),
    keyword("runs", RunsOpt),
    keyword("dataset", DatasetOpt),
)
FORCE = force_parameter(FORCE_HELP)


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(baselines_command)


def baselines_command(ctx: typer.Context, **given: Any) -> None:
    from sgpred import api
    from sgpred.cli._common import console, progress_callback, record_result, skipped, state, summary, warn

    st = state(ctx)
    options = config_values(BaselinesOptions, given)  # --target, ...: declared in BaselinesOptions
    options["seed"] = st.seed_or_global(options["seed"])  # the global --seed
    with progress_callback(st) as progress:
        result = api.baselines(
            workspace=st.ws,
            graphs=given["graphs"],
            runs=given["runs"],
            datasets=given["dataset"] or None,
            force=given["force"],
            workers=st.workers,
            progress=progress,
            **options,
        )
    for entry in result.info["sets"]:
        if entry.skipped:
            skipped(f"baselines {entry.selection.dataset}", result.output)
        summary(f"baselines {entry.selection.dataset}", _set_rows(entry))
    for warning in result.warnings:
        warn(warning)
    console.print(
        f"{result.counts['folders']} baseline folder(s) in {result.output}; next: `sgpred eval --report table`"
    )
    record_result(result)  # for --json and -v


baselines_command.__signature__ = command_signature(BaselinesOptions, FORCE, leading=LEADING)  # type: ignore[attr-defined]


def _set_rows(entry: BaselineSet) -> dict[str, str]:
    """The summary of one dataset's baselines: split, selection, node counts, constants, folders."""
    sel, counts = entry.selection, entry.counts
    rows = {
        "split": sel.source,
        "target / every": f"{sel.target} / {sel.every}",
        "train scenes / nodes": f"{len(sel.split['train'])} / {counts.get('train_nodes', 0):,}",
        "test scenes / nodes": f"{len(sel.split['test'])} / {counts.get('test_nodes', 0):,}",
    }
    for o in entry.outcomes:
        rows[f"{o.baseline.name} (m/s²)"] = f"{o.constant[sel.dataset]:+.4f}"
    rows["folders"] = entry.folders
    return rows
