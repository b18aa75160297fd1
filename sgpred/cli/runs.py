"""`sgpred runs`: the run folders of a workspace (`runs list`) and two runs side by side (`runs diff`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

RunsDirOpt = Annotated[Path | None, typer.Option("--runs", help="Runs folder (default WORKSPACE/runs).")]
RunArg = Annotated[
    str, typer.Argument(help="A run name (in the runs folder) or a run folder.", show_default=False)
]
AllOpt = Annotated[
    bool, typer.Option("--all", help="Every parameter and metric, not only those that differ.")
]

runs_app = typer.Typer(
    help="List the run folders, or show two runs' parameters and metrics side by side.",
    no_args_is_help=True,
    rich_markup_mode="rich",
)


def register(app: typer.Typer, name: str) -> None:
    app.add_typer(runs_app, name=name)


@runs_app.command(
    "list",
    epilog="Example:\n\n  sgpred runs list\n\n  sgpred --json runs list | jq '.info.runs[].best_val_l1'",
)
def list_command(ctx: typer.Context, runs: RunsDirOpt = None) -> None:
    """Each run folder: name, model, status (finished / unfinished / diverged), epochs, best val L1."""
    from sgpred import api
    from sgpred.cli._common import record_result, show_rows, state

    result = api.runs_list(workspace=state(ctx).ws, runs_dir=runs)
    columns = ("name", "model", "status", "epochs", "best_val_l1")
    show_rows(f"runs: {result.output}", columns, [[r[c] for c in columns] for r in result.info["runs"]])
    record_result(result)


@runs_app.command(
    "diff",
    epilog="Examples:\n\n  sgpred runs diff single recurrent5\n\n  sgpred runs diff single-seed0 single-seed1 --all",
)
def diff_command(
    ctx: typer.Context, a: RunArg, b: RunArg, runs: RunsDirOpt = None, everything: AllOpt = False
) -> None:
    """Two runs' parameters (config.json) and metrics (metrics.json) side by side; only what differs."""
    from sgpred import api
    from sgpred.cli._common import record_result, show_rows, state

    result = api.runs_diff(a, b, workspace=state(ctx).ws, runs_dir=runs, everything=everything)
    info: dict[str, Any] = dict(result.info)
    rows = [[r["section"], r["key"], _cell(r["a"]), _cell(r["b"])] for r in info["rows"]]
    title = f"runs diff: {info['a']} vs {info['b']}" + (
        "" if everything else " (what differs; --all for all)"
    )
    show_rows(title, ("", "key", info["a"], info["b"]), rows)
    record_result(result)


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
