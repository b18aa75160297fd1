"""The scene bootstrap of L1 (sgpred.evaluation.uncertainty): what it resamples, how seeds and pairs of
models combine, and its edge cases, on generated prediction tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sgpred.evaluation.uncertainty import (
    difference_interval,
    l1_interval,
    scene_bootstrap,
    scene_bootstrap_difference,
    scene_sums,
)


def _preds(scenes: int, nodes: int = 50, *, spread: float = 0.5, seed: int = 0, dataset="interaction"):
    """``scenes`` scenes of ``nodes`` nodes; each scene's errors share an offset (sd ``spread``)."""
    rng = np.random.default_rng(seed)
    scene = np.repeat(np.arange(scenes), nodes)
    label = rng.normal(0, 1, scene.size)
    offset = rng.normal(0, spread, scenes)[scene]
    return pd.DataFrame(
        {
            "dataset": dataset,
            "scene": [f"s{s:03d}" for s in scene],
            "pred": label + 1.0 + offset + rng.normal(0, 0.1, scene.size),
            "label": label,
        }
    )


def _l1(df: pd.DataFrame) -> float:
    return float(np.abs(df["pred"] - df["label"]).mean())


def test_the_interval_contains_the_point_l1():
    df = _preds(20)
    lo, hi = scene_bootstrap([df])
    assert lo < _l1(df) < hi
    interval = l1_interval([df])
    assert interval.point == pytest.approx(_l1(df)) and interval.scenes == 20 and interval.resamples == 1000


def test_more_scenes_give_a_narrower_interval():
    few, many = (l1_interval([_preds(n, seed=1)]) for n in (8, 128))
    assert many.hi - many.lo < 0.5 * (few.hi - few.lo)  # ~ 1 / sqrt(scenes): a quarter expected


def test_the_same_seed_gives_the_same_interval_and_another_seed_another():
    df = _preds(12)
    assert scene_bootstrap([df], seed=3) == scene_bootstrap([df], seed=3)
    assert scene_bootstrap([df], seed=3) != scene_bootstrap([df], seed=4)
    assert scene_bootstrap([df], n=50) != scene_bootstrap([df], n=2000)


def test_the_level_sets_the_width():
    df = _preds(12)
    (lo90, hi90), (lo99, hi99) = scene_bootstrap([df], level=0.9), scene_bootstrap([df], level=0.99)
    assert lo99 < lo90 < hi90 < hi99


def test_scenes_are_resampled_not_nodes():
    # Errors constant within a scene (0, 1, .., 9) and 1000 nodes each: a node bootstrap would see 10 000
    # independent draws and an interval ~0.03 wide; the scenes' spread (sd 2.9 over 10) makes it ~3.5.
    scene = np.repeat(np.arange(10), 1000)
    df = pd.DataFrame(
        {"dataset": "interaction", "scene": scene.astype(str), "pred": scene.astype(float), "label": 0.0}
    )
    lo, hi = scene_bootstrap([df])
    assert hi - lo > 2.5
    assert lo < 4.5 < hi


def test_a_scene_is_a_dataset_and_scene_pair():
    both = pd.concat([_preds(1, dataset="interaction"), _preds(1, seed=2, dataset="pandaset")])
    assert len(scene_sums(both).keys) == 2 and not l1_interval([both]).degenerate


def test_one_scene_says_so_instead_of_a_zero_width_interval():
    interval = l1_interval([_preds(1)])
    assert interval.degenerate and interval.scenes == 1
    assert all(math.isnan(x) for x in scene_bootstrap([_preds(1)]))


def test_seeds_are_averaged_on_the_same_draw():
    a = _preds(15)
    b = a.assign(pred=a["label"] + 3 * (a["pred"] - a["label"]))  # every |error| three times a's
    lo, hi = scene_bootstrap([a])
    lo2, hi2 = scene_bootstrap([a, b])  # per resample (L1 + 3 L1) / 2 = 2 L1
    assert (lo2, hi2) == pytest.approx((2 * lo, 2 * hi))
    assert l1_interval([a, b]).point == pytest.approx(2 * _l1(a))


def test_seeds_on_different_scenes_are_drawn_each_on_their_own():
    a, b = _preds(10, seed=1), _preds(12, seed=2).assign(scene=lambda d: "t" + d["scene"])
    interval = l1_interval([a, b])
    assert interval.point == pytest.approx((_l1(a) + _l1(b)) / 2)
    assert interval.lo < interval.point < interval.hi


def test_a_single_table_needs_no_list():
    df = _preds(6)
    assert scene_bootstrap(df) == scene_bootstrap([df])  # type: ignore[arg-type]


def test_the_paired_difference_sees_a_small_consistent_gap():
    a = _preds(20, spread=1.0).assign(pred=lambda d: d["label"] + (d["pred"] - d["label"]).abs())
    b = a.assign(pred=a["pred"] + 0.05)  # errors are all positive: b is 0.05 worse on every node
    (_, a_hi), (b_lo, _) = scene_bootstrap([a]), scene_bootstrap([b])
    assert b_lo < a_hi  # the two intervals overlap ...
    diff = difference_interval([a], [b])
    assert diff.excludes_zero and diff.hi < 0  # ... yet a is better beyond the scenes' noise
    assert diff.point == pytest.approx(-0.05) and diff.lo <= diff.point <= diff.hi
    assert scene_bootstrap_difference([a], [b]) == (diff.lo, diff.hi)
    noise = np.random.default_rng(0).normal(0, 0.01, len(a))  # no gap, only noise
    same = difference_interval([a], [a.assign(pred=a["pred"] + noise)])
    assert not same.excludes_zero


def test_the_paired_difference_needs_the_same_scenes():
    with pytest.raises(ValueError, match="same test scenes"):
        difference_interval([_preds(5)], [_preds(6)])


@pytest.mark.parametrize("kwargs", [{"n": 0}, {"n": 2.5}, {"n": True}, {"level": 1.0}, {"level": 0}])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        scene_bootstrap([_preds(3)], **kwargs)
