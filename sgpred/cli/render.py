"""`sgpred render`: draw a scene graph over its lanes (PNG / SVG, or a GIF / PNG folder for a range)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.config_options import REQUIRED, command_signature, config_values, keyword
from sgpred.cli.scene_args import GraphsOpt, SceneArg, check_frame_given
from sgpred.render_options import RenderOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred render DR_USA_Roundabout_FT_000 120\n\n"
    "  sgpred render DR_USA_Roundabout_FT_000 120 --out ft.svg --edges lon,lat\n\n"
    "  sgpred render DR_USA_Roundabout_FT_000 --frames 100:160 --out ft.gif --no-labels\n\n"
    "  sgpred render pandaset_001 --frames 0:79 --out frames/\n\n"
    "  sgpred render DR_USA_Intersection_MA_000 2686 --around 141 --radius 25 --dpi 200\n\n"
    "  sgpred render DR_USA_Roundabout_FT_000 120 --forecast forecast\n\n"
    "Draws lane bounds and centerlines, participants as oriented boxes with their track ids, and each\n"
    "edge e_ij as an arrow from i (who hears) to j, coloured by type (lon blue, lat green, int red),\n"
    "labelled with its distance in m (and its probability when below 1) where the label overlaps\n"
    "nothing (a note counts those left out); a pair related both ways is one line, int thin under\n"
    "lon / lat. Nodes without a label are pale and dashed; the focal track is outlined in magenta.\n"
    "An interactive page of a whole scene: sgpred view. Lanes: --map, else the graphs'\n"
    "per-scene lanes, else the scene's Lanelet2 map, else lanes inferred from the tracks. See docs/lanes.md."
)

FrameArg = Annotated[
    int | None,
    typer.Argument(metavar="FRAME", help="Frame number to draw (or --frames).", show_default=False),
]
FramesOpt = Annotated[
    str | None, typer.Option("--frames", help="Range A:B (inclusive): a GIF or a PNG folder.")
]
TracksOpt = Annotated[
    Path | None,
    typer.Option(
        "--tracks", "-t", help="Track folder, for box sizes and the map (default: the workspace's)."
    ),
]
MapOpt = Annotated[Path | None, typer.Option("--map", help="Lanelet2 map to draw (overrides the scene's).")]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "-o",
        help="Output .png/.svg (one frame), .gif or a folder (--frames). Default WORKSPACE/renders/.",
    ),
]
ForecastOpt = Annotated[
    str | None,
    typer.Option(
        "--forecast",
        metavar="RUN",
        help="A forecast run (name or folder): draw its predicted modes (with probabilities) and the "
        "ground truth of the frame's cases.",
    ),
]
# what to draw, from where, to where (not RenderOptions: the scene, its frames, the folders and files)
LEADING = (
    keyword("scene", SceneArg, REQUIRED),
    keyword("frame", FrameArg),
    keyword("frames", FramesOpt),
    keyword("graphs", GraphsOpt),
    keyword("tracks", TracksOpt),
    keyword("map_file", MapOpt),
    keyword("out", OutOpt),
)
FORECAST = keyword("forecast", ForecastOpt)


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(render)


def render(ctx: typer.Context, **given: Any) -> None:
    """Bird's-eye view of a scene graph: lanes, participants, and edges with their distances."""
    from sgpred import api
    from sgpred.cli._common import console, progress_callback, record_result, state

    frame, frames = given["frame"], given["frames"]
    check_frame_given("render", frame, frames)
    st = state(ctx)
    paths = {key: given[key] for key in ("graphs", "tracks", "map_file", "out", "forecast")}
    with progress_callback(st) as progress:
        result = api.render(
            given["scene"],
            frame,
            workspace=st.ws,
            frames=frames,
            progress=progress,
            **paths,
            **config_values(RenderOptions, given),  # --fps, --edges, --labels, ...: declared in RenderOptions
        )
    lanes = result.info["lanes"]
    if frames is None:
        console.print(f"render: {result.output} (lanes: {lanes})")
    else:
        console.print(f"render: {result.output} ({result.counts['frames']} frames; lanes: {lanes})")
    record_result(result)  # for --json and -v


render.__signature__ = command_signature(RenderOptions, FORECAST, leading=LEADING)  # type: ignore[attr-defined]
