"""A synthetic PandaSet sequence, written in PandaSet's exact file layout and cuboid column dtypes.

Why: PandaSet cannot be shipped with the project, yet ``convert pandaset`` and ``dedup`` need data with
known answers (true velocities, which cuboids are duplicates). The scene is a road with two lanes in the
ego's direction and one oncoming lane, a left curve, parked cars, a parking lot (the density knob),
pedestrians on the sidewalk, cones and signs. Vehicles follow their lane with the Intelligent Driver
Model, so accelerations depend on the leader; the lead car of the ego's lane brakes for a while, and the
ego (in that lane) reacts. Objects in the forward lidar's field of view get a second cuboid (sensor_id 1,
its own uuid, ``cuboids.sibling_id`` pointing both ways, a slightly offset box), as in PandaSet.

Layout written under ``OUT/<seq>/``::

    annotations/cuboids/00.pkl.gz ... 79.pkl.gz   pickled DataFrames (CUBOID_DTYPES)
    lidar/poses.json        [{"position": {x, y, z}, "heading": {w, x, y, z}}, ...]
    lidar/timestamps.json   Unix seconds, ~10 Hz with jitter
    meta/timestamps.json    camera timestamps (lidar + a few ms)
    meta/gps.json           [{"lat", "long", "height", "xvel", "yvel"}, ...]
"""

from __future__ import annotations

import json
import math
import time
import uuid as uuidlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from sgpred.errors import OptionError
from sgpred.io import atomic_path, check_writable
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.synth.pandaset_options import SynthOptions
from sgpred.tracks import wrap_angle

STAGE = "synth-pandaset"

# Column order and dtypes of a real PandaSet cuboid pickle (annotations/cuboids/NN.pkl.gz).
CUBOID_DTYPES: dict[str, str] = {
    "uuid": "object",
    "label": "object",
    "yaw": "float64",
    "stationary": "bool",
    "camera_used": "int64",
    "position.x": "float64",
    "position.y": "float64",
    "position.z": "float64",
    "dimensions.x": "float64",
    "dimensions.y": "float64",
    "dimensions.z": "float64",
    "attributes.object_motion": "object",
    "cuboids.sibling_id": "object",
    "cuboids.sensor_id": "int64",
    "attributes.pedestrian_behavior": "object",
    "attributes.pedestrian_age": "object",
    "attributes.rider_status": "object",
}

LANE_WIDTH = 3.5
MAX_BRAKE = 5.0  # m/s^2, the most any simulated vehicle decelerates
EGO_LENGTH, EGO_WIDTH = 5.2, 2.0
GPS_ORIGIN = (37.7749, -122.4194)  # lat, long of the local frame's origin (San Francisco)

