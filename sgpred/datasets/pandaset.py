"""PandaSet sequences -> the common track table (one scene per sequence, ``pandaset_<seq>``).

A sequence folder holds ``annotations/cuboids/NN.pkl.gz`` (or ``.pkl``: a pickled pandas DataFrame per
frame), ``lidar/poses.json`` (the ego pose per frame) and ``lidar/timestamps.json`` (Unix seconds per
frame). The pickles are read with pandas directly (the official devkit does not install on current
Python). Reading a pickle runs code from the file: convert only data you trust, as with the devkit.

Conventions (checked on the real frame in tests):

- Cuboid ``yaw = 0`` points along +y, counter-clockwise, so ``heading = wrap(yaw + pi/2)``;
  ``length = dimensions.y``, ``width = dimensions.x``.
- The ego pose quaternion uses the same body convention (+y forward): ``heading = wrap(yaw_q + pi/2)``
  where ``yaw_q`` is the quaternion's rotation about z. (On the real frame the forward lidar's cuboids
  lie ahead along this heading.)
- PandaSet has no velocities: per contiguous run of frames of a track, the positions are low-passed with
  a zero-phase Butterworth filter (``scipy.signal.sosfiltfilt``), then differentiated with ``np.gradient``
  over the real lidar timestamps (second-order central differences on the uneven grid). Runs too short
  for the filter's padding fall back to plain differences; one-frame runs get velocity 0. Both counted.
- Velocities are computed on whole tracks first; only then are objects farther than ``max_range`` from the
  ego (in that frame) dropped, so the cut does not shorten the filter's input.

Bad input (no poses, an unreadable pickle or one that is not a DataFrame, missing columns, non-numeric
boxes, frame counts that do not match the poses or timestamps) raises ``DataError`` naming the file. A box
that is NaN, infinite or beyond the physical bounds of ``sgpred.datasets.bounds`` (and, after the
velocities, a row faster than its speed bound) is dropped and counted by reason (``BOX_FAULTS``).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.datasets import bounds
from sgpred.datasets.base import ConvertSummary, DatasetAdapter, UnitPlan
from sgpred.datasets.bounds import DropTally
from sgpred.datasets.pandaset_options import EGO_LENGTH as EGO_LENGTH  # re-exported: the ego box
from sgpred.datasets.pandaset_options import EGO_WIDTH as EGO_WIDTH
from sgpred.datasets.pandaset_options import ConvertOptions
from sgpred.errors import DataError, OptionError
from sgpred.tracks import AgentType, MotionState, safe_scene_id, to_table, wrap_angle, write_scene
from sgpred.workspace import files_fingerprint

DATASET = "pandaset"

# PandaSet label -> agent_type. Vehicle-like classes that drive in lanes map to car/truck/bus/motorcycle.
LABEL_TYPES: dict[str, str] = {
    "Car": AgentType.CAR,
    "Pickup Truck": AgentType.CAR,
    "Emergency Vehicle": AgentType.CAR,
    "Medium-sized Truck": AgentType.TRUCK,
    "Semi-truck": AgentType.TRUCK,
    "Other Vehicle - Construction Vehicle": AgentType.TRUCK,
    "Bus": AgentType.BUS,
    "Motorcycle": AgentType.MOTORCYCLE,
    "Motorized Scooter": AgentType.MOTORCYCLE,
    "Bicycle": AgentType.BICYCLE,
    "Other Vehicle - Pedicab": AgentType.BICYCLE,
    "Pedestrian": AgentType.PEDESTRIAN,
    "Pedestrian with Object": AgentType.PEDESTRIAN,
    "Personal Mobility Device": AgentType.OTHER,
    "Other Vehicle - Uncommon": AgentType.OTHER,
    "Train": AgentType.OTHER,
    "Trolley": AgentType.OTHER,
    "Tram / Subway": AgentType.OTHER,
    "Animals - Bird": AgentType.OTHER,
    "Animals - Other": AgentType.OTHER,
}
# Things that never move on their own: dropped unless keep_static (then stored as ``other``).
STATIC_LABELS: frozenset[str] = frozenset(
    {
        "Cones",
        "Signs",
        "Construction Signs",
        "Pylons",
        "Road Barriers",
        "Temporary Construction Barriers",
        "Rolling Containers",
        "Towed Object",
    }
)
MOTION_STATES = {"Parked": MotionState.PARKED, "Stopped": MotionState.STOPPED, "Moving": MotionState.MOVING}

REQUIRED_COLUMNS = ("uuid", "label", "yaw", "position.x", "position.y", "dimensions.x", "dimensions.y")
BOX_COLUMNS = ("yaw", "position.x", "position.y", "dimensions.x", "dimensions.y")
# Read when present (null otherwise): old exports lack the dual-lidar columns.
OPTIONAL_COLUMNS = ("attributes.object_motion", "cuboids.sensor_id", "cuboids.sibling_id")

EGO_ID = "ego"
EGO_MOVING_SPEED = 0.3  # m/s; the ego's motion_state is "moving" at or above, "stopped" below

_FRAME_FILE = re.compile(r"^(\d+)\.pkl(\.gz)?$")

# Why a cuboid was dropped (the first listed fault wins), as INTERACTION's reasons where they agree; after
# the velocities, rows faster than sgpred.datasets.bounds.MAX_SPEED are dropped as velocity_out_of_range.
BOX_FAULTS = ("nan_position", bounds.POSITION_OUT_OF_RANGE, bounds.BAD_SIZE, "nan_heading")


@dataclass
class SequenceResult:
    """What one sequence contributed (picklable; travels back from worker processes)."""

    scene: dict[str, Any]  # a row of SCENE_SCHEMA
    frames: int = 0
    tracks: int = 0
    rows: int = 0
    cuboids_in: int = 0
    dropped_static: int = 0
    dropped_range: int = 0
    filtered_runs: int = 0
    short_runs: int = 0  # too short to filter: plain differences
    single_frame_runs: int = 0  # velocity 0
    unknown_labels: Counter[str] = field(default_factory=Counter)
    dropped: dict[str, int] = field(default_factory=dict)  # faulty rows by reason (BOX_FAULTS, speed)
    first_dropped: dict[str, str] = field(default_factory=dict)  # reason -> "file row N (uuid ...)"


# --- discovery -------------------------------------------------------------------------------------


def discover_sequences(root: str | Path) -> tuple[list[Path], list[Path]]:
    """(sequence folders, other folders) under ``root``, sorted by name: a sequence has
    ``annotations/cuboids/`` (symlinked folders are followed); the other folders (hidden ones not
    listed) are skipped.
    ``root`` itself is the one sequence when it is one; DataError when there is none."""
    root = Path(root)
    if not root.exists():
        raise DataError("not found", path=root)
    if (root / "annotations" / "cuboids").is_dir():
        return [root], []
    if not root.is_dir():
        raise DataError("expected a PandaSet folder (sequences 001/, 002/, ...)", path=root)
    folders = sorted(d for d in root.iterdir() if d.is_dir())
    seqs = [d for d in folders if (d / "annotations" / "cuboids").is_dir()]
    if not seqs:
        raise DataError("no PandaSet sequences here (folders with annotations/cuboids/)", path=root)
    return seqs, [d for d in folders if d not in seqs and not d.name.startswith(".")]


def skipped_warning(skipped: Sequence[Path]) -> list[str]:
    """The warning for folders beside the sequences that have no cuboid annotations (none: no warning)."""
    if not skipped:
        return []
    names = ", ".join(d.name for d in skipped[:5]) + (", ..." if len(skipped) > 5 else "")
    return [
        f"skipped {len(skipped)} folder(s) in {skipped[0].parent} without annotations/cuboids/ "
        f"(no labels to convert): {names}"
    ]


def frame_files(seq: Path) -> list[Path]:
    """The cuboid pickles of a sequence in frame order; frame numbers must run 0..n-1."""
    folder = seq / "annotations" / "cuboids"
    found: dict[int, Path] = {}
    for p in folder.iterdir():
        m = _FRAME_FILE.match(p.name)
        if m is None:
            continue
        i = int(m.group(1))
        if i not in found or p.name.endswith(".gz"):  # both present: the official .pkl.gz wins
            found[i] = p
    if not found:
        raise DataError("no cuboid pickles (NN.pkl.gz or NN.pkl)", path=folder)
    missing = sorted(set(range(max(found) + 1)) - set(found))
    if missing:
        raise DataError(f"cuboid frames are not contiguous: frame {missing[0]:02d} missing", path=folder)
    return [found[i] for i in range(len(found))]


# --- reading raw files ------------------------------------------------------------------------------


def _read_json(path: Path, what: str):
    if not path.exists():
        raise DataError(f"no {what} ({path.parent.name}/{path.name} missing)", path=path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"not valid JSON: {exc}", path=path) from exc


def read_poses(seq: Path) -> np.ndarray:
    """Ego poses as an array (F, 3): x, y, heading (rad from +x)."""
    path = seq / "lidar" / "poses.json"
    raw = _read_json(path, "ego poses")
    if not isinstance(raw, list) or not raw:
        raise DataError("expected a non-empty list of poses", path=path)
    out = np.empty((len(raw), 3))
    for i, pose in enumerate(raw):
        try:
            p, q = pose["position"], pose["heading"]
            x, y = float(p["x"]), float(p["y"])
            w, qx, qy, qz = (float(q[k]) for k in ("w", "x", "y", "z"))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"pose lacks position x/y or heading w/x/y/z ({exc})", path=path, key=i) from exc
        yaw_q = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        out[i] = (x, y, yaw_q + math.pi / 2)
    if not np.isfinite(out).all():
        raise DataError("non-finite ego pose", path=path, key=int(np.where(~np.isfinite(out).all(1))[0][0]))
    far = ~bounds.position_in_range(out[:, 0], out[:, 1])
    if far.any():
        raise DataError(
            f"ego pose beyond {bounds.MAX_ABS_POSITION:g} m", path=path, key=int(np.flatnonzero(far)[0])
        )
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def read_timestamps(seq: Path) -> np.ndarray:
    """Lidar timestamps (F,), Unix seconds, strictly increasing."""
    path = seq / "lidar" / "timestamps.json"
    raw = _read_json(path, "lidar timestamps")
    try:
        t = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError("expected a list of numbers (Unix seconds)", path=path) from exc
    if t.ndim != 1 or t.size == 0:
        raise DataError("expected a non-empty list of numbers (Unix seconds)", path=path)
    bad = np.where(~np.isfinite(t))[0]
    if bad.size:
        raise DataError("non-finite timestamp", path=path, key=int(bad[0]))
    back = np.where(np.diff(t) <= 0)[0]
    if back.size:
        raise DataError("timestamps do not increase", path=path, key=int(back[0] + 1))
    return t


def read_cuboids(path: Path, drops: DropTally | None = None) -> pd.DataFrame:
    """One frame's cuboid DataFrame, checked: required columns, numeric boxes, unique uuids. Boxes that
    are NaN, infinite or beyond the physical bounds (``box_faults``) are dropped, counted in ``drops``."""
    try:
        df = pd.read_pickle(path)
    except Exception as exc:  # noqa: BLE001  (any unpickling failure is bad input)
        raise DataError(f"not a readable pickle ({type(exc).__name__}: {exc})", path=path) from exc
    if not isinstance(df, pd.DataFrame):
        raise DataError(f"pickle holds a {type(df).__name__}, not a pandas DataFrame", path=path)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"cuboid table lacks column(s) {', '.join(missing)}", path=path)
    df = df.reset_index(drop=True)
    for c in BOX_COLUMNS:
        values = pd.to_numeric(df[c], errors="coerce").astype(np.float64)
        bad = np.flatnonzero(values.isna().to_numpy() & df[c].notna().to_numpy())
        if bad.size:
            i = int(bad[0])
            raise DataError(
                f"non-numeric {c} ({df[c].iloc[i]!r}; uuid {df['uuid'].iloc[i]})", path=path, key=f"row {i}"
            )
        df[c] = values
    fault = box_faults(df)
    if (fault >= 0).any():
        for code in np.unique(fault[fault >= 0]):
            rows = np.flatnonzero(fault == code)
            if drops is not None:
                drops.add(
                    BOX_FAULTS[code], len(rows), f"{path} row {rows[0]} (uuid {df['uuid'].iloc[rows[0]]})"
                )
        df = df[fault < 0].reset_index(drop=True)
    dup = df["uuid"].duplicated()
    if dup.any():
        i = int(np.where(dup)[0][0])
        raise DataError(f"uuid {df['uuid'].iloc[i]} twice in one frame", path=path, key=f"row {i}")
    return df


def box_faults(df: pd.DataFrame) -> np.ndarray:
    """(N,) int: index into BOX_FAULTS of each cuboid's first fault, -1 for a good one."""
    x, y = df["position.x"].to_numpy(), df["position.y"].to_numpy()
    dx, dy = df["dimensions.x"].to_numpy(), df["dimensions.y"].to_numpy()
    checks = [  # in BOX_FAULTS order
        ~(np.isfinite(x) & np.isfinite(y)),
        ~bounds.position_in_range(x, y),
        ~(np.isfinite(dx) & np.isfinite(dy) & bounds.size_ok(dx) & bounds.size_ok(dy)),
        ~np.isfinite(df["yaw"].to_numpy()),
    ]
    fault: np.ndarray = np.full(len(df), -1, dtype=np.int64)
    for code in range(len(checks) - 1, -1, -1):  # the first listed fault wins
        fault[checks[code]] = code
    return fault


