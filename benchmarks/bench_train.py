"""Training and evaluation throughput of the paper's models (graphs per second), and the loading share.

    .venv/bin/python benchmarks/bench_train.py                      # synthetic INTERACTION-sized graphs
    .venv/bin/python benchmarks/bench_train.py --graphs WS/graphs   # a real graphs folder (build-graphs)

For each model (single, recurrent15) and batch size (1 and the default), and each ``--batch-chunks``
value (the sampler's chunk of consecutive target frames; batch size 1 always shuffles plainly), it
trains for ``--seconds`` with the real loop's steps (sampler order, batching, forward, L1, backward,
clip, Adam), and reports:
training graphs/s (a recurrent sample of T frames counts T graphs), the share of the time spent
assembling batches from the precollated tensors ("loading"), and the time of one full epoch (measured
at the default batch size; extrapolated from the rate at batch size 1, marked ``~``). Evaluation graphs/s
is measured over the validation split with the evaluation batch size. Each point runs on sgpred train's
default thread count for its batch size (one thread at batch size 1) unless ``--threads`` is given.
The points run one after another: for the ratio of two of them on a machine whose speed drifts, see
bench_ratio.py.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from sgpred.models import build_model, model_config
from sgpred.scene.reader import open_graphs, select_dataset
from sgpred.training.config import auto_batch_chunk, auto_batch_size
from sgpred.training.data import load_flat, make_samples, resolve_target
from sgpred.training.devices import auto_threads
from sgpred.training.loop import evaluate, set_determinism, train_step
from sgpred.training.sampler import EpochSampler
from sgpred.training.splits import make_split


def synthetic_graphs(root: Path, scenes: int, frames: int) -> Path:
    from sgpred.synth.graphs import make_graphs_folder

    # spawn_every=22 gives about 7-8 participants per frame, as the INTERACTION recordings here
    return make_graphs_folder(root, scenes=scenes, frames=frames, seed=0, spawn_every=22)


def _warm_up(samples, model) -> None:
    """One untimed forward and backward pass: the first one in a process imports numba and loads the
    compiled aggregation loops (about half a second, once per training run), which would otherwise
    weigh on a one-epoch measurement."""
    batch = samples.batch(torch.arange(min(len(samples), 2)))
    model(batch).sum().backward()
    model.zero_grad(set_to_none=True)


def train_rate(
    samples, model_kind: str, seq: int, batch: int, chunk: int, seconds: float, full_epoch: bool
) -> dict:
    torch.manual_seed(0)
    flat = samples.flat
    model = build_model(model_config(model_kind, flat.x.shape[1], flat.edge_attr.shape[1]))
    model.encoder.fit_normalization(flat.x, flat.edge_attr)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)
    perm = EpochSampler(samples, chunk).epoch(torch.Generator().manual_seed(0))
    _warm_up(samples, model)
    load = total = 0.0
    done = 0
    t0 = time.perf_counter()
    for rows in perm.split(batch):
        a = time.perf_counter()
        b = samples.batch(rows)
        load += time.perf_counter() - a
        train_step(model, b, opt, 1.0)
        done += len(rows)
        total = time.perf_counter() - t0
        if not full_epoch and total > seconds:
            break
    graphs = done * seq
    epoch_s = total if done == len(samples) else total * len(samples) / done
    return {
        "model": model_kind if model_kind == "single" else f"recurrent{seq}",
        "batch_size": batch,
        "batch_chunk": chunk,
        "graphs_per_s": graphs / total,
        "load_share": load / total,
        "epoch_s": epoch_s,
        "epoch_measured": done == len(samples),
        "samples": len(samples),
        "_model": model,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--graphs", type=Path, help="graphs folder (default: synthetic, INTERACTION-sized)")
    ap.add_argument("--dataset", help="dataset inside the graphs folder (when several)")
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--seconds", type=float, default=20.0, help="measuring time per batch-size-1 point")
    ap.add_argument("--batch-sizes", default="1,auto", help="comma-separated; auto = sgpred train's default")
    ap.add_argument("--models", default="single,recurrent15")
    ap.add_argument(
        "--batch-chunks",
        default="auto",
        help="comma-separated chunk sizes of consecutive targets (sgpred train --batch-chunk); auto = its default",
    )
    ap.add_argument(
        "--every", type=int, default=1, help="keep every K-th target frame (sgpred train --every)"
    )
    ap.add_argument("--threads", type=int, default=0, help="CPU threads (0 = sgpred train's default)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    set_determinism(0, torch.device("cpu"), args.threads or auto_threads())  # as sgpred train

    tmp = None
    if args.graphs is None:
        tmp = tempfile.TemporaryDirectory(prefix="sgpred-bench-")
        t = time.perf_counter()
        args.graphs = synthetic_graphs(Path(tmp.name) / "graphs", args.scenes, args.frames)
        print(
            f"synthetic graphs: {args.scenes} scenes x {args.frames} frames in {time.perf_counter() - t:.1f}s"
        )
    folder = select_dataset(open_graphs(args.graphs), args.dataset)
    split = make_split(folder.index, 0)
    target = resolve_target("auto", folder.datasets)
    t = time.perf_counter()
    train_flat = load_flat(folder, split["train"])
    val_flat = load_flat(folder, split["val"])
    load_s = time.perf_counter() - t
    n_graphs = train_flat.num_graphs
    print(
        f"graphs: {folder.root} ({', '.join(folder.datasets)}); train {n_graphs} graphs, "
        f"{len(train_flat.x)} nodes, {train_flat.edge_index.shape[1]} edges "
        f"({len(train_flat.x) / n_graphs:.1f} nodes, {train_flat.edge_index.shape[1] / n_graphs:.1f} edges per graph); "
        f"shards loaded and precollated in {load_s:.2f}s"
    )
    results = []
    for spec in args.models.split(","):
        kind, seq = ("single", 1) if spec == "single" else ("recurrent", int(spec.removeprefix("recurrent")))
        samples = make_samples(train_flat, seq=seq, target=target, every=args.every)
        val = make_samples(val_flat, seq=seq, target=target)
        base = None
        sizes = [
            auto_batch_size(len(samples)) if b == "auto" else int(b) for b in args.batch_sizes.split(",")
        ]
        chunks = [
            auto_batch_chunk(seq, 1, args.every) if c == "auto" else int(c)
            for c in args.batch_chunks.split(",")
        ]
        chunks = list(dict.fromkeys(chunks))  # "1,auto" is one point where auto is 1
        for bs, chunk in [(s, c) for s in sizes for c in (chunks if s > 1 else [1])]:
            threads = args.threads or auto_threads(bs)  # as sgpred train
            torch.set_num_threads(threads)
            r = train_rate(samples, kind, seq, bs, chunk, args.seconds, full_epoch=bs != 1)
            r["threads"] = threads
            model = r.pop("_model")
            t = time.perf_counter()
            evaluate(model, val, 1024)
            r["eval_graphs_per_s"] = len(val) * seq / (time.perf_counter() - t)
            base = base or r["graphs_per_s"]
            r["speedup_vs_bs1"] = r["graphs_per_s"] / base
            results.append(r)
            print(
                f"{r['model']:>12} batch {bs:>4} chunk {chunk:>3} threads {threads}: train {r['graphs_per_s']:8.0f} graphs/s "
                f"(x{r['speedup_vs_bs1']:.1f} vs batch 1), loading {100 * r['load_share']:4.1f}% of the time, "
                f"epoch {'' if r['epoch_measured'] else '~'}{r['epoch_s']:.1f}s ({r['samples']} samples), "
                f"eval {r['eval_graphs_per_s']:8.0f} graphs/s",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
