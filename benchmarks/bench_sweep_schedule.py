"""How a seed sweep uses the machine: one after the other at 1 or 2 threads, or side by side (the schedule
``train --seeds`` chooses without ``-j``).

    .venv/bin/python benchmarks/bench_sweep_schedule.py [--workspace WS] [--seeds 0,1,2] [--rounds 2]

Builds a small generated workspace (``sgpred synth interaction`` -> ``convert`` -> ``build-graphs``)
unless ``--workspace`` already has graphs, then runs the real ``sgpred train --seeds ...`` (one whole
process, with loading) of a Recurrent5 in three settings:

1. ``-j 1 ... --threads 1``: one run after the other, one thread each;
2. ``-j 1 ... --threads 2``: one after the other, two threads each;
3. no ``-j``, no ``--threads``: the chosen schedule (on 2 cores: 2 side by side, 1 thread each, a queue).

The settings alternate within each round (1 2 3, then 3 2 1, ...), so that all see the same load; per
setting the median over rounds of the wall seconds and the CPU seconds (the command and every process
it started), with the 1-minute load average before each command (the machine is shared: quote it with
every figure), and the median seconds per epoch of the runs (metrics.csv: the training alone, without
the start-up, imports and loading of each process; side by side, two epochs run at once). Settings 1
and 3 train the same runs at the same thread count, so their ``best.pt`` must be equal: the script
checks it (scheduling does not change results). ``--json FILE`` keeps it all.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SETTINGS = {
    "one after the other, 1 thread each (-j 1 --threads 1)": ["-j", "1", "train", "--threads", "1"],
    "one after the other, 2 threads each (-j 1 --threads 2)": ["-j", "1", "train", "--threads", "2"],
    "chosen schedule (no -j, no --threads)": ["train"],
}


def sgpred(*args: str) -> list[str]:
    return [sys.executable, "-m", "sgpred", "-q", *args]


def load_average() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def build_workspace(ws: Path, duration: float, vehicles: int) -> None:
    if (ws / "graphs").exists():
        return
    data = ws / "data"
    subprocess.run(sgpred("--seed", "3", "synth", "interaction", str(data), "--duration", str(duration),
                          "--vehicles", str(vehicles), "--recordings", "3"), check=True)  # fmt: skip
    subprocess.run(sgpred("-w", str(ws), "convert", "interaction", str(data)), check=True)
    subprocess.run(sgpred("-w", str(ws), "build-graphs"), check=True)


def timed(cmd: list[str]) -> dict[str, float]:
    """Wall and CPU seconds (user + system, the command and its waited-for children) of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = load_average()
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load_before": load, "load_after": load_average()}


def epoch_figures(runs: Path, seeds: str) -> dict[str, float]:
    """The training alone, without start-up and loading: the median seconds per epoch over the sweep's
    runs (metrics.csv), and the runs' slots (side by side) from their start and end times."""
    import csv

    epochs = []
    for seed in seeds.split(","):
        with open(runs / f"recurrent5-seed{seed}" / "metrics.csv") as f:
            epochs += [float(row["time_s"]) for row in csv.DictReader(f)]
    return {"epoch_s": statistics.median(epochs), "epochs": len(epochs)}


def same_weights(a: Path, b: Path) -> bool:
    import torch

    wa = torch.load(a / "best.pt", weights_only=True)["model"]
    wb = torch.load(b / "best.pt", weights_only=True)["model"]
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--workspace", type=Path, default=None)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--duration", type=float, default=120.0, help="synth: seconds per recording")
    parser.add_argument("--vehicles", type=int, default=40, help="synth: vehicles per recording")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    ws = args.workspace or Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    build_workspace(ws, args.duration, args.vehicles)
    model = ["--model", "recurrent", "--seq", "5", "--epochs", str(args.epochs), "--device", "cpu"]
    names = list(SETTINGS)
    figures: dict[str, list[dict[str, float]]] = {name: [] for name in names}
    for round_ in range(args.rounds):
        for name in names if round_ % 2 == 0 else names[::-1]:
            runs = ws / f"runs-setting{names.index(name) + 1}"
            cmd = sgpred("-w", str(ws), *SETTINGS[name], *model, "--seeds", args.seeds, "--runs", str(runs),
                         "--force")  # fmt: skip
            figures[name].append(timed(cmd) | epoch_figures(runs, args.seeds))
            print(f"round {round_ + 1} {name}: {figures[name][-1]}", flush=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    first, chosen = ws / "runs-setting1", ws / "runs-setting3"
    identical = all(
        same_weights(first / f"recurrent5-seed{s}", chosen / f"recurrent5-seed{s}") for s in seeds
    )
    print(
        f"\n{len(seeds)} seeds, Recurrent5, {args.epochs} epochs, {os.cpu_count()} cores, {args.rounds} rounds"
    )
    print("| setting | wall (median) | CPU (median) | s/epoch (median) | wall per round | load before each |")
    print("|---|---:|---:|---:|---|---|")
    base = statistics.median(f["wall_s"] for f in figures[names[0]])
    for name in names:
        walls = [f["wall_s"] for f in figures[name]]
        wall, cpu = statistics.median(walls), statistics.median(f["cpu_s"] for f in figures[name])
        loads = " ".join(f"{f['load_before']:.1f}" for f in figures[name])
        each = " ".join(f"{w:.1f}" for w in walls)
        epoch = statistics.median(f["epoch_s"] for f in figures[name])
        print(
            f"| {name} | {wall:.1f} s ({wall / base:.2f}x) | {cpu:.1f} s | {epoch:.2f} | {each} | {loads} |"
        )
    print(f"best.pt of settings 1 and 3 (1 thread each, scheduled differently) identical: {identical}")
    if args.json:
        args.json.write_text(json.dumps({"figures": figures, "identical": identical}, indent=1))


if __name__ == "__main__":
    main()
