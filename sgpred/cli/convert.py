"""`sgpred convert`: one sub-command per registered dataset (sgpred.datasets.DATASETS), each in its own
module ``sgpred.cli.convert_<dataset>`` exposing ``register(sub, name)``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from sgpred.results import StageResult

HELP = "Raw dataset files into the common track table (Parquet, hive-partitioned by dataset and scene)."

# Options every convert sub-command has.
OutOption = Annotated[
    Path | None, typer.Option("--out", "-o", help="Output track folder (default WORKSPACE/tracks).")
]
ForceOption = Annotated[
    bool, typer.Option("--force", "-f", help="Rerun even if inputs and parameters are unchanged.")
]


def register(app: typer.Typer, name: str) -> None:
    from sgpred.datasets import dataset_names

    sub = typer.Typer(help=HELP, no_args_is_help=True)
    for dataset in dataset_names():
        importlib.import_module(f"sgpred.cli.convert_{dataset}").register(sub, dataset)
    app.add_typer(sub, name=name)


def run_command(
    ctx: typer.Context,
    dataset: str,
    root: Path,
    *,
    out: Path | None,
    force: bool,
    summary_rows: Callable[[StageResult, bool], dict[str, Any]],
    **options: Any,
) -> None:
    """What every convert sub-command does: ``api.convert`` with progress bars, then its warnings and
    ``summary_rows(result, verbose)`` as the summary table (or "skipped")."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.convert(
            dataset,
            root,
            workspace=st.ws,
            out=out,
            force=force,
            workers=st.workers,
            progress=progress,
            **options,
        )
    show_result(result, f"convert {dataset}", None if result.skipped else summary_rows(result, st.verbose))


def table_rows(result: StageResult) -> dict[str, Any]:
    """The summary rows every track-table convert starts with: output, scenes, tracks, rows in and out."""
    c = result.counts
    return {
        "output": str(result.output),
        "scenes": c["scenes"],
        "tracks": c["tracks"],
        "rows in": c["rows_in"],
        "rows out": c["rows_out"],
    }
