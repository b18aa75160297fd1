"""`sgpred cases`: the forecasting cases (INTERPRET's single-agent windows) cut from the graphs."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.choices import CaseTargets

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
StrideOpt = Annotated[
    int,
    typer.Option("--stride", min=1, help="Frames between two cases' last observed frames (not Argoverse 2)."),
]
EveryOpt = Annotated[
    int, typer.Option("--every", min=1, help="Keep every K-th case of a scene (quick runs).")
]
TargetsOpt = Annotated[
    CaseTargets,
    typer.Option("--targets", help="Whose futures: auto is focal for Argoverse 2, else vehicles."),
]
FractionsOpt = Annotated[str, typer.Option("--fractions", help="Train,val,test shares (as train).")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Split seed (default: the global --seed).")]
ForceOpt = Annotated[
    bool, typer.Option("--force", "-f", help="Rerun even if inputs and parameters are unchanged.")
]


def cases_command(
    ctx: typer.Context,
    graphs: GraphsOpt = None,
    out: OutOpt = None,
    stride: StrideOpt = 10,
    every: EveryOpt = 1,
    targets: TargetsOpt = CaseTargets.auto,
    fractions: FractionsOpt = "0.7,0.15,0.15",
    seed: SeedOpt = None,
    force: ForceOpt = False,
) -> None:
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state
    from sgpred.cli.choices import choice_value

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.build_cases(
            workspace=st.ws,
            graphs=graphs,
            out=out,
            stride=stride,
            every=every,
            targets=choice_value(targets),
            seed=st.seed if seed is None else seed,
            fractions=fractions,
            force=force,
            workers=st.workers,
            progress=progress,
        )
    show_result(result, "cases", None if result.skipped else summary_rows(result.counts, result.output))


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
