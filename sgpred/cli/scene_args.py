"""What `sgpred render` and `sgpred export` both take: a scene of the graphs folder, and a frame or a range."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgpred.errors import UsageError

SceneArg = Annotated[
    str,
    typer.Argument(metavar="SCENE", help="Scene id (as in the graphs' index.parquet).", show_default=False),
]
GraphsOpt = Annotated[
    Path | None, typer.Option("--graphs", "-g", help="Graphs folder (default WORKSPACE/graphs).")
]


def check_frame_given(command: str, frame: int | None, frames: str | None) -> None:
    """Refuse a call with neither FRAME nor --frames: both commands draw or write at least one frame."""
    if frame is None and frames is None:
        raise UsageError(f"{command} needs a FRAME or --frames A:B")
