"""`sgpred convert interaction ROOT`: INTERACTION track files into the common track table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.convert import ForceOption, OutOption, run_command, table_rows

EPILOG = (
    "Examples:\n\n"
    "  sgpred convert interaction ~/data/INTERACTION-Dataset-DR-v1_1\n\n"
    "  sgpred -j 4 convert interaction DATA --maps DATA/maps --split DATA/val-list.txt --out tracks/\n\n"
    "Reads recorded_trackfiles/<location>/vehicle_tracks_NNN.csv (+ pedestrian_tracks_NNN.csv) and v1.2\n"
    "multi-agent files anywhere under ROOT, chosen by their header. See docs/tracks.md."
)

RootArgument = Annotated[
    Path,
    typer.Argument(
        help="INTERACTION folder, zip archive, or one track file (.csv, .csv.gz, .csv.zst), searched recursively."
    ),
]
MapsOption = Annotated[
    Path | None,
    typer.Option(
        "--maps", help="Folder of <location>.osm maps (default: maps/ beside recorded_trackfiles/)."
    ),
]
SplitOption = Annotated[
    Path | None,
    typer.Option(
        "--split",
        help="Official validation list (location lines, then vehicle_tracks_NNN lines); "
        "default: a validation-set-list*.txt found under ROOT.",
    ),
]
NoSplitOption = Annotated[bool, typer.Option("--no-split", help="Set no train/val split.")]
TestScenarioOption = Annotated[
    bool,
    typer.Option(
        "--include-test-scenario",
        help="Also convert the devkit's synthetic .TestScenarioForScripts recording (left out by default: "
        "it is not traffic).",
    ),
]


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(convert_interaction)


def convert_interaction(
    ctx: typer.Context,
    root: RootArgument,
    out: OutOption = None,
    maps: MapsOption = None,
    split: SplitOption = None,
    no_split: NoSplitOption = False,
    include_test_scenario: TestScenarioOption = False,
    force: ForceOption = False,
) -> None:
    """Convert INTERACTION recordings (vehicles, pedestrians, v1.2 cases) to the track table."""
    run_command(
        ctx,
        "interaction",
        root,
        out=out,
        force=force,
        summary_rows=summary_rows,
        maps=maps,
        split="auto" if split is None else split,
        no_split=no_split,
        include_test_scenario=include_test_scenario,
    )


def summary_rows(result: Any, verbose: bool) -> dict[str, Any]:
    """The summary table: scenes, tracks and rows, drops by reason, maps, the split, per location (-v)."""
    c = result.counts
    rows = {**table_rows(result), "rows dropped": c["rows_dropped"]}
    for reason, n in c["rows_dropped_by_reason"].items():
        rows[f"  {reason}"] = n
    rows["locations"] = len(c["per_location"])
    rows["maps found / missing"] = f"{c['maps_found']} / {c['maps_missing']}"
    if result.info["split_file"] is not None or any(k != "none" for k in c["splits"]):
        rows["split (scenes)"] = ", ".join(f"{k} {v}" for k, v in c["splits"].items())
    if verbose:
        for loc, v in c["per_location"].items():
            rows[loc] = f"{v['scenes']} scenes, {v['tracks']} tracks, {v['rows']:,} rows"
    return rows
