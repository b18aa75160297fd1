"""`sgpred synth pandaset OUT`: a synthetic sequence in PandaSet's file layout (for tests and the demo)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import typer

EPILOG = (
    "Examples:\n\n"
    "  sgpred synth pandaset data/pandaset-synth\n\n"
    "  sgpred --seed 3 synth pandaset data/ps --sequences 4 --objects 120\n\n"
    "Writes OUT/001/annotations/cuboids/00.pkl.gz ..., lidar/poses.json, lidar/timestamps.json,\n"
    "meta/timestamps.json, meta/gps.json. Then: sgpred convert pandaset OUT && sgpred dedup"
)


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(synth_pandaset)


def synth_pandaset(
    ctx: typer.Context,
    out: Path = typer.Argument(..., help="Folder to write sequences 001/, 002/, ... into."),
    seed: int = typer.Option(None, "--seed", help="Random seed (default: the global --seed)."),
    frames: int = typer.Option(80, "--frames", min=2, help="Frames per sequence (10 Hz)."),
    objects: int = typer.Option(
        None, "--objects", min=0, help="Physical objects per sequence (default ~32; duplicates extra)."
    ),
    density: float = typer.Option(1.0, "--density", min=0.0, help="Scale the default object mix."),
    sequences: int = typer.Option(1, "--sequences", min=1, help="How many sequences (seeds differ)."),
    no_gzip: bool = typer.Option(False, "--no-gzip", help="Write NN.pkl instead of NN.pkl.gz."),
    force: bool = typer.Option(False, "--force", "-f", help="Write even if OUT already has sequences."),
) -> None:
    """Generate PandaSet-format sequences: IDM traffic on a curved road, parked cars, duplicates."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.synth(
            "pandaset",
            out,
            workspace=st.ws,
            seed=st.seed_or_global(seed),
            frames=frames,
            objects=objects,
            density=density,
            sequences=sequences,
            gzip=not no_gzip,
            force=force,
            progress=progress,
        )
    show_result(result, "synth pandaset", summary_rows(result.output, result.counts, result.info))


def summary_rows(out_dir: Path, counts: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
    """The summary table of the written sequences."""
    return {
        "output": str(out_dir),
        "seed": info["seed"],
        "sequences": counts["sequences"],
        "frames": counts["frames"],
        "cuboids": counts["cuboids"],
        "cuboids per frame": counts["cuboids"] / counts["frames"],
        "duplicate cuboids (forward lidar)": counts["duplicates"],
    }
