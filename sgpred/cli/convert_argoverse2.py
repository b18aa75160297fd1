"""`sgpred convert argoverse2 ROOT`: Argoverse 2 motion-forecasting scenarios into the common track table."""

from __future__ import annotations

from typing import Any

import typer

from sgpred.cli.convert import convert_signature, run_declared_command, table_rows
from sgpred.datasets.argoverse2_options import ConvertOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred convert argoverse2 ~/data/av2/motion-forecasting\n\n"
    "  sgpred -j 8 convert argoverse2 ~/data/av2/motion-forecasting/val --out sgpred-work/tracks-av2\n\n"
    "Every scenario_<id>.parquet under ROOT is one scene; its map is the log_map_archive_<id>.json beside\n"
    "it and its split the folder that holds the scenario folder (train/, val/, test/). See\n"
    "docs/argoverse2.md."
)

ROOT_HELP = "Argoverse 2 folder (train/, val/, test/ or scenario folders) or one scenario file."


def register(sub: typer.Typer, name: str) -> None:
    sub.command(name, epilog=EPILOG)(convert_argoverse2)


def convert_argoverse2(ctx: typer.Context, **given: Any) -> None:
    """Convert Argoverse 2 scenarios (tracks, their maps and splits) to the track table."""
    # --keep-static: declared in ConvertOptions
    run_declared_command(ctx, "argoverse2", ConvertOptions, given, summary_rows)


convert_argoverse2.__signature__ = convert_signature(ConvertOptions, ROOT_HELP)  # type: ignore[attr-defined]


def summary_rows(result: Any, verbose: bool) -> dict[str, Any]:
    """The summary table: scenes, tracks and rows, drops by reason, maps, splits, agent types (-v)."""
    c = result.counts
    rows = table_rows(result)
    for reason, n in c["rows_dropped_by_reason"].items():
        rows[f"  dropped: {reason}"] = n
    rows["maps found / missing"] = f"{c['maps_found']} / {c['maps_missing']}"
    rows["splits"] = ", ".join(f"{k} {v}" for k, v in c["splits"].items())
    if verbose:
        for kind, n in c["agent_types"].items():
            rows[f"  agent_type {kind}"] = n
        for kind, n in c["track_categories"].items():
            rows[f"  tracks {kind}"] = n
    return rows
