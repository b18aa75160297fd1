"""Prediction throughput of a trained forecast run: cases per second of ``load_forecaster(run).predict``.

    .venv/bin/python benchmarks/bench_forecast_predict.py WS/runs/forecast [--split test] [--threads 1]
                                                          [--repeat 3]

Reads the run's workspace cases (WS/cases, the cases beside the run's graphs), predicts every case of
the split scene by scene (one ``predict`` per scene, as ``eval --report forecast`` does), and prints the
cases, the seconds and cases/s per repeat, split into graph loading (the scene's shard) and the model,
with the load average before and after (2 shared cores: times grow with the load). The first repeat
includes the one-time warm-up of the compiled aggregation; the best of the others is the figure.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--split", default="test")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import torch

    from sgpred.forecast.cases import open_cases
    from sgpred.forecast.predict import load_forecaster

    torch.set_num_threads(args.threads)
    print(f"load before: {load()}")
    predictor = load_forecaster(args.run)
    cases = open_cases(predictor.graphs.root.parent / "cases")
    shards = [cases.shard(scene) for scene in cases.split_scenes(args.split)]
    total = sum(len(s.frame) for s in shards)
    for rep in range(args.repeat):
        graphs_s = model_s = 0.0
        for shard in shards:
            t0 = time.perf_counter()
            predictor.scene_graphs(shard.scene, reload=True)  # every repeat reads the graphs again
            t1 = time.perf_counter()
            predictor.predict(shard)
            graphs_s, model_s = graphs_s + t1 - t0, model_s + time.perf_counter() - t1
        wall = graphs_s + model_s
        print(f"repeat {rep + 1}: {total} cases ({len(shards)} scenes) in {wall:.2f} s = {total / wall:,.0f} "
              f"cases/s (graphs {graphs_s:.2f} s, model {model_s:.2f} s = {total / model_s:,.0f} cases/s)")  # fmt: skip
    print(f"load after: {load()}  threads {args.threads}")


if __name__ == "__main__":
    main()
