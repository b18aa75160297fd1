"""`sgpred convert pandaset ROOT`: PandaSet cuboid annotations and ego poses into the common track table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.convert import ForceOption, OutOption, run_command

EPILOG = (
    "Examples:\n\n"
    "  sgpred convert pandaset ~/data/pandaset\n\n"
    "  sgpred -w work-ps -j 4 convert pandaset ~/data/pandaset --max-range 60 --keep-static\n\n"
    "  sgpred convert pandaset ~/data/pandaset/001 --out sgpred-work/tracks-pandaset\n\n"
    "ROOT holds sequences 001/, 002/, ... (or is one sequence). Each becomes scene pandaset_<seq>, with the\n"
    "ego as track 'ego'. If the output folder holds another dataset's tracks, the command stops: give\n"
    "--out (or another --workspace), or --force to replace them. See docs/pandaset.md."
)


# Defaults shown in --help without importing the library (pandas) at start-up; equal to
# sgpred.datasets.pandaset.EGO_LENGTH / EGO_WIDTH (a test checks).
EGO_LENGTH = 5.2
EGO_WIDTH = 2.0

RootArgument = Annotated[
    Path, typer.Argument(help="PandaSet folder (sequences 001/, 002/, ...) or one sequence.")
]
MaxRangeOption = Annotated[
    float,
    typer.Option(
        "--max-range", help="Drop objects farther than this from the ego in that frame (m; inf: keep)."
    ),
]
KeepStaticOption = Annotated[
    bool,
    typer.Option("--keep-static", help="Keep cones, signs, barriers, towed objects (as agent_type other)."),
]
FilterOrderOption = Annotated[
    int, typer.Option("--filter-order", help="Butterworth low-pass order for velocities.")
]
CutoffOption = Annotated[
    float, typer.Option("--cutoff-hz", help="Low-pass cut-off (Hz), below half the frame rate.")
]
EgoLengthOption = Annotated[float, typer.Option("--ego-length", help="Length of the ego's box (m).")]
EgoWidthOption = Annotated[float, typer.Option("--ego-width", help="Width of the ego's box (m).")]


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(convert_pandaset)


def convert_pandaset(
    ctx: typer.Context,
    root: RootArgument,
    out: OutOption = None,
    max_range: MaxRangeOption = 80.0,
    keep_static: KeepStaticOption = False,
    filter_order: FilterOrderOption = 2,
    cutoff_hz: CutoffOption = 1.0,
    ego_length: EgoLengthOption = EGO_LENGTH,
    ego_width: EgoWidthOption = EGO_WIDTH,
    force: ForceOption = False,
) -> None:
    """Convert PandaSet sequences (cuboids, ego poses) to the track table, with filtered velocities."""
    run_command(
        ctx,
        "pandaset",
        root,
        out=out,
        force=force,
        summary_rows=lambda result, verbose: summary_rows(result, max_range),
        max_range=max_range,
        keep_static=keep_static,
        filter_order=filter_order,
        cutoff_hz=cutoff_hz,
        ego_length=ego_length,
        ego_width=ego_width,
    )


def summary_rows(result: Any, max_range: float) -> dict[str, Any]:
    """The summary table: scenes, frames, tracks and rows, what was dropped, how velocities were made."""
    counts = result.counts
    return {
        "output": str(result.output),
        "scenes": counts["scenes"],
        "frames": counts["frames"],
        "tracks (incl. ego)": counts["tracks"],
        "rows": counts["rows"],
        "cuboids read": counts["cuboids_in"],
        "static dropped": counts["dropped_static"],
        "invalid dropped": counts.get("dropped_invalid", 0),
        f"beyond {max_range:g} m dropped": counts["dropped_range"],
        "velocity runs filtered": counts["filtered_runs"],
        "  too short: plain differences": counts["short_runs"],
        "  one frame: velocity 0": counts["single_frame_runs"],
    }
