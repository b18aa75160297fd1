"""`sgpred synth interaction OUT`: a synthetic INTERACTION recording (Lanelet2 map + IDM traffic)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import typer

from sgpred.cli.synth import run_synth_command, synth_signature
from sgpred.synth.interaction_options import StageOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred synth interaction                       # into WORKSPACE/synth/interaction\n\n"
    "  sgpred --seed 3 synth interaction data/ --duration 300 --vehicles 150\n\n"
    "  sgpred convert interaction data/               # reads it like the real dataset\n\n"
    "Writes OUT/maps/SYN_Merge_Crossing.osm and OUT/recorded_trackfiles/SYN_Merge_Crossing/\n"
    "vehicle_tracks_NNN.csv + pedestrian_tracks_NNN.csv (--recordings); the same --seed gives identical files."
)


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(synth_interaction)


def synth_interaction(ctx: typer.Context, **given: Any) -> None:
    """Generate a map (two-lane road, on-ramp merge, crossing road, crosswalk) and IDM traffic on it."""
    run_synth_command(  # --duration, --vehicles, ...: declared in StageOptions
        ctx,
        "interaction",
        StageOptions,
        given,
        lambda result: None if result.skipped else summary_rows(result.output, result.counts, result.info),
    )


synth_interaction.__signature__ = synth_signature(  # type: ignore[attr-defined]
    StageOptions,
    "Output folder (default WORKSPACE/synth/interaction).",
    out_required=False,
    force_help="Regenerate even if the output is up to date.",
)


def summary_rows(out_dir: Path, counts: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
    """The summary table of a written recording set."""
    return {
        "output": str(out_dir),
        "map": str(info["map"]),
        "recordings": info["recordings"],
        "vehicles": counts["vehicles"],
        "pedestrians": counts["pedestrians"],
        "rows (vehicles / pedestrians)": f"{counts['vehicle_rows']:,} / {counts['pedestrian_rows']:,}",
        "seed": info["seed"],
    }
