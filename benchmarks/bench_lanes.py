"""Lane graphs and matching: map load time (lanelet2 vs cache), matching time per frame against the number
of participants, and lane inference time on a synthetic PandaSet sequence.

    .venv/bin/python benchmarks/bench_lanes.py [--maps ../shared/data/interaction/maps]

Prints one table; single process, one core.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from timing import best_of


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--maps",
        type=Path,
        default=Path(__file__).resolve().parents[1].parent / "shared/data/interaction/maps",
    )
    args = ap.parse_args()

    from sgpred.lanes.lanelet2_map import load_lanelet2_map
    from sgpred.scene.matching import MatchIndex

    maps = sorted(args.maps.glob("*.osm"))
    if maps:
        with tempfile.TemporaryDirectory() as cache:
            cold = [best_of(lambda m=m: load_lanelet2_map(m), 1) for m in maps]
            for m in maps:
                load_lanelet2_map(m, Path(cache))
            warm = [best_of(lambda m=m: load_lanelet2_map(m, Path(cache)), 3) for m in maps]
        print(f"maps: {len(maps)}; build from lanelet2 mean {1e3 * np.mean(cold):.1f} ms (max {1e3 * max(cold):.1f}); "
              f"from cache mean {1e3 * np.mean(warm):.1f} ms")  # fmt: skip
        lanes = load_lanelet2_map(next(m for m in maps if "Roundabout_FT" in m.name))
    else:
        from sgpred.synth.interaction_map import write_map

        tmp = Path(tempfile.mkdtemp())
        lanes = load_lanelet2_map(write_map(tmp / "syn.osm").path)
        print("real maps not found: matching on the synthetic map")

    index = MatchIndex(lanes)
    rng = np.random.default_rng(0)
    pts, _, lane_of, _ = lanes.segments()
    print(f"\nmatching on {Path(lanes.source).name}: {lanes.num_lanes} lanes, {len(pts)} segments")
    print(f"{'participants':>12} {'per frame (ms)':>15} {'per participant (us)':>21}")
    for n in (5, 20, 50, 100, 200):
        pick = rng.integers(0, len(pts), n)
        xy = pts[pick] + rng.normal(0, 0.8, (n, 2))
        a, b, _, _ = lanes.segments()
        d = (b - a)[pick]
        heading = np.arctan2(d[:, 1], d[:, 0]) + rng.normal(0, 0.1, n)
        t = best_of(lambda xy=xy, heading=heading: index.match(xy, heading), 20)
        print(f"{n:>12} {1e3 * t:>15.3f} {1e6 * t / n:>21.1f}")
    n = 30_000
    pick = rng.integers(0, len(pts), n)
    xy = pts[pick] + rng.normal(0, 0.8, (n, 2))
    t = best_of(lambda: index.match(xy, rng.uniform(-np.pi, np.pi, n)), 3)
    print(f"whole scene at once ({n} rows): {t:.3f} s, {n / t:,.0f} rows/s")

    from sgpred.datasets.pandaset import ConvertOptions, convert_sequence
    from sgpred.lanes.inferred import infer_lanes
    from sgpred.synth.pandaset import generate_pandaset

    with tempfile.TemporaryDirectory() as tmp:
        generate_pandaset(tmp, seed=0)
        tracks, _ = convert_sequence(Path(tmp) / "001", ConvertOptions())
    t = best_of(lambda: infer_lanes(tracks), 3)
    graph = infer_lanes(tracks)
    print(f"\ninfer_lanes on a synthetic PandaSet sequence ({tracks.track_id.nunique()} tracks, {len(tracks)} rows): "
          f"{1e3 * t:.0f} ms, {graph.num_lanes} lanes")  # fmt: skip


if __name__ == "__main__":
    main()
