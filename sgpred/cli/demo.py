"""`sgpred demo`: the whole pipeline on generated INTERACTION- and PandaSet-format data, then Table 1.

It runs the same stage commands a user types, in-process, into two workspaces under the global
workspace (``<ws>/interaction`` and ``<ws>/pandaset``: one track table per dataset), so every artifact can
be inspected afterwards and a rerun skips the stages whose inputs did not change.
"""

from __future__ import annotations

from pathlib import Path

import typer

HELP = """Run the whole pipeline on generated data and print the paper's Table 1.

Generate (synth), convert, dedup (PandaSet), build-graphs, baselines, train Single Step, Single Step
without edge data and Recurrent5, then eval, for an INTERACTION-format scenario (Lanelet2 map, IDM
traffic) and a PandaSet-format one (cuboids with the two lidars' duplicates). A few minutes on 2 cores.

Examples:

  sgpred demo

  sgpred -w /tmp/demo --seed 3 demo --epochs 40

  sgpred -w /tmp/demo eval --runs /tmp/demo/interaction/runs --report markdown
"""


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP)(demo_command)


MODELS: tuple[tuple[str, ...], ...] = (
    ("--model", "single"),
    ("--model", "single", "--no-edge-data"),
    ("--model", "recurrent", "--seq", "5"),
)


def pipeline(
    ws: Path, *, seed: int, epochs: int, recordings: int, sequences: int
) -> list[tuple[str, list[str]]]:
    """The stage command lines of the demo, as (title, argv) pairs, global options included."""
    inter, panda = ws / "interaction", ws / "pandaset"
    steps: list[tuple[str, list[str]]] = []

    def stage(title: str, work: Path, *args: str) -> None:
        steps.append((title, ["--workspace", str(work), "--seed", str(seed), *args]))

    stage(
        "INTERACTION: generate",
        inter,
        "synth",
        "interaction",
        str(inter / "raw"),
        "--recordings",
        str(recordings),
    )
    stage("INTERACTION: convert", inter, "convert", "interaction", str(inter / "raw"))
    stage("PandaSet: generate", panda, "synth", "pandaset", str(panda / "raw"), "--sequences", str(sequences))
    stage("PandaSet: convert", panda, "convert", "pandaset", str(panda / "raw"))
    stage("PandaSet: dedup", panda, "dedup")
    for label, work in (("INTERACTION", inter), ("PandaSet", panda)):
        stage(f"{label}: build-graphs", work, "build-graphs")
        stage(f"{label}: baselines", work, "baselines")
        for model in MODELS:
            stage(f"{label}: train {' '.join(model[1:])}", work, "train", *model, "--epochs", str(epochs))
    return steps


def demo_command(
    ctx: typer.Context,
    epochs: int = typer.Option(30, "--epochs", min=1, help="Training epochs per model (the paper: 200)."),
    recordings: int = typer.Option(6, "--recordings", min=3, help="INTERACTION-format recordings (scenes)."),
    sequences: int = typer.Option(10, "--sequences", min=3, help="PandaSet-format sequences (scenes)."),
) -> None:
    """Run the demo's stage commands in-process, showing each, then eval over all runs."""
    from sgpred.cli import invoke
    from sgpred.cli._common import console, state
    from sgpred.io import check_writable
    from sgpred.workspace import Workspace

    st = state(ctx)
    ws = check_writable(st.ws.root, folder=True)  # a workspace that is a file: one line, before any stage
    for title, argv in pipeline(ws, seed=st.seed, epochs=epochs, recordings=recordings, sequences=sequences):
        console.rule(f"[bold]{title}")
        console.print(f"$ sgpred {' '.join(argv)}", style="dim", highlight=False)
        if code := invoke(argv):  # the global flags are inherited; Ctrl-C and errors propagate
            raise typer.Exit(code)
    console.rule("[bold]Table 1")
    runs = [
        str(p)
        for work in ("interaction", "pandaset")
        for p in sorted(Workspace(ws / work).runs.iterdir())
        if not p.name.startswith(".")
    ]
    if code := invoke(["--workspace", str(ws), "eval", *runs, "--report", "markdown"]):
        raise typer.Exit(code)
