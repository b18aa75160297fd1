"""Labels beyond the paper's: the speed change at several horizons, and the 2-D acceleration in the
participant's own frame (longitudinal and lateral), with the recorded future displacement for ADE / FDE.

``build-graphs --horizons 0.5,1,2,3`` and / or ``--lateral`` add to every shard (see
sgpred.scene.tensors, all optional; the default build writes none of them):

- ``targets``: the column names, ``a@<h>s`` per horizon h (seconds) and with ``--lateral`` also
  ``a_lon@<h>s`` and ``a_lat@<h>s`` per horizon;
- ``y_targets`` (N, K) float32 and ``y_targets_mask`` (N, K) bool, one column per name;
- with ``--lateral``: ``future`` (N, S, 2) float32, the recorded displacement p(t + k dt) - p(t) in the
  participant's frame at t for k = 1..S (S: the longest horizon in frames, dt the frame period), and
  ``future_mask`` (N, S) bool (False where the track has no row k frames later).

The labels, with k = h / dt frames (dt: the recording's frame period, the median timestamp step between
consecutive frames of a track; a horizon that is not a whole number of frames is refused) and the
elapsed time dt_k taken from the two timestamps, as the paper's label is:

    a@h     = (v(t + k) - v(t)) / dt_k                          speed change (``labels`` of build.py)
    a_lon@h, a_lat@h = R(-psi_t) (v_vec(t + k) - v_vec(t)) / dt_k    velocity-vector change, rotated

where v_vec = (vx, vy) from the track table and psi_t the participant's heading at t (its velocity
direction where the heading is unknown, e.g. INTERACTION's pedestrians; masked where neither is known).
Why the two differ: the speed change only sees the velocity's length. A car turning at constant speed
has a@h = 0, but its velocity vector rotates: over a turn of angle w h the change along the old heading
is v (cos(w h) - 1) / h (a_lon < 0) and across it v sin(w h) / h, the centripetal v^2 / r as h -> 0
(a_lat). On a straight road a_lon@h and a@h agree and a_lat@h is about 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import OptionError

WHOLE_FRAME_TOLERANCE = 0.05  # frames: a horizon must be within this of a whole number of frames
MIN_HEADING_SPEED = 0.1  # m/s: below this the velocity gives no direction (heading fallback)


def parse_horizons(value: str | float | Sequence[float] | None) -> tuple[float, ...]:
    """Horizons in seconds from "0.5,1,2,3", a number or a sequence: positive, finite, distinct,
    kept in increasing order. Errors name the key ``horizons``."""
    if value is None:
        return ()
    if isinstance(value, bool):
        raise OptionError("horizons", f"must be seconds, not {value!r}")
    if isinstance(value, str):
        parts: list[Any] = [p.strip() for p in value.split(",") if p.strip()]
    elif isinstance(value, int | float):
        parts = [value]
    else:
        parts = list(value)
    out = []
    for part in parts:
        try:
            h = float(part) if not isinstance(part, bool) else math.nan
        except (TypeError, ValueError):
            raise OptionError("horizons", f"must be seconds separated by commas, not {part!r}") from None
        if not math.isfinite(h) or h <= 0:
            raise OptionError("horizons", f"must be positive seconds, not {part!r}")
        out.append(h)
    if len(set(out)) != len(out):
        raise OptionError("horizons", f"repeats a horizon: {value}")
    return tuple(sorted(out))


def horizon_name(h: float) -> str:
    """The horizon's part of a column name: 1 -> "1s", 0.5 -> "0.5s"."""
    return f"{h:g}s"


def target_names(horizons: Sequence[float], lateral: bool) -> list[str]:
    """The label columns: a@h per horizon, then (lateral) a_lon@h and a_lat@h per horizon."""
    names = [f"a@{horizon_name(h)}" for h in horizons]
    if lateral:
        names += [f"{c}@{horizon_name(h)}" for h in horizons for c in ("a_lon", "a_lat")]
    return names


def parse_target(name: str) -> tuple[str, float]:
    """(component "a" / "a_lon" / "a_lat", horizon in seconds) of a column name."""
    component, _, horizon = name.partition("@")
    return component, float(horizon.removesuffix("s"))


def frame_period_ms(df: pd.DataFrame) -> float | None:
    """The frame period (ms): the median of (timestamp step / frame step) between consecutive rows of
    a track; None when no track has two rows (no label can be made then)."""
    if len(df) < 2:
        return None
    d = df.sort_values(["tix", "frame"], kind="stable")
    same = d["tix"].to_numpy()[1:] == d["tix"].to_numpy()[:-1]
    dframe = np.diff(d["frame"].to_numpy(np.int64))[same]
    dts = np.diff(d["timestamp_ms"].to_numpy(np.float64))[same]
    ok = dframe > 0
    if not ok.any():
        return None
    return float(np.median(dts[ok] / dframe[ok]))


def horizon_frames(horizons: Sequence[float], period_ms: float, key: str = "horizons") -> list[int]:
    """Frames per horizon at ``period_ms``; an OptionError (``key``) for a horizon that is not a whole
    number of frames (within WHOLE_FRAME_TOLERANCE) or shorter than one frame."""
    out = []
    for h in horizons:
        frames = h * 1000.0 / period_ms
        k = int(round(frames))
        if k < 1 or abs(frames - k) > WHOLE_FRAME_TOLERANCE:
            raise OptionError(
                key,
                f"has {h:g} s, {frames:.3g} frames at this recording's frame period of {period_ms:g} ms; "
                "each horizon must be a whole number of frames",
            )
        out.append(k)
    return out


