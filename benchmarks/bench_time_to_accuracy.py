"""Time to accuracy: CPU-seconds and wall seconds until a model's validation L1 first reaches a target,
for the paper's protocol and the fast one, side by side on the same machine.

    .venv/bin/python benchmarks/bench_time_to_accuracy.py WS                 # Recurrent15, seed 0
    .venv/bin/python benchmarks/bench_time_to_accuracy.py WS --models recurrent15,single --seed 1

WS is a workspace with graphs (build-graphs); by default the runs are those of Table 1 at scale
(``--every 10 --dataset interaction``, examples/reproduce_table1.sh). For each model the two protocols
train at once, one process and one thread each (``sgpred train --protocol paper|fast``), into
WS/runs/tta-<model>-<protocol>-seed<k>; every second the script reads each process tree's CPU time
(/proc), and at each new row of the run's metrics.csv it records (epoch, val L1, CPU s, wall s). The
target is the paper protocol's final validation L1 (its best epoch's, the one its best.pt keeps) of the
same seed; each protocol's time to accuracy is the CPU and wall time at the first epoch whose validation
L1 is at or below it. At the end ``sgpred eval`` scores both runs on the test split (L1). The machine's
load average is printed at the start and the end, and everything goes to WS/reports/tta-seed<k>.json.

Finished runs are skipped by ``sgpred train`` (their curves are then read from an earlier
tta-*.curve.csv beside the report); ``--train paper`` or ``--train fast`` trains only that side, and
reads the other's curve from an earlier call. ``--fast-args "--epochs 20 --lr 3e-2" --label e20``
measures a candidate fast setting (run tta-<model>-fast-e20-seed<k>, report tta-e20-seed<k>.json)
against the paper curve already there.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from timing import load

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
MODELS = {
    "single": ["--model", "single"],
    "single-noedge": ["--model", "single", "--no-edge-data"],
    "recurrent5": ["--model", "recurrent", "--seq", "5"],
    "recurrent10": ["--model", "recurrent", "--seq", "10"],
    "recurrent15": ["--model", "recurrent", "--seq", "15"],
}


@dataclass
class Side:
    """One training process and the curve it leaves: rows of (epoch, val_l1, cpu_s, wall_s)."""

    name: str
    run_dir: Path
    curve_path: Path
    proc: subprocess.Popen | None = None
    rows: list[dict[str, float]] = field(default_factory=list)
    cpu_s: float = 0.0


def tree_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of ``pid`` and its descendants (children reaped included)."""
    children: dict[int, list[int]] = {}
    stats: dict[int, list[str]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        stats[int(entry)] = fields
        children.setdefault(int(fields[1]), []).append(int(entry))
    total, stack = 0.0, [pid]
    while stack:
        p = stack.pop()
        stack += children.get(p, [])
        if p in stats:
            utime, stime, cutime, cstime = (int(v) for v in stats[p][11:15])
            total += (utime + stime + cutime + cstime) / CLOCK_TICKS
    return total


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    try:
        with open(run_dir / "metrics.csv", newline="") as f:
            return list(csv.DictReader(f))
    except OSError:
        return []


def watch(sides: list[Side]) -> None:
    """Poll every second until every process has ended, recording each new epoch's times."""
    t0 = time.perf_counter()
    while any(s.proc is not None and s.proc.poll() is None for s in sides):
        time.sleep(1.0)
        for side in sides:
            if side.proc is None:
                continue
            if side.proc.poll() is None:
                side.cpu_s = max(side.cpu_s, tree_cpu_seconds(side.proc.pid))
            metrics = read_metrics(side.run_dir)
            for row in metrics[len(side.rows) :]:
                side.rows.append(
                    {
                        "epoch": int(row["epoch"]),
                        "val_l1": float(row["val_l1"]),
                        "cpu_s": round(side.cpu_s, 1),
                        "wall_s": round(time.perf_counter() - t0, 1),
                    }
                )
                write_curve(side)  # as it goes: a curve survives an interrupted benchmark
    for side in sides:
        if side.proc is not None and side.proc.returncode != 0:
            sys.exit(f"error: the {side.name} run failed (exit {side.proc.returncode}); see {side.run_dir}")


def write_curve(side: Side) -> None:
    with open(side.curve_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["epoch", "val_l1", "cpu_s", "wall_s"])
        writer.writeheader()
        writer.writerows(side.rows)


def read_curve(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def time_to(rows: list[dict[str, float]], target: float) -> dict[str, float] | None:
    """The first row whose validation L1 is at or below ``target`` (None: never reached)."""
    return next((row for row in rows if row["val_l1"] <= target), None)


def test_l1(sgpred: list[str], ws: Path, runs: list[str], seed: int, out: Path) -> dict[str, float]:
    """Each run's test L1, from ``sgpred eval --report json`` (written to ``out``)."""
    cmd = [*sgpred, "-w", str(ws), "--seed", str(seed), "eval", *runs, "--report", "json", "--out", str(out)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    rows = json.loads(out.read_text())["rows"]
    return {row["run"]: row["l1"] for row in rows if row.get("run") in runs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("workspace", type=Path)
    ap.add_argument("--models", default="recurrent15", help=f"comma-separated, of {', '.join(MODELS)}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--dataset", default="interaction")
    ap.add_argument(
        "--train",
        default="paper,fast",
        help="the protocols to train now; the other's curve is read from an earlier call's curve file",
    )
    ap.add_argument("--fast-args", default="", help="more `sgpred train` options for the fast side")
    ap.add_argument("--label", default="", help="names the fast run and the report (with --fast-args)")
    ap.add_argument("--sgpred", default=f"{sys.executable} -m sgpred", help="the command to run")
    args = ap.parse_args()
    sgpred = args.sgpred.split()
    reports = args.workspace / "reports"
    reports.mkdir(parents=True, exist_ok=True)
    print(f"load at start: {load()}", flush=True)
    result: dict[str, object] = {"seed": args.seed, "load_start": load(), "models": {}}
    for model in args.models.split(","):
        result["models"][model] = bench_model(args, sgpred, model, reports)  # type: ignore[index]
    result["load_end"] = load()
    print(f"load at end: {load()}")
    out = reports / f"tta-{args.label + '-' if args.label else ''}seed{args.seed}.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"report: {out}")


def bench_model(args: argparse.Namespace, sgpred: list[str], model: str, reports: Path) -> dict[str, object]:
    """Both protocols of ``model`` side by side -> their curves, times to the target and test L1."""
    sides = []
    label = f"-{args.label}" if args.label else ""  # names the fast run, the eval report
    for protocol in ("paper", "fast"):
        name = f"tta-{model}-{protocol}{label if protocol == 'fast' else ''}-seed{args.seed}"
        side = Side(protocol, args.workspace / "runs" / name, reports / f"{name}.curve.csv")
        if protocol not in args.train.split(","):
            side.rows = read_curve(side.curve_path) if side.curve_path.exists() else []
        else:
            cmd = [
                *sgpred,
                "-w",
                str(args.workspace),
                "--seed",
                str(args.seed),
                "train",
                *MODELS[model],
                "--every",
                str(args.every),
                "--dataset",
                args.dataset,
                "--threads",
                "1",
                "--protocol",
                protocol,
                "--name",
                name,
                *(args.fast_args.split() if protocol == "fast" else []),
            ]
            side.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        sides.append(side)
    print(f"{model}: training {args.train.replace(',', ' and ')} (load {load()})", flush=True)
    watch(sides)
    if any(not side.rows for side in sides):
        print(f"  {model}: one side has no curve yet (--train {args.train})")
        return {"load_end": load()}
    for side in sides:
        if not side.rows and side.curve_path.exists():  # a skipped (finished) run: its earlier curve
            side.rows = read_curve(side.curve_path)
    paper, fast = sides
    target = min(row["val_l1"] for row in paper.rows)
    reached = {side.name: time_to(side.rows, target) for side in sides}
    runs = [s.run_dir.name for s in sides]
    tests = test_l1(
        sgpred, args.workspace, runs, args.seed, reports / f"tta-{model}{label}-seed{args.seed}-eval.json"
    )
    summary: dict[str, object] = {"target_val_l1": target, "load_end": load()}
    for side in sides:
        hit = reached[side.name]
        summary[side.name] = {
            "epochs": len(side.rows),
            "best_val_l1": min(row["val_l1"] for row in side.rows),
            "total_cpu_s": side.rows[-1]["cpu_s"],
            "total_wall_s": side.rows[-1]["wall_s"],
            "reached_epoch": None if hit is None else hit["epoch"],
            "reached_cpu_s": None if hit is None else hit["cpu_s"],
            "reached_wall_s": None if hit is None else hit["wall_s"],
            "test_l1": tests.get(side.run_dir.name),
        }
        print(f"  {side.name:5s} {json.dumps(summary[side.name])}")
    if reached["fast"] is not None and reached["paper"] is not None:
        ratio = reached["paper"]["cpu_s"] / max(reached["fast"]["cpu_s"], 1e-9)
        summary["cpu_ratio"] = round(ratio, 2)
        print(f"  target val L1 {target:.4f}: fast reaches it with {ratio:.1f}x fewer CPU-seconds")
    else:
        print(f"  target val L1 {target:.4f}: the fast protocol did not reach it")
    return summary


if __name__ == "__main__":
    main()
