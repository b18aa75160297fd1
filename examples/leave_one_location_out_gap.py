"""What a location costs when it is never seen: Single Step trained with it against trained without it,
on the same nodes (that location's official validation recordings), with a paired scene bootstrap.

    python examples/leave_one_location_out_gap.py WS WS-lolo [--seeds 0,1] [--out gap.md]

WS: a workspace of all the locations whose ``single-seed<k>`` runs were trained on the official split
(``examples/beyond_the_paper.sh`` or ``examples/reproduce_table1.sh``); WS-lolo: what
``examples/leave_one_location_out.sh`` made (``train-without-<X>/runs/single-seed<k>``, ``loc-<X>/graphs``).
Both trained with the same options (epochs, every), so that the location is the only difference.

Per held-out location X: the runs of WS predict their test split, kept to X's recordings; the runs
trained without X predict the same recordings from ``loc-X/graphs``; the nodes are matched by (scene,
frame, track). The table gives both L1 (mean ± std over the seeds), their difference with its paired 95%
interval (the same scene draws for both, ``sgpred.evaluation.uncertainty.difference_interval``) and
Zero's L1 on those nodes. Prints Markdown.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from sgpred.errors import SgpredError
from sgpred.evaluation.uncertainty import difference_interval
from sgpred.training.predict import predict_run

LOCATIONS = {"FT": "DR_USA_Roundabout_FT", "MA": "DR_USA_Intersection_MA", "EP0": "DR_USA_Intersection_EP0"}
NODE = ["dataset", "scene", "frame", "track_id"]


def with_location(ws: Path, seed: int, location: str) -> pd.DataFrame:
    """The all-locations run's test predictions on ``location``'s recordings, in node order."""
    preds = predict_run(ws / "runs" / f"single-seed{seed}", split="test")
    return preds[preds.scene.str.startswith(location)].sort_values(NODE, ignore_index=True)


def without_location(lolo: Path, short: str, seed: int, scenes: list[str]) -> pd.DataFrame:
    """The run trained without the location, on ``scenes`` of its graphs, in node order."""
    run = lolo / f"train-without-{short}" / "runs" / f"single-seed{seed}"
    preds = predict_run(run, lolo / f"loc-{short}" / "graphs", split="test", scenes=scenes)
    return preds.sort_values(NODE, ignore_index=True)


def l1(preds: pd.DataFrame) -> float:
    return float(np.mean(np.abs(preds["pred"] - preds["label"])))


def row(ws: Path, lolo: Path, short: str, seeds: list[int]) -> str:
    inside = [with_location(ws, s, LOCATIONS[short]) for s in seeds]
    scenes = sorted(inside[0].scene.unique())
    outside = [without_location(lolo, short, s, scenes) for s in seeds]
    for table in [*inside[1:], *outside]:  # the same nodes and labels, or the comparison means nothing
        if not table[NODE].equals(inside[0][NODE]) or not np.array_equal(table.label, inside[0].label):
            sys.exit(f"error: {short}: the two workspaces' nodes differ; were they built alike?")
    a, b = [l1(t) for t in inside], [l1(t) for t in outside]
    gap = difference_interval(outside, inside)
    sd = (lambda xs: f" ± {np.std(xs, ddof=1):.3f}") if len(seeds) > 1 else (lambda xs: "")
    return (
        f"| {short} | {len(scenes)} | {len(inside[0]):,} | {np.mean(a):.3f}{sd(a)} | {np.mean(b):.3f}{sd(b)} | "
        f"{gap.point:+.3f} [{gap.lo:+.3f}, {gap.hi:+.3f}] | {np.mean(np.abs(inside[0].label)):.3f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workspace", type=Path)
    ap.add_argument("lolo", type=Path)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--locations", default=",".join(LOCATIONS))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    try:
        body = [row(args.workspace, args.lolo, short, seeds) for short in args.locations.split(",")]
    except SgpredError as exc:  # a missing or unfinished run, other graphs: one line, as sgpred says it
        sys.exit(f"error: {exc}")
    lines = [
        "| held out | its test recordings | nodes | trained with it: L1 | trained without it: L1 "
        "| difference [paired 95% CI] | Zero L1 |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *body,
    ]
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