# --- velocity ---------------------------------------------------------------------------------------


def filter_padlen(order: int) -> int:
    """``sosfiltfilt``'s default padding for a Butterworth low-pass of ``order``; runs need more samples."""
    n_sections = (order + 1) // 2
    return 3 * (2 * n_sections + 1 - (1 if order % 2 else 0))


def velocities(t: np.ndarray, xy: np.ndarray, order: int, cutoff_hz: float) -> tuple[np.ndarray, str]:
    """Velocity (n, 2) of one contiguous run sampled at times ``t`` (n,), positions ``xy`` (n, 2).

    The positions are low-passed first (zero-phase, odd padding, so a constant velocity passes unchanged
    up to the run's ends), then differentiated over the real timestamps. Filtering positions rather than
    differenced velocities lowered the error at the ends of a run (RMSE 0.18 -> 0.13 m/s on a synthetic
    sequence; docs/pandaset.md).
    The filter treats the slightly jittered samples as evenly spaced at their median interval.
    Returns the velocity and how it was made: ``"filtered"``, ``"plain"`` (too short) or ``"single"``.
    """
    from scipy.signal import butter, sosfiltfilt

    n = len(t)
    if n == 1:
        return np.zeros((1, 2)), "single"
    if n <= filter_padlen(order):
        return np.gradient(xy, t, axis=0), "plain"
    fs = 1.0 / float(np.median(np.diff(t)))
    if cutoff_hz >= fs / 2:
        raise OptionError("cutoff_hz", f"{cutoff_hz} is not below half the frame rate ({fs / 2:.3g} Hz)")
    sos = butter(order, cutoff_hz, fs=fs, output="sos")
    origin = xy.mean(axis=0)
    smooth = sosfiltfilt(sos, xy - origin, axis=0)
    return np.gradient(smooth, t, axis=0), "filtered"


