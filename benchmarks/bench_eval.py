"""Evaluation throughput: `sgpred baselines` and `sgpred eval` against loading the graphs they read, and
eval's prediction against a training forward pass.

  python benchmarks/bench_eval.py                       # synthetic graphs (no data needed)
  python benchmarks/bench_eval.py --workspace WS        # the runs and graphs of a real workspace

Per run (both modes): target graphs, samples, nodes, the seconds ``predict_run`` reports (building the
samples and running the model; reading the split is ``load s``), its wall time with the checkpoint,
and samples/s.

With ``--workspace``, side by side in one run (interleaved rounds, the median of each; whole processes,
with Python's start, imports, reading and writing):

- ``load (baselines)``: a process that only opens the graphs and loads the train and test splits that
  ``sgpred baselines --dataset D --every K`` reads; then ``baselines`` itself (``--force``, into a
  scratch runs folder), and the ratio;
- ``load (eval)``: a process that only opens the graphs and loads the split of every run eval scores;
  then ``eval --no-cache`` (every run predicted) with each ``--jobs`` count, and the ratio;
- prediction against training: per run, on its own samples, ``predict_samples`` at eval's batch
  (``PREDICT_BATCH`` graphs, inference mode) against the forward pass of a training step at the run's
  training batch size (no_grad, consecutive samples), interleaved, the best of ``--repeat``; samples/s
  and graphs/s (a recurrent sample of T frames is T graphs) and the ratio.

The load average (``uptime``) is printed before and after: the machine is shared, quote it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

LOAD_BASELINES = """
import sys
from sgpred.evaluation.baselines import default_selections
from sgpred.scene.reader import open_graphs
from sgpred.training.data import load_flat
graphs, dataset, every = sys.argv[1], sys.argv[2], int(sys.argv[3])
(sel,) = default_selections(graphs, seed=0, fractions=[0.7, 0.15, 0.15], every=every, datasets=[dataset])
folder = open_graphs(graphs)
for part in ("train", "test"):
    flat = load_flat(folder, sel.split[part])
    print(part, flat.num_graphs)
"""

LOAD_EVAL = """
import json, sys
from pathlib import Path
from sgpred.scene.reader import open_graphs
from sgpred.training.data import load_flat
seen = set()
for run in sys.argv[1:]:
    config = json.loads((Path(run) / "config.json").read_text())
    graphs = config["graphs"]["path"] if isinstance(config["graphs"], dict) else config["graphs"]
    split = json.loads((Path(run) / "split.json").read_text())
    key = (graphs, tuple(split["test"]))
    if key not in seen:
        seen.add(key)
        print(run, load_flat(open_graphs(graphs), split["test"]).num_graphs)
"""


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def run_process(cmd: list[str], threads: int) -> tuple[float, int]:
    """Wall seconds and peak resident memory (MiB, of exactly this child: run these before the parent
    grows, a child's peak starts at its parent's size) of one process with ``threads`` torch threads."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=REPO, env=env)
    err = proc.stderr.read() if proc.stderr else b""
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"{' '.join(cmd[:6])} ... failed:\n{err.decode()[-2000:]}")
    return wall, usage.ru_maxrss // 1024


def _train_runs(ws: Path, frames: int, scenes: int) -> Path:
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    small = make_graphs_folder(ws / "graphs-small", scenes=scenes, frames=40, dataset="interaction")
    for cfg in (TrainConfig(epochs=1), TrainConfig(model="recurrent", seq=15, epochs=1)):
        train(cfg, small, ws / "runs")
    return make_graphs_folder(ws / "graphs", scenes=scenes, frames=frames, dataset="interaction")


def model_runs(ws: Path) -> list[Path]:
    """The trained runs of a workspace (read without importing sgpred: see ``stages``)."""
    runs = (ws / "runs").iterdir()
    return sorted(p for p in runs if (p / "best.pt").exists() and "kind" not in _config(p))


def _config(run: Path) -> dict:
    return json.loads((run / "config.json").read_text())


