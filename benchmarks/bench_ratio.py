"""Training speed of the default batch against batch size 1, interleaved in one process.

    .venv/bin/python benchmarks/bench_ratio.py --graphs WS/graphs --model recurrent15 --rounds 6

bench_train.py measures each setting once, one after the other; on a shared machine the speed drifts
by 5-15% over minutes, which moves a ratio of two such measurements as much. Here the settings take
turns in rounds of ``--seconds`` each (batch size 1 on one and on two threads, then the default batch
with each ``--batch-chunks`` value, on sgpred train's default threads), all training the same model
with the real loop's steps, and the ratio is taken per round, so that drift cancels. Reported: the
median graphs/s of each setting, and the median (min-max) per-round ratio to batch size 1 on the
faster of its two thread counts; ``--json FILE`` keeps every round.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from sgpred.models import build_model, model_config
from sgpred.scene.reader import open_graphs, select_dataset
from sgpred.training.config import auto_batch_chunk, auto_batch_size
from sgpred.training.data import load_flat, make_samples, resolve_target
from sgpred.training.devices import auto_threads
from sgpred.training.loop import set_determinism, train_step
from sgpred.training.sampler import EpochSampler
from sgpred.training.splits import make_split


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--graphs", type=Path, required=True, help="a graphs folder (build-graphs)")
    ap.add_argument("--dataset", help="dataset inside the graphs folder (when several)")
    ap.add_argument("--model", default="recurrent15", help="single or recurrentT")
    ap.add_argument("--batch-chunks", default="auto", help="comma-separated; auto = sgpred train's default")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=4.0, help="per setting and round")
    ap.add_argument("--json", type=Path, help="also write every round's rates and ratios here")
    args = ap.parse_args()

    kind, seq = (
        ("single", 1) if args.model == "single" else ("recurrent", int(args.model[len("recurrent") :]))
    )
    folder = select_dataset(open_graphs(args.graphs), args.dataset)
    flat = load_flat(folder, make_split(folder.index, 0)["train"])
    samples = make_samples(flat, seq=seq, target=resolve_target("auto", folder.datasets))
    default_bs = auto_batch_size(len(samples))
    chunks = [auto_batch_chunk(seq) if c == "auto" else int(c) for c in args.batch_chunks.split(",")]
    settings = [(1, 1, 1), (1, 1, 2)] + [
        (default_bs, c, auto_threads(default_bs)) for c in dict.fromkeys(chunks)
    ]

    set_determinism(0, torch.device("cpu"))  # sgpred train's settings (the threads change per setting)
    model = build_model(model_config(kind, flat.x.shape[1], flat.edge_attr.shape[1]))
    model.encoder.fit_normalization(flat.x, flat.edge_attr)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)
    orders = {
        s: EpochSampler(samples, s[1]).epoch(torch.Generator().manual_seed(0)).split(s[0]) for s in settings
    }
    cursor = dict.fromkeys(settings, 0)
    rates: dict[tuple, list[float]] = {s: [] for s in settings}
    train_step(model, samples.batch(orders[settings[-1]][0]), opt, 1.0)  # numba's first call, untimed
    for _ in range(args.rounds):
        for s in settings:
            torch.set_num_threads(s[2])
            graphs, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < args.seconds:
                rows = orders[s][cursor[s] % len(orders[s])]
                cursor[s] += 1
                train_step(model, samples.batch(rows), opt, 1.0)
                graphs += len(rows) * seq
            rates[s].append(graphs / (time.perf_counter() - t0))
    base = [max(a, b) for a, b in zip(rates[settings[0]], rates[settings[1]], strict=True)]
    results = []
    for s in settings:
        ratio = [r / b for r, b in zip(rates[s], base, strict=True)]
        results.append(
            {
                "batch_size": s[0],
                "batch_chunk": s[1],
                "threads": s[2],
                "graphs_per_s": rates[s],
                "ratio": ratio,
            }
        )
        print(
            f"{args.model} batch {s[0]:>4} chunk {s[1]:>3} threads {s[2]}: "
            f"{statistics.median(rates[s]):8.0f} graphs/s (median of {args.rounds} rounds); "
            f"vs batch 1 on its faster thread count: {statistics.median(ratio):5.1f}x "
            f"({min(ratio):.1f}-{max(ratio):.1f})"
        )
    if args.json:
        args.json.write_text(json.dumps({"model": args.model, "settings": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