# --- one sequence -----------------------------------------------------------------------------------


def read_sequence(
    seq: Path, drops: DropTally | None = None
) -> tuple[pd.DataFrame, np.ndarray, np.ndarray, list[Path]]:
    """All cuboids of a sequence (with a ``frame`` column; faulty boxes dropped into ``drops``), the ego
    poses (F, 3), the timestamps (F,) and the cuboid files (F,)."""
    files = frame_files(seq)
    poses = read_poses(seq)
    t = read_timestamps(seq)
    if len(poses) != len(files):
        raise DataError(
            f"{len(poses)} poses but {len(files)} cuboid frames", path=seq / "lidar" / "poses.json"
        )
    if len(t) != len(files):
        raise DataError(
            f"{len(t)} timestamps but {len(files)} cuboid frames", path=seq / "lidar" / "timestamps.json"
        )
    frames = []
    for i, path in enumerate(files):
        df = read_cuboids(path, drops)
        cols = [c for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if c in df.columns]
        df = df[cols].copy()
        df["frame"] = i
        frames.append(df)
    cub = pd.concat(frames, ignore_index=True)
    for c in OPTIONAL_COLUMNS:
        if c not in cub.columns:
            cub[c] = None
    return cub, poses, t, files


def drop_static(cub: pd.DataFrame, keep_static: bool) -> tuple[pd.DataFrame, pd.Series, int]:
    """The cuboids (less the static ones unless ``keep_static``), their labels as text, and how many
    static cuboids were dropped."""
    labels = cub["label"].astype(str)
    if keep_static:
        return cub, labels, 0
    static = labels.isin(STATIC_LABELS).to_numpy()
    return cub[~static].reset_index(drop=True), labels[~static].reset_index(drop=True), int(static.sum())


