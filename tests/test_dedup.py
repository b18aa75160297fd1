"""Dedup: box geometry, IoU conflicts, exact maximum independent set, tie-breaks, id switches, round trips."""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
import pytest
import shapely

from sgpred import dedup as dd
from sgpred.datasets import pandaset as ps
from sgpred.synth.pandaset import SynthConfig, simulate_pandaset, write_sequence
from sgpred.tracks import to_table


def cols(rows):
    """Columns for dedup_arrays from (track_id, frame, x, y, heading, length, width[, sensor, is_ego])."""
    out = {
        k: [] for k in ("track_id", "frame", "x", "y", "heading", "length", "width", "sensor_id", "is_ego")
    }
    for r in rows:
        r = (*r, *(-1, False)[len(r) - 7 :])  # defaults: sensor_id -1, not the ego
        for k, v in zip(out, r, strict=True):
            out[k].append(v)
    c = {k: np.asarray(v) for k, v in out.items()}
    c["track_id"] = c["track_id"].astype(object)
    c["sensor_id"] = c["sensor_id"].astype(float)
    for k in ("x", "y", "heading", "length", "width"):
        c[k] = c[k].astype(float)
    return c


def test_box_corners_area_and_orientation():
    poly = shapely.polygons(dd.box_corners([1.0], [2.0], [math.pi / 2], [4.0], [2.0]))[0]
    assert shapely.area(poly) == pytest.approx(8.0)
    minx, miny, maxx, maxy = poly.bounds
    assert (maxx - minx, maxy - miny) == pytest.approx((2.0, 4.0))  # length along +y at heading pi/2
    assert poly.centroid.x == pytest.approx(1.0) and poly.centroid.y == pytest.approx(2.0)


def test_conflict_pairs_iou_and_frames():
    corners = dd.box_corners([0, 0, 2, 0], [0, 0, 0, 0], [0, 0, 0, 0], [4, 4, 4, 4], [2, 2, 2, 2])
    frame = np.array([0, 0, 0, 1])
    i, j, iou = dd.conflict_pairs(corners, frame, 0.2)
    got = {(int(a), int(b)): float(v) for a, b, v in zip(i, j, iou, strict=True)}
    assert got == pytest.approx({(0, 1): 1.0, (0, 2): 1 / 3, (1, 2): 1 / 3})  # row 3 is another frame
    i, _, _ = dd.conflict_pairs(corners, frame, 0.5)
    assert len(i) == 1


def _brute_force(nodes, edges, rank):
    es = {frozenset(e) for e in edges}
    best = None
    for k in range(len(nodes), -1, -1):
        for s in itertools.combinations(nodes, k):
            if all(frozenset(p) not in es for p in itertools.combinations(s, 2)):
                key = sorted(rank[v] for v in s)
                if best is None or key < best[1]:
                    best = (set(s), key)
        if best is not None:
            return best[0]
    return set()


def test_maximum_not_maximal_where_greedy_fails():
    # Path a - b - c with b the best-ranked: greedy by rank keeps {b} (1 box); the maximum keeps {a, c}.
    nodes, edges, rank = [0, 1, 2], [(0, 1), (1, 2)], {0: 1, 1: 0, 2: 2}
    chosen, exact = dd.max_independent_set(nodes, edges, rank)
    assert exact and chosen == {0, 2}
    # Star: centre best-ranked, 4 leaves.
    chosen, _ = dd.max_independent_set(
        list(range(5)), [(0, k) for k in range(1, 5)], {k: k for k in range(5)}
    )
    assert chosen == {1, 2, 3, 4}


def test_exact_against_brute_force_with_tie_breaks():
    rnd = random.Random(0)
    for _ in range(60):
        k = rnd.randint(2, 9)
        nodes = list(range(k))
        edges = [e for e in itertools.combinations(nodes, 2) if rnd.random() < 0.35]
        rank = dict(zip(nodes, rnd.sample(range(100), k), strict=True))
        chosen, exact = dd.max_independent_set(nodes, edges, rank)
        assert exact and chosen == _brute_force(nodes, edges, rank)


def test_greedy_fallback_above_the_limit():
    nodes = list(range(12))
    edges = [(i, i + 1) for i in range(11)]  # a path: the maximum has 6 nodes
    chosen, exact = dd.max_independent_set(nodes, edges, {v: v for v in nodes}, exact_max_nodes=5)
    assert not exact
    assert all(not ({a, b} <= chosen) for a, b in edges)  # independent
    assert all(v in chosen or any({v, u} in map(set, edges) for u in chosen) for v in nodes)  # maximal
    keep, stats = dd.dedup_arrays(
        cols([(f"t{i:02d}", 0, 3.0 * i, 0.0, 0.0, 4.5, 2.0) for i in range(12)]),
        dd.DedupOptions(iou=0.1, exact_max_nodes=5),
    )
    assert stats.fallback_components == 1 and stats.conflicts == 11


