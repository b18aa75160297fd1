"""`sgpred render`: draw a scene graph over its lanes (PNG / SVG, or a GIF / PNG folder for a range)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgpred.render_options import DEFAULT_DPI, GIF_FPS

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

SceneArg = Annotated[
    str,
    typer.Argument(metavar="SCENE", help="Scene id (as in the graphs' index.parquet).", show_default=False),
]
FrameArg = Annotated[
    int | None,
    typer.Argument(metavar="FRAME", help="Frame number to draw (or --frames).", show_default=False),
]
FramesOpt = Annotated[
    str | None, typer.Option("--frames", help="Range A:B (inclusive): a GIF or a PNG folder.")
]
GraphsOpt = Annotated[
    Path | None, typer.Option("--graphs", "-g", help="Graphs folder (default WORKSPACE/graphs).")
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
FpsOpt = Annotated[float, typer.Option("--fps", help="GIF frames per second (10 = real time).")]
EdgesOpt = Annotated[
    str | None,
    typer.Option("--edges", metavar="TYPES", help="Relation types to draw, e.g. lon,int (default: all)."),
]
LabelsOpt = Annotated[
    bool, typer.Option("--labels/--no-labels", help="Distance labels on the edges (track ids stay).")
]

AroundOpt = Annotated[
    str | None, typer.Option("--around", metavar="TRACK", help="Zoom: a square view around this track id.")
]
RadiusOpt = Annotated[
    float | None,
    typer.Option("--radius", metavar="M", help="Half the side of the --around view in m (default 30)."),
]
DpiOpt = Annotated[int, typer.Option("--dpi", help="Dots per inch of a PNG (the picture is 7.5 in wide).")]
ForecastOpt = Annotated[
    str | None,
    typer.Option(
        "--forecast",
        metavar="RUN",
        help="A forecast run (name or folder): draw its predicted modes (with probabilities) and the "
        "ground truth of the frame's cases.",
    ),
]


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(render)


def render(
    ctx: typer.Context,
    scene: SceneArg,
    frame: FrameArg = None,
    frames: FramesOpt = None,
    graphs: GraphsOpt = None,
    tracks: TracksOpt = None,
    map_file: MapOpt = None,
    out: OutOpt = None,
    fps: FpsOpt = GIF_FPS,
    edges: EdgesOpt = None,
    labels: LabelsOpt = True,
    around: AroundOpt = None,
    radius: RadiusOpt = None,
    dpi: DpiOpt = DEFAULT_DPI,
    forecast: ForecastOpt = None,
) -> None:
    """Bird's-eye view of a scene graph: lanes, participants, and edges with their distances."""
    from sgpred import api
    from sgpred.cli._common import console, progress_callback, record_result, state
    from sgpred.errors import UsageError

    if frame is None and frames is None:
        raise UsageError("render needs a FRAME or --frames A:B")
    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.render(
            scene,
            frame,
            workspace=st.ws,
            frames=frames,
            graphs=graphs,
            tracks=tracks,
            map_file=map_file,
            out=out,
            fps=fps,
            edges=edges,
            labels=labels,
            around=around,
            radius=radius,
            dpi=dpi,
            progress=progress,
            forecast=forecast,
        )
    lanes = result.info["lanes"]
    if frames is None:
        console.print(f"render: {result.output} (lanes: {lanes})")
    else:
        console.print(f"render: {result.output} ({result.counts['frames']} frames; lanes: {lanes})")
    record_result(result)  # for --json and -v
