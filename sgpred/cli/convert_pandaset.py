"""`sgpred convert pandaset ROOT`: PandaSet cuboid annotations and ego poses into the common track table."""

from __future__ import annotations

from typing import Any

import typer

from sgpred.cli.convert import convert_signature, given_options, run_declared_command
from sgpred.datasets.pandaset_options import ConvertOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred convert pandaset ~/data/pandaset\n\n"
    "  sgpred -w work-ps -j 4 convert pandaset ~/data/pandaset --max-range 60 --keep-static\n\n"
    "  sgpred convert pandaset ~/data/pandaset/001 --out sgpred-work/tracks-pandaset\n\n"
    "ROOT holds sequences 001/, 002/, ... (or is one sequence). Each becomes scene pandaset_<seq>, with the\n"
    "ego as track 'ego'. If the output folder holds another dataset's tracks, the command stops: give\n"
    "--out (or another --workspace), or --force to replace them. See docs/pandaset.md."
)


ROOT_HELP = "PandaSet folder (sequences 001/, 002/, ...) or one sequence."


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(convert_pandaset)


def convert_pandaset(ctx: typer.Context, **given: Any) -> None:
    """Convert PandaSet sequences (cuboids, ego poses) to the track table, with filtered velocities."""

    def rows(result: Any, verbose: bool) -> dict[str, Any]:  # after the run: the options are checked
        return summary_rows(result, ConvertOptions(**given_options(ConvertOptions, given)).max_range)

    run_declared_command(ctx, "pandaset", ConvertOptions, given, rows)  # --max-range, ...: in ConvertOptions


convert_pandaset.__signature__ = convert_signature(ConvertOptions, ROOT_HELP)  # type: ignore[attr-defined]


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
