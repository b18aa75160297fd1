"""`sgpred run`: bring every stage of a pipeline file (sgpred.toml) up to date, in order."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

EPILOG = (
    "Examples:\n\n"
    "  sgpred -w work run                 # work/sgpred.toml\n\n"
    "  sgpred run experiments/table1.toml\n\n"
    "  sgpred --json run -f sgpred.toml | jq '.info.steps'\n\n"
    "The file has one table per stage ([synth], [convert], [dedup], [build-graphs], [baselines], one\n"
    "[[train]] per run with an optional [train.sweep], [eval]). Each stage reruns only when its manifest\n"
    "says its parameters or inputs changed, so everything after a changed stage reruns too; a run whose\n"
    "folder holds another configuration or other graphs is retrained. See docs/pipeline.md."
)

FileArg = Annotated[
    Path | None,
    typer.Argument(metavar="FILE", help="Pipeline file (default WORKSPACE/sgpred.toml).", show_default=False),
]
FileOpt = Annotated[Path | None, typer.Option("--file", "-f", help="Pipeline file (as FILE).")]


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(run_command)


def run_command(ctx: typer.Context, file: FileArg = None, file_opt: FileOpt = None) -> None:
    """Bring every stage of a pipeline file up to date, in order (what changed reruns, with all after it)."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, record_result, show_steps, state, warn_all
    from sgpred.errors import UsageError

    if file is not None and file_opt is not None:
        raise UsageError("give the pipeline file once (FILE or --file)")
    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.run_pipeline(file or file_opt, workspace=st.ws, workers=st.workers, progress=progress)
    warn_all(result)
    show_steps(f"run: {result.info['file']}", result.info["steps"])
    record_result(result)
