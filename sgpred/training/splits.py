"""Train / validation / test split by scene, never by frame (frames of one recording are correlated).

Rules (``make_split``):

1. If the index has an official ``split`` column with ``val`` or ``test`` scenes (``convert --split``
   with the INTERACTION validation list): official ``test`` scenes are the test split; official ``val``
   scenes become the **test** split when there is no official test (INTERACTION's test labels are not
   public, so its validation list is what papers report on), else the validation split. The validation
   split for early stopping is then carved out of the remaining (train or unlabelled) scenes by seed.
2. Otherwise every scene is assigned by a seeded shuffle. Fractions apply to the number of graphs, not of
   scenes, because recordings differ in length by orders of magnitude (a 90-frame case beside a
   3000-frame recording): walking the shuffled scenes, a scene joins the split being filled while that
   brings its graph count closer to its target (and always when the split is still empty).

Every split must hold at least one scene: too few scenes is a DataError naming the split that cannot be
filled, never a silent empty split.

``by="time"`` (``sgpred train --split-by time``, for a single recording or a handful) is the weaker
protocol: ``make_time_split`` cuts *every* scene into contiguous train, val and test blocks of frames, in
this order, with ``gap`` frames left out between two blocks (``time_gap``: at least the longest sample
window plus the label horizon, so no sample or label of one block reads a frame of the next). The
split then lists blocks ``"<scene>@<first>:<last>"`` (sgpred.scene.reader) instead of scene ids; the
official split column is not used. Frames of one recording are correlated, so its scores are
optimistic next to a split by scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, OptionError
from sgpred.options import check_float
from sgpred.training.config import DEFAULT_FRACTIONS, SPLIT_BY  # the option's default and values

SPLITS: tuple[str, ...] = ("train", "val", "test")
# The longest sample window a time split leaves room for by default (frames): the paper's longest model,
# Recurrent15. Every run (and the baselines) with a window up to this gets the same blocks; a longer
# window widens the gaps, so its split (and the baselines eval fits for it) differs.
TIME_SPLIT_WINDOW = 15


def time_gap(window: int, label_horizon: int) -> int:
    """Frames left out between two blocks of a time split: the longest window (at least
    TIME_SPLIT_WINDOW) plus the label horizon (frames between the two speeds of a label)."""
    return max(TIME_SPLIT_WINDOW, int(window)) + int(label_horizon)


def parse_fractions(fractions: Sequence[float] | str, *, path: str | Path | None = None) -> list[float]:
    """Train, val and test shares, checked (``check_fractions``): three numbers, or text such as
    "0.7,0.15,0.15" (what ``--fractions`` of train and baselines take)."""
    if isinstance(fractions, str):
        wrong = OptionError(
            "fractions", f"must be three numbers like 0.7,0.15,0.15, not {fractions!r}", path=path
        )
        try:
            values = [float(x) for x in fractions.split(",")]
        except ValueError as exc:
            raise wrong from exc
        if len(values) != 3:
            raise wrong
        fractions = values
    return list(check_fractions(fractions, path=path))


def check_fractions(fractions: Any, *, path: str | Path | None = None) -> tuple[float, float, float]:
    """(train, val, test) from three finite non-negative numbers summing to 1, train and val positive."""
    if not isinstance(fractions, list | tuple) or len(fractions) != 3:
        raise OptionError(
            "fractions", f"must be three numbers (train, val, test), got {fractions!r}", path=path
        )
    for f in fractions:
        check_float("fractions", f, path=path)
    if any(f < 0 for f in fractions) or abs(sum(fractions) - 1.0) > 1e-6:
        raise OptionError(
            "fractions", f"must be three non-negative numbers summing to 1, got {fractions}", path=path
        )
    if fractions[0] <= 0 or fractions[1] <= 0:
        raise OptionError(
            "fractions", "must give the train and validation splits a positive share", path=path
        )
    return float(fractions[0]), float(fractions[1]), float(fractions[2])


def _scene_table(index_df: pd.DataFrame) -> pd.DataFrame:
    """One row per scene: graphs (count) and the official split (None when absent)."""
    if index_df.empty:
        raise DataError("graph index is empty: no graphs to split")
    if "scene" not in index_df.columns:
        raise DataError("graph index has no 'scene' column", key="scene")
    if "dataset" in index_df.columns:
        per = index_df.groupby("scene")["dataset"].nunique()
        if (per > 1).any():
            raise DataError(f"scene id {per[per > 1].index[0]!r} occurs in several datasets", key="scene")
    weight = index_df["labelled"] if "labelled" in index_df.columns else pd.Series(1, index=index_df.index)
    table = pd.DataFrame({"scene": index_df["scene"], "w": (weight > 0).astype(int)})
    out = table.groupby("scene", sort=True)["w"].sum().rename("graphs").to_frame()
    out["graphs"] = out["graphs"].clip(lower=1)
    if "split" in index_df.columns:
        official = index_df.groupby("scene", sort=True)["split"].first()
        out["official"] = official.where(official.notna(), None)
    else:
        out["official"] = None
    return out


def _fill(scenes: list[str], weights: dict[str, int], targets: list[float]) -> list[list[str]]:
    """Assign ``scenes`` (already shuffled) in order to len(targets) groups by graph-count targets."""
    groups: list[list[str]] = [[] for _ in targets]
    k, filled = 0, 0.0
    for idx, s in enumerate(scenes):
        w = weights[s]
        while k < len(targets) - 1 and groups[k]:
            left_after = len(targets) - 1 - k  # groups after k that are still empty
            if len(scenes) - idx > left_after and abs(filled + w - targets[k]) < abs(filled - targets[k]):
                break
            k, filled = k + 1, 0.0
        groups[k].append(s)
        filled += w
    return groups


def split_method(index_df: pd.DataFrame, by: str = "scene") -> str:
    """``time`` for a time split; ``official`` when rule 1 applies, else ``seeded``."""
    if by == "time":
        return "time"
    if "split" not in index_df.columns:
        return "seeded"
    return "official" if index_df["split"].isin(["val", "test"]).any() else "seeded"


def make_split(
    index_df: pd.DataFrame,
    seed: int,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    *,
    by: str = "scene",
    gap: int = 0,
) -> dict[str, list[str]]:
    """Scene ids per split: ``{"train": [...], "val": [...], "test": [...]}`` (sorted, disjoint).

    ``index_df``: the graphs' index.parquet (columns scene, optionally labelled, split, dataset).
    Deterministic for a given ``seed``; see the module docstring for the rules. ``by="time"``: blocks
    of every scene instead (``make_time_split``, ``gap`` frames between them; ``seed`` is not used).
    """
    if by == "time":
        return make_time_split(index_df, fractions, gap)
    if by != "scene":
        raise OptionError("split_by", f"must be one of {', '.join(SPLIT_BY)}, not {by!r}")
    f_train, f_val, f_test = check_fractions(fractions)
    table = _scene_table(index_df)
    weights = table["graphs"].to_dict()
    rng = np.random.default_rng(seed)
    out: dict[str, list[str]]
    if split_method(index_df) == "official":
        off = table["official"]
        has_test = (off == "test").any()
        test = sorted(off.index[off == "test"]) if has_test else sorted(off.index[off == "val"])
        val = sorted(off.index[off == "val"]) if has_test else []
        pool = sorted(s for s in table.index if s not in set(test) | set(val))
        if not val:
            pool = [pool[i] for i in rng.permutation(len(pool))]
            total = sum(weights[s] for s in pool)
            val, train = _fill(pool, weights, [total * f_val / (f_train + f_val), float("inf")])
        else:
            train = pool
        out = {"train": sorted(train), "val": sorted(val), "test": test}
    else:
        scenes = list(table.index)
        scenes = [scenes[i] for i in rng.permutation(len(scenes))]
        total = float(sum(weights.values()))
        targets = (
            [total * f_test, total * f_val, float("inf")] if f_test > 0 else [total * f_val, float("inf")]
        )
        groups = _fill(scenes, weights, targets)
        if f_test > 0:
            test, val, train = groups
        else:
            (val, train), test = groups, []
        out = {"train": sorted(train), "val": sorted(val), "test": sorted(test)}
    n, wanted = len(table), [name for name, f in zip(SPLITS, (f_train, f_val, f_test), strict=True) if f > 0]
    for name in wanted:
        if not out[name]:
            raise DataError(
                f"the {name} split cannot be filled: {n} scene(s) are too few for a split by scene into "
                f"{'/'.join(wanted)} (each needs at least one whole scene); cut each recording into "
                "blocks of frames instead (`sgpred train --split-by time`)"
            )
    return out


def _blocks(frames: np.ndarray, fractions: Sequence[float], gap: int) -> list[tuple[int, int] | None]:
    """(first, last) frame of each split's block of one scene (None where its share is 0)."""
    first, last = int(frames[0]), int(frames[-1])
    shares = [f for f in fractions if f > 0]
    usable = last - first + 1 - gap * (len(shares) - 1)
    lengths = [int(round(usable * f / sum(shares))) for f in shares[:-1]]
    lengths.append(usable - sum(lengths))
    out: list[tuple[int, int] | None] = []
    start = first
    for f in fractions:
        if f <= 0:
            out.append(None)
            continue
        length = lengths[len([b for b in out if b is not None])]
        out.append((start, start + length - 1))
        start += length + gap
    return out