def unknown_labels(labels: pd.Series) -> Counter[str]:
    """How often each label outside LABEL_TYPES and STATIC_LABELS occurs (stored as agent_type other)."""
    known = labels.isin(LABEL_TYPES.keys()) | labels.isin(STATIC_LABELS)
    return Counter(labels[~known].tolist())


def object_rows(cub: pd.DataFrame, labels: pd.Series) -> pd.DataFrame:
    """The cuboids as track rows without velocities: agent type, box, motion state, lidar columns."""
    agent = labels.map(LABEL_TYPES).fillna(AgentType.OTHER.value).astype(str)
    sensor = pd.to_numeric(cub["cuboids.sensor_id"], errors="coerce")
    sibling = cub["cuboids.sibling_id"].where(cub["cuboids.sibling_id"].notna(), None)
    sibling = sibling.map(lambda s: None if s is None or str(s) in ("-", "", "nan") else str(s))
    motion = cub["attributes.object_motion"].map(MOTION_STATES)
    return pd.DataFrame(
        {
            "track_id": cub["uuid"].astype(str),
            "frame": cub["frame"].astype(np.int64),
            "agent_type": agent,
            "x": cub["position.x"],
            "y": cub["position.y"],
            "heading": wrap_angle(cub["yaw"].to_numpy() + np.pi / 2),
            "length": cub["dimensions.y"],
            "width": cub["dimensions.x"],
            "motion_state": motion.astype(object).where(motion.notna(), None),
            "is_ego": False,
            "sensor_id": sensor.astype("Int16"),
            "sibling_id": sibling,
        }
    )


