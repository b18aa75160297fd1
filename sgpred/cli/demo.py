"""`sgpred demo`: the whole pipeline on generated INTERACTION-, PandaSet- and Argoverse 2-format data, then
Table 1.

It runs the same stage commands a user types, in-process, into three workspaces under the global
workspace (``<ws>/interaction``, ``<ws>/pandaset`` and ``<ws>/argoverse2``: one track table per dataset),
so every artifact can be inspected afterwards and a rerun skips the stages whose inputs did not change.
"""

from __future__ import annotations

from pathlib import Path

import typer

HELP = """Run the whole pipeline on generated data and print the paper's Table 1.

Generate (synth), convert, dedup (PandaSet), build-graphs, baselines, train Single Step, Single Step
without edge data and Recurrent5, then eval, for an INTERACTION-format scenario (Lanelet2 map, IDM
traffic) and a PandaSet-format one (cuboids with the two lidars' duplicates); Single Step and Recurrent5
on Argoverse 2-format scenarios (vector maps, an intersection). Then the trajectory forecaster on the
INTERACTION part (train --model forecast for a few epochs, eval --report forecast: minADE / minFDE / MR
over six modes against the forecast baselines). A few minutes on 2 cores.

Examples:

  sgpred demo

  sgpred -w /tmp/demo --seed 3 demo --epochs 40

  sgpred demo --threads 1   (a busy machine: one thread per training)

  sgpred -w /tmp/demo eval --runs /tmp/demo/interaction/runs --report markdown
"""


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP)(demo_command)


MODELS: tuple[tuple[str, ...], ...] = (
    ("--model", "single"),
    ("--model", "single", "--no-edge-data"),
    ("--model", "recurrent", "--seq", "5"),
)
AV2_MODELS: tuple[tuple[str, ...], ...] = (MODELS[0], MODELS[2])  # a small third part: no ablation
WORKSPACES = ("interaction", "pandaset", "argoverse2")
FORECAST_EPOCHS = 5  # at most: the forecast part is a few seconds
SCENARIOS = 8  # Argoverse 2-format scenarios: --scenarios's default, and pipeline()'s


def pipeline(
    ws: Path,
    *,
    seed: int,
    epochs: int,
    recordings: int,
    sequences: int,
    scenarios: int = SCENARIOS,
    threads: int | None = None,
) -> list[tuple[str, list[str]]]:
    """The stage command lines of the demo, as (title, argv) pairs, global options included
    (``threads``: each training's ``--threads``; None: train's default)."""
    inter, panda, av2 = (ws / name for name in WORKSPACES)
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
    raw = str(av2 / "raw")
    stage("Argoverse 2: generate", av2, "synth", "argoverse2", raw, "--scenarios", str(scenarios))
    stage("Argoverse 2: convert", av2, "convert", "argoverse2", raw)
    extra = () if threads is None else ("--threads", str(threads))
    parts = (("INTERACTION", inter, MODELS), ("PandaSet", panda, MODELS), ("Argoverse 2", av2, AV2_MODELS))
    for label, work, models in parts:
        stage(f"{label}: build-graphs", work, "build-graphs")
        stage(f"{label}: baselines", work, "baselines")
        for model in models:
            stage(
                f"{label}: train {' '.join(model[1:])}",
                work,
                "train",
                *model,
                "--epochs",
                str(epochs),
                *extra,
            )
    quick = str(min(epochs, FORECAST_EPOCHS))  # the cases are cut on the way (train builds them)
    stage("INTERACTION: train forecast", inter, "train", "--model", "forecast", "--epochs", quick, *extra)
    return steps


def demo_command(
    ctx: typer.Context,
    epochs: int = typer.Option(30, "--epochs", min=1, help="Training epochs per model (the paper: 200)."),
    recordings: int = typer.Option(6, "--recordings", min=3, help="INTERACTION-format recordings (scenes)."),
    sequences: int = typer.Option(10, "--sequences", min=3, help="PandaSet-format sequences (scenes)."),
    scenarios: int = typer.Option(
        SCENARIOS, "--scenarios", min=3, help="Argoverse 2-format scenarios (scenes)."
    ),
    threads: int | None = typer.Option(
        None,
        "--threads",
        min=0,
        help="CPU threads of each training, as train --threads (what train's busy-machine warning "
        "suggests)  [default: train's]",
    ),
) -> None:
    """Run the demo's stage commands in-process, showing each, then eval over all runs."""
    from sgpred.cli import invoke
    from sgpred.cli._common import console, state
    from sgpred.io import check_writable
    from sgpred.training.run_folder import is_forecast_run
    from sgpred.workspace import Workspace

    st = state(ctx)
    ws = check_writable(st.ws.root, folder=True)  # a workspace that is a file: one line, before any stage
    steps = pipeline(
        ws,
        seed=st.seed,
        epochs=epochs,
        recordings=recordings,
        sequences=sequences,
        scenarios=scenarios,
        threads=threads,
    )
    for title, argv in steps:
        console.rule(f"[bold]{title}")
        console.print(f"$ sgpred {' '.join(argv)}", style="dim", highlight=False)
        if code := invoke(argv):  # the global flags are inherited; Ctrl-C and errors propagate
            raise typer.Exit(code)
    console.rule("[bold]Table 1")
    runs = [
        str(p)
        for work in WORKSPACES
        for p in sorted(Workspace(ws / work).runs.iterdir())
        if not p.name.startswith(".") and not is_forecast_run(p)
    ]
    if code := invoke(["--workspace", str(ws), "eval", *runs, "--report", "markdown"]):
        raise typer.Exit(code)
    console.rule("[bold]Forecasting (INTERACTION, six modes)")
    if code := invoke(["--workspace", str(ws / WORKSPACES[0]), "eval", "--report", "forecast"]):
        raise typer.Exit(code)
