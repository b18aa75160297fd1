"""Two trainings side by side against one after the other: what oversubscribed threads cost.

    .venv/bin/python benchmarks/bench_side_by_side.py --workspace WS [--every 10] [--rounds 1]

Runs the real ``sgpred train`` (whole processes, with loading) of a Recurrent5 and a Single Step on the
workspace's graphs, in three settings: side by side with 2 threads each (4 threads on 2 cores: what two
plain ``sgpred train`` commands do), side by side with 1 thread each (the share a sweep gives them:
cores / runs), and one after the other with 2 threads each. Reported per setting: the total wall time
and, per training, its wall time and its median seconds per epoch (metrics.csv), with the load average
before and after (the machine is shared: quote it with every figure). ``--json FILE`` keeps it all.

``--wait-policies PASSIVE,ACTIVE`` runs every setting once per OpenMP wait policy (the trainings'
``OMP_WAIT_POLICY``; sgpred sets PASSIVE unless told otherwise, ACTIVE is OpenMP's own default), the
policies alternated within each setting so that both see the same load; ``--settings`` picks settings
by their number (1, 2, 3 in the order above).

The issue measured on the full set (every 10th frame): Recurrent5 7 s per epoch alone, 30-106 s beside
a Single Step, which went from 1.4 to 3-4 s.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SETTINGS = {
    "side by side, 2 threads each": (True, 2),
    "side by side, 1 thread each (the share)": (True, 1),
    "one after the other, 2 threads each": (False, 2),
}


def load_average() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def command(args: argparse.Namespace, model: str, threads: int, runs: Path) -> list[str]:
    """``sgpred train`` of ``model`` ("recurrent5" or "single") into ``runs``."""
    which = ["--model", "recurrent", "--seq", "5"] if model == "recurrent5" else ["--model", "single"]
    epochs = args.epochs_recurrent if model == "recurrent5" else args.epochs_single
    return [
        sys.executable, "-m", "sgpred", "-q", "-w", str(args.workspace), "train", *which,
        "--every", str(args.every), "--epochs", str(epochs), "--threads", str(threads), "--device", "cpu",
        "--graphs", str(args.graphs), "--runs", str(runs), "--name", model, "--force",
    ]  # fmt: skip


def epoch_seconds(run: Path) -> list[float]:
    with open(run / "metrics.csv") as f:
        return [float(row["time_s"]) for row in csv.DictReader(f)]


def run_setting(
    args: argparse.Namespace, together: bool, threads: int, runs: Path, policy: str | None = None
) -> dict:
    """The two trainings as the setting says (``policy``: their OMP_WAIT_POLICY, None: as inherited);
    per training its wall and epoch times."""
    quiet = subprocess.DEVNULL  # each training's summary table (its figures are read from metrics.csv)
    env = {**os.environ, "OMP_WAIT_POLICY": policy} if policy else None
    start = time.perf_counter()
    walls: dict[str, float] = {}
    models = ("recurrent5", "single")
    if together:
        procs = {
            m: (subprocess.Popen(command(args, m, threads, runs), stdout=quiet, env=env), time.perf_counter())
            for m in models
        }
        for m, (proc, t0) in procs.items():
            if proc.wait() != 0:
                raise SystemExit(f"{m} failed (exit {proc.returncode})")
            walls[m] = time.perf_counter() - t0
    else:
        for m in models:
            t0 = time.perf_counter()
            subprocess.run(command(args, m, threads, runs), check=True, stdout=quiet, env=env)
            walls[m] = time.perf_counter() - t0
    out = {"total_wall_s": time.perf_counter() - start}
    for m in models:
        epochs = epoch_seconds(runs / m)
        out[m] = {"wall_s": walls[m], "epochs": len(epochs), "median_epoch_s": statistics.median(epochs)}
        out[m]["epoch_s"] = epochs
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", type=Path, required=True)
    ap.add_argument("--graphs", type=Path, help="default: WORKSPACE/graphs")
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--epochs-recurrent", type=int, default=4)
    ap.add_argument("--epochs-single", type=int, default=20, help="about as long as the recurrent run")
    ap.add_argument("--rounds", type=int, default=1, help="each round runs the settings in turn")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--wait-policies", default="", help="e.g. PASSIVE,ACTIVE (default: as inherited)")
    ap.add_argument("--settings", default="1,2,3", help="which settings, by number")
    args = ap.parse_args()
    args.graphs = args.graphs or args.workspace / "graphs"
    cores = len(os.sched_getaffinity(0))
    results = []
    with tempfile.TemporaryDirectory(prefix="side-by-side-") as tmp:
        policies = [p for p in args.wait_policies.split(",") if p] or [None]
        chosen = [int(k) for k in args.settings.split(",")]
        for rnd in range(args.rounds):
            for k, (name, (together, threads)) in enumerate(SETTINGS.items(), 1):
                for policy in policies if k in chosen else []:
                    before = load_average()
                    folder = Path(tmp) / f"r{rnd}-{threads}-{together}-{policy}"
                    row = run_setting(args, together, threads, folder, policy)
                    row.update(
                        setting=name, policy=policy, round=rnd, load_before=before, load_after=load_average()
                    )
                    results.append(row)
                    _print_row(row)
    if args.json:
        args.json.write_text(json.dumps({"cores": cores, "every": args.every, "results": results}, indent=2))


def _print_row(row: dict) -> None:
    name = row["setting"] + (f" [{row['policy']}]" if row["policy"] else "")
    per_model = " | ".join(
        f"{m} {row[m]['wall_s']:5.1f} s, {row[m]['median_epoch_s']:5.2f} s/epoch"
        for m in ("recurrent5", "single")
    )
    print(
        f"{name:52s} total {row['total_wall_s']:6.1f} s | {per_model} | "
        f"load {row['load_before']} -> {row['load_after']}",
        flush=True,
    )


if __name__ == "__main__":
    main()