def test_chain_keeps_both_ends_in_a_scene():
    # a - b - c overlap in a chain (a and c do not); b lives longest, so a greedy-by-rank rule keeps only b.
    rows = [("a", 0, 0.0, 0, 0, 4.0, 2.0), ("b", 0, 2.0, 0, 0, 4.0, 2.0), ("c", 0, 4.0, 0, 0, 4.0, 2.0)]
    rows += [("b", f, 50.0, 0, 0, 4.0, 2.0) for f in range(1, 5)]
    rows += [
        ("ego", 0, 30.0, 0, 0, 5.0, 2.0, -1, True),
        ("d", 0, 31.0, 0, 0, 4.0, 2.0),
        ("e", 0, 32.0, 0, 0, 4.0, 2.0),
    ]
    c = cols(rows)
    keep, stats = dd.dedup_arrays(c, dd.DedupOptions(iou=0.2))
    assert sorted(c["track_id"][~keep]) == ["b", "d", "e"]  # the ego stays even against two boxes
    assert stats.components == 2 and stats.largest_component == 3 and stats.conflicts == 5


def test_tie_break_is_consistent_across_frames():
    rows = []
    for f in range(20):  # two equal-life duplicates of one object, slightly offset, in every frame
        rows += [("b", f, 10 + f, 0.1, 0.0, 4.5, 1.9), ("a", f, 10 + f, 0.0, 0.0, 4.5, 1.9)]
    keep, stats = dd.dedup_arrays(cols(rows), dd.DedupOptions())
    c = cols(rows)
    assert set(c["track_id"][keep]) == {"a"} and stats.removed == 20 and stats.id_switches == 0
    # A longer-living track wins over the smaller id; sensor 0 wins at equal life.
    rows2 = rows + [("b", 20, 30, 0, 0, 4.5, 1.9)]
    keep, _ = dd.dedup_arrays(cols(rows2), dd.DedupOptions())
    assert set(cols(rows2)["track_id"][keep]) == {"b"}
    rows3 = [(t, f, x, y, h, le, w, 0 if t == "b" else 1) for t, f, x, y, h, le, w in rows]
    keep, _ = dd.dedup_arrays(cols(rows3), dd.DedupOptions())
    assert set(cols(rows3)["track_id"][keep]) == {"b"}


def test_id_switch_is_measured():
    # Track a alone for frames 0-4; from frame 5 track b (which lives longer) doubles it and wins.
    rows = [("a", f, f, 0, 0, 4.5, 1.9) for f in range(10)]
    rows += [("b", f, f, 0.05, 0, 4.5, 1.9) for f in range(5, 25)]
    keep, stats = dd.dedup_arrays(cols(rows), dd.DedupOptions())
    assert stats.removed == 5 and stats.id_switches == 1


def test_ego_is_never_removed_and_boxless_rows_stay():
    rows = [("ego", 0, 0, 0, 0, 5.2, 2.0, -1, True), ("zz", 0, 0.1, 0, 0, 4.5, 1.9, 0, False)]
    rows += [("a", 0, 20, 0, 0, 4.5, 1.9, -1, False), ("b", 0, 20.2, 0, 0, 4.5, 1.9, -1, False)]
    rows += [("p", 0, 20, 0, 0, float("nan"), float("nan"), -1, False)]
    c = cols(rows)
    keep, stats = dd.dedup_arrays(c, dd.DedupOptions())
    assert dict(zip(c["track_id"], keep, strict=True)) == {
        "ego": True,
        "zz": False,
        "a": True,
        "b": False,
        "p": True,
    }
    assert stats.without_box == 1


@pytest.fixture(scope="module")
def synth_tracks(tmp_path_factory):
    root = tmp_path_factory.mktemp("ps_dedup")
    seq = simulate_pandaset(SynthConfig(seed=5))
    path = write_sequence(seq, root)
    df, _ = ps.convert_sequence(path, ps.ConvertOptions(max_range=math.inf, keep_static=True))
    return df, seq


def test_round_trip_removes_exactly_the_duplicates(synth_tracks):
    df, seq = synth_tracks
    keep, stats = dd.dedup_arrays(dd.table_columns(to_table(df)), dd.DedupOptions())
    dup_ids = set(seq.truth.loc[seq.truth["duplicate"], "uuid"])
    is_dup = df["track_id"].isin(dup_ids).to_numpy()
    assert is_dup.sum() > 100
    assert (keep == ~is_dup).all()  # every duplicate removed, nothing else
    assert stats.id_switches == 0 and stats.fallback_components == 0
    assert stats.sibling["pairs_conflicting_one_kept"] == stats.sibling["pairs"] == is_dup.sum()


