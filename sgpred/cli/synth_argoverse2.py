"""`sgpred synth argoverse2 OUT`: scenarios in Argoverse 2's released motion-forecasting layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.results import StageResult

EPILOG = (
    "Examples:\n\n"
    "  sgpred synth argoverse2 data/av2-synth\n\n"
    "  sgpred --seed 3 synth argoverse2 data/av2 --scenarios 40 --splits train,val,test\n\n"
    "Writes OUT/<split>/<scenario_id>/scenario_<id>.parquet and log_map_archive_<id>.json.\n"
    "Then: sgpred convert argoverse2 OUT && sgpred build-graphs"
)

OutArg = Annotated[Path, typer.Argument(help="Folder to write <split>/<scenario_id>/ folders into.")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed (default: the global --seed).")]
ScenariosOpt = Annotated[int, typer.Option("--scenarios", min=1, help="How many scenarios.")]
SplitsOpt = Annotated[
    str, typer.Option("--splits", help="Split folders the scenarios are dealt into, in turn (empty: none).")
]
VehiclesOpt = Annotated[
    int, typer.Option("--vehicles", min=1, help="Vehicles on the main road of each scenario.")
]
ForceOpt = Annotated[
    bool, typer.Option("--force", "-f", help="Rerun even if inputs and parameters are unchanged.")
]


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(synth_argoverse2)


def synth_argoverse2(
    ctx: typer.Context,
    out: OutArg,
    seed: SeedOpt = None,
    scenarios: ScenariosOpt = 4,
    splits: SplitsOpt = "train,val",
    vehicles: VehiclesOpt = 8,
    force: ForceOpt = False,
) -> None:
    """Generate Argoverse 2-format scenarios: a two-lane road with a crossing road, vehicles, a pedestrian."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.synth(
            "argoverse2",
            out,
            workspace=st.ws,
            seed=st.seed_or_global(seed),
            scenarios=scenarios,
            splits=splits,
            vehicles=vehicles,
            force=force,
            progress=progress,
        )
    show_result(result, "synth argoverse2", summary_rows(result))


def summary_rows(result: StageResult) -> dict[str, Any]:
    """The summary table of the written scenarios."""
    rows: dict[str, Any] = {"output": str(result.output), "seed": result.info.get("seed")}
    rows["scenarios"] = result.counts.get("scenarios", 0)
    rows["rows"] = result.counts.get("rows", 0)
    for split, n in dict(result.counts.get("splits", {})).items():
        rows[f"  {split or '(no split)'}"] = n
    return rows
