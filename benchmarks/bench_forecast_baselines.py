"""The forecast baselines on interaction-full's official split: the figures a forecasting model must beat.

    .venv/bin/python benchmarks/bench_forecast_baselines.py WS                       # convert + build + cases
    .venv/bin/python benchmarks/bench_forecast_baselines.py WS --graphs OTHER/graphs # reuse built graphs
    .venv/bin/python benchmarks/bench_forecast_baselines.py WS --data ../shared/data/interaction-full

WS is a workspace (made when missing): ``convert interaction`` of ``--data`` (its official validation list:
the 16 validation recordings become the test split), ``build-graphs``, ``cases`` (defaults: 10 + 30 frames,
stride 10), each skipped while up to date; ``--graphs`` takes graphs built elsewhere instead (the cases
are then written to WS/cases). Then ``eval --report forecast-json`` scores constant velocity, constant
velocity along the lane and constant acceleration on the test split's cases. Printed: the cases per
split, each baseline's minADE / minFDE / MR at K = 6 and K = 1 with minFDE's 95 % scene-bootstrap
interval, the stage times, and the load before and after (2 shared cores: times
grow with the load, the metrics do not).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from timing import load

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "interaction-full"


def timed(label: str, fn, *args, **kwargs):
    start = time.perf_counter()
    result = fn(*args, **kwargs)
    print(f"{label}: {result.status}, {time.perf_counter() - start:.1f} s")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("workspace", type=Path)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--graphs", type=Path, default=None, help="graphs built elsewhere (read only)")
    parser.add_argument("--bootstrap", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    from sgpred import api

    ws = args.workspace
    print(f"load before: {load()}")
    if args.graphs is None:
        # as examples/beyond_the_paper.sh: the maps and the official validation list are found in --data
        timed("convert", api.convert, "interaction", args.data, workspace=ws, workers=args.workers)
        timed("build-graphs", api.build_graphs, workspace=ws, workers=args.workers)
    cases = timed("cases", api.build_cases, workspace=ws, graphs=args.graphs, workers=args.workers)
    c = cases.counts
    print(f"cases: {c['cases']:,} (train {c['cases_train']:,} / val {c['cases_val']:,} / test {c['cases_test']:,})"
          f" in {c['scenes']} scenes; {c['cases_without_lanes']:,} without a lane")  # fmt: skip
    start = time.perf_counter()
    result = api.evaluate(workspace=ws, graphs=args.graphs, report="forecast-json", bootstrap=args.bootstrap)
    print(
        f"eval --report forecast: {time.perf_counter() - start:.1f} s ({result.counts['cases']:,} test cases)"
    )
    print(f"{'baseline':34} {'K':>2} {'minADE':>7} {'minFDE':>7} {'MR':>6}  minFDE 95% CI")
    for row in (r for r in result.info["rows"] if r["location"] == "all"):
        for k in (6, 1):
            ci = row.get(f"minFDE_{k}_ci") or [float("nan")] * 2
            print(f"{row['model']:34} {k:>2} {row[f'minADE_{k}']:7.3f} {row[f'minFDE_{k}']:7.3f} "
                  f"{row[f'MR_{k}']:6.3f}  [{ci[0]:.3f}, {ci[1]:.3f}]")  # fmt: skip
    print(f"load after: {load()}")


if __name__ == "__main__":
    main()
