"""`sgpred predict`: a trained run's predictions, one row per predicted node, as Parquet or CSV."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgpred.cli.choices import Device, PredictSplit, choice_value

HELP = """Write a trained run's predictions: one row per predicted node of the split.

Examples:

  sgpred predict single --out single.parquet

  sgpred predict recurrent15 --split val --out val.csv

  sgpred predict single --out - | head   (CSV on standard output)

  sgpred predict single --graphs OTHER/graphs --split all --out other.parquet   (another workspace's scenes)

Columns: dataset, scene, frame, track (track id), type (agent type), is_ego, pred, label (m/s²); a --horizon / --lateral run adds pred:<column> and label:<column> per output. The file is Parquet or CSV by the suffix of --out, written whole or not at all. An unfinished (interrupted) run is refused unless --include-unfinished.
"""

RunArg = Annotated[str, typer.Argument(metavar="RUN", help="Run name (in WORKSPACE/runs) or run folder.")]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "-o",
        help="File: .parquet or .csv; - for CSV on standard output  [default: WORKSPACE/predictions/<run>-<split>.parquet]",
    ),
]
GraphsOpt = Annotated[
    Path | None,
    typer.Option(
        "--graphs", "-g", help="Graphs folder  [default: the run's]; another workspace's: with --split all"
    ),
]
RunsOpt = Annotated[Path | None, typer.Option("--runs", help="Runs folder  [default: WORKSPACE/runs]")]
SplitOpt = Annotated[PredictSplit, typer.Option("--split", help="all: every scene (other data)")]
DeviceOpt = Annotated[Device, typer.Option("--device", help="auto: CUDA when available")]
UnfinishedOpt = Annotated[
    bool, typer.Option("--include-unfinished", help="Also an interrupted run (its best.pt so far).")
]


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP)(predict_command)


def predict_command(
    ctx: typer.Context,
    run: RunArg,
    out: OutOpt = None,
    graphs: GraphsOpt = None,
    runs: RunsOpt = None,
    split: SplitOpt = PredictSplit.test,
    device: DeviceOpt = Device.auto,
    include_unfinished: UnfinishedOpt = False,
) -> None:
    from sgpred import api
    from sgpred.cli._common import record_result, reserve_stdout, show_result, state, warn

    st = state(ctx)
    split, device = choice_value(split), choice_value(device)
    to_stdout = out is not None and str(out) == "-"
    if to_stdout:
        reserve_stdout("--out -")  # the CSV alone on stdout; refused beside --json
    target = out if out is not None else st.ws.root / "predictions" / f"{Path(run).name}-{split}.parquet"
    result = api.write_predictions(
        run,
        target,
        workspace=st.ws,
        runs=runs,
        graphs=graphs,
        split=split,
        device=device,
        include_unfinished=include_unfinished,
    )
    if to_stdout:
        typer.echo(result.info["text"], nl=False)
        for message in result.warnings:
            warn(message)
        record_result(result)
        return
    c = result.counts
    rows = {"run": result.info["run"], "split": split, "rows (predicted nodes)": c["rows"]}
    rows |= {"scenes": c["scenes"], "graphs": c["graphs"], "tracks": c["tracks"]}
    rows |= {"columns": ", ".join(result.info["columns"]), "file": str(result.output)}
    show_result(result, "predict", rows)