def ego_rows(poses: np.ndarray, opts: ConvertOptions) -> pd.DataFrame:
    """The ego as track ``ego``, one row per frame, in the object rows' columns."""
    n = len(poses)
    return pd.DataFrame(
        {
            "track_id": EGO_ID,
            "frame": np.arange(n, dtype=np.int64),
            "agent_type": AgentType.CAR.value,
            "x": poses[:, 0],
            "y": poses[:, 1],
            "heading": poses[:, 2],
            "length": opts.ego_length,
            "width": opts.ego_width,
            "motion_state": None,
            "is_ego": True,
            "sensor_id": pd.array([pd.NA] * n, dtype="Int16"),
            "sibling_id": None,
        }
    )


def run_velocities(df: pd.DataFrame, t: np.ndarray, opts: ConvertOptions) -> tuple[np.ndarray, Counter[str]]:
    """Velocity (N, 2) of rows sorted by track, frame, per contiguous run of frames of each track
    (``velocities``), and how many runs were made each way."""
    frame = df["frame"].to_numpy()
    tid = df["track_id"].to_numpy()
    new_run: np.ndarray = np.ones(len(df), dtype=bool)
    new_run[1:] = (tid[1:] != tid[:-1]) | (frame[1:] != frame[:-1] + 1)
    starts = np.flatnonzero(new_run)
    ends: np.ndarray = np.append(starts[1:], len(df))
    xy = df[["x", "y"]].to_numpy()
    vel = np.empty_like(xy)
    kinds: Counter[str] = Counter()
    for a, b in zip(starts, ends, strict=True):
        vel[a:b], kind = velocities(t[frame[a:b]], xy[a:b], opts.filter_order, opts.cutoff_hz)
        kinds[kind] += 1
    return vel, kinds


