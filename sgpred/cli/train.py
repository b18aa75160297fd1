"""`sgpred train`: the paper's models and training protocol on the workspace's graphs."""

from __future__ import annotations

from pathlib import Path

import typer

HELP = """Train a model on the scene graphs (the paper's protocol by default).

Examples:

  sgpred train --model single

  sgpred train --model single --no-edge-data

  sgpred train --model recurrent --seq 15

  sgpred train --config my.toml --lr 3e-4 --name my-run

Each run is a folder runs/<name>/ (config, split, best.pt/last.pt, metrics.csv/json, loss.png).
An interrupted run continues with --resume; a finished run with the same config is skipped.
"""


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(train_command)


def train_command(
    ctx: typer.Context,
    model: str = typer.Option(None, "--model", "-m", help="single | recurrent  [default: single]"),
    seq: int = typer.Option(
        None, "--seq", help="Recurrent: scenes per sequence (paper: 5, 10, 15)  [default: 5]"
    ),
    stride: int = typer.Option(
        None, "--stride", help="Recurrent: frames between the scenes of a sequence  [default: 1]"
    ),
    no_edge_data: bool = typer.Option(
        False, "--no-edge-data", help="Ablation: all edge attributes set to zero."
    ),
    steps: int = typer.Option(None, "--steps", help="Message-passing steps  [default: 1]"),
    conv: str = typer.Option(
        None,
        "--conv",
        help="nnconv (the paper's) | gatv2 | pyg-nnconv (torch_geometric's NNConv, slower)  [default: nnconv]",
    ),
    batch_size: int = typer.Option(
        None,
        "--batch-size",
        "-b",
        help="Samples per batch; 1 = the paper  [default: 128 for >= 8192 training samples, else 32]",
    ),
    batch_chunk: int = typer.Option(
        None,
        "--batch-chunk",
        help="Shuffle chunks of K consecutive target frames of a scene (batches then share frames, "
        "computed once); 1 = plain shuffling  [default: 16 where a sample spans at least 15 target "
        "spacings (seq*stride/every >= 15), else 8 where neighbouring targets share at least half their "
        "frames (recurrent, --every <= seq*stride/2), else 1]",
    ),
    epochs: int = typer.Option(None, "--epochs", help="Maximum epochs  [default: 200]"),
    lr: float = typer.Option(None, "--lr", help="Adam learning rate  [default: 1e-3]"),
    patience: int = typer.Option(
        None, "--patience", help="Early stop after this many epochs without improvement  [default: 25]"
    ),
    every: int = typer.Option(None, "--every", help="Keep every K-th target frame  [default: 1]"),
    target: str = typer.Option(None, "--target", help="all | ego | auto (ego for PandaSet, all otherwise)"),
    dataset: str = typer.Option(
        None, "--dataset", help="Train on this dataset's graphs (needed when several)."
    ),
    device: str = typer.Option(None, "--device", help="auto | cpu | cuda  [default: auto]"),
    threads: int = typer.Option(
        None,
        "--threads",
        help="CPU threads (0 = the available cores, at most 4, and 1 for --batch-size 1; a resumed run keeps its count)  [default: 0]",
    ),
    seed: int = typer.Option(None, "--seed", help="Seed (default: the global --seed)."),
    config: Path = typer.Option(
        None, "--config", "-c", help="JSON or TOML file of options; flags override it."
    ),
    name: str = typer.Option(
        None, "--name", help="Run folder name  [default: from the model, e.g. recurrent15]"
    ),
    graphs: Path = typer.Option(None, "--graphs", help="Graphs folder  [default: WORKSPACE/graphs]"),
    runs: Path = typer.Option(None, "--runs", help="Runs folder  [default: WORKSPACE/runs]"),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run from its last.pt."),
    force: bool = typer.Option(
        False, "--force", help="Retrain even if a finished run with this config exists."
    ),
) -> None:
    from sgpred.cli._common import state

    st = state(ctx)
    from sgpred.cli._common import console, error_console, make_progress, summary
    from sgpred.training.config import build_config
    from sgpred.training.loop import Callbacks, train

    cfg = build_config(
        config,
        model=model,
        seq=seq,
        stride=stride,
        edge_data=False if no_edge_data else None,
        steps=steps,
        conv=conv,
        batch_size=batch_size,
        batch_chunk=batch_chunk,
        epochs=epochs,
        lr=lr,
        patience=patience,
        every=every,
        target=target,
        dataset=dataset,
        device=device,
        threads=threads,
        seed=st.seed if seed is None else seed,
        name=name,
    )
    graphs_dir = graphs or st.ws.graphs
    runs_dir = runs or st.ws.runs

    bar = make_progress(st)
    tasks: dict[str, int] = {}

    def on_start(info: dict) -> None:
        tasks["epoch"] = bar.add_task(
            f"train {info['name']}",
            total=info["epochs"],
            completed=info["start_epoch"],
            status=f"{info['train_samples']} train / {info['val_samples']} val samples",
        )
        tasks["batch"] = bar.add_task("  batches", total=info["batches"], status="")

    def on_batch(done: int, total: int) -> None:
        bar.update(tasks["batch"], completed=done)

    def on_epoch(row: dict) -> None:
        bar.update(tasks["batch"], completed=0)
        bar.update(
            tasks["epoch"],
            completed=row["epoch"],
            status=f"train L1 {row['train_l1']:.4f}  val L1 {row['val_l1']:.4f}  lr {row['lr']:.1e}",
        )

    finished: dict[str, int] = {"epoch": 0}

    def on_epoch_done(row: dict) -> None:
        finished["epoch"] = row["epoch"]
        on_epoch(row)

    try:
        with bar:
            result = train(
                cfg,
                graphs_dir,
                runs_dir,
                resume=resume,
                force=force,
                callbacks=Callbacks(on_start=on_start, on_batch=on_batch, on_epoch=on_epoch_done),
            )
            if "batch" in tasks:
                bar.remove_task(tasks["batch"])
    except KeyboardInterrupt:
        error_console.print(
            f"interrupted; last.pt holds epoch {finished['epoch']}: continue with the same command and --resume"
            if finished["epoch"]
            else "interrupted before the first epoch ended; nothing to resume"
        )
        raise typer.Exit(130) from None
    s = result.summary
    if result.status == "skipped":
        console.print(
            f"train: {result.run_dir} is finished with this configuration, skipped; use --force to retrain"
        )
    summary(
        f"train {result.run_dir.name} ({result.status})",
        {
            "run folder": str(result.run_dir),
            "epochs run": s.get("epochs_run", 0),
            "stopped by": s.get("stop_reason", ""),
            "best epoch": s.get("best_epoch", 0),
            "best val L1 (m/s²)": float(s.get("best_val_l1", float("nan"))),
            "train samples": s.get("train_samples", 0),
            "batch size": s.get("batch_size", 0),
            "training time (s)": float(s.get("train_time_s", 0.0)),
            "graphs/s": float(s.get("train_graphs_per_s", 0.0)),
            "device": s.get("device", ""),
        },
    )
