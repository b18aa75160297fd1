"""Bootstrap confidence intervals of L1 over test scenes, for one model and for a difference of two.

Why scenes and not nodes: the nodes of one scene (one recording, its frames and its participants) are
not independent draws. The same drivers, the same junction and the same traffic fill all its frames, so
the errors of a scene's nodes move together. Resampling nodes would treat 100 000 correlated nodes as
100 000 independent ones and give an interval far too narrow; resampling whole scenes ((dataset, scene)
pairs) with replacement keeps each scene's correlation inside it, and the interval says how much the
figure would move with another draw of scenes like these (a cluster bootstrap).

L1 of a resample: the scenes drawn (a scene drawn twice counts twice), L1 = sum of |pred - label| over
their nodes / their node count, i.e. the node-weighted mean of the scene-level L1, as the report's L1 is
over all nodes. The interval is the percentile interval of B such resamples at the ``level`` asked.

Seeds: several prediction tables of one model (its seeds, on the same nodes) give, per resample, the mean
over the seeds of each seed's L1 on the *same* drawn scenes, so the interval is that of the seed-mean row
the report shows (the seeds' own spread is the ± std beside it). Where the seeds were tested on different
scenes (a seeded split: each its own test set), each seed's scenes are drawn on their own and the seeds'
L1 averaged per resample.

Cost: the tables are reduced once to per-scene sums and counts (S scenes); the B resamples are a (B, S)
multinomial draw and two matrix products, no pandas per resample. Deterministic for a ``seed``.

One scene: every resample is that scene, the interval would be zero wide and say nothing, so it is
(NaN, NaN) and ``SceneInterval.degenerate`` is True; the report writes "1 scene" instead.

Few scenes (2 to ``FEW_SCENES`` - 1): the interval is computed but not to be trusted. S scenes allow only
C(2S - 1, S) distinct resamples (3 for two scenes, 126 for five), and a percentile bootstrap over few
clusters covers the truth less often than its level says (its spread is that of the S scenes at hand,
which few scenes underestimate). ``SceneInterval.few_scenes`` marks such an interval: every report
writes ``FEW_MARK`` beside it with ``few_scenes_note`` and eval warns. Ten is a rule of thumb (cluster
bootstraps are usually asked to have tens of clusters), not a measured coverage.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

SCENE_KEY = ("dataset", "scene")
FEW_SCENES = 10  # an interval over fewer test scenes than this is marked (module docstring)
FEW_MARK = "†"
_CHUNK_CELLS = 1 << 22  # resamples are drawn in blocks of at most this many (resample, scene) weights


@dataclass(frozen=True)
class SceneSums:
    """One prediction table reduced to its scenes: keys (S,) of (dataset, scene), abs_sum (S,) the sum of
    |pred - label| over each scene's nodes, count (S,) their number. Only scenes with a node are kept."""

    keys: tuple[tuple[str, str], ...]
    abs_sum: np.ndarray
    count: np.ndarray

    @property
    def l1(self) -> float:
        total = float(self.count.sum())
        return float(self.abs_sum.sum()) / total if total else math.nan


@dataclass(frozen=True)
class SceneInterval:
    """A bootstrap interval: ``point`` the figure on the scenes as they are, ``lo``..``hi`` its percentile
    interval at ``level`` from ``resamples`` draws of ``scenes`` scenes (NaN when ``degenerate``)."""

    point: float
    lo: float
    hi: float
    scenes: int
    resamples: int
    level: float

    @property
    def degenerate(self) -> bool:
        """Fewer than two scenes: nothing to resample, no interval."""
        return self.scenes < 2 or not (math.isfinite(self.lo) and math.isfinite(self.hi))

    @property
    def few_scenes(self) -> bool:
        """An interval over 2 to FEW_SCENES - 1 scenes: computed, but too few to trust (marked)."""
        return not self.degenerate and self.scenes < FEW_SCENES

    @property
    def excludes_zero(self) -> bool:
        """For a difference: the interval lies wholly on one side of 0 (the difference is not noise)."""
        return not self.degenerate and (self.lo > 0 or self.hi < 0)


def few_mark(interval: SceneInterval | None) -> str:
    """FEW_MARK (after a space) beside an interval over too few scenes, else nothing."""
    return f" {FEW_MARK}" if interval is not None and interval.few_scenes else ""


def few_scenes_note(intervals: Sequence[SceneInterval], mark: str = FEW_MARK) -> list[str]:
    """The reports' footnote when an interval is marked (none otherwise)."""
    few = [ci.scenes for ci in intervals if ci.few_scenes]
    if not few:
        return []
    return [
        f"{mark} from only {min(few)}{'' if min(few) == max(few) else f'-{max(few)}'} test scenes (fewer "
        f"than {FEW_SCENES}): too few for a scene bootstrap to be trusted; the interval is likely too "
        "narrow (more test scenes: a larger test fraction or more recordings)."
    ]


