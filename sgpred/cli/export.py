"""`sgpred export`: a scene graph as GraphML or node-link JSON, one typed edge per relation, for other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from sgpred.cli.config_options import REQUIRED, command_signature, config_values, keyword
from sgpred.cli.scene_args import GraphsOpt, SceneArg, check_frame_given
from sgpred.render_options import ExportOptions

EPILOG = (
    "Examples:\n\n"
    "  sgpred export DR_USA_Roundabout_FT_000 120 --out ft.graphml\n\n"
    "  sgpred export DR_USA_Roundabout_FT_000 --frames 100:160 --format json --out ft.json\n\n"
    "  sgpred export pandaset_001 10 --format json --out - | jq '.edges | length'\n\n"
    "A networkx MultiDiGraph: nodes keyed by track id (a range: <frame>/<track id>) with track_id, frame,\n"
    "agent_type, is_ego, pos_x, pos_y, heading, speed, label and the node features (feat_<column>);\n"
    "one edge i -> j (i hears j) per relation, keyed by its type, with type, distance and probability.\n"
    "Read back with networkx.read_graphml, or node_link_graph(data, edges='edges'). See docs/scene-graphs.md."
)

FrameArg = Annotated[
    int | None, typer.Argument(metavar="FRAME", help="Frame to export (or --frames).", show_default=False)
]
FramesOpt = Annotated[
    str | None, typer.Option("--frames", metavar="A:B", help="Range A:B (inclusive), as one graph.")
]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out", "-o", help="Output file, - for standard output (default WORKSPACE/exports/<scene>_<frame>)."
    ),
]


# what to export, from where (not ExportOptions: the scene, its frames, the folder and the file)
LEADING = (
    keyword("scene", SceneArg, REQUIRED),
    keyword("frame", FrameArg),
    keyword("frames", FramesOpt),
    keyword("graphs", GraphsOpt),
)
OUT = keyword("out", OutOpt)


def register(app: typer.Typer, name: str) -> None:
    app.command(name, epilog=EPILOG)(export_command)


def export_command(ctx: typer.Context, **given: Any) -> None:
    """Export a scene graph to GraphML or JSON (networkx, one typed edge per relation)."""
    from sgpred import api
    from sgpred.cli._common import console, record_result, reserve_stdout, state

    frame, frames, out = given["frame"], given["frames"], given["out"]
    check_frame_given("export", frame, frames)
    st = state(ctx)
    if out is not None and str(out) == "-":
        reserve_stdout("--out -")  # standard output holds the graph alone (refused under --json)
    result = api.export(
        given["scene"],
        frame,
        workspace=st.ws,
        frames=frames,
        graphs=given["graphs"],
        out=out,
        **config_values(ExportOptions, given),  # --format: declared in ExportOptions
    )
    record_result(result)  # for --json and -v
    if result.info["stdout"]:
        typer.echo(result.info["text"], nl=False)
        return
    c = result.counts
    console.print(
        f"export: {result.output} ({result.info['format']}; {c['graphs']} graph(s), {c['nodes']} nodes, "
        f"{c['edges']} edges)",
        highlight=False,
    )


export_command.__signature__ = command_signature(ExportOptions, OUT, leading=LEADING)  # type: ignore[attr-defined]
