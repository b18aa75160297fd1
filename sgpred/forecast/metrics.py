"""Trajectory metrics with the published definitions (INTERPRET, Argoverse 2), on numpy arrays.

Shapes (C cases, K modes, T future steps):

- ``trajectories`` (C, K, T, 2): predicted positions in each case's target frame (m), modes sorted most
  probable first, so "K = 1" is the most probable mode and "K = 6" the first six;
- ``probabilities`` (C, K): the modes' probabilities (summing to 1 per case);
- ``future`` (C, T, 2) the ground truth in the same frame; ``future_mask`` (C, T) bool its valid steps
  (all True for the cases of :mod:`sgpred.forecast.cases`); ``speed`` (C,) the ground-truth speed at the
  last observed step (m/s).

Definitions (per case; a report averages over cases):

- ADE of a mode: the mean L2 error over the valid steps; FDE: the L2 error at the last valid step.
  minFDE_K: the smallest FDE of the first K modes. minADE_K: for INTERACTION the smallest ADE of
  them (INTERPRET's evaluation script takes the minimum over modes of the mean distance), for Argoverse
  2 the ADE of the mode with the smallest FDE (Argoverse's convention: "both min_fde and min_ade
  correspond to the trajectory which has minimum fde"). FDE at a horizon (1, 2, 3 s): minFDE_K there.
- MR_K (INTERPRET): the endpoint error of a mode is taken in the frame of the ground-truth heading at
  the last observed step, which is the target frame itself (x longitudinal, y lateral); a mode misses
  when |lateral| > 1 m or |longitudinal| > ``miss_threshold(v)``: 1 m below 1.4 m/s, 1 + (v - 1.4) /
  (11 - 1.4) m up to 11 m/s, 2 m above, v the ground-truth speed at the last observed step. A case misses
  when every one of its first K modes misses.
- MR_K at 2 m (Argoverse 2): a case misses when every mode's endpoint L2 error exceeds 2 m.
- brier-minFDE_K (Argoverse 2): minFDE_K + (1 - p)^2, p the probability of the mode with the smallest FDE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LATERAL_MISS_M = 1.0
SLOW_MPS, FAST_MPS = 1.4, 11.0  # INTERPRET's speed bounds of the longitudinal miss threshold
SLOW_MISS_M, FAST_MISS_M = 1.0, 2.0
AV2_MISS_M = 2.0


@dataclass(frozen=True)
class Forecast:
    """What a predictor returns for C cases: ``trajectories`` (C, K, T, 2) float32 in the target frame,
    ``probabilities`` (C, K) float32 summing to 1, modes sorted most probable first."""

    trajectories: np.ndarray
    probabilities: np.ndarray

    def __post_init__(self) -> None:
        t, p = np.asarray(self.trajectories), np.asarray(self.probabilities)
        if t.ndim != 4 or t.shape[-1] != 2 or p.shape != t.shape[:2]:
            raise ValueError(f"a Forecast needs (C, K, T, 2) and (C, K), got {t.shape} and {p.shape}")


def errors(trajectories: np.ndarray, future: np.ndarray) -> np.ndarray:
    """(C, K, T) L2 distance of every mode's every step to the ground truth (C, T, 2)."""
    return np.linalg.norm(trajectories - future[:, None], axis=-1)


def last_valid(future_mask: np.ndarray) -> np.ndarray:
    """(C,) index of each case's last valid future step (T - 1 when every step is valid)."""
    t = future_mask.shape[1]
    return t - 1 - np.argmax(future_mask[:, ::-1], axis=1)


def ade(trajectories: np.ndarray, future: np.ndarray, future_mask: np.ndarray) -> np.ndarray:
    """(C, K) mean L2 error of each mode over the valid steps."""
    err = errors(trajectories, future)
    w: np.ndarray = future_mask[:, None, :].astype(np.float64)
    return (err * w).sum(axis=2) / np.maximum(w.sum(axis=2), 1.0)


def fde(trajectories: np.ndarray, future: np.ndarray, future_mask: np.ndarray) -> np.ndarray:
    """(C, K) L2 error of each mode at the last valid step."""
    return endpoint_offsets(trajectories, future, future_mask, norm=True)


def endpoint_offsets(
    trajectories: np.ndarray, future: np.ndarray, future_mask: np.ndarray, *, norm: bool = False
) -> np.ndarray:
    """(C, K, 2) predicted minus true position at each case's last valid step (``norm``: (C, K) its L2)."""
    idx = last_valid(future_mask)
    rows = np.arange(len(idx))
    diff = trajectories[rows, :, idx] - future[rows, idx][:, None]
    return np.linalg.norm(diff, axis=-1) if norm else diff


def min_ade(
    trajectories: np.ndarray,
    future: np.ndarray,
    future_mask: np.ndarray,
    k: int,
    *,
    by_endpoint: bool = False,
) -> np.ndarray:
    """(C,) minADE_k: the smallest ADE of the first k modes; ``by_endpoint``: the ADE of the mode with
    the smallest FDE (Argoverse's convention)."""
    a = ade(trajectories[:, :k], future, future_mask)
    if not by_endpoint:
        return a.min(axis=1)
    best = fde(trajectories[:, :k], future, future_mask).argmin(axis=1)
    return a[np.arange(len(best)), best]