def future_rows(df: pd.DataFrame, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(index of the same track's row k frames later, found) per row of ``df`` (rows with ``tix``)."""
    tix = df["tix"].to_numpy(np.int64)
    frame = df["frame"].to_numpy(np.int64)
    if not len(frame):
        return np.zeros(0, np.int64), np.zeros(0, bool)
    f0 = frame.min()
    span = int(frame.max() - f0 + k + 1)
    key = tix * span + (frame - f0)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    want = key + k
    pos = np.minimum(np.searchsorted(skey, want), len(skey) - 1)
    return order[pos], skey[pos] == want


def frame_heading(df: pd.DataFrame) -> np.ndarray:
    """(N,) the direction of each participant's own frame: its heading, else its velocity direction
    (at least MIN_HEADING_SPEED), else NaN."""
    heading = df["heading"].to_numpy(np.float64)
    vx, vy = (pd.to_numeric(df[c], errors="coerce").to_numpy(np.float64) for c in ("vx", "vy"))
    moving = np.hypot(vx, vy) >= MIN_HEADING_SPEED
    fallback = np.where(moving, np.arctan2(vy, vx), np.nan)
    return np.where(np.isfinite(heading), heading, fallback)


def to_local(dx: np.ndarray, dy: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World vectors (dx, dy) in the frame of heading psi: R(-psi) (dx, dy) -> (along, left)."""
    c, s = np.cos(psi), np.sin(psi)
    return c * dx + s * dy, -s * dx + c * dy


def speed_label(df: pd.DataFrame, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, mask): (v(t + k) - v(t)) / dt over k frames, dt from the timestamps (the paper's label at k
    frames; build.labels is this at delta_frames)."""
    fut, found = future_rows(df, k)
    ts = df["timestamp_ms"].to_numpy(np.float64)
    v = df["speed"].to_numpy(np.float64)
    dt = (ts[fut] - ts) / 1000.0 if len(ts) else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = (v[fut] - v) / dt if len(ts) else np.zeros(0)
    mask = found & (dt > 0) & np.isfinite(y)
    return np.where(mask, y, 0.0), mask


def planar_label(df: pd.DataFrame, k: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a_lon, a_lat, mask): the velocity-vector change over k frames in the frame of psi at t."""
    fut, found = future_rows(df, k)
    if not len(fut):
        z = np.zeros(0)
        return z, z, z.astype(bool)
    ts = df["timestamp_ms"].to_numpy(np.float64)
    vx, vy = (pd.to_numeric(df[c], errors="coerce").to_numpy(np.float64) for c in ("vx", "vy"))
    dt = (ts[fut] - ts) / 1000.0
    with np.errstate(divide="ignore", invalid="ignore"):
        lon, lat = to_local((vx[fut] - vx) / dt, (vy[fut] - vy) / dt, psi)
    mask = found & (dt > 0) & np.isfinite(lon) & np.isfinite(lat)
    return np.where(mask, lon, 0.0), np.where(mask, lat, 0.0), mask


def future_displacement(df: pd.DataFrame, steps: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N, steps, 2) float32, (N, steps) bool): p(t + k) - p(t) in the frame of psi at t, k = 1..steps."""
    n = len(df)
    out: np.ndarray = np.zeros((n, steps, 2), np.float32)
    mask: np.ndarray = np.zeros((n, steps), bool)
    x, y = df["x"].to_numpy(np.float64), df["y"].to_numpy(np.float64)
    for k in range(1, steps + 1):
        fut, found = future_rows(df, k)
        if not n:
            break
        along, left = to_local(x[fut] - x, y[fut] - y, psi)
        ok = found & np.isfinite(along) & np.isfinite(left)
        out[:, k - 1, 0] = np.where(ok, along, 0.0)
        out[:, k - 1, 1] = np.where(ok, left, 0.0)
        mask[:, k - 1] = ok
    return out, mask


@dataclass
class SceneTargets:
    """The optional label tensors of one scene (numpy; build.py turns them into tensors)."""

    names: list[str]
    values: np.ndarray  # (N, K) float32
    mask: np.ndarray  # (N, K) bool
    future: np.ndarray | None  # (N, S, 2) float32, lateral only
    future_mask: np.ndarray | None  # (N, S) bool
    period_ms: float | None


def scene_targets(
    df: pd.DataFrame, horizons: Sequence[float], lateral: bool, period_ms: float | None = None
) -> SceneTargets:
    """The label columns of a scene's rows (sorted, with ``tix``: build.prepare_rows) for ``horizons``
    (seconds) and, with ``lateral``, the frame components and the future displacement. The horizons are
    frames at ``period_ms`` (the dataset's registered frame period), else at the period measured from
    the timestamps."""
    names = target_names(horizons, lateral)
    n = len(df)
    values: np.ndarray = np.zeros((n, len(names)), np.float32)
    mask: np.ndarray = np.zeros((n, len(names)), bool)
    period = period_ms if period_ms is not None else frame_period_ms(df)
    frames = horizon_frames(horizons, period) if period is not None else []
    future = future_mask = None
    psi = frame_heading(df) if lateral else np.zeros(n)
    if lateral:
        future, future_mask = future_displacement(df, max(frames) if frames else 0, psi)
    for j, k in enumerate(frames):
        a, m = speed_label(df, k)
        values[:, j], mask[:, j] = a, m
        if lateral:
            lon, lat, m = planar_label(df, k, psi)
            col = len(horizons) + 2 * j
            values[:, col], values[:, col + 1] = lon, lat
            mask[:, col], mask[:, col + 1] = m, m
    return SceneTargets(names, values, mask, future, future_mask, period)