def make_time_split(
    index_df: pd.DataFrame, fractions: Sequence[float] = DEFAULT_FRACTIONS, gap: int = 0
) -> dict[str, list[str]]:
    """Blocks ``scene@first:last`` per split: every scene's frames cut into contiguous train, val and
    test blocks (in time order, by ``fractions`` of its frame span), ``gap`` frames apart.

    A scene too short to give every split a block with at least one labelled graph is a DataError
    naming the scene and the split."""
    from sgpred.scene.reader import block_id  # lazy: keeps torch out of this module's import

    shares = check_fractions(fractions)
    if isinstance(gap, bool) or not isinstance(gap, int | np.integer) or gap < 0:
        raise OptionError("gap", f"must be a non-negative integer, got {gap!r}")
    _scene_table(index_df)  # the index's checks: not empty, scene ids unique across datasets
    labelled = index_df["labelled"] > 0 if "labelled" in index_df.columns else pd.Series(True, index_df.index)
    out: dict[str, list[str]] = {name: [] for name in SPLITS}
    for scene, rows in index_df.groupby("scene", sort=True):
        frames = np.sort(rows["frame"].to_numpy())
        have = np.sort(rows.loc[labelled[rows.index], "frame"].to_numpy())
        for name, block in zip(SPLITS, _blocks(frames, shares, gap), strict=True):
            if block is None:
                continue
            inside = (have >= block[0]) & (have <= block[1])
            if block[1] < block[0] or not inside.any():
                raise DataError(
                    f"the {name} split cannot be filled: scene {scene!r} ({len(frames)} frames) is too "
                    f"short for a time split with {gap} frames between its blocks"
                )
            out[name].append(block_id(str(scene), *block))
    return out
