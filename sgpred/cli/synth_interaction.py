"""`sgpred synth interaction OUT`: a synthetic INTERACTION recording (Lanelet2 map + IDM traffic)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import typer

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


def synth_interaction(
    ctx: typer.Context,
    out: Path = typer.Argument(None, help="Output folder (default WORKSPACE/synth/interaction)."),
    seed: int = typer.Option(None, "--seed", help="Random seed (default: the global --seed)."),
    duration: float = typer.Option(60.0, "--duration", min=1.0, help="Seconds of traffic (10 Hz)."),
    vehicles: int = typer.Option(24, "--vehicles", min=0, help="Vehicles entering during the recording."),
    pedestrians: int = typer.Option(4, "--pedestrians", min=0, help="Pedestrians crossing the road."),
    recordings: int = typer.Option(
        1, "--recordings", min=1, help="Recordings (vehicle_tracks_NNN), one scene each."
    ),
    force: bool = typer.Option(False, "--force", "-f", help="Regenerate even if the output is up to date."),
) -> None:
    """Generate a map (two-lane road, on-ramp merge, crossing road, crosswalk) and IDM traffic on it."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.synth(
            "interaction",
            out,
            workspace=st.ws,
            seed=st.seed_or_global(seed),
            duration=duration,
            vehicles=vehicles,
            pedestrians=pedestrians,
            recordings=recordings,
            force=force,
            progress=progress,
        )
    rows = None if result.skipped else summary_rows(result.output, result.counts, result.info)
    show_result(result, "synth interaction", rows)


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
