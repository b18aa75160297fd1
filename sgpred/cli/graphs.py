"""`sgpred build-graphs`: tracks + lanes -> scene-graph tensors (one shard per scene) and index.parquet."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.results import StageResult
from sgpred.scene.relation_params import RelationParams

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
MaxDistanceOpt = Annotated[
    float, typer.Option("--max-distance", min=0.1, help="Maximum along-road distance of a relation (m).")
]
NodeFeaturesOpt = Annotated[
    str, typer.Option("--node-features", help="Comma-separated node feature groups, in order.")
]
LabelHorizonOpt = Annotated[
    float,
    typer.Option(
        "--label-horizon",
        min=0.001,
        help="Label horizon (s): a = dv over this time, in frames of each scene's dataset "
        "(10 at 10 Hz, 25 at 25 Hz).",
    ),
]
DeltaFramesOpt = Annotated[
    int | None,
    typer.Option("--delta-frames", min=1, help="Label horizon in frames instead, the same at every dataset."),
]
LatChangeOnlyOpt = Annotated[
    bool, typer.Option("--lat-change-only", help="lat only between lanes with an allowed lane change.")
]
AllowMissingMapsOpt = Annotated[
    bool,
    typer.Option(
        "--allow-missing-maps", help="Infer lanes from the tracks where a map is missing or broken."
    ),
]
KNearestOpt = Annotated[
    int | None,
    typer.Option(
        "--k-nearest",
        min=1,
        help="Keep per node and relation type only the K nearest relations (lon: the leader first; "
        "lat: per side; int: the nearest conflict). Default: all.",
    ),
]
HorizonsOpt = Annotated[
    str | None,
    typer.Option(
        "--horizons",
        help="Extra label columns a@h: the speed change over each horizon, in seconds (e.g. 0.5,1,2,3; "
        "each a whole number of frames). Default: none (y stays the 1-s label).",
    ),
]
LateralOpt = Annotated[
    bool,
    typer.Option(
        "--lateral",
        help="Also the 2-D acceleration in the participant's frame (a_lon@h, a_lat@h per horizon; "
        "1 s without --horizons) and the recorded future displacement, for ADE / FDE.",
    ),
]
ForceOpt = Annotated[
    bool, typer.Option("--force", "-f", help="Rerun even if inputs and parameters are unchanged.")
]


def build_graphs_command(
    ctx: typer.Context,
    tracks: TracksOpt = None,
    out: OutOpt = None,
    max_distance: MaxDistanceOpt = RelationParams.max_distance,
    node_features: NodeFeaturesOpt = "type,speed",
    label_horizon: LabelHorizonOpt = 1.0,
    delta_frames: DeltaFramesOpt = None,
    lat_change_only: LatChangeOnlyOpt = False,
    allow_missing_maps: AllowMissingMapsOpt = False,
    k_nearest: KNearestOpt = None,
    horizons: HorizonsOpt = None,
    lateral: LateralOpt = False,
    force: ForceOpt = False,
) -> None:
    """Build the scene graphs: nodes, lon/lat/int edges with probability and distance, labels."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.build_graphs(
            workspace=st.ws,
            tracks=tracks,
            out=out,
            max_distance=max_distance,
            node_features=node_features,
            label_horizon=label_horizon,
            delta_frames=delta_frames,
            lat_change_only=lat_change_only,
            allow_missing_maps=allow_missing_maps,
            k_nearest=k_nearest,
            horizons=horizons,
            lateral=lateral,
            force=force,
            workers=st.workers,
            progress=progress,
        )
    show_result(result, "build-graphs", None if result.skipped else summary_rows(result))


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
