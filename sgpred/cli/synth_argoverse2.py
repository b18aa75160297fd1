"""`sgpred synth argoverse2 OUT`: scenarios in Argoverse 2's released motion-forecasting layout."""

from __future__ import annotations

from typing import Any

import typer

from sgpred.cli.config_options import RERUN_HELP
from sgpred.cli.synth import run_synth_command, synth_signature
from sgpred.results import StageResult
from sgpred.synth.argoverse2_options import StageOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred synth argoverse2 data/av2-synth\n\n"
    "  sgpred --seed 3 synth argoverse2 data/av2 --scenarios 40 --splits train,val,test\n\n"
    "Writes OUT/<split>/<scenario_id>/scenario_<id>.parquet and log_map_archive_<id>.json.\n"
    "Then: sgpred convert argoverse2 OUT && sgpred build-graphs"
)


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(synth_argoverse2)


def synth_argoverse2(ctx: typer.Context, **given: Any) -> None:
    """Generate Argoverse 2-format scenarios: a two-lane road with a crossing road, vehicles, a pedestrian."""
    run_synth_command(ctx, "argoverse2", StageOptions, given, summary_rows)  # declared in StageOptions


synth_argoverse2.__signature__ = synth_signature(  # type: ignore[attr-defined]
    StageOptions,
    "Folder to write <split>/<scenario_id>/ folders into.",
    out_required=True,
    force_help=RERUN_HELP,
)


def summary_rows(result: StageResult) -> dict[str, Any]:
    """The summary table of the written scenarios."""
    rows: dict[str, Any] = {"output": str(result.output), "seed": result.info.get("seed")}
    rows["scenarios"] = result.counts.get("scenarios", 0)
    rows["rows"] = result.counts.get("rows", 0)
    for split, n in dict(result.counts.get("splits", {})).items():
        rows[f"  {split or '(no split)'}"] = n
    return rows
