"""CPU time of a training step under each protocol's backward pass, interleaved in one process.

    .venv/bin/python benchmarks/bench_fast_backward.py WS/graphs --seq 15 --every 10

``--protocol paper`` backpropagates as autograd does; ``fast`` through cheaper kernels
(sgpred.training.protocols.configure_backward): the recurrent LSTM through truncated_packed_lstm (the
input projection inside, summed block by block) and narrow inputs' weight gradients in BLAS's faster
order (sgpred.models.layers.Linear). Three variants run the same prebuilt batches (the real loop's
sampler, batch size and train_step) one after another, ``--reps`` rounds, one thread: paper, fast with
the LSTM kernel only, fast. Reported: CPU ms per step (process time) and each variant's ratio to paper
per round, median over the rounds (the machine's drift cancels in a round).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from sgpred.models import build_model, model_config
from sgpred.models.layers import Linear
from sgpred.scene.reader import open_graphs, select_dataset
from sgpred.training.config import auto_batch_chunk, auto_batch_size
from sgpred.training.data import load_flat, make_samples, resolve_target
from sgpred.training.loop import set_determinism, train_step
from sgpred.training.sampler import EpochSampler
from sgpred.training.splits import make_split


def set_variant(model: torch.nn.Module, window: int | None, skinny: bool) -> None:
    for module in model.modules():
        if isinstance(module, Linear):
            module.fast_backward = skinny
        if hasattr(module, "backprop_window"):
            module.backprop_window = window


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("graphs", type=Path)
    ap.add_argument("--dataset")
    ap.add_argument("--seq", type=int, default=15, help="scenes per sample (1: Single Step)")
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--batches", type=int, default=30)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    set_determinism(0, torch.device("cpu"), 1)
    folder = select_dataset(open_graphs(args.graphs), args.dataset)
    flat = load_flat(folder, make_split(folder.index, 0)["train"])
    samples = make_samples(
        flat, seq=args.seq, target=resolve_target("auto", folder.datasets), every=args.every
    )
    kind = "single" if args.seq == 1 else "recurrent"
    model = build_model(model_config(kind, flat.x.shape[1], flat.edge_attr.shape[1]))
    model.encoder.fit_normalization(flat.x, flat.edge_attr)
    opt = torch.optim.Adam(model.parameters(), lr=1e-5, fused=True)  # small steps: a steady model
    order = EpochSampler(samples, auto_batch_chunk(args.seq, 1, args.every)).epoch(
        torch.Generator().manual_seed(0)
    )
    batches = [
        samples.batch(rows) for rows in list(order.split(auto_batch_size(len(samples))))[: args.batches]
    ]
    variants = {"paper": (None, False), "fast, LSTM kernel only": (args.seq, False), "fast": (args.seq, True)}
    train_step(model, batches[0], opt, 1.0)  # warm-up: the numba kernels load
    per_step: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.reps):
        for name, (window, skinny) in variants.items():
            set_variant(model, window, skinny)
            start = time.process_time()
            for batch in batches:
                train_step(model, batch, opt, 1.0)
            per_step[name].append((time.process_time() - start) / len(batches) * 1e3)
    load = open("/proc/loadavg").read().split()[:3]
    print(
        f"{kind} seq {args.seq}: {len(batches)} batches of {len(batches[0].y)} targets, {args.reps} rounds, load {' '.join(load)}"
    )
    for name, times in per_step.items():
        ratios = [t / p for t, p in zip(times, per_step["paper"], strict=True)]
        print(
            f"  {name:24s} {statistics.median(times):7.1f} ms/step  x{statistics.median(ratios):.3f} of paper "
            f"(rounds {min(ratios):.3f}-{max(ratios):.3f})"
        )


if __name__ == "__main__":
    main()
