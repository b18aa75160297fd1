"""`sgpred convert interaction ROOT`: INTERACTION track files into the common track table."""

from __future__ import annotations

from typing import Any

import typer

from sgpred.cli.convert import convert_signature, run_declared_command, table_rows
from sgpred.datasets.interaction_options import ConvertOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred convert interaction ~/data/INTERACTION-Dataset-DR-v1_1\n\n"
    "  sgpred -j 4 convert interaction DATA --maps DATA/maps --split DATA/val-list.txt --out tracks/\n\n"
    "Reads recorded_trackfiles/<location>/vehicle_tracks_NNN.csv (+ pedestrian_tracks_NNN.csv) and v1.2\n"
    "multi-agent files anywhere under ROOT, chosen by their header. See docs/tracks.md."
)

ROOT_HELP = (
    "INTERACTION folder, zip archive, or one track file (.csv, .csv.gz, .csv.zst), searched recursively."
)


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(convert_interaction)


def convert_interaction(ctx: typer.Context, **given: Any) -> None:
    """Convert INTERACTION recordings (vehicles, pedestrians, v1.2 cases) to the track table."""
    # --maps, --split, ...: declared in ConvertOptions
    run_declared_command(ctx, "interaction", ConvertOptions, given, summary_rows)


convert_interaction.__signature__ = convert_signature(ConvertOptions, ROOT_HELP)  # type: ignore[attr-defined]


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
