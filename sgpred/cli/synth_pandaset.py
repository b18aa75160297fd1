"""`sgpred synth pandaset OUT`: a synthetic sequence in PandaSet's file layout (for tests and the demo)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import typer

from sgpred.cli.synth import run_synth_command, synth_signature
from sgpred.synth.pandaset_options import SynthOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred synth pandaset data/pandaset-synth\n\n"
    "  sgpred --seed 3 synth pandaset data/ps --sequences 4 --objects 120\n\n"
    "Writes OUT/001/annotations/cuboids/00.pkl.gz ..., lidar/poses.json, lidar/timestamps.json,\n"
    "meta/timestamps.json, meta/gps.json. Then: sgpred convert pandaset OUT && sgpred dedup"
)


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(synth_pandaset)


def synth_pandaset(ctx: typer.Context, **given: Any) -> None:
    """Generate PandaSet-format sequences: IDM traffic on a curved road, parked cars, duplicates."""
    run_synth_command(  # --frames, --objects, ...: declared in SynthOptions
        ctx,
        "pandaset",
        SynthOptions,
        given,
        lambda result: summary_rows(result.output, result.counts, result.info),
    )


synth_pandaset.__signature__ = synth_signature(  # type: ignore[attr-defined]
    SynthOptions,
    "Folder to write sequences 001/, 002/, ... into.",
    out_required=True,
    force_help="Write even if OUT already has sequences.",
)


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
