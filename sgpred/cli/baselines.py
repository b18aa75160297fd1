"""`sgpred baselines`: Zero, Mean (test labels, as the paper) and Mean (train) as run folders."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from sgpred.cli.choices import SplitBy, Target, choice_value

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
TargetOpt = Annotated[
    Target, typer.Option("--target", help="auto: ego for PandaSet, all otherwise (as train).")
]
EveryOpt = Annotated[
    int, typer.Option("--every", min=1, help="Keep every K-th target frame (as train --every).")
]
FractionsOpt = Annotated[str, typer.Option("--fractions", help="Train,val,test shares (as train).")]
SplitByOpt = Annotated[SplitBy, typer.Option("--split-by", help="As train; folders then end in -time.")]
LikeOpt = Annotated[
    str | None, typer.Option("--like", help="Copy the split, dataset and target selection of this run.")
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Split seed (default: the global --seed).")]
ForceOpt = Annotated[bool, typer.Option("--force", "-f", help="Refit even if the baselines are up to date.")]


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(baselines_command)


def baselines_command(
    ctx: typer.Context,
    graphs: GraphsOpt = None,
    runs: RunsOpt = None,
    dataset: DatasetOpt = None,
    target: TargetOpt = Target.auto,
    every: EveryOpt = 1,
    fractions: FractionsOpt = "0.7,0.15,0.15",
    split_by: SplitByOpt = SplitBy.scene,
    like: LikeOpt = None,
    seed: SeedOpt = None,
    force: ForceOpt = False,
) -> None:
    from sgpred import api
    from sgpred.cli._common import console, progress_callback, record_result, skipped, state, summary, warn

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.baselines(
            workspace=st.ws,
            graphs=graphs,
            runs=runs,
            datasets=dataset or (),
            target=choice_value(target),
            every=every,
            fractions=fractions,
            like=like,
            split_by=choice_value(split_by),
            seed=st.seed if seed is None else seed,
            force=force,
            workers=st.workers,
            progress=progress,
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