def per_run_table(runs: list[Path], graphs: Path | None, device: str, repeat: int) -> None:
    from sgpred.training.predict import predict_run

    print(f"{'run':<24} {'graphs':>7} {'samples':>7} {'nodes':>7} {'load s':>7} {'predict s':>9} "
          f"{'samples/s':>9} {'wall s':>7}")  # fmt: skip
    for run in runs:
        best = None
        for _ in range(repeat):
            stats: dict = {}
            t0 = time.perf_counter()
            preds = predict_run(run, graphs_dir=graphs, split="test", device=device, stats=stats)
            wall = time.perf_counter() - t0
            if best is None or stats["seconds"] < best[0]["seconds"]:
                best = (stats, wall, len(preds))
        stats, wall, nodes = best
        print(
            f"{run.name:<24} {stats['graphs']:>7} {stats['samples']:>7} {nodes:>7} {stats['load_seconds']:>7.2f} "
            f"{stats['seconds']:>9.3f} {stats['samples'] / stats['seconds']:>9.0f} {wall:>7.2f}"
        )


def _time_prediction_and_forward(model, samples, batch: int, repeat: int) -> dict[str, list[float]]:
    """Seconds of eval's prediction loop and of training-batch forward passes over ``samples``, each
    warmed once (compiled kernels, first touch of the pages), then interleaved ``repeat`` times."""
    import torch

    from sgpred.training.loop import predict_samples
    from sgpred.training.predict import PREDICT_BATCH

    chunks = torch.arange(len(samples)).split(batch)

    def predict() -> None:
        with torch.inference_mode():
            predict_samples(model, samples, PREDICT_BATCH)

    def forward() -> None:
        with torch.no_grad():
            for rows in chunks:
                model(samples.batch(rows))

    predict(), forward()
    times: dict[str, list[float]] = {"predict": [], "forward": []}
    for _ in range(repeat):
        for name, fn in (("predict", predict), ("forward", forward)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def prediction_against_training(runs: list[Path], repeat: int) -> None:
    """Eval's prediction loop against a training step's forward pass, same model and samples."""
    import torch

    from sgpred.scene.reader import open_graphs
    from sgpred.training.data import load_flat, make_samples
    from sgpred.training.predict import PREDICT_BATCH, load_model, load_run_config, load_run_split

    print(f"\nprediction (batch {PREDICT_BATCH} graphs, inference mode) against a training forward pass "
          f"(the run's batch, no_grad), torch threads {torch.get_num_threads()}, best of {repeat}")  # fmt: skip
    print(f"{'run':<24} {'samples':>7} {'batch':>5} {'predict/s':>10} {'graphs/s':>9} "
          f"{'forward/s':>10} {'graphs/s':>9} {'ratio':>6}")  # fmt: skip
    for run in runs:
        cfg = load_run_config(run)
        train = cfg["train"]
        flat = load_flat(open_graphs(cfg["graphs"]["path"]), load_run_split(run)["test"])
        samples = make_samples(
            flat, seq=int(train["seq"]), stride=int(train["stride"]), every=int(train["every"]),
            target=cfg["target_resolved"],
        )  # fmt: skip
        batch = int(cfg.get("batch_size_resolved") or train.get("batch_size") or 128)
        times = _time_prediction_and_forward(load_model(run), samples, batch, repeat)
        p, f = min(times["predict"]), min(times["forward"])
        n, t = len(samples), samples.seq_len
        print(f"{run.name:<24} {n:>7} {batch:>5} {n / p:>10.0f} {n * t / p:>9.0f} {n / f:>10.0f} "
              f"{n * t / f:>9.0f} {f / p:>6.2f}")  # fmt: skip


def _stored_every(ws: Path, dataset: str) -> int:
    path = ws / "runs" / f"baseline-zero-{dataset}" / "config.json"
    return int(json.loads(path.read_text())["every"]) if path.exists() else 1


def stages(ws: Path, args: argparse.Namespace) -> None:
    """Whole processes side by side: the loads and the stages that read them, interleaved rounds."""
    py = sys.executable
    runs = [str(p) for p in model_runs(ws)]
    every = args.every if args.every is not None else _stored_every(ws, args.dataset)
    scratch = Path(tempfile.mkdtemp(prefix="bench-eval-runs-"))
    sgpred = [py, "-m", "sgpred", "-q", "-w", str(ws)]
    sides = {
        "load (baselines)": [py, "-c", LOAD_BASELINES, str(ws / "graphs"), args.dataset, str(every)],
        f"baselines --every {every}": [
            *sgpred,
            "baselines",
            "--dataset",
            args.dataset,
            "--every",
            str(every),
            "--runs",
            str(scratch),
            "--force",
        ],  # fmt: skip
        "load (eval)": [py, "-c", LOAD_EVAL, *runs],
    }
    for jobs in args.jobs:
        engine = ["--executor", args.executor] if args.executor else []
        sides[f"eval --no-cache -j {jobs}"] = [
            *sgpred[:3], *engine, "-j", str(jobs), *sgpred[3:], "eval", "--no-cache",
            "--report", "json", "--out", "-",
        ]  # fmt: skip
    times: dict[str, list[float]] = {name: [] for name in sides}
    rss: dict[str, int] = {}
    try:
        for _ in range(args.rounds):
            for name, cmd in sides.items():
                wall, peak = run_process(cmd, args.threads)
                times[name].append(wall)
                rss[name] = max(rss.get(name, 0), peak)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    median = {name: statistics.median(v) for name, v in times.items()}
    print(f"\nwhole processes, median of {args.rounds} interleaved rounds ({len(runs)} model runs, "
          f"OMP_NUM_THREADS={args.threads})")  # fmt: skip
    print(f"{'process':<32} {'wall s':>7} {'peak MiB':>8} {'x load':>6}  all rounds")
    for name, wall in median.items():
        ref = median["load (baselines)"] if name.startswith("baselines") else median["load (eval)"]
        ratio = "" if name.startswith("load") else f"{wall / ref:.2f}"
        rounds = " ".join(f"{t:.1f}" for t in times[name])
        print(f"{name:<32} {wall:>7.2f} {rss[name]:>8} {ratio:>6}  {rounds}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, help="Score this workspace's runs (default: synthetic)")
    ap.add_argument("--frames", type=int, default=1500, help="Synthetic: frames per scene")
    ap.add_argument("--scenes", type=int, default=8, help="Synthetic: scenes")
    ap.add_argument("--threads", type=int, default=min(os.cpu_count() or 1, 4), help="torch threads")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=3, help="In-process timings: the best of this many")
    ap.add_argument("--rounds", type=int, default=3, help="Workspace: interleaved rounds of the processes")
    ap.add_argument("--dataset", default="interaction", help="Workspace: the baselines' dataset")
    ap.add_argument("--every", type=int, help="Workspace: baselines --every (default: the stored set's)")
    ap.add_argument("--jobs", type=lambda s: [int(j) for j in s.split(",")], default=[1],
                    help="Workspace: eval -j counts, e.g. 1,2")  # fmt: skip
    ap.add_argument("--executor", help="Workspace: eval's --executor (process, ray)")
    ap.add_argument("--no-stages", action="store_true", help="Workspace: skip the whole-process timings")
    args = ap.parse_args()

    print(f"load average before: {uptime()}")
    if args.workspace is not None and not args.no_stages:
        stages(args.workspace, args)  # first: a child's peak memory starts at this process's size
    import torch

    torch.set_num_threads(args.threads)
    tmp = None
    if args.workspace is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-eval-")
        ws = Path(tmp.name)
        t0 = time.perf_counter()
        graphs: Path | None = _train_runs(ws, args.frames, args.scenes)
        print(f"setup (synthetic graphs, two 1-epoch runs): {time.perf_counter() - t0:.1f} s")
    else:
        ws, graphs = args.workspace, None
    runs = model_runs(ws)
    print(f"\ndevice {args.device}, torch threads {args.threads}, graphs: {graphs or 'each run`s own'}")
    per_run_table(runs, graphs, args.device, args.repeat)
    if args.workspace is not None:
        prediction_against_training(runs, args.repeat)
    else:
        from sgpred.evaluation.evaluate import evaluate

        t0 = time.perf_counter()
        ev = evaluate(ws / "runs", graphs_dir=graphs, device=args.device)
        print(f"evaluate() over {len(ev.models)} runs + {len(ev.results) - len(ev.models)} baselines: "
              f"{time.perf_counter() - t0:.2f} s")  # fmt: skip
        tmp.cleanup() if tmp is not None else None
    print(f"load average after: {uptime()}")


if __name__ == "__main__":
    main()