# (label, length, width, height) of vehicle kinds, with sampling weights for moving traffic.
_VEHICLES = [
    ("Car", 4.6, 1.85, 1.6, 0.70),
    ("Pickup Truck", 5.5, 2.0, 1.9, 0.12),
    ("Medium-sized Truck", 7.5, 2.4, 3.0, 0.06),
    ("Bus", 12.0, 2.55, 3.2, 0.04),
    ("Motorcycle", 2.1, 0.8, 1.4, 0.08),
]


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. ``density`` scales every object group; ``n_objects`` sets the total directly."""

    seed: int = 0
    n_frames: int = 80
    n_objects: int | None = None  # physical objects in the world (before duplicates); None: from density
    density: float = 1.0
    position_noise: float = 0.02  # m, annotation jitter (std) added to every cuboid centre
    annotate_range: float = 150.0  # m from the ego; farther objects are not annotated in that frame
    forward_fov_deg: float = 70.0  # forward lidar's horizontal field of view (duplicates inside it)
    forward_range: float = 120.0  # m
    gzip: bool = True  # .pkl.gz like the official release, else .pkl


@dataclass
class _Path:
    """A polyline parametrised by arc length: ``at(s)`` gives x, y, heading (arrays of the shape of s)."""

    xy: np.ndarray  # (n, 2)
    s: np.ndarray = field(init=False)
    h: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        d = np.diff(self.xy, axis=0)
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))])
        seg = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self.h = np.concatenate([seg[:1], 0.5 * (seg[1:] + seg[:-1]), seg[-1:]])

    def at(self, s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=np.float64)
        return (
            np.interp(s, self.s, self.xy[:, 0]),
            np.interp(s, self.s, self.xy[:, 1]),
            np.interp(s, self.s, self.h),
        )

    def offset(self, d: float) -> _Path:
        """The parallel line ``d`` metres to the left (negative: right)."""
        return _Path(self.xy + d * np.stack([-np.sin(self.h), np.cos(self.h)], axis=1))

    def reversed(self) -> _Path:
        return _Path(self.xy[::-1].copy())


def _reference_line(step: float = 0.5) -> _Path:
    """Straight 200 m along +x, a left curve (radius 70 m, 70 degrees), then straight 250 m."""
    l1, radius, angle, l2 = 200.0, 70.0, math.radians(70.0), 250.0
    a = np.arange(-l1, 0.0, step)
    pts = [np.stack([a, np.zeros_like(a)], axis=1)]
    th = np.arange(0.0, angle, step / radius)
    pts.append(np.stack([radius * np.sin(th), radius * (1 - np.cos(th))], axis=1))
    end = np.array([radius * math.sin(angle), radius * (1 - math.cos(angle))])
    b = np.arange(0.0, l2 + step, step)
    pts.append(end + b[:, None] * np.array([math.cos(angle), math.sin(angle)]))
    return _Path(np.concatenate(pts))


def _idm(s: np.ndarray, v: np.ndarray, lengths: np.ndarray, v_des: np.ndarray) -> np.ndarray:
    """IDM accelerations of one lane's vehicles, ordered front (index 0) to back; shapes (n,)."""
    a_max, b, t_head, s0, delta = 1.5, 2.0, 1.4, 2.0, 4.0
    acc = a_max * (1 - (np.maximum(v, 0) / v_des) ** delta)
    if len(s) > 1:
        gap = s[:-1] - s[1:] - 0.5 * (lengths[:-1] + lengths[1:])
        dv = v[1:] - v[:-1]
        s_star = s0 + np.maximum(0.0, v[1:] * t_head + v[1:] * dv / (2 * math.sqrt(a_max * b)))
        acc[1:] -= a_max * (s_star / np.maximum(gap, 0.1)) ** 2
    return acc


@dataclass
class _Object:
    """One physical object: per-frame pose and velocity, box size, label and attributes."""

    uuid: str
    label: str
    length: float
    width: float
    height: float
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    static_class: bool = False  # cones, signs: motion attribute NaN
    pedestrian: bool = False
    rider: str | float = math.nan
    dup_uuid: str = ""


@dataclass(frozen=True)
class SynthSequence:
    """A generated sequence in memory: cuboid frames, ego poses, timestamps, and the ground truth."""

    name: str
    frames: tuple[pd.DataFrame, ...]
    poses: list[dict]
    timestamps: np.ndarray  # (F,) Unix seconds
    gps: list[dict]
    truth: pd.DataFrame  # uuid, frame, x, y, heading, vx, vy, speed, duplicate, sensor_id (+ "ego" rows)


def _uuid(rng: np.random.Generator) -> str:
    return str(uuidlib.UUID(bytes=rng.bytes(16), version=4))


def _spread(rng: np.random.Generator, lo: float, hi: float, k: int) -> np.ndarray:
    """``k`` increasing positions in [lo, hi], evenly spaced with jitter (gaps >= 0.6 of the spacing)."""
    step = (hi - lo) / max(k, 1)
    return lo + step * (np.arange(k) + rng.uniform(0.1, 0.5, k))


def _counts(cfg: SynthConfig) -> dict[str, int]:
    base = {"lane0_ahead": 4, "lane0_behind": 2, "lane1": 5, "oncoming": 5, "parked": 8, "lot": 0,
            "pedestrians": 3, "cones": 4, "signs": 1}  # fmt: skip
    total = sum(base.values())
    scale = cfg.density if cfg.n_objects is None else cfg.n_objects / total
    caps = {"lane0_ahead": 8, "lane0_behind": 4, "lane1": 14, "oncoming": 14, "parked": 22, "pedestrians": 6}
    counts = {k: max(0, round(v * scale)) for k, v in base.items()}
    want = total * scale if cfg.n_objects is None else cfg.n_objects
    for k, cap in caps.items():
        counts[k] = min(counts[k], cap)
    counts["lot"] = max(0, round(want) - sum(counts.values()))  # overflow parks in the lot
    return counts


