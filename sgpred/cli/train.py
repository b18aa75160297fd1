"""`sgpred train`: the paper's models and training protocol on the workspace's graphs (``sgpred.api.train``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.choices import ConvKind, EventLogKind, ModelKind, Protocol, SampleOrder
from sgpred.cli.choices import Device as DeviceName
from sgpred.cli.choices import SplitBy as SplitByName
from sgpred.cli.choices import Target as TargetName
from sgpred.training.protocols import FAST_PRESET

if TYPE_CHECKING:
    from sgpred.cli._common import AppState
    from sgpred.results import StageResult

HELP = """Train a model on the scene graphs (the paper's protocol by default).

Examples:

  sgpred train --model single

  sgpred train --model single --no-edge-data

  sgpred train --model single --relations lon,int   (the lat edges removed: run single-rel-lon-int)

  sgpred train --model recurrent --seq 15

  sgpred train --config my.toml --lr 3e-4 --name my-run

  sgpred train --split-by time --fractions 0.6,0.2,0.2   (a single recording)

  sgpred -j 3 train --model recurrent --seeds 0,1,2   (three runs side by side: recurrent5-seed0, ...)

  sgpred train --nproc 2   (one run, DDP on two local processes; several machines: torchrun, docs/cluster.md)

Each run is a folder runs/<name>/ (config, split, best.pt/last.pt, metrics.csv/json, loss.png).
An interrupted run continues with --resume; a finished run with the same config is skipped; --resume
with a larger --epochs extends a finished one.

A sweep (--seeds, or a [sweep] table of values per option in the --config file, e.g. lr = [1e-3, 3e-4])
trains one run per combination, -j of them side by side (--executor process or ray), each with its
share of the cores unless --threads is given.
"""

CHUNK_HELP = (
    "Shuffle chunks of K consecutive target frames of a scene (batches then share frames, "
    "computed once); 1 = plain shuffling  [default: 16 where a sample spans at least 15 target "
    "spacings (seq*stride/every >= 15), else 8 where neighbouring targets share at least half their "
    "frames (recurrent, --every <= seq*stride/2), else 1]"
)
# --help panels (typer's rich_help_panel): ~35 options read by what they are about
MODEL_PANEL = "Model"
DATA_PANEL = "Data: graphs, split, targets"
OPTIMISATION_PANEL = "Optimisation"
RUN_PANEL = "Run: device, threads, seeds, processes"
OUTPUT_PANEL = "Output and logging"

THREADS_HELP = (
    "CPU threads (0 = the available cores, at most 4, and 1 for --batch-size 1; a resumed run keeps its "
    "count)  [default: 0]"
)

Model = Annotated[
    ModelKind | None,
    typer.Option("--model", "-m", help="The paper's models  [default: single]"),
]
Seq = Annotated[
    int | None, typer.Option("--seq", help="Recurrent: scenes per sequence (paper: 5, 10, 15)  [default: 5]")
]
Stride = Annotated[
    int | None,
    typer.Option("--stride", help="Recurrent: frames between the scenes of a sequence  [default: 1]"),
]
NoEdgeData = Annotated[
    bool, typer.Option("--no-edge-data", help="Ablation: all edge attributes set to zero.")
]
Relations = Annotated[
    str | None,
    typer.Option(
        "--relations",
        help="Ablation: keep only these edge types, e.g. lon,int (of lon, lat, int), or none for no edges "
        "at all; the others are removed from the graphs  [default: all]",
    ),
]
Horizon = Annotated[
    str | None,
    typer.Option(
        "--horizon",
        help="Train on the graphs' label column a@H (seconds, one of build-graphs --horizons) instead of "
        "the 1-s label, or all: one output per horizon  [default: the paper's 1-s y]",
    ),
]
Lateral = Annotated[
    bool,
    typer.Option(
        "--lateral",
        help="Predict the acceleration in the participant's frame: a_lon and a_lat (graphs built with "
        "--lateral; with --horizon all, every horizon x component)",
    ),
]
Steps = Annotated[int | None, typer.Option("--steps", help="Message-passing steps  [default: 1]")]
Conv = Annotated[
    ConvKind | None,
    typer.Option(
        "--conv",
        help="nnconv (the paper's), gatv2 or pyg-nnconv (torch_geometric's NNConv, slower)  [default: nnconv]",
    ),
]
BatchSize = Annotated[
    int | None,
    typer.Option(
        "--batch-size",
        "-b",
        help="Samples per batch; 1 = the paper  [default: 128 for >= 8192 training samples, else 32]",
    ),
]
BatchChunk = Annotated[int | None, typer.Option("--batch-chunk", help=CHUNK_HELP)]
Order = Annotated[
    SampleOrder | None,
    typer.Option(
        "--order",
        help="block: windows of shuffled blocks of consecutive samples, for a flat store larger "
        "than memory (docs/training.md)  [default: random]",
    ),
]
ProtocolOption = Annotated[
    Protocol | None,
    typer.Option(
        "--protocol",
        help="paper: Adam, plateau schedule, early stop (Zipfl et al.); fast: a one-cycle schedule "
        "over a fixed budget, for the same accuracy in less time (docs/training.md)  [default: paper]",
    ),
]
Epochs = Annotated[
    int | None,
    typer.Option(
        "--epochs",
        help=f"Maximum epochs; --protocol fast: the budget ({FAST_PRESET['epochs']} unless given)  [default: 200]",
    ),
]
Lr = Annotated[
    float | None,
    typer.Option(
        "--lr",
        help=f"Adam learning rate; --protocol fast: the one-cycle peak ({FAST_PRESET['lr']:g} unless given)  "
        "[default: 1e-3]",
    ),
]
Patience = Annotated[
    int | None,
    typer.Option(
        "--patience", help="Early stop after this many epochs without improvement (paper)  [default: 25]"
    ),
]
Every = Annotated[int | None, typer.Option("--every", help="Keep every K-th target frame  [default: 1]")]
Target = Annotated[
    TargetName | None,
    typer.Option(
        "--target",
        help="auto: ego for PandaSet, all otherwise; focal and scored: "
        "Argoverse 2's focal track and its scored tracks (the focal one included)",
    ),
]
Dataset = Annotated[
    str | None, typer.Option("--dataset", help="Train on this dataset's graphs (needed when several).")
]
Device = Annotated[
    DeviceName | None, typer.Option("--device", help="auto: CUDA when torch sees one  [default: auto]")
]
Threads = Annotated[int | None, typer.Option("--threads", help=THREADS_HELP)]
Seed = Annotated[int | None, typer.Option("--seed", help="Seed (default: the global --seed).")]
Seeds = Annotated[
    str | None,
    typer.Option(
        "--seeds", help="A sweep: one run per seed, e.g. 0,1,2 (runs <name>-seed<k>; -j side by side)"
    ),
]
Nproc = Annotated[
    int | None,
    typer.Option(
        "--nproc",
        help="Train one run on N local processes with DDP (gloo on the CPU, one GPU each with CUDA); "
        "--batch-size is the global batch, threads default to cores / N (docs/cluster.md)  [default: 1]",
    ),
]
Config = Annotated[
    Path | None, typer.Option("--config", "-c", help="JSON or TOML file of options; flags override it.")
]
Name = Annotated[
    str | None, typer.Option("--name", help="Run folder name  [default: from the model, e.g. recurrent15]")
]
Graphs = Annotated[Path | None, typer.Option("--graphs", help="Graphs folder  [default: WORKSPACE/graphs]")]
Runs = Annotated[Path | None, typer.Option("--runs", help="Runs folder  [default: WORKSPACE/runs]")]
Fractions = Annotated[
    str | None, typer.Option("--fractions", help="Train,val,test shares  [default: 0.7,0.15,0.15]")
]
SplitBy = Annotated[
    SplitByName | None,
    typer.Option(
        "--split-by",
        help="scene (whole scenes per split) or time (blocks of frames of every scene, gaps between; "
        "weaker, for a single recording)  [default: scene]",
    ),
]
Log = Annotated[
    EventLogKind | None,
    typer.Option("--log", help="tensorboard: event files beside metrics.csv (needs sgpred[tensorboard])"),
]
Resume = Annotated[
    bool,
    typer.Option(
        "--resume", help="Continue an interrupted run from its last.pt (or extend one to a larger --epochs)."
    ),
]
Force = Annotated[
    bool, typer.Option("--force", "-f", help="Retrain even if a finished run with this config exists.")
]

PANELS: dict[str, tuple[Any, ...]] = {
    MODEL_PANEL: (Model, Seq, Stride, Steps, Conv, NoEdgeData, Relations, Horizon, Lateral),
    DATA_PANEL: (Graphs, Dataset, Target, Every, Fractions, SplitBy),
    OPTIMISATION_PANEL: (ProtocolOption, Epochs, Lr, Patience, BatchSize, BatchChunk, Order),
    RUN_PANEL: (Device, Threads, Seed, Seeds, Nproc, Config, Resume, Force),
    OUTPUT_PANEL: (Name, Runs, Log),
}
for _panel, _options in PANELS.items():  # one table instead of a panel argument in each option
    for _option in _options:
        _option.__metadata__[0].rich_help_panel = _panel


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(train_command)


def train_command(
    ctx: typer.Context,
    model: Model = None,
    seq: Seq = None,
    stride: Stride = None,
    no_edge_data: NoEdgeData = False,
    relations: Relations = None,
    horizon: Horizon = None,
    lateral: Lateral = False,
    steps: Steps = None,
    conv: Conv = None,
    batch_size: BatchSize = None,
    batch_chunk: BatchChunk = None,
    order: Order = None,
    protocol: ProtocolOption = None,
    epochs: Epochs = None,
    lr: Lr = None,
    patience: Patience = None,
    every: Every = None,
    target: Target = None,
    dataset: Dataset = None,
    fractions: Fractions = None,
    split_by: SplitBy = None,
    device: Device = None,
    threads: Threads = None,
    seed: Seed = None,
    seeds: Seeds = None,
    nproc: Nproc = None,
    log: Log = None,
    config: Config = None,
    name: Name = None,
    graphs: Graphs = None,
    runs: Runs = None,
    resume: Resume = False,
    force: Force = False,
) -> None:
    from sgpred.cli._common import state
    from sgpred.cli.choices import choice_value

    given = dict(locals())  # the options as parsed, by TrainConfig field name
    st = state(ctx)
    options = {key: choice_value(given[key]) for key in TRAIN_OPTIONS}
    options["edge_data"] = False if no_edge_data else None
    options["lateral"] = True if lateral else None  # a flag left out keeps the config file's value
    if seeds is None or seed is not None:  # (--seed beside --seeds: refused by the API)
        options["seed"] = st.seed if seed is None else seed  # the global --seed beats the config file's
    if fractions is not None:
        from sgpred.training.splits import parse_fractions

        options["fractions"] = parse_fractions(fractions)
    paths = dict(workspace=st.workspace, graphs=graphs, runs=runs, config_file=config)
    sweep = dict(seeds=seeds, workers=st.workers)
    ranks = {} if nproc is None else {"nproc": nproc}
    result = _run(st, paths, options | sweep | ranks, resume=resume, force=force)
    if result.info.get("rank"):  # torchrun's ranks other than 0 print nothing: rank 0 shows the run
        raise SystemExit(0)
    _show(result)


# The options passed on to sgpred.api.train as they are (edge_data, seed, fractions are converted).
TRAIN_OPTIONS = (
    "model",
    "seq",
    "stride",
    "steps",
    "conv",
    "batch_size",
    "batch_chunk",
    "order",
    "protocol",
    "epochs",
    "lr",
    "patience",
    "every",
    "target",
    "dataset",
    "split_by",
    "relations",
    "horizon",
    "device",
    "threads",
    "log",
    "name",
)


def _run(
    st: AppState, paths: dict[str, Any], options: dict[str, Any], *, resume: bool, force: bool
) -> StageResult:
    """``sgpred.api.train`` with progress bars; Ctrl-C or SIGTERM says what last.pt holds (exit 130/143)."""
    from sgpred import api, interrupts
    from sgpred.cli._common import progress_callback
    from sgpred.training.sweep import SWEEP_TASK, SweepError

    epochs: list[int] = []  # the epoch task's reports: the first is the start, later ones finished epochs
    swept: list[int] = []  # the sweep task's reports (a sweep only)

    try:
        with progress_callback(st) as bars:

            def progress(task: str, done: int, total: int | None, status: str = "") -> None:
                if task.startswith("train "):
                    epochs.append(done)
                elif task == SWEEP_TASK:
                    swept.append(done)
                bars(task, done, total, status)

            return api.train(resume=resume, force=force, progress=progress, **paths, **options)
    except SweepError as exc:  # the runs' table, then the one error line naming the failed run
        _show(exc.result)
        raise
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: say what is kept (main prints it, exit 130/143)
        finished = epochs[-1] if len(epochs) > 1 else 0
        raise interrupts.Interrupted(
            "interrupted; finished runs are kept: continue the sweep with the same command and --resume"
            if swept
            else f"interrupted; last.pt holds epoch {finished}: continue with the same command and --resume"
            if finished
            else "interrupted before the first epoch ended; nothing to resume",
            interrupts.exit_code(exc),
        ) from None


def _show(result: StageResult) -> None:
    """The summary table (after a note when the run was already finished); a sweep's table of runs."""
    from sgpred.cli._common import console, record_result, summary

    if result.info.get("run") == "sweep":
        _show_sweep(result)
        return
    s = result.counts
    if result.skipped:
        console.print(
            f"train: {result.output} is finished with this configuration, skipped; use --force to retrain"
        )
    summary(
        f"train {result.output.name} ({result.info['run']})",
        {
            "run folder": str(result.output),
            "epochs run": s.get("epochs_run", 0),
            "stopped by": s.get("stop_reason", ""),
            "best epoch": s.get("best_epoch", 0),
            f"best val {s.get('val_metric', 'L1 (m/s²)')}": float(s.get("best_val_l1", float("nan"))),
            "train samples": s.get("train_samples", 0),
            "batch size": s.get("batch_size", 0),
            "training time (s)": float(s.get("train_time_s", 0.0)),
            "graphs/s": float(s.get("train_graphs_per_s", 0.0)),
            "device": s.get("device", ""),
        },
    )
    record_result(result)  # for --json and -v


def _show_sweep(result: StageResult) -> None:
    """One row per run of a sweep: name, what happened, epochs, best validation L1, training time."""
    from rich.table import Table

    from sgpred.cli._common import console, record_result

    c = result.counts
    done = ", ".join(f"{c[k]} {k}" for k in ("trained", "resumed", "skipped", "failed") if c.get(k))
    table = Table(title=f"train: sweep of {c['runs']} runs ({done})", title_justify="left")
    table.add_column("run", no_wrap=True)
    for column in ("status", "epochs", "best val L1", "time (s)", "threads"):
        table.add_column(column, justify="left" if column == "status" else "right")
    for run in result.info["runs"]:
        s = run.get("counts", {})
        best = s.get("best_val_l1")
        time_s = s.get("train_time_s")
        table.add_row(
            run["name"],
            run["status"],
            str(s.get("epochs_run", "")),
            "" if best is None else f"{float(best):.4f}",
            "" if time_s is None else f"{float(time_s):,.1f}",
            str(run.get("threads") or ""),
        )
    console.print(table)
    record_result(result)
