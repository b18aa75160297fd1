"""Benchmark of the per-scene stages at Argoverse 2 scale: convert + build-graphs on generated scenarios,
on the process pool and on Ray, and what that means for the released 250,000 scenarios.

    .venv/bin/python benchmarks/bench_argoverse2.py                       # 2,000 scenarios, -j 2
    .venv/bin/python benchmarks/bench_argoverse2.py --scenarios 200 --engines serial,process,ray
    RAY_ADDRESS=HOST:6379 .venv/bin/python benchmarks/bench_argoverse2.py --engines ray --workers 32

The scenarios come from ``sgpred.api.synth("argoverse2", ...)`` (the released layout: one parquet file
and one vector map per scenario), generated once into ``--data`` and reused. Each engine's stages run as
``sgpred --executor ENGINE -j WORKERS convert argoverse2 ...`` and ``... build-graphs`` in a fresh
process and an empty workspace (its own lanes cache), so a stage's wall time is the whole of it: start-up,
reading, writing, and for Ray starting a local Ray (or connecting to ``RAY_ADDRESS``). The outputs of
the engines are compared (scenes.parquet, index.parquet, every shard) and must be byte-identical.
Printed per engine and stage: wall time and scenarios/s, the CPU time of all its processes, the start-up
(the same stage on ``--base`` scenarios) and the marginal cost per scenario (the difference of the two
runs), then the extrapolation to 250,000 scenarios: start-up + marginal wall time on these workers, and
the marginal CPU time in core-hours (what a cluster has to supply). On a loaded machine the wall times
grow with the load (printed before and after); the CPU times much less.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from timing import load

RELEASED = 250_000  # Argoverse 2 motion forecasting: train + val + test scenarios
STAGES = ("convert", "build-graphs")


def generate(data: Path, scenarios: int) -> float:
    """Generate (or reuse) ``scenarios`` scenarios under ``data``; the seconds it took."""
    from sgpred import api

    start = time.perf_counter()
    result = api.synth("argoverse2", data, scenarios=scenarios)
    print(f"scenarios: {scenarios:,} in {data} ({result.status}, {time.perf_counter() - start:.1f} s)")
    return time.perf_counter() - start


def stage_argv(stage: str, data: Path) -> list[str]:
    return ["convert", "argoverse2", str(data)] if stage == "convert" else ["build-graphs"]


def run_stage(stage: str, data: Path, ws: Path, engine: str, workers: int) -> dict:
    """One stage as a user runs it (a new process): its wall time, the CPU time of every process it
    started (pool workers; for a local Ray its daemons and workers too) and its ``--json`` summary."""
    cmd = [sys.executable, "-m", "sgpred", "--json", "-w", str(ws), "--executor", engine, "-j", str(workers)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(
        [*cmd, *stage_argv(stage, data)],
        capture_output=True,
        text=True,
        env={**os.environ, "SGPRED_NO_PROGRESS": "1"},
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{engine} {stage} failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "counts": json.loads(proc.stdout).get("counts", {})}


def outputs(ws: Path) -> dict[str, bytes]:
    """The files whose bytes must not depend on the engine."""
    files = {name: ws / name for name in ("tracks/scenes.parquet", "graphs/index.parquet")}
    files.update({f"graphs/shards/{p.name}": p for p in sorted((ws / "graphs" / "shards").glob("*.pt"))})
    return {name: path.read_bytes() for name, path in files.items()}


def run_engine(engine: str, workers: int, data: Path, ws: Path) -> dict[str, dict]:
    shutil.rmtree(ws, ignore_errors=True)
    return {stage: run_stage(stage, data, ws, engine, workers) for stage in STAGES}


def report(engine: str, workers: int, n: int, base: int, big: dict, small: dict) -> dict:
    """Print one engine's figures: each stage on ``n`` scenarios, and the marginal cost per scenario
    (``n`` against ``base`` scenarios: start-up left out) extrapolated to the released set. CPU time is
    counted for serial and the process pool only: Ray's workers are not children this process waits for."""
    row: dict = {"engine": engine, "workers": workers, "scenarios": n, "base_scenarios": base, "stages": {}}
    counted = engine != "ray"
    for stage in STAGES:
        t, t0 = big[stage], small[stage]
        wall_ms = 1000 * (t["wall_s"] - t0["wall_s"]) / (n - base)
        cpu_ms = 1000 * (t["cpu_s"] - t0["cpu_s"]) / (n - base) if counted else None
        row["stages"][stage] = {**t, "startup_s": t0["wall_s"], "wall_ms": wall_ms, "cpu_ms": cpu_ms}
        cpu = f", {cpu_ms:6.1f} ms CPU" if cpu_ms is not None else ""
        print(
            f"  {engine:8s} {stage:13s} {t['wall_s']:7.1f} s ({n / t['wall_s']:5.1f} scenarios/s); "
            f"start-up {t0['wall_s']:5.1f} s; per scenario {wall_ms:6.1f} ms wall{cpu}"
        )
    wall_ms = sum(r["wall_ms"] for r in row["stages"].values())
    hours = (sum(small[s]["wall_s"] for s in STAGES) + RELEASED * wall_ms / 1000) / 3600
    held = hours * workers
    row.update({"released_hours": hours, "released_core_hours_held": held})
    text = f"{RELEASED:,} scenarios: {hours:.1f} h on {workers} worker(s) here ({held:.0f} core-hours held"
    if counted:
        cpu_hours = RELEASED * sum(r["cpu_ms"] for r in row["stages"].values()) / 1000 / 3600
        row["released_cpu_hours"] = cpu_hours
        text += f", {cpu_hours:.0f} of CPU"
    total = sum(big[s]["wall_s"] for s in STAGES)
    print(f"  {engine:8s} both stages: {total:.1f} s for {n:,} ({n / total:.1f} scenarios/s); {text})")
    return row


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenarios", type=int, default=2000)
    parser.add_argument("--base", type=int, default=20, help="the small run that measures start-up")
    parser.add_argument("--workers", "-j", type=int, default=2)
    parser.add_argument("--engines", default="process,ray", help="comma-separated: serial, process, ray")
    parser.add_argument(
        "--data", type=Path, help="where the generated scenarios are kept (default: temporary)"
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    print(f"load: {load()} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data = args.data or root / "raw"
        generate(data, args.scenarios)
        generate(root / "base", args.base)  # the first scenarios of the same seed
        rows, first = [], None
        for engine in args.engines.split(","):
            workers = 1 if engine == "serial" else args.workers
            small = run_engine(engine, workers, root / "base", root / f"base-{engine}")
            big = run_engine(engine, workers, data, root / f"ws-{engine}")
            rows.append(report(engine, workers, args.scenarios, args.base, big, small))
            files = outputs(root / f"ws-{engine}")
            if first is not None and files != first:
                sys.exit(f"{engine}: outputs differ from {rows[0]['engine']}'s")
            first = first or files
        if len(rows) > 1:
            print(
                f"outputs byte-identical across {', '.join(r['engine'] for r in rows)} ({len(first or {})} files)"
            )
    print(f"load: {load()}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