S_EGO0 = 170.0  # m, the ego's start along the reference line

_Track = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # x, y, heading, vx, vy per frame


def simulate_pandaset(cfg: SynthConfig = SynthConfig(), name: str = "001") -> SynthSequence:
    """Simulate one sequence (deterministic for ``cfg``); nothing is written.

    The steps draw from one generator in a fixed order (clock, moving traffic, parked cars, parking lot,
    pedestrians, cones and signs, world transform, duplicate ids, annotation noise), so a seed gives the
    same sequence every time.
    """
    rng = np.random.default_rng([cfg.seed, int(name) if name.isdigit() else 0])
    n = cfg.n_frames
    clock = _draw_clock(rng, n)
    counts = _counts(cfg)
    ref = _reference_line()
    objects, ego_truth = _moving_traffic(rng, ref, counts, clock)
    objects += _parked_cars(rng, ref, counts["parked"], n)
    objects += _parking_lot(rng, ref, counts["lot"], n)
    objects += _pedestrians(rng, ref, counts["pedestrians"], clock.t_rel)
    objects += _cones_and_signs(rng, ref, counts, n)
    ego = _transform_world(_RigidTransform.draw(rng), ego_truth, objects)
    _assign_duplicate_uuids(rng, objects)
    frames, truth_rows = _annotate_frames(objects, ego, cfg, rng)
    return SynthSequence(
        name, tuple(frames), _ego_poses(ego), clock.timestamps, _ego_gps(ego), _truth_table(truth_rows)
    )


@dataclass(frozen=True)
class _Clock:
    """Frame times: ``dts`` (n-1,) steps, ``t_rel`` (n,) seconds from the first frame, Unix ``timestamps``."""

    dts: np.ndarray
    t_rel: np.ndarray
    timestamps: np.ndarray


def _draw_clock(rng: np.random.Generator, n: int) -> _Clock:
    """~10 Hz lidar frames with jitter, starting at a random time of a random day."""
    dts = np.clip(0.1 + rng.normal(0, 0.0015, n - 1), 0.095, 0.105)
    t_rel = np.concatenate([[0.0], np.cumsum(dts)])
    timestamps = 1557539924.49981 + 86400.0 * rng.integers(0, 400) + rng.uniform(0, 3600) + t_rel
    return _Clock(dts, t_rel, timestamps)


# --- moving traffic: IDM platoons, one per lane ----------------------------------------------------


def _moving_traffic(
    rng: np.random.Generator, ref: _Path, counts: dict[str, int], clock: _Clock
) -> tuple[list[_Object], _Track]:
    """The vehicles of the two lanes in the ego's direction and the oncoming lane, and the ego's track."""
    lanes = {
        0: ref.offset(-LANE_WIDTH / 2),
        1: ref.offset(LANE_WIDTH / 2),
        2: ref.offset(1.5 * LANE_WIDTH).reversed(),
    }
    objects: list[_Object] = []
    ego_truth = None
    for lane_id, path in lanes.items():
        lane_objects, ego = _lane_traffic(rng, lane_id, path, counts, clock)
        objects += lane_objects
        if ego is not None:
            ego_truth = ego
    assert ego_truth is not None
    return objects, ego_truth


def _pick_vehicle(rng: np.random.Generator) -> tuple[str, float, float, float]:
    """A vehicle kind drawn by its weight, with a slightly varied length and width."""
    w = np.array([v[4] for v in _VEHICLES])
    label, length, width, height, _ = _VEHICLES[rng.choice(len(_VEHICLES), p=w / w.sum())]
    return label, length * rng.uniform(0.95, 1.05), width * rng.uniform(0.97, 1.03), height


