"""`sgpred cases`: the forecasting cases (INTERPRET's single-agent windows) cut from the graphs."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, force_parameter, keyword, listed_first
from sgpred.forecast.case_options import CaseOptions

HELP = """Cut the forecasting cases from the scene graphs (WORKSPACE/graphs -> WORKSPACE/cases).

Examples:

  sgpred cases

  sgpred cases --stride 5 --every 4

A case is one target at one frame: 10 observed + 30 predicted frames at 10 Hz (Argoverse 2: 50 + 60, its focal tracks), the target a vehicle present in every one of them, in its own frame, with the lanes ahead of it. The split is the one `sgpred train` makes with the same --seed and --fractions (an official validation list is the test split). `sgpred train --model forecast` and `sgpred eval --report forecast` run this stage themselves when needed.
"""

GraphsOpt = Annotated[
    Path | None, typer.Option("--graphs", help="Graphs folder  [default: WORKSPACE/graphs]")
]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Cases folder  [default: WORKSPACE/cases]")]
FOLDERS = (
    keyword("graphs", GraphsOpt),
    keyword("out", OutOpt),
)
FORCE = force_parameter()
# --help's order (CaseOptions' fields are in the manifest's order); the other options follow as declared
HELP_ORDER = ("graphs", "out", "stride", "every", "targets", "fractions")


def cases_command(ctx: typer.Context, **given: Any) -> None:
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    options = config_values(CaseOptions, given)  # --stride, ...: declared in CaseOptions
    options["seed"] = st.seed_or_global(options["seed"])  # the global --seed
    with progress_callback(st) as progress:
        result = api.build_cases(
            workspace=st.ws,
            graphs=given["graphs"],
            out=given["out"],
            force=given["force"],
            workers=st.workers,
            progress=progress,
            **options,
        )
    show_result(result, "cases", None if result.skipped else summary_rows(result.counts, result.output))


cases_command.__signature__ = listed_first(  # type: ignore[attr-defined]
    command_signature(CaseOptions, FORCE, leading=FOLDERS), HELP_ORDER
)


def summary_rows(counts: Mapping[str, Any], output: Path) -> dict[str, Any]:
    """The summary table: cases per split, scenes, and what had no case."""
    return {
        "output": str(output),
        "cases (train / val / test)": f"{counts['cases']:,} ({counts['cases_train']:,} / "
        f"{counts['cases_val']:,} / {counts['cases_test']:,})",
        "scenes (without a case)": f"{counts['scenes']} ({counts['scenes_without_cases']})",
        "target tracks (too short)": f"{counts['target_tracks']:,} ({counts['short_tracks']:,})",
        "cases without a lane": f"{counts['cases_without_lanes']:,}",
    }


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(cases_command)