def test_real_frame_agrees_with_sibling_pairs(pandaset_root):
    df, _ = ps.convert_sequence(
        pandaset_root / "001", ps.ConvertOptions(keep_static=True, max_range=math.inf)
    )
    c = dd.table_columns(to_table(df))
    keep, stats = dd.dedup_arrays(c, dd.DedupOptions())
    row = {t: i for i, t in enumerate(c["track_id"])}
    corners = dd.box_corners(c["x"], c["y"], c["heading"], c["length"], c["width"])
    pi, pj, _ = dd.conflict_pairs(corners, c["frame"], 0.2)
    overlaps = set(pi.tolist()) | set(pj.tolist())
    pairs = {
        tuple(sorted((row[t], row[s])))
        for t, s in zip(c["track_id"], c["sibling_id"], strict=True)
        if s in row
    }
    conflicting = [p for p in pairs if p in set(zip(pi.tolist(), pj.tolist(), strict=True))]
    one_kept = [p for p in conflicting if keep[p[0]] != keep[p[1]]]
    # Agreement with PandaSet's own sibling pairs (12 pairs in this frame, all overlapping): 12 / 12.
    assert len(pairs) == 12 and len(conflicting) == 12 and len(one_kept) == 12
    in_pair = {i for p in pairs for i in p}
    for i in np.flatnonzero(~keep):
        assert i in in_pair or i in overlaps  # no lone cuboid removed unless it overlaps another box
    assert set(c["sensor_id"][~keep]) == {1.0}  # ties at equal life go to the 360-degree lidar
    assert stats.sibling == {
        "pairs": 12,
        "pairs_missing_sibling": 1,
        "pairs_conflicting": 12,
        "pairs_conflicting_one_kept": 12,
        "pairs_not_conflicting": 0,
    }


def test_options_are_checked_by_key():
    from sgpred.cli import error_text
    from sgpred.errors import OptionError

    assert dd.DedupOptions(iou=1).iou == 1.0 and isinstance(dd.DedupOptions(iou=1).iou, float)
    with pytest.raises(OptionError) as err:
        dd.DedupOptions(iou=0.0)
    assert error_text(err.value) == "--iou must be in (0, 1] (got 0.0)"
    with pytest.raises(OptionError, match="at least 2") as err:
        dd.DedupOptions(exact_max_nodes=1)
    assert err.value.key == "exact_max_nodes"


def test_api_dedup_done_then_skipped(synth_tracks, tmp_path):
    from sgpred import api
    from sgpred.tracks import read_tracks, write_scene, write_scenes_table

    df, seq = synth_tracks
    src = tmp_path / "ws" / "tracks"
    write_scene(to_table(df), src)
    scene = {"dataset": df.dataset.iloc[0], "scene": df.scene.iloc[0], "location": "", "map_path": None,
             "source": "synth", "split": None, "tracks": int(df.track_id.nunique()), "rows": len(df),
             "frames": int(df.frame.nunique())}  # fmt: skip
    write_scenes_table([scene], src)
    events = []
    res = api.dedup(
        workspace=tmp_path / "ws",
        progress=lambda task, done, total, status="": events.append((task, done, total)),
    )
    assert res.status == "done" and res.stage == "dedup" and res.output == tmp_path / "ws" / "tracks-dedup"
    dup = int(df["track_id"].isin(set(seq.truth.loc[seq.truth["duplicate"], "uuid"])).sum())
    assert res.counts["removed"] == dup and res.counts["kept"] == len(df) - dup and res.counts["scenes"] == 1
    assert res.info["sibling_pairs"]["pairs_conflicting_one_kept"] == dup
    assert len(read_tracks(res.output)) == len(df) - dup and (res.output / "report.json").exists()
    assert events[-1] == ("dedup", 1, 1)
    again = api.dedup(workspace=tmp_path / "ws")
    assert again.status == "skipped" and again.counts["removed"] == dup
    assert api.dedup(workspace=tmp_path / "ws", iou=0.5).status == "done"


def test_api_dedup_refuses_outputs_it_must_not_or_cannot_write(synth_tracks, tmp_path):
    from sgpred import api
    from sgpred.errors import DataError, UsageError
    from sgpred.tracks import write_scene, write_scenes_table

    df, _ = synth_tracks
    src = tmp_path / "tracks"
    write_scene(to_table(df), src)
    scene = {"dataset": df.dataset.iloc[0], "scene": df.scene.iloc[0], "location": "", "map_path": None,
             "source": "synth", "split": None, "tracks": int(df.track_id.nunique()), "rows": len(df),
             "frames": int(df.frame.nunique())}  # fmt: skip
    write_scenes_table([scene], src)
    (tmp_path / "afile").write_text("keep")
    for out in (tmp_path / "afile", tmp_path / "afile" / "dedup"):
        with pytest.raises(DataError) as err:
            api.dedup(workspace=tmp_path / "ws", input=src, out=out)
        assert err.value.path == str(out) and "file, not a folder" in str(err.value)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match="not an sgpred stage output"):
        api.dedup(workspace=tmp_path / "ws", input=src, out=mine)
    assert (mine / "notes.txt").read_text() == "mine" and (tmp_path / "afile").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "mine", "tracks"]