def _lane_start(
    rng: np.random.Generator, lane_id: int, path: _Path, counts: dict[str, int]
) -> tuple[np.ndarray, int] | None:
    """Start positions (arc length, front to back) of a lane's vehicles and the ego's index (-1: not in
    this lane); None for an empty lane. Lane 0 holds the ego."""
    if lane_id == 0:
        n_ahead, n_behind = counts["lane0_ahead"], counts["lane0_behind"]
        ahead = _spread(rng, S_EGO0 + 20.0, S_EGO0 + 250.0, n_ahead)[::-1]
        behind = _spread(rng, S_EGO0 - 130.0, S_EGO0 - 20.0, n_behind)[::-1]
        return np.array([*ahead, S_EGO0, *behind]), n_ahead
    k = counts["lane1" if lane_id == 1 else "oncoming"]
    if k == 0:
        return None
    if lane_id == 1:
        s = _spread(rng, S_EGO0 - 110.0, S_EGO0 + 250.0, k)[::-1]
    else:  # the oncoming lane runs backwards: reference s in [S_EGO0 - 60, S_EGO0 + 300]
        s = _spread(rng, path.s[-1] - S_EGO0 - 300.0, path.s[-1] - S_EGO0 + 60.0, k)[::-1]
    return s, -1


def _lane_traffic(
    rng: np.random.Generator, lane_id: int, path: _Path, counts: dict[str, int], clock: _Clock
) -> tuple[list[_Object], _Track | None]:
    """One lane's platoon driven with IDM: its objects, and the ego's track if the ego drives in it."""
    start = _lane_start(rng, lane_id, path, counts)
    if start is None:
        return [], None
    s, ego_index = start
    kinds = [_pick_vehicle(rng) for _ in range(len(s))]
    if ego_index >= 0:
        kinds[ego_index] = ("ego", EGO_LENGTH, EGO_WIDTH, 1.8)
    lengths = np.array([k[1] for k in kinds])
    v_des = rng.uniform(11.0, 15.0, len(s))
    v_des[0] = max(v_des[0], 12.0)
    v = v_des * rng.uniform(0.75, 1.0, len(s))
    s_hist, v_hist = _drive_platoon(s, v, lengths, v_des, ego_index, clock)
    x, y, hd = path.at(s_hist)
    vx, vy = v_hist * np.cos(hd), v_hist * np.sin(hd)
    objects: list[_Object] = []
    ego = None
    for i, (label, length, width, height) in enumerate(kinds):
        if i == ego_index:
            ego = (x[:, i], y[:, i], hd[:, i], vx[:, i], vy[:, i])
            continue
        rider = "With Rider" if label == "Motorcycle" else math.nan
        objects.append(_Object(_uuid(rng), label, length, width, height, x[:, i], y[:, i], hd[:, i],
                               vx[:, i], vy[:, i], rider=rider))  # fmt: skip
    return objects, ego


