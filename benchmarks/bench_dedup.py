"""Dedup throughput (objects per second) on synthetic PandaSet sequences, beside a naive all-pairs IoU loop.

Two cases: PandaSet density (about 24 boxes a frame reach dedup) and a stress case (about 200 a frame).
For each, in the same run:

- ``sgpred``: ``dedup_arrays`` on the whole 80-frame scene (geometry, STRtree, IoU, components, maximum
  independent sets, id switches, sibling agreement), best of ``--repeat``;
- ``sgpred+io``: ``dedup_job``, i.e. the same plus reading and writing the scene's Parquet file;
- ``naive``: for every frame, a Python double loop over all pairs computing the IoU of two shapely
  polygons (the stress case loops over the first ``--naive-frames`` frames only; objects/s is per
  object actually processed). It must find the same conflicting pairs; the script checks that.

Run: ``.venv/bin/python benchmarks/bench_dedup.py`` (about a minute on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely
from timing import best_of

from sgpred import dedup as dd
from sgpred.datasets import pandaset as ps
from sgpred.synth.pandaset import SynthConfig, simulate_pandaset, write_sequence
from sgpred.tracks import to_table, write_scene


def naive_pairs(c: dict, frames: np.ndarray, iou_min: float) -> set[tuple[int, int]]:
    """All-pairs IoU per frame with scalar shapely calls: the baseline."""
    polys = shapely.polygons(dd.box_corners(c["x"], c["y"], c["heading"], c["length"], c["width"]))
    found = set()
    for f in frames:
        rows = np.flatnonzero(c["frame"] == f).tolist()
        for a_i, a in enumerate(rows):
            pa = polys[a]
            for b in rows[a_i + 1 :]:
                pb = polys[b]
                inter = pa.intersection(pb).area
                if inter > 0 and inter / (pa.area + pb.area - inter) >= iou_min:
                    found.add((a, b))
    return found


def run_case(name: str, cfg: SynthConfig, tmp: Path, repeat: int, naive_frames: int | None) -> dict:
    seq_dir = write_sequence(simulate_pandaset(cfg), tmp / name)
    df, _ = ps.convert_sequence(seq_dir, ps.ConvertOptions(max_range=math.inf, keep_static=True))
    table = to_table(df)
    scene_path = write_scene(table, tmp / f"{name}-tracks")
    c = dd.table_columns(table)
    n, n_frames = len(df), int(df["frame"].nunique())
    opts = dd.DedupOptions()

    keep, stats = dd.dedup_arrays(c, opts)
    t_core = best_of(lambda: dd.dedup_arrays(c, opts), repeat)
    corners = dd.box_corners(c["x"], c["y"], c["heading"], c["length"], c["width"])
    t_pairs = best_of(lambda: dd.conflict_pairs(corners, c["frame"], opts.iou), repeat)
    job = dd.Job(str(scene_path), "pandaset", "pandaset_001", str(tmp / f"{name}-out"), opts)
    t_io = best_of(lambda: dd.dedup_job(job), repeat)

    frames = np.unique(c["frame"])[: naive_frames or None]
    sel = np.isin(c["frame"], frames)
    t0 = time.perf_counter()
    naive = naive_pairs(c, frames, opts.iou)
    t_naive = time.perf_counter() - t0
    i, j, _ = dd.conflict_pairs(corners, c["frame"], opts.iou)
    fast = {(int(a), int(b)) for a, b in zip(i, j, strict=True) if sel[a]}
    assert fast == naive, "vectorised and naive conflicts differ"
    n_naive = int(sel.sum())
    return {
        "case": name,
        "frames": n_frames,
        "objects": n,
        "objects_per_frame": round(n / n_frames, 1),
        "conflicts": stats.conflicts,
        "removed": stats.removed,
        "sgpred_objects_per_s": round(n / t_core),
        "sgpred_pairs_only_objects_per_s": round(n / t_pairs),
        "sgpred_with_io_objects_per_s": round(n / t_io),
        "naive_frames": len(frames),
        "naive_objects_per_s": round(n_naive / t_naive),
        "speedup_vs_naive": round((n / t_core) / (n_naive / t_naive), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--naive-frames", type=int, default=10, help="frames the naive loop runs in the stress case"
    )
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    cases = [
        ("pandaset-density", SynthConfig(seed=0, density=0.72), None),
        ("stress-200", SynthConfig(seed=0, n_objects=225), args.naive_frames),
    ]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, cfg, naive_frames in cases:
            results.append(run_case(name, cfg, Path(tmp), args.repeat, naive_frames))
    print(f"shapely {shapely.__version__}")
    keys = list(results[0])
    print("\t".join(keys))
    for r in results:
        print("\t".join(str(r[k]) for k in keys))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