def min_fde(trajectories: np.ndarray, future: np.ndarray, future_mask: np.ndarray, k: int) -> np.ndarray:
    """(C,) minFDE_k: the smallest FDE of the first k modes."""
    return fde(trajectories[:, :k], future, future_mask).min(axis=1)


def min_fde_at(trajectories: np.ndarray, future: np.ndarray, step: int, k: int) -> np.ndarray:
    """(C,) minFDE_k at future step index ``step`` (e.g. 9 for 1 s at 10 Hz): the L2 error there."""
    return errors(trajectories[:, :k, step : step + 1], future[:, step : step + 1])[..., 0].min(axis=1)


def miss_threshold(speed: np.ndarray) -> np.ndarray:
    """(C,) INTERPRET's longitudinal miss threshold (m) for the ground-truth speed (m/s): 1 m below
    1.4 m/s, growing linearly to 2 m at 11 m/s, 2 m above."""
    v = np.asarray(speed, dtype=np.float64)
    ramp = SLOW_MISS_M + (v - SLOW_MPS) / (FAST_MPS - SLOW_MPS) * (FAST_MISS_M - SLOW_MISS_M)
    return np.where(v < SLOW_MPS, SLOW_MISS_M, np.where(v <= FAST_MPS, ramp, FAST_MISS_M))


def interpret_miss(
    trajectories: np.ndarray, future: np.ndarray, future_mask: np.ndarray, speed: np.ndarray, k: int
) -> np.ndarray:
    """(C,) bool: INTERPRET's miss of the first k modes (module docstring). The error is taken in the
    target frame, which is the frame of the ground-truth heading at the last observed step."""
    off = endpoint_offsets(trajectories[:, :k], future, future_mask)
    lon, lat = np.abs(off[..., 0]), np.abs(off[..., 1])
    mode_misses = (lat > LATERAL_MISS_M) | (lon > miss_threshold(speed)[:, None])
    return mode_misses.all(axis=1)


def distance_miss(
    trajectories: np.ndarray,
    future: np.ndarray,
    future_mask: np.ndarray,
    k: int,
    threshold: float = AV2_MISS_M,
) -> np.ndarray:
    """(C,) bool: every one of the first k modes ends more than ``threshold`` m from the truth (AV2 MR)."""
    return fde(trajectories[:, :k], future, future_mask).min(axis=1) > threshold


def brier_min_fde(
    trajectories: np.ndarray, probabilities: np.ndarray, future: np.ndarray, future_mask: np.ndarray, k: int
) -> np.ndarray:
    """(C,) brier-minFDE_k: minFDE_k + (1 - p)^2, p the probability of the mode that has it (probabilities
    of the first k modes renormalised to sum to 1, as av2-api does)."""
    d = fde(trajectories[:, :k], future, future_mask)
    best = d.argmin(axis=1)
    p = probabilities[:, :k] / np.maximum(probabilities[:, :k].sum(axis=1, keepdims=True), 1e-12)
    rows = np.arange(len(best))
    return d[rows, best] + (1.0 - p[rows, best]) ** 2


def case_metrics(
    forecast: Forecast,
    future: np.ndarray,
    future_mask: np.ndarray,
    speed: np.ndarray,
    *,
    period_s: float = 0.1,
    argoverse2: bool = False,
) -> dict[str, np.ndarray]:
    """Every metric of the report, per case: name -> (C,) float64 (misses as 0 / 1).

    minADE_1, minFDE_1, MR_1, minADE_6, minFDE_6, MR_6 (INTERPRET), FDE_1@1s ... FDE_6@3s (minFDE_1 / _6 at
    1, 2, 3 s, where the horizon reaches them); with ``argoverse2`` also MR_6@2m and brier-minFDE_6, and
    minADE of the best-endpoint mode (see the module docstring)."""
    t: np.ndarray = np.asarray(forecast.trajectories, dtype=np.float64)
    f: np.ndarray = np.asarray(future, dtype=np.float64)
    fm: np.ndarray = np.asarray(future_mask, dtype=bool)
    out: dict[str, np.ndarray] = {}
    for k in (1, 6):
        out[f"minADE_{k}"] = min_ade(t, f, fm, k, by_endpoint=argoverse2)
        out[f"minFDE_{k}"] = min_fde(t, f, fm, k)
        out[f"MR_{k}"] = interpret_miss(t, f, fm, speed, k).astype(np.float64)
    for k in (1, 6):
        for seconds in (1, 2, 3):
            step = int(round(seconds / period_s)) - 1
            if step < f.shape[1]:
                out[f"FDE_{k}@{seconds}s"] = min_fde_at(t, f, step, k)
    if argoverse2:
        out["MR_6@2m"] = distance_miss(t, f, fm, 6).astype(np.float64)
        out["brier-minFDE_6"] = brier_min_fde(t, forecast.probabilities.astype(np.float64), f, fm, 6)
    return out