def _drive_platoon(
    s: np.ndarray, v: np.ndarray, lengths: np.ndarray, v_des: np.ndarray, ego_index: int, clock: _Clock
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate IDM in 20 ms sub-steps; (frames, vehicles) positions and speeds at the frame times.

    With the ego in the lane (``ego_index`` > 0), its leader brakes from 2.5 s to 5 s and all behind react.
    """
    n = len(clock.t_rel)
    s_hist, v_hist = np.empty((n, len(s))), np.empty((n, len(s)))
    for f in range(n):
        s_hist[f], v_hist[f] = s, v
        if f == n - 1:
            break
        steps = max(1, math.ceil(clock.dts[f] / 0.02))
        h = clock.dts[f] / steps
        for sub in range(steps):
            t = clock.t_rel[f] + sub * h
            vd = v_des.copy()
            if ego_index > 0 and 2.5 <= t <= 5.0:
                vd[ego_index - 1] = 0.35 * v_des[ego_index - 1]  # the ego's leader brakes; all react
            a = _idm(s, v, lengths, vd)
            a = np.clip(a, -MAX_BRAKE, None)  # IDM far above its desired speed asks for the impossible
            a = np.maximum(a, -(v / h))  # no reversing
            s = s + v * h + 0.5 * a * h * h
            v = np.maximum(v + a * h, 0.0)
    return s_hist, v_hist


# --- static objects and pedestrians ----------------------------------------------------------------


def _static(
    rng: np.random.Generator,
    n: int,
    label: str,
    px: float,
    py: float,
    ph: float,
    size: tuple[float, float, float],
    **kw,
) -> _Object:
    """An object standing still at (px, py) with heading ph for all ``n`` frames."""
    z = np.zeros(n)
    return _Object(_uuid(rng), label, *size, z + px, z + py, z + ph, z.copy(), z.copy(), **kw)


def _parked_cars(rng: np.random.Generator, ref: _Path, k: int, n: int) -> list[_Object]:
    """``k`` cars and pickups parked along the right kerb, facing either way."""
    objects = []
    kerb = ref.offset(-LANE_WIDTH - 1.8)
    s_park = 60.0 + np.cumsum(rng.uniform(7.5, 11.0, k))
    for sp in s_park:
        label = "Car" if rng.random() < 0.8 else "Pickup Truck"
        px, py, ph = kerb.at(sp)
        size = (4.6 * rng.uniform(0.95, 1.05), 1.85, 1.6) if label == "Car" else (5.5, 2.0, 1.9)
        objects.append(
            _static(rng, n, label, float(px), float(py), float(ph) + rng.choice([0.0, math.pi]), size)
        )
    return objects


def _parking_lot(rng: np.random.Generator, ref: _Path, n_lot: int, n: int) -> list[_Object]:
    """``n_lot`` cars in rows of at most 40 beside the road (where high densities overflow to)."""
    objects = []
    rows = max(1, math.ceil(n_lot / 40))
    for i in range(n_lot):
        r, c = divmod(i, math.ceil(n_lot / rows))
        lot_row = ref.offset(-LANE_WIDTH - 12.0 - 6.5 * r)
        px, py, ph = lot_row.at(40.0 + 3.0 * c)
        objects.append(
            _static(rng, n, "Car", float(px), float(py), float(ph) + math.pi / 2, (4.5, 1.85, 1.6))
        )
    return objects


def _pedestrians(rng: np.random.Generator, ref: _Path, k: int, t_rel: np.ndarray) -> list[_Object]:
    """``k`` pedestrians walking on the sidewalk, each on its own line so none overlap."""
    objects = []
    for i in range(k):
        walk = ref.offset(-LANE_WIDTH - 4.5 - 0.9 * i)
        speed = rng.uniform(1.0, 1.6) * rng.choice([-1.0, 1.0])
        sp = S_EGO0 + rng.uniform(-20.0, 80.0) + speed * t_rel
        px, py, ph = walk.at(sp)
        ph = ph + (math.pi if speed < 0 else 0.0)
        vx, vy = abs(speed) * np.cos(ph), abs(speed) * np.sin(ph)
        objects.append(_Object(_uuid(rng), "Pedestrian", rng.uniform(0.5, 0.9), rng.uniform(0.5, 0.8), 1.7,
                               px, py, ph, vx, vy, pedestrian=True))  # fmt: skip
    return objects


def _cones_and_signs(rng: np.random.Generator, ref: _Path, counts: dict[str, int], n: int) -> list[_Object]:
    """Cones between the lane and the oncoming lane, construction signs beside the road."""
    objects = []
    median = ref.offset(LANE_WIDTH + 0.05)
    for i in range(counts["cones"]):
        px, py, ph = median.at(S_EGO0 + 30.0 + 5.0 * i)
        objects.append(
            _static(rng, n, "Cones", float(px), float(py), float(ph), (0.4, 0.4, 0.7), static_class=True)
        )
    for i in range(counts["signs"]):
        px, py, ph = ref.offset(-LANE_WIDTH - 3.2).at(S_EGO0 + 60.0 + 25.0 * i)
        objects.append(
            _static(
                rng,
                n,
                "Construction Signs",
                float(px),
                float(py),
                float(ph),
                (0.3, 0.9, 1.5),
                static_class=True,
            )
        )
    return objects


# --- the world frame, annotations and ego records --------------------------------------------------


@dataclass(frozen=True)
class _RigidTransform:
    """A rotation by ``rot`` then a shift, so nothing depends on axis alignment."""

    rot: float
    shift: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator) -> _RigidTransform:
        rot = rng.uniform(-math.pi, math.pi)
        shift = rng.uniform(-50.0, 50.0, 2)
        return cls(rot, shift)

    def __call__(self, x, y, h, vx, vy):
        c, s_ = math.cos(self.rot), math.sin(self.rot)
        return (
            c * x - s_ * y + self.shift[0],
            s_ * x + c * y + self.shift[1],
            h + self.rot,
            c * vx - s_ * vy,
            s_ * vx + c * vy,
        )


def _transform_world(tf: _RigidTransform, ego_truth: _Track, objects: list[_Object]) -> _Track:
    """Move the ego and every object (in place) into the world frame; returns the ego's track."""
    ex, ey, eh, evx, evy = tf(*ego_truth)
    eh = np.asarray(wrap_angle(eh))
    for o in objects:
        o.x, o.y, o.heading, o.vx, o.vy = tf(o.x, o.y, o.heading, o.vx, o.vy)
        o.heading = np.asarray(wrap_angle(o.heading))
    return ex, ey, eh, evx, evy


def _assign_duplicate_uuids(rng: np.random.Generator, objects: list[_Object]) -> None:
    """Moving objects and pedestrians get the uuid of their forward-lidar duplicate."""
    for o in objects:
        if not o.static_class and not _is_parked(o):
            o.dup_uuid = _uuid(rng)


def _annotate_frames(
    objects: list[_Object], ego: _Track, cfg: SynthConfig, rng: np.random.Generator
) -> tuple[list[pd.DataFrame], list[tuple]]:
    """Each frame's cuboids (objects within range of the ego, duplicates in the forward lidar's view),
    and the ground-truth rows (the ego's last in each frame)."""
    ex, ey, eh, evx, evy = ego
    frames: list[pd.DataFrame] = []
    truth_rows: list[tuple] = []
    for f in range(cfg.n_frames):
        rows_f: list[dict] = []
        for o in objects:
            rows_f += _object_cuboids(o, f, ego, cfg, rng, truth_rows)
        frames.append(_frame_df(rows_f))
        truth_rows.append(
            ("ego", f, ex[f], ey[f], eh[f], evx[f], evy[f], math.hypot(evx[f], evy[f]), False, -1)
        )
    return frames, truth_rows


def _object_cuboids(
    o: _Object, f: int, ego: _Track, cfg: SynthConfig, rng: np.random.Generator, truth_rows: list[tuple]
) -> list[dict]:
    """The cuboid rows of ``o`` in frame ``f`` (none, one, or it and its duplicate); appends their truth."""
    ex, ey, eh = ego[0], ego[1], ego[2]
    dx, dy = o.x[f] - ex[f], o.y[f] - ey[f]
    dist = math.hypot(dx, dy)
    if dist > cfg.annotate_range:
        return []
    half_fov = math.radians(cfg.forward_fov_deg) / 2
    bearing = math.remainder(math.atan2(dy, dx) - eh[f], 2 * math.pi)
    in_fwd = bool(o.dup_uuid) and abs(bearing) <= half_fov and dist <= cfg.forward_range
    speed = math.hypot(o.vx[f], o.vy[f])
    base = _cuboid_row(o, f, speed, bearing, dist, rng, cfg.position_noise)
    base["cuboids.sensor_id"] = 0 if in_fwd else -1
    base["cuboids.sibling_id"] = o.dup_uuid if in_fwd else "-"
    truth_rows.append((o.uuid, f, o.x[f], o.y[f], o.heading[f], o.vx[f], o.vy[f], speed, False, base["cuboids.sensor_id"]))  # fmt: skip
    if not in_fwd:
        return [base]
    truth_rows.append((o.dup_uuid, f, o.x[f], o.y[f], o.heading[f], o.vx[f], o.vy[f], speed, True, 1))
    return [base, _duplicate_row(base, o, rng)]


def _duplicate_row(base: dict, o: _Object, rng: np.random.Generator) -> dict:
    """The forward lidar's cuboid of ``o``: its own uuid, sibling ids both ways, a slightly offset box."""
    dup = dict(base)
    off = rng.normal(0.0, 0.06, 2)
    dup["uuid"], dup["cuboids.sensor_id"], dup["cuboids.sibling_id"] = o.dup_uuid, 1, o.uuid
    dup["position.x"] += off[0]
    dup["position.y"] += off[1]
    dup["dimensions.x"] *= rng.uniform(0.97, 1.03)
    dup["dimensions.y"] *= rng.uniform(0.97, 1.03)
    dup["yaw"] = math.remainder(dup["yaw"] + rng.normal(0.0, 0.01), 2 * math.pi)
    return dup


def _truth_table(rows: list[tuple]) -> pd.DataFrame:
    return pd.DataFrame(
        rows, columns=["uuid", "frame", "x", "y", "heading", "vx", "vy", "speed", "duplicate", "sensor_id"]
    )


def _ego_poses(ego: _Track) -> list[dict]:
    """lidar/poses.json entries; PandaSet's ego frame has +y forward, like the cuboids' yaw."""
    ex, ey, eh = ego[0], ego[1], ego[2]
    poses = []
    for f in range(len(ex)):
        q = (eh[f] - math.pi / 2) / 2
        poses.append({"position": {"x": float(ex[f]), "y": float(ey[f]), "z": 0.0},
                      "heading": {"w": math.cos(q), "x": 0.0, "y": 0.0, "z": math.sin(q)}})  # fmt: skip
    return poses


def _ego_gps(ego: _Track) -> list[dict]:
    """meta/gps.json entries: the ego's position around GPS_ORIGIN and its velocity."""
    ex, ey, _, evx, evy = ego
    lat0, lon0 = GPS_ORIGIN
    return [
        {
            "lat": lat0 + float(ey[f]) / 111_320.0,
            "long": lon0 + float(ex[f]) / (111_320.0 * math.cos(math.radians(lat0))),
            "height": 20.0,
            "xvel": float(evx[f]),
            "yvel": float(evy[f]),
        }
        for f in range(len(ex))
    ]


def _is_parked(o: _Object) -> bool:
    return not o.pedestrian and not np.any(np.hypot(o.vx, o.vy) > 0)


def _cuboid_row(o: _Object, f: int, speed: float, bearing: float, dist: float, rng, noise: float) -> dict:
    parked = _is_parked(o)
    if o.static_class or o.pedestrian:
        motion: str | float = math.nan
    else:
        motion = "Parked" if parked else ("Moving" if speed > 0.2 else "Stopped")
    camera = -1 if dist > 100.0 else int(((bearing + math.pi / 6) % (2 * math.pi)) // (math.pi / 3))
    nx, ny = rng.normal(0.0, noise, 2) if noise > 0 else (0.0, 0.0)
    return {
        "uuid": o.uuid,
        "label": o.label,
        "yaw": math.remainder(float(o.heading[f]) - math.pi / 2, 2 * math.pi),
        "stationary": bool(parked or o.static_class),
        "camera_used": camera,
        "position.x": float(o.x[f]) + nx,
        "position.y": float(o.y[f]) + ny,
        "position.z": o.height / 2,
        "dimensions.x": o.width,
        "dimensions.y": o.length,
        "dimensions.z": o.height,
        "attributes.object_motion": motion,
        "cuboids.sibling_id": "-",
        "cuboids.sensor_id": -1,
        "attributes.pedestrian_behavior": "Walking" if o.pedestrian else math.nan,
        "attributes.pedestrian_age": "Adult" if o.pedestrian else math.nan,
        "attributes.rider_status": o.rider,
    }


def _frame_df(rows: list[dict]) -> pd.DataFrame:
    """Rows in PandaSet's column order with its dtypes (object strings with NaN, not pandas' str dtype)."""
    data = {c: pd.Series([r[c] for r in rows], dtype=dt) for c, dt in CUBOID_DTYPES.items()}
    return pd.DataFrame(data)


def write_sequence(seq: SynthSequence, root: str | Path, *, gzip: bool = True) -> Path:
    """Write ``seq`` under ``root/<name>/`` in PandaSet's layout; returns the sequence folder."""
    out = Path(root) / seq.name
    cub = out / "annotations" / "cuboids"
    cub.mkdir(parents=True, exist_ok=True)
    (out / "lidar").mkdir(exist_ok=True)
    (out / "meta").mkdir(exist_ok=True)
    for f, df in enumerate(seq.frames):
        if gzip:  # mtime=0: byte-identical files for the same seed
            df.to_pickle(cub / f"{f:02d}.pkl.gz", compression={"method": "gzip", "mtime": 0})
        else:
            df.to_pickle(cub / f"{f:02d}.pkl", compression=None)
    (out / "lidar" / "poses.json").write_text(json.dumps(seq.poses))
    (out / "lidar" / "timestamps.json").write_text(json.dumps([float(t) for t in seq.timestamps]))
    (out / "meta" / "timestamps.json").write_text(json.dumps([float(t) + 0.004 for t in seq.timestamps]))
    (out / "meta" / "gps.json").write_text(json.dumps(seq.gps))
    return out


def generate_sequences(
    out: str | Path, cfg: SynthConfig, n_sequences: int = 1, *, progress: ProgressCallback | None = None
) -> list[SynthSequence]:
    """Simulate and write sequences ``001`` .. under ``out``; returns them (with their ground truth).

    ``progress`` hears of each sequence simulated (task "synth pandaset").
    """
    names = [f"{i + 1:03d}" for i in range(n_sequences)]
    seqs = [simulate_pandaset(cfg, name) for name in tracked(names, progress, "synth pandaset", n_sequences)]
    for seq in seqs:
        write_sequence(seq, out, gzip=cfg.gzip)
    return seqs


def generate_pandaset(
    out: str | Path,
    *,
    seed: int = 0,
    n_frames: int = 80,
    n_objects: int | None = None,
    density: float = 1.0,
    n_sequences: int = 1,
    position_noise: float = 0.02,
    gzip: bool = True,
) -> Path:
    """Write ``n_sequences`` synthetic sequences (``001``, ``002``, ...) under ``out``; returns ``out``.

    Deterministic for the arguments. ``n_objects`` is the number of physical objects per sequence
    (duplicates come on top); ``density`` scales the default mix (about 32 cuboids a frame at density 1,
    about 5 of them forward-lidar duplicates; ``n_objects=225`` gives about 195 a frame).
    """
    cfg = SynthConfig(seed=seed, n_frames=n_frames, n_objects=n_objects, density=density,
                      position_noise=position_noise, gzip=gzip)  # fmt: skip
    generate_sequences(out, cfg, n_sequences)
    return Path(out)


@dataclass(frozen=True)
class StageOptions(SynthOptions):
    """The declared options (``sgpred.synth.pandaset_options.SynthOptions``) and the generator's config."""

    def config(self) -> SynthConfig:
        return SynthConfig(
            seed=self.seed, n_frames=self.frames, n_objects=self.objects, density=self.density, gzip=self.gzip
        )


def synth_stage(
    out_dir: Path, options: StageOptions, *, force: bool = False, progress: ProgressCallback | None = None
) -> StageResult:
    """Write the sequences into ``out_dir`` (replaced whole; a folder that is not empty only with ``force``).

    ``counts``: ``sequences``, ``frames`` (all sequences), ``cuboids`` and ``duplicates`` (forward-lidar
    cuboids); ``info``: the ``seed``. There is no manifest: the folder is a raw dataset, like the release.
    """
    check_writable(out_dir, folder=True)
    if out_dir.exists() and any(out_dir.iterdir()) and not force:
        raise OptionError("force", f"is needed to replace {out_dir}: the folder is not empty")
    start = time.perf_counter()
    with atomic_path(out_dir) as tmp:
        seqs = generate_sequences(tmp, options.config(), options.sequences, progress=progress)
    counts = {
        "sequences": options.sequences,
        "frames": options.frames * options.sequences,
        "cuboids": sum(len(f) for s in seqs for f in s.frames),
        "duplicates": sum(int((f["cuboids.sensor_id"] == 1).sum()) for s in seqs for f in s.frames),
    }
    elapsed = time.perf_counter() - start
    return StageResult(STAGE, "done", out_dir, counts=counts, elapsed_s=elapsed, info={"seed": options.seed})
