"""eval of a sweep: its runs in one pass (the samples and batches made once, every model on each batch)
against each run predicted on its own (eval before the one pass).

    .venv/bin/python benchmarks/bench_sweep_eval.py --runs WS/runs [NAME ...] [--rounds 5]

Both in this process, alternated round by round (one pass, per run, per run, one pass, ...), so that
both see the same load: ``sgpred.evaluation.evaluate.evaluate`` of the named runs (default: every run
of the folder) without the cache, once as eval does it and once with ``predict_run`` wrapped, which
turns the one pass off (eval groups runs only for ``predict_run`` itself). Per mode the median over the
rounds of the wall and CPU seconds of the whole evaluate call (reading the split, the baselines fit on
the runs' split, the predictions, the report rows) and of the predictions alone (the runs' ``seconds``:
samples, batches and models). Checks that both give every run the same table. The 1-minute load
average is printed with each round (the machine is shared: quote it).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import pandas as pd

from sgpred.evaluation.evaluate import evaluate
from sgpred.training.predict import predict_run


def per_run(run_dir, **kwargs):
    """predict_run, not recognised as eval's own predictor: every run predicted on its own."""
    return predict_run(run_dir, **kwargs)


def timed(
    runs: Path, names: list[str], predict, split: str
) -> tuple[dict[str, float], dict[str, pd.DataFrame]]:
    load = os.getloadavg()[0]
    wall, cpu = time.perf_counter(), time.process_time()
    ev = evaluate(runs, names, predict=predict, split=split)
    figures = {
        "wall_s": time.perf_counter() - wall,
        "cpu_s": time.process_time() - cpu,
        "predict_s": sum(r.seconds for r in ev.models),
        "load": load,
    }
    return figures, {r.run: r.preds for r in ev.models}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("names", nargs="*")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--split", default="test", help="the split scored (train: a larger one)")
    args = parser.parse_args()
    modes = {"one pass (eval today)": None, "each run on its own (before)": per_run}
    figures: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    tables: dict[str, dict[str, pd.DataFrame]] = {}
    for round_ in range(args.rounds):
        for mode in list(modes) if round_ % 2 == 0 else list(modes)[::-1]:
            got, tables[mode] = timed(args.runs, args.names, modes[mode], args.split)
            figures[mode].append(got)
            print(f"round {round_ + 1} {mode}: {got}", flush=True)
    first, second = tables.values()
    same = first.keys() == second.keys() and all(first[k].equals(second[k]) for k in first)
    nodes = len(next(iter(first.values())))
    print(
        f"\n{len(first)} runs ({', '.join(first)}), {args.split} split ({nodes:,} nodes), {args.rounds} rounds"
    )
    print("| mode | evaluate wall | evaluate CPU | predictions (s) | load per round |")
    print("|---|---:|---:|---:|---|")
    for mode, rows in figures.items():
        med = {k: statistics.median(r[k] for r in rows) for k in ("wall_s", "cpu_s", "predict_s")}
        loads = " ".join(f"{r['load']:.1f}" for r in rows)
        print(f"| {mode} | {med['wall_s']:.2f} s | {med['cpu_s']:.2f} s | {med['predict_s']:.2f} | {loads} |")
    print(f"every run's table identical in both modes: {same}")


if __name__ == "__main__":
    main()