def add_velocities(df: pd.DataFrame, vel: np.ndarray) -> None:
    """Set vx, vy and speed, and the ego's motion state from its speed (in place)."""
    df["vx"], df["vy"] = vel[:, 0], vel[:, 1]
    df["speed"] = np.hypot(vel[:, 0], vel[:, 1])
    is_ego = df["is_ego"].to_numpy()
    df.loc[is_ego, "motion_state"] = np.where(
        df.loc[is_ego, "speed"] >= EGO_MOVING_SPEED, MotionState.MOVING.value, MotionState.STOPPED.value
    )


def drop_fast(df: pd.DataFrame, files: Sequence[Path], drops: DropTally) -> pd.DataFrame:
    """The rows at most sgpred.datasets.bounds.MAX_SPEED fast; the others are counted in ``drops``."""
    fast = ~bounds.speed_in_range(df["vx"].to_numpy(), df["vy"].to_numpy())
    if not fast.any():
        return df
    i = int(np.flatnonzero(fast)[0])
    where = f"{files[int(df['frame'].iloc[i])]} (track {df['track_id'].iloc[i]})"
    drops.add(bounds.VELOCITY_OUT_OF_RANGE, int(fast.sum()), where)
    return df[~fast].reset_index(drop=True)


def cut_range(df: pd.DataFrame, poses: np.ndarray, max_range: float) -> tuple[pd.DataFrame, int]:
    """The rows within ``max_range`` of the ego in the same frame (the ego itself is at distance 0), and
    how many were dropped."""
    xy = df[["x", "y"]].to_numpy()
    frame = df["frame"].to_numpy()
    dist = np.hypot(xy[:, 0] - poses[frame, 0], xy[:, 1] - poses[frame, 1])
    keep = dist <= max_range
    return df[keep].reset_index(drop=True), int((~keep).sum())


def convert_sequence(seq: Path, opts: ConvertOptions) -> tuple[pd.DataFrame, SequenceResult]:
    """One sequence as track rows (TRACK_COLUMNS order) and its counts; nothing is written.

    read (faulty boxes dropped) -> drop static -> object and ego rows -> velocities on whole tracks ->
    drop rows beyond the speed bound -> range cut -> timestamps.
    """
    seq = Path(seq)
    drops = DropTally()
    cub, poses, t, files = read_sequence(seq, drops)
    scene = safe_scene_id(DATASET, seq.name)
    res = SequenceResult(scene={}, frames=len(t), cuboids_in=len(cub) + sum(drops.counts.values()))
    cub, labels, res.dropped_static = drop_static(cub, opts.keep_static)
    res.unknown_labels = unknown_labels(labels)
    obj = object_rows(cub, labels)
    if (obj["track_id"] == EGO_ID).any():
        raise DataError(f"a cuboid has uuid {EGO_ID!r}, reserved for the ego track", path=seq)
    df = pd.concat([obj, ego_rows(poses, opts)], ignore_index=True)
    df = df.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)
    vel, kinds = run_velocities(df, t, opts)
    res.filtered_runs, res.short_runs, res.single_frame_runs = (
        kinds["filtered"],
        kinds["plain"],
        kinds["single"],
    )
    add_velocities(df, vel)
    df = drop_fast(df, files, drops)
    res.dropped, res.first_dropped = dict(sorted(drops.counts.items())), dict(sorted(drops.first.items()))
    df, res.dropped_range = cut_range(df, poses, opts.max_range)
    df["timestamp_ms"] = np.rint(t[df["frame"].to_numpy()] * 1000.0).astype(np.int64)
    df["dataset"], df["scene"], df["location"] = DATASET, scene, ""
    res.rows, res.tracks = len(df), int(df["track_id"].nunique())
    res.scene = {
        "dataset": DATASET,
        "scene": scene,
        "location": "",
        "map_path": None,
        "source": str(seq.resolve()),
        "split": None,
        "tracks": res.tracks,
        "rows": res.rows,
        "frames": res.frames,
    }
    return df, res


@dataclass(frozen=True)
class Job:
    """One sequence to convert into ``out`` (a track folder being written)."""

    seq: Path
    out: Path
    opts: ConvertOptions


