"""`sgpred view`: one self-contained interactive HTML page per scene (map, participants, relations,
time slider, hover details, relation toggles; a run's predictions with --run)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgpred.cli.render import GraphsOpt, MapOpt, TracksOpt  # the same options as render's

EPILOG = (
    "Examples:\n\n"
    "  sgpred view DR_USA_Roundabout_FT_000\n\n"
    "  sgpred view DR_USA_Roundabout_FT_000 --run recurrent5 --frames 100:400 --out ft.html\n\n"
    "  sgpred view scene_a scene_b --out pages/\n\n"
    "Each page is one file with its data, script and style inline (no server, no network): open it in "
    "a browser. The slider and the play button (or the arrow keys and space) step through the frames; "
    "hover a participant for its features, label and, with --run, the run's prediction; hover an edge "
    "for its type, distance and probability; the checkboxes hide a relation type; a click on a "
    "participant highlights it; the wheel zooms, a drag pans.\n\n"
    "The URL's hash keeps the frame, the hidden types and the highlighted track, so a link shows what "
    "you saw: ft.html#frame=120&hide=int&node=17.\n\n"
    "Drawn as sgpred render draws (a pair related both ways is one line). Lanes: --map, else the "
    "graphs' per-scene lanes, else the scene's Lanelet2 map, else lanes inferred from the tracks. "
    "See docs/lanes.md."
)

ScenesArg = Annotated[
    list[str],
    typer.Argument(metavar="SCENE", help="Scene ids (as in the graphs' index.parquet).", show_default=False),
]
RunOpt = Annotated[
    str | None,
    typer.Option(
        "--run", "-r", metavar="NAME", help="A training run (runs/NAME or its folder): show its predictions."
    ),
]
FramesOpt = Annotated[str | None, typer.Option("--frames", help="Only frames A:B (inclusive).")]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out", "-o", help="Output .html (one scene) or a folder (default WORKSPACE/views/<scene>.html)."
    ),
]


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(view)


def view(
    ctx: typer.Context,
    scenes: ScenesArg,
    run: RunOpt = None,
    frames: FramesOpt = None,
    graphs: GraphsOpt = None,
    tracks: TracksOpt = None,
    map_file: MapOpt = None,
    out: OutOpt = None,
) -> None:
    """An interactive HTML page per scene: frames on a slider, hover details, relation toggles."""
    from sgpred import api
    from sgpred.cli._common import console, progress_callback, record_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.view(
            scenes,
            workspace=st.ws,
            run=run,
            frames=frames,
            graphs=graphs,
            tracks=tracks,
            map_file=map_file,
            out=out,
            progress=progress,
        )
    for page in result.info["pages"]:
        console.print(f"view: {page}")
    console.print(f"view: {result.counts['scenes']} scene(s), {result.counts['frames']} frames")
    record_result(result)  # for --json and -v