def few_scenes_warning(intervals: Sequence[SceneInterval]) -> str | None:
    """eval's warning for the marked intervals (None when there is none)."""
    few = [ci.scenes for ci in intervals if ci.few_scenes]
    if not few:
        return None
    return (
        f"{len(few)} L1 interval{'s rest' if len(few) > 1 else ' rests'} on fewer than {FEW_SCENES} test "
        f"scenes (as few as {min(few)}), marked {FEW_MARK}: too few for a scene bootstrap to be trusted"
    )


def scene_sums(preds: pd.DataFrame, mask: np.ndarray | None = None) -> SceneSums:
    """Per-scene |error| sums and node counts of a prediction table (columns dataset, scene, pred,
    label; N rows), of the rows where ``mask`` (N,) bool is True when given. Scenes sorted by key."""
    return grouped_scene_sums(preds, {"": mask})[""]


def grouped_scene_sums(
    preds: pd.DataFrame,
    masks: Mapping[str, np.ndarray | None] | None = None,
    *,
    labels: np.ndarray | None = None,
) -> dict[str, SceneSums]:
    """``scene_sums`` of several node groups of one table, with the scenes found once: ``masks`` (group ->
    (N,) bool, None: every node; a report's few groups), or ``labels`` (N,) the group of each node (one
    pass however many groups: a report by scene). Groups in mask order, labels sorted."""
    if len(preds) == 0:
        return {g: SceneSums((), np.zeros(0), np.zeros(0)) for g in (masks or {})}
    err = np.abs(preds["pred"].to_numpy(np.float64) - preds["label"].to_numpy(np.float64))
    (d_codes, datasets), (s_codes, scenes) = (pd.factorize(preds[c], sort=True) for c in SCENE_KEY)
    pairs, codes = np.unique(d_codes.astype(np.int64) * len(scenes) + s_codes, return_inverse=True)
    names = [np.asarray(u, dtype=object).astype(str).tolist() for u in (datasets, scenes)]  # fast to index
    keys = [(names[0][p // len(scenes)], names[1][p % len(scenes)]) for p in pairs.tolist()]
    if labels is not None:
        return _labelled_scene_sums(labels, codes, err, keys)
    out = {}
    for group, mask in (masks or {}).items():
        c, e = (codes, err) if mask is None else (codes[mask], err[mask])
        count = np.bincount(c, minlength=len(pairs)).astype(np.float64)
        abs_sum = np.bincount(c, weights=e, minlength=len(pairs))
        present = np.flatnonzero(count)
        out[group] = SceneSums(tuple(keys[i] for i in present), abs_sum[present], count[present])
    return out


def _labelled_scene_sums(
    labels: np.ndarray, codes: np.ndarray, err: np.ndarray, keys: Sequence[tuple[str, str]]
) -> dict[str, SceneSums]:
    """Per group of ``labels`` (N,): its scenes' sums, from one sparse (group, scene) count."""
    names, groups = np.unique(labels, return_inverse=True)
    cells, at = np.unique(groups.astype(np.int64) * len(keys) + codes, return_inverse=True)  # sorted
    count: np.ndarray = np.bincount(at).astype(np.float64)
    abs_sum: np.ndarray = np.bincount(at, weights=err)
    group_of: np.ndarray = cells // len(keys)
    scene_of: np.ndarray = cells % len(keys)
    bounds = np.asarray(np.searchsorted(group_of, np.arange(len(names) + 1)))
    return {
        str(name): SceneSums(tuple(keys[i] for i in scene_of[lo:hi]), abs_sum[lo:hi], count[lo:hi])
        for name, lo, hi in zip(names, bounds[:-1].tolist(), bounds[1:].tolist(), strict=True)
    }


def _check(n: int, level: float) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n (resamples) must be an integer >= 1, not {n!r}")
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0 < level < 1:
        raise ValueError(f"level must be a number between 0 and 1 (exclusive), not {level!r}")


def _weights(rng: np.random.Generator, n: int, scenes: int) -> np.ndarray:
    """(n, scenes) counts: how often each scene is drawn in each of n resamples (rows sum to scenes)."""
    rows = max(1, _CHUNK_CELLS // max(scenes, 1))
    p = np.full(scenes, 1.0 / scenes)
    blocks = [rng.multinomial(scenes, p, size=min(rows, n - i)) for i in range(0, n, rows)]
    return np.concatenate(blocks).astype(np.float64)


@lru_cache(maxsize=4)
def _shared_weights(seed: int, n: int, scenes: int) -> np.ndarray:
    """The draw of ``seed`` for ``scenes`` scenes, the same for every table with that many scenes: the
    rows of a report are resampled alike (common random numbers), and computed once. Read-only."""
    w = _weights(np.random.default_rng(seed), n, scenes)
    w.flags.writeable = False
    return w


def _aligned(sums: Sequence[SceneSums]) -> tuple[np.ndarray, np.ndarray] | None:
    """(k, S) abs sums and counts when the k tables have the same scenes, else None."""
    if any(s.keys != sums[0].keys for s in sums[1:]):
        return None
    return np.stack([s.abs_sum for s in sums]), np.stack([s.count for s in sums])


def _resampled_l1(sums: Sequence[SceneSums], n: int, seed: int) -> np.ndarray:
    """(n,) the seed-mean L1 of each resample (see the module docstring for shared / own draws)."""
    aligned = _aligned(sums)
    rng = np.random.default_rng(seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        if aligned is not None:
            w = _shared_weights(seed, n, len(sums[0].keys))  # (n, S), shared by the seeds
            per_seed = (w @ aligned[0].T) / (w @ aligned[1].T)  # (n, k)
        else:
            per_seed = np.stack(
                [(w @ s.abs_sum) / (w @ s.count) for s in sums for w in [_weights(rng, n, len(s.keys))]],
                axis=1,
            )
    return per_seed.mean(axis=1)


def _interval(point: float, samples: np.ndarray, scenes: int, n: int, level: float) -> SceneInterval:
    finite = samples[np.isfinite(samples)]
    if scenes < 2 or finite.size == 0:
        return SceneInterval(point, math.nan, math.nan, scenes, n, float(level))
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(finite, [alpha, 1.0 - alpha])
    return SceneInterval(point, float(lo), float(hi), scenes, n, float(level))


def _as_sums(preds: Sequence[pd.DataFrame] | pd.DataFrame | Sequence[SceneSums]) -> list[SceneSums]:
    items = [preds] if isinstance(preds, (pd.DataFrame, SceneSums)) else list(preds)
    if not items:
        raise ValueError("no prediction tables given")
    return [p if isinstance(p, SceneSums) else scene_sums(p) for p in items]


def _scene_count(sums: Sequence[SceneSums]) -> int:
    return min(len(s.keys) for s in sums)


def l1_interval(
    preds: Sequence[pd.DataFrame] | pd.DataFrame | Sequence[SceneSums],
    *,
    n: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> SceneInterval:
    """The scene-bootstrap interval of L1 (``scene_bootstrap``) with its point, scene count and B.

    ``preds``: one prediction table, or k of them (the seeds of one model), or their ``scene_sums``."""
    _check(n, level)
    sums = _as_sums(preds)
    point = float(np.mean([s.l1 for s in sums]))
    scenes = _scene_count(sums)
    if scenes < 2:
        return _interval(point, np.zeros(0), scenes, n, level)
    return _interval(point, _resampled_l1(sums, n, seed), scenes, n, level)


def scene_bootstrap(
    preds: Sequence[pd.DataFrame], *, n: int = 1000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile confidence interval (lo, hi) of L1 = mean |pred - label| over nodes, from ``n``
    resamples of the test scenes ((dataset, scene) pairs) with replacement.

    ``preds``: k >= 1 prediction tables (columns dataset, scene, pred, label; N_i rows each), the seeds of
    one model on the same nodes; per resample the L1 is the mean over the seeds. Deterministic for
    ``seed``. Fewer than two scenes: (NaN, NaN), there is nothing to resample (module docstring)."""
    interval = l1_interval(preds, n=n, level=level, seed=seed)
    return interval.lo, interval.hi


def difference_interval(
    a: Sequence[pd.DataFrame] | pd.DataFrame | Sequence[SceneSums],
    b: Sequence[pd.DataFrame] | pd.DataFrame | Sequence[SceneSums],
    *,
    n: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> SceneInterval:
    """Paired scene bootstrap of L1(a) - L1(b) for two models on the same test scenes.

    Each resample draws the scenes once and scores both models on that same draw, so the scene-to-scene
    variation they share (hard scenes are hard for both) cancels; the interval is much narrower than
    the two models' own intervals suggest. ``excludes_zero`` on the result: the difference is real at
    ``level``. The scenes are those of ``a``'s first table; every table must hold exactly those scenes.
    """
    _check(n, level)
    sa, sb = _as_sums(a), _as_sums(b)
    if any(s.keys != sa[0].keys for s in [*sa, *sb]):
        raise ValueError("a paired difference needs both models on the same test scenes")
    point = float(np.mean([s.l1 for s in sa]) - np.mean([s.l1 for s in sb]))
    scenes = len(sa[0].keys)
    if scenes < 2:
        return _interval(point, np.zeros(0), scenes, n, level)
    w = _shared_weights(seed, n, scenes)  # (n, S), the same draw for a and b
    with np.errstate(invalid="ignore", divide="ignore"):
        la = np.mean([(w @ s.abs_sum) / (w @ s.count) for s in sa], axis=0)
        lb = np.mean([(w @ s.abs_sum) / (w @ s.count) for s in sb], axis=0)
    return _interval(point, la - lb, scenes, n, level)


def scene_bootstrap_difference(
    a: Sequence[pd.DataFrame], b: Sequence[pd.DataFrame], *, n: int = 1000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """(lo, hi) of the paired scene bootstrap of L1(a) - L1(b) (``difference_interval``): an interval
    wholly above 0 says b is better beyond the scenes' noise, wholly below 0 that a is."""
    interval = difference_interval(a, b, n=n, level=level, seed=seed)
    return interval.lo, interval.hi
