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

Every split must hold at least one scene: too few scenes is a DataError, never a silent empty split.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, OptionError
from sgpred.options import check_float

SPLITS: tuple[str, ...] = ("train", "val", "test")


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


def split_method(index_df: pd.DataFrame) -> str:
    """``official`` when rule 1 applies, else ``seeded``."""
    if "split" not in index_df.columns:
        return "seeded"
    return "official" if index_df["split"].isin(["val", "test"]).any() else "seeded"


def make_split(
    index_df: pd.DataFrame, seed: int, fractions: Sequence[float] = (0.7, 0.15, 0.15)
) -> dict[str, list[str]]:
    """Scene ids per split: ``{"train": [...], "val": [...], "test": [...]}`` (sorted, disjoint).

    ``index_df``: the graphs' index.parquet (columns scene, optionally labelled, split, dataset).
    Deterministic for a given ``seed``; see the module docstring for the rules.
    """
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
    n = len(table)
    for name in SPLITS:
        if not out[name] and not (name == "test" and f_test == 0):
            raise DataError(
                f"the {name} split is empty: {n} scene(s) are too few for a scene-level "
                f"train/val/test split (each split needs at least one whole scene)"
            )
    return out
