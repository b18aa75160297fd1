"""Score a trained forecast run on the cases of another workspace (data it never saw), beside the baselines.

    .venv/bin/python examples/forecast_other_data.py RUN WS [--split all]

RUN is a forecast run folder (``sgpred train --model forecast``); WS a workspace whose graphs were built
with the same node and edge features (its cases are cut with the defaults when it has none). Used for
the real Argoverse 2 scenario: one scenario cannot be split into train / val / test, so the model is
trained on generated Argoverse 2-format scenarios and scored on the real one's focal case
(examples/forecast_results.md). Prints minADE / minFDE / MR at K = 6 and 1 (Argoverse 2: MR@2m and
brier-minFDE too) for the run and each forecast baseline over the split's cases (default: all of them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

COLUMNS = ("minADE_6", "minFDE_6", "MR_6", "minADE_1", "minFDE_1", "MR_6@2m", "brier-minFDE_6")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("workspace", type=Path)
    parser.add_argument("--split", default="all", choices=("all", "train", "val", "test"))
    args = parser.parse_args()

    import numpy as np

    from sgpred import api
    from sgpred.forecast.baselines import BASELINES, baseline
    from sgpred.forecast.cases import open_cases
    from sgpred.forecast.metrics import case_metrics
    from sgpred.forecast.predict import load_forecaster

    if not (args.workspace / "cases" / "manifest.json").exists():
        api.build_cases(workspace=args.workspace)
    cases = open_cases(args.workspace / "cases")
    scenes = cases.scenes if args.split == "all" else cases.split_scenes(args.split)
    shards = [cases.shard(s) for s in scenes]
    predictors = {args.run.name: load_forecaster(args.run, graphs=args.workspace / "graphs")}
    predictors.update({name: baseline(name) for name in BASELINES})
    print(f"{sum(len(s.frame) for s in shards)} cases in {len(shards)} scene(s) of {args.workspace}")
    print(f"{'predictor':<24}" + "".join(f"{c:>16}" for c in COLUMNS))
    for name, predictor in predictors.items():
        per_case: dict[str, list[np.ndarray]] = {}
        for shard in shards:
            av2 = shard.dataset == "argoverse2"
            metrics = case_metrics(predictor.predict(shard), shard.future.numpy(), shard.future_mask.numpy(),
                                   shard.speed.numpy(), period_s=shard.period_s, argoverse2=av2)  # fmt: skip
            for key, values in metrics.items():
                per_case.setdefault(key, []).append(values)
        means = {k: float(np.concatenate(v).mean()) for k, v in per_case.items()}
        print(f"{name:<24}" + "".join(f"{means[c]:>16.3f}" if c in means else f"{'-':>16}" for c in COLUMNS))


if __name__ == "__main__":
    main()
