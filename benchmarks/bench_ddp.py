"""Data-parallel training against one process, side by side: graphs/s of `sgpred train --nproc 2`
(1 thread per rank) against one process with 2 threads and with 1 thread, on a real graphs folder.

    .venv/bin/python benchmarks/bench_ddp.py --workspace /tmp/b-ws --epochs 4 --rounds 2

Each point is a whole `sgpred train` command in a fresh process (start-up and loading included in
``wall_s``); ``graphs_per_s`` is the median of the epochs after the first (the first pays for numba's
compiled loops and the caches). The configurations run interleaved, ``--rounds`` times, so that a
machine whose load drifts weighs on all of them alike; the load average is read before each command.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

CONFIGS = {  # name -> (processes, threads per process)
    "1 proc x 1 thread": (1, 1),
    "1 proc x 2 threads": (1, 2),
    "2 procs x 1 thread": (2, 1),
}
MODELS = {"single": ["--model", "single"], "recurrent5": ["--model", "recurrent", "--seq", "5"]}


def run_point(ws: Path, model: str, procs: int, threads: int, epochs: int, every: int) -> dict:
    name = f"bench-ddp-{model}-{procs}x{threads}"
    cmd = [
        sys.executable,
        "-m",
        "sgpred",
        "-q",
        "-w",
        str(ws),
        "train",
        *MODELS[model],
        "--every",
        str(every),
    ]
    cmd += ["--epochs", str(epochs), "--threads", str(threads), "--device", "cpu", "--name", name, "--force"]
    cmd += ["--nproc", str(procs)] if procs > 1 else []
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ, SGPRED_NO_PROGRESS="1"))
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    metrics = json.loads((ws / "runs" / name / "metrics.json").read_text())
    rates = [row["graphs_per_s"] for row in metrics["epochs"][1:]] or [metrics["epochs"][0]["graphs_per_s"]]
    return {
        "graphs_per_s": statistics.median(rates),
        "epoch_s": statistics.median(row["time_s"] for row in metrics["epochs"][1:] or metrics["epochs"]),
        "wall_s": wall,
        "cpu_s": cpu,  # the command's processes (every rank), loading included
        "load": load,
        "val_l1": metrics["epochs"][-1]["val_l1"],
        "world_size": metrics["summary"].get("world_size", 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, required=True, help="a workspace with graphs/ (build-graphs)")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--models", default="single,recurrent5")
    ap.add_argument(
        "--configs", default=",".join(CONFIGS), help="a comma-separated subset of: " + ", ".join(CONFIGS)
    )
    args = ap.parse_args()
    results: dict[str, dict[str, list[dict]]] = {}
    for _ in range(args.rounds):
        for model in args.models.split(","):
            for config in args.configs.split(","):
                procs, threads = CONFIGS[config]
                point = run_point(args.workspace, model, procs, threads, args.epochs, args.every)
                results.setdefault(model, {}).setdefault(config, []).append(point)
                print(model, config, json.dumps({k: round(v, 3) for k, v in point.items()}), flush=True)
    print(
        "\n| model | configuration | graphs/s (median of rounds) | epoch (s) | command wall (s) | CPU (s) | load |"
    )
    print("|---|---|---|---|---|---|---|")
    for model, configs in results.items():
        for config, points in configs.items():
            rate = statistics.median(p["graphs_per_s"] for p in points)
            epoch = statistics.median(p["epoch_s"] for p in points)
            wall = statistics.median(p["wall_s"] for p in points)
            cpu = statistics.median(p["cpu_s"] for p in points)
            loads = ", ".join(f"{p['load']:.1f}" for p in points)
            print(f"| {model} | {config} | {rate:,.0f} | {epoch:.2f} | {wall:.1f} | {cpu:.1f} | {loads} |")


if __name__ == "__main__":
    main()
