"""`sgpred build-graphs`: tracks + lanes -> scene-graph tensors (one shard per scene) and index.parquet."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, force_parameter, keyword, listed_first
from sgpred.results import StageResult
from sgpred.scene.graph_options import GraphOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred build-graphs\n\n"
    "  sgpred -j 2 build-graphs --max-distance 80 --node-features type,speed,heading --force\n\n"
    "  sgpred build-graphs --tracks work/tracks-dedup --out work/graphs-50m\n\n"
    "  sgpred build-graphs --k-nearest 1 --out work/graphs-k1\n\n"
    "  sgpred build-graphs --horizons 0.5,1,2,3 --lateral --out work/graphs-targets\n\n"
    "Reads WORKSPACE/tracks-dedup when present, else WORKSPACE/tracks. Per frame: vehicles and bicycles\n"
    "matched to lanes, lon / lat / int relations within --max-distance, label a = dv / 1 s.\n"
    "Node feature groups: type, speed, heading, velocity, size, lanes, ego, lane_position.\n"
    "See docs/scene-graphs.md."
)

TracksOpt = Annotated[
    Path | None,
    typer.Option(
        "--tracks", "-i", help="Track folder (default WORKSPACE/tracks-dedup, else WORKSPACE/tracks)."
    ),
]
OutOpt = Annotated[Path | None, typer.Option("--out", "-o", help="Graphs folder (default WORKSPACE/graphs).")]
FOLDERS = (
    keyword("tracks", TracksOpt),
    keyword("out", OutOpt),
)
FORCE = force_parameter()
# --help's order (GraphOptions' fields are in the manifest's order); the other options follow as declared
HELP_ORDER = ("tracks", "out", "max_distance", "node_features", "label_horizon", "delta_frames")


def build_graphs_command(ctx: typer.Context, **given: Any) -> None:
    """Build the scene graphs: nodes, lon/lat/int edges with probability and distance, labels."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.build_graphs(
            workspace=st.ws,
            tracks=given["tracks"],
            out=given["out"],
            force=given["force"],
            workers=st.workers,
            progress=progress,
            **config_values(GraphOptions, given),  # --max-distance, ...: declared in GraphOptions
        )
    show_result(result, "build-graphs", None if result.skipped else summary_rows(result))


build_graphs_command.__signature__ = listed_first(  # type: ignore[attr-defined]
    command_signature(GraphOptions, FORCE, leading=FOLDERS), HELP_ORDER
)


def summary_rows(result: StageResult) -> dict[str, Any]:
    """The summary table of a finished build (from ``result.counts``, the stage's totals)."""
    tot: Mapping[str, Any] = result.counts
    g = max(tot["graphs"], 1)
    e = max(tot["edges"], 1)
    types = [key.removeprefix("edges_") for key in tot if key.startswith("edges_") and key != "edges_found"]
    rows = {
        "output": str(result.output),
        "scenes": tot["scenes"],
        "graphs": tot["graphs"],
        "mean nodes / graph": tot["nodes"] / g,
        "mean edges / graph": tot["edges"] / g,
        "edges per node": tot["edges"] / max(tot["nodes"], 1),
        f"{' / '.join(types)} share": " / ".join(f"{tot[f'edges_{t}'] / e:.0%}" for t in types),
        "labelled nodes": f"{tot['labelled'] / max(tot['nodes'], 1):.1%}",
    }
    if result.info.get("k_nearest") is not None:
        rows["k nearest (max distance)"] = f"{result.info['k_nearest']} ({result.info['max_distance']:g} m)"
        rows["relations found / kept"] = f"{tot['edges_found']:,} / {tot['edges']:,}"
    for loc, d in sorted(tot["by_location"].items()):
        if d["vehicles"]:
            rows[f"vehicles on a lane: {loc}"] = f"{d['matched'] / d['vehicles']:.1%} of {d['vehicles']:,}"
    rows["graphs / s"] = tot["graphs"] / max(result.elapsed_s, 1e-9)
    return rows


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(build_graphs_command)
