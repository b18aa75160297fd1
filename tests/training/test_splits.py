"""Scene-level splits: disjoint whole scenes, seeded, official lists honoured, clear errors."""

from __future__ import annotations

import pandas as pd
import pytest

from sgpred.errors import DataError, OptionError, UsageError
from sgpred.scene.reader import parse_part
from sgpred.training.splits import make_split, parse_fractions, split_method, time_gap


def _index(sizes: dict[str, int], official: dict[str, str] | None = None) -> pd.DataFrame:
    rows = []
    for scene, n in sizes.items():
        for f in range(n):
            rows.append(
                {
                    "dataset": "d",
                    "scene": scene,
                    "frame": f,
                    "labelled": 1,
                    "split": (official or {}).get(scene),
                }
            )
    return pd.DataFrame(rows)


SIZES = {f"s{k}": n for k, n in enumerate([300, 250, 300, 180, 200, 9, 9, 9, 30, 120])}


def test_split_is_by_whole_scenes_and_deterministic():
    index = _index(SIZES)
    split = make_split(index, seed=0)
    scenes = [s for part in split.values() for s in part]
    assert sorted(scenes) == sorted(SIZES)  # every scene exactly once
    assert len(set(scenes)) == len(scenes)
    assert all(split[k] for k in ("train", "val", "test"))
    assert make_split(index, seed=0) == split
    assert any(make_split(index, seed=s) != split for s in range(1, 6))
    assert split_method(index) == "seeded"


def test_fractions_follow_graph_counts():
    index = _index(SIZES)
    split = make_split(index, seed=3, fractions=(0.6, 0.2, 0.2))
    total = sum(SIZES.values())
    train = sum(SIZES[s] for s in split["train"])
    assert train / total > 0.4


def test_official_validation_list_is_the_test_split():
    official = {s: "train" for s in SIZES} | {"s1": "val", "s4": "val"}
    index = _index(SIZES, official)
    split = make_split(index, seed=0)
    assert split["test"] == ["s1", "s4"]
    assert set(split["val"]).isdisjoint({"s1", "s4"}) and split["val"]
    assert split_method(index) == "official"
    # official train and test lists: val stays the official val, test the official test
    both = _index(SIZES, official | {"s0": "test"})
    split2 = make_split(both, seed=0)
    assert split2["test"] == ["s0"] and split2["val"] == ["s1", "s4"]


def test_all_official_train_is_a_seeded_split():
    index = _index(SIZES, {s: "train" for s in SIZES})
    assert split_method(index) == "seeded"
    assert make_split(index, seed=0) == make_split(_index(SIZES), seed=0)


def test_too_few_scenes_is_a_clear_error():
    with pytest.raises(DataError, match="the train split cannot be filled: 2 scene") as err:
        make_split(_index({"a": 10, "b": 10}), seed=0)
    assert "--split-by time" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(DataError, match="the train split cannot be filled: 1 scene.*into train/val "):
        make_split(_index({"a": 10}), seed=0, fractions=(0.5, 0.5, 0))  # no test split asked for
    assert make_split(_index({"a": 10, "b": 10}), seed=0, fractions=(0.5, 0.5, 0))["test"] == []
    with pytest.raises(DataError, match="empty"):
        make_split(_index({}), seed=0)


def test_fractions_parse_as_train_and_baselines_take_them():
    assert parse_fractions("0.6,0.2,0.2") == [0.6, 0.2, 0.2] == parse_fractions((0.6, 0.2, 0.2))
    for bad, words in [("a,b,c", "like 0.7"), ("0.5,0.5", "like 0.7"), ("0.5,0.5,0.5", "summing to 1")]:
        with pytest.raises(OptionError, match=words) as err:
            parse_fractions(bad)
        assert err.value.key == "fractions"
    with pytest.raises(OptionError, match="positive share"):
        parse_fractions("0.9,0,0.1")


def _blocks(split: dict) -> dict:
    """split part -> {scene: (first, last)} of a time split."""
    out: dict = {}
    for name, entries in split.items():
        for entry in entries:
            scene, frames = parse_part(entry)
            assert frames is not None, entry
            out.setdefault(name, {})[scene] = frames
    return out


def test_time_split_cuts_every_scene_into_blocks_with_gaps():
    sizes = {"long": 300, "short": 120}
    gap = time_gap(5, 10)
    assert gap == 25  # the window of Recurrent15 (the longest default) plus the label horizon
    assert time_gap(40, 10) == 50
    split = make_split(_index(sizes), seed=0, by="time", gap=gap)
    assert make_split(_index(sizes), seed=99, by="time", gap=gap) == split  # no seed involved
    assert split_method(_index(sizes), "time") == "time"
    blocks = _blocks(split)
    for scene, n in sizes.items():
        (t0, t1), (v0, v1), (s0, s1) = (blocks[k][scene] for k in ("train", "val", "test"))
        assert t0 == 0 and s1 == n - 1  # frames 0 .. n-1, in time order: train, val, test
        assert t0 <= t1 < v0 <= v1 < s0 <= s1
        assert v0 - t1 - 1 == gap and s0 - v1 - 1 == gap  # the frames left out between two blocks
        usable = n - 2 * gap
        assert abs((t1 - t0 + 1) - 0.7 * usable) <= 1 and abs((v1 - v0 + 1) - 0.15 * usable) <= 1
    two = _blocks(make_split(_index(sizes), seed=0, fractions=(0.8, 0.2, 0), by="time", gap=gap))
    assert "test" not in two and two["val"]["long"][1] == 299


def test_time_split_of_a_too_short_scene_names_the_scene_and_the_split():
    with pytest.raises(DataError, match="the train split cannot be filled: scene 'tiny' \\(40 frames\\)"):
        make_split(_index({"ok": 500, "tiny": 40}), seed=0, by="time", gap=25)
    with pytest.raises(DataError, match="the test split cannot be filled: scene 'tiny' \\(55 frames\\)"):
        make_split(_index({"ok": 500, "tiny": 55}), seed=0, by="time", gap=25)
    with pytest.raises(OptionError) as err:
        make_split(_index({"ok": 500}), seed=0, by="frame")
    assert err.value.key == "split_by"


def test_three_scenes_always_fill_three_splits():
    for seed in range(10):
        split = make_split(_index({"a": 1, "b": 1, "c": 1000}), seed=seed)
        assert all(len(v) == 1 for v in split.values())


def test_bad_fractions():
    with pytest.raises(UsageError):
        make_split(_index(SIZES), seed=0, fractions=(0.5, 0.5, 0.5))
    with pytest.raises(UsageError):
        make_split(_index(SIZES), seed=0, fractions=(0.8, 0.0, 0.2))
