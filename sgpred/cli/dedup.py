"""`sgpred dedup`: remove duplicate boxes (e.g. PandaSet's two-lidar cuboids) from a track table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, force_parameter, keyword
from sgpred.dedup_options import DedupOptions
from sgpred.results import StageResult

EPILOG = (
    "Examples:\n\n"
    "  sgpred dedup\n\n"
    "  sgpred dedup --iou 0.3 --force\n\n"
    "  sgpred dedup --input work/tracks-pandaset --out work/tracks-pandaset-dedup\n\n"
    "Per frame, boxes overlapping with IoU >= --iou conflict; a maximum independent set of the conflict\n"
    "graph is kept (ties: longer-living track, then the 360-degree lidar, then track id). Writes the same\n"
    "track-table layout plus report.json and frame_stats.parquet. See docs/pandaset.md."
)

InputOpt = Annotated[
    Path | None, typer.Option("--input", "-i", help="Track folder to read (default WORKSPACE/tracks).")
]
OutOpt = Annotated[
    Path | None, typer.Option("--out", "-o", help="Output track folder (default WORKSPACE/tracks-dedup).")
]
EXTRA = (
    keyword("input", InputOpt),
    keyword("out", OutOpt),
)


def dedup_command(ctx: typer.Context, **given: Any) -> None:
    """Remove duplicate boxes per frame (maximum independent set of the IoU conflict graph)."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    paths = {"input": given["input"], "out": given["out"]}
    with progress_callback(st) as progress:
        result = api.dedup(
            workspace=st.ws,
            force=given["force"],
            workers=st.workers,
            progress=progress,
            **paths,
            **config_values(DedupOptions, given),  # --iou, --exact-max-nodes: declared in DedupOptions
        )
    show_result(result, "dedup", None if result.skipped else summary_rows(result))


FORCE = force_parameter()
dedup_command.__signature__ = command_signature(DedupOptions, FORCE, leading=EXTRA)  # type: ignore[attr-defined]


def summary_rows(result: StageResult) -> dict[str, Any]:
    """The summary table of a finished dedup (from ``result.counts``, the report's totals)."""
    t = result.counts
    rows: dict[str, Any] = {
        "output": str(result.output),
        "scenes": t["scenes"],
        "objects in": t["objects_in"],
        "conflicts (IoU pairs)": t["conflicts"],
        "components": t["components"],
        "removed": t["removed"],
        "kept": t["kept"],
        "id switches": t["id_switches"],
    }
    if t["fallback_components"]:
        rows["greedy (too large)"] = t["fallback_components"]
    if t["without_box"]:
        rows["rows without a box size"] = t["without_box"]
    sib = result.info.get("sibling_pairs") or {}
    if sib:
        rows["sibling pairs one kept"] = f"{sib['pairs_conflicting_one_kept']} / {sib['pairs_conflicting']}"
    return rows


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(dedup_command)