def convert_job(job: Job) -> SequenceResult:
    """Convert one sequence and write its scene file (top-level: runs in worker processes)."""
    df, res = convert_sequence(job.seq, job.opts)
    write_scene(to_table(df, source=job.seq), job.out)
    return res


def totals(results: list[SequenceResult]) -> dict[str, Any]:
    """Counts over all sequences, for the manifest and the summary."""
    unknown: Counter = Counter()
    dropped: Counter = Counter()
    for r in results:
        unknown.update(r.unknown_labels)
        dropped.update(r.dropped)
    keys = ("frames", "tracks", "rows", "cuboids_in", "dropped_static", "dropped_range", "filtered_runs",
            "short_runs", "single_frame_runs")  # fmt: skip
    out = {"scenes": len(results), **{k: sum(getattr(r, k) for r in results) for k in keys}}
    out["unknown_labels"] = dict(sorted(unknown.items()))
    out["dropped_invalid"] = sum(dropped.values())
    out["dropped_by_reason"] = dict(sorted(dropped.items()))
    return out


def input_fingerprint(seqs: list[Path]) -> str:
    """Fingerprint of the files the conversion reads (cuboid pickles, poses, timestamps), by name
    (relative to the sequences' common folder), size and content (``sgpred.workspace.files_fingerprint``:
    a dataset moved or copied whole keeps it); a real sequence's point clouds and camera images are not
    walked."""
    files = [
        f
        for seq in seqs
        for f in (*frame_files(seq), seq / "lidar" / "poses.json", seq / "lidar" / "timestamps.json")
    ]
    root = (
        os.path.commonpath([os.path.abspath(s.parent) for s in seqs]) if seqs else None
    )  # names keep the sequence
    return files_fingerprint(files, root=root)


def params(root: Path, opts: ConvertOptions) -> dict[str, Any]:
    return {"dataset": DATASET, "root": str(Path(root).resolve()), **asdict(opts)}


def result_warnings(counts: dict[str, Any], filter_order: int) -> list[str]:
    """The warnings over all sequences: unknown labels, and runs too short for the velocity filter."""
    warnings = [
        f"{n} cuboid(s) of unknown label {label!r} stored as agent_type 'other'"
        for label, n in counts["unknown_labels"].items()
    ]
    if counts["short_runs"] or counts["single_frame_runs"]:
        warnings.append(
            f"{counts['short_runs']} track run(s) too short to filter (<= {filter_padlen(filter_order)} "
            f"frames) used plain differences; {counts['single_frame_runs']} one-frame run(s) got velocity 0"
        )
    return warnings


class PandaSetAdapter:
    """PandaSet as a ``sgpred.datasets.base.DatasetAdapter``: one unit per sequence folder."""

    name = DATASET
    options_type = ConvertOptions
    convert_unit = staticmethod(convert_job)
    map_hint = "PandaSet has no lane maps"  # its scenes have no location, so none is ever missing

    def params(self, root: Path, options: ConvertOptions) -> dict[str, Any]:
        return params(root, options)

    def discover(self, root: Path, options: ConvertOptions) -> UnitPlan:
        seqs, skipped = discover_sequences(root)
        return UnitPlan(Path(root), tuple(seqs), tuple(seqs), tuple(skipped_warning(skipped)))

    def input_fingerprints(self, plan: UnitPlan) -> dict[str, str]:
        return {"root": input_fingerprint(list(plan.units))}

    def jobs(self, plan: UnitPlan, out: Path, options: ConvertOptions) -> list[Job]:
        return [Job(seq, out, options) for seq in plan.units]

    def scene_rows(self, result: SequenceResult) -> list[dict[str, Any]]:
        return [result.scene]

    def summarize(
        self, plan: UnitPlan, options: ConvertOptions, results: Sequence[SequenceResult]
    ) -> ConvertSummary:
        counts = totals(list(results))
        warnings = [
            f"{r.scene['scene']}: {line}"
            for r in results
            for line in DropTally(Counter(r.dropped), r.first_dropped).warnings("row")
        ]
        return ConvertSummary(counts, {}, (*warnings, *result_warnings(counts, options.filter_order)))


ADAPTER: DatasetAdapter[ConvertOptions, UnitPlan, Job, SequenceResult] = PandaSetAdapter()
