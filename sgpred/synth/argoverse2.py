"""Synthetic Argoverse 2 motion-forecasting scenarios in the released layout, for the demo and the tests.

Layout written under ``OUT/`` (``splits`` names the folders; scenario i goes into ``splits[i % n]``, or
straight under OUT when ``splits`` is empty)::

    train/<scenario_id>/scenario_<scenario_id>.parquet      scenario_schema(); by track_id, timestep
    train/<scenario_id>/log_map_archive_<scenario_id>.json  lane_segments, drivable_areas, crossings
    val/...  test/...

Each scenario is 11 s at 10 Hz (timesteps 0-109, ``observed`` for 0-49; a ``test`` scenario holds only the
observed 5 s, like the release) on its own map: a straight two-lane eastbound road (dashed white between
the lanes, a bike lane to the right behind a solid line), a two-way road crossing it at an intersection
(opposite lanes named as left neighbours across a double yellow line, as AV2 does), and a right-turn lane
from the main road's right lane onto the southbound lane (a merge). Vehicles on the main road follow
their leader with the Intelligent Driver Model; vehicles on the crossing road stop at the line and go
when the main road is clear for ``CROSS_GAP`` s; one main-road vehicle is the ego (``AV``); a cyclist
rides the bike lane, a pedestrian walks the sidewalk, a parked object is ``static``. Of the vehicles seen
all 110 timesteps one is the focal track (``object_category`` 3) and up to two are scored (2); others seen
throughout are unscored (1), the rest fragments (0). The same arguments give byte-identical files.
"""

from __future__ import annotations

import functools
import json
import math
import uuid as uuidlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.synth.argoverse2_options import StageOptions, check_splits
from sgpred.workspace import Stage, StageRun, refuse_foreign_folder

STAGE = "synth-argoverse2"
STEPS = 110  # 11 s at 10 Hz
OBSERVED = 50  # the first 5 s are observed
DT = 0.1
WARMUP = 20  # simulated steps before timestep 0
CITIES = ("austin", "dearborn", "miami", "palo-alto", "pittsburgh", "washington-dc")
LANE_WIDTH = 3.5
BIKE_WIDTH = 1.5
CROSS_GAP = 5.0  # s: a crossing vehicle goes when no main-road vehicle reaches the box sooner
BOX = 6.0  # m: the intersection box is |x| <= BOX on the main road, |y| <= ... on the crossing road
ORIGIN = (2150.0, -640.0)  # where the map's intersection lies in the city frame


def scenario_schema():
    """The column names and types of a released scenario file (as read from one with pyarrow)."""
    import pyarrow as pa

    return pa.schema(
        [
            ("observed", pa.bool_()),
            ("track_id", pa.string()),
            ("object_type", pa.string()),
            ("object_category", pa.int64()),
            ("timestep", pa.int64()),
            ("position_x", pa.float64()),
            ("position_y", pa.float64()),
            ("heading", pa.float64()),
            ("velocity_x", pa.float64()),
            ("velocity_y", pa.float64()),
            ("scenario_id", pa.string()),
            ("start_timestamp", pa.float64()),
            ("end_timestamp", pa.float64()),
            ("num_timestamps", pa.int64()),
            ("focal_track_id", pa.string()),
            ("city", pa.string()),
            ("map_id", pa.uint64()),
            ("slice_id", pa.string()),
        ]
    )


# --- the map -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LaneSpec:
    """One lane segment of the generated map, in map coordinates (intersection at 0, 0)."""

    name: str
    center: tuple[tuple[float, float], ...]  # control points; straight lanes have two
    width: float
    lane_type: str = "VEHICLE"
    is_intersection: bool = False
    left_mark: str = "NONE"
    right_mark: str = "NONE"
    left: str | None = None
    right: str | None = None
    successors: tuple[str, ...] = ()


def _road(
    prefix: str,
    y: float,
    width: float,
    marks: tuple[str, str],
    sides: tuple[str | None, str | None],
    lane_type: str = "VEHICLE",
) -> list[LaneSpec]:
    """Three eastbound segments at ``y`` (before, inside and after the intersection); ``marks`` and
    ``sides`` (neighbour prefixes) are (left, right); inside the intersection nothing is painted."""
    xs = (-100.0, -BOX, BOX, 100.0)
    out = []
    for i in range(3):
        inside = i == 1
        left, right = (None if p is None else f"{p}{i + 1}" for p in sides)
        out.append(
            LaneSpec(
                f"{prefix}{i + 1}",
                ((xs[i], y), (xs[i + 1], y)),
                width,
                lane_type,
                inside,
                "NONE" if inside else marks[0],
                "NONE" if inside else marks[1],
                left,
                right,
                (f"{prefix}{i + 2}",) if i < 2 else (),
            )
        )
    return out


def _crossing(prefix: str, x: float, north: bool, other: str) -> list[LaneSpec]:
    """Three segments of one direction of the crossing road at ``x``; the oncoming lane is named as the
    left neighbour across a double yellow line, as AV2 does."""
    ys = (-60.0, -BOX, 9.0, 60.0) if north else (60.0, 9.0, -BOX, -60.0)
    out = []
    for i in range(3):
        inside = i == 1
        out.append(
            LaneSpec(
                f"{prefix}{i + 1}",
                ((x, ys[i]), (x, ys[i + 1])),
                LANE_WIDTH,
                "VEHICLE",
                inside,
                "NONE" if inside else "DOUBLE_SOLID_YELLOW",
                "NONE" if inside else "SOLID_WHITE",
                f"{other}{i + 1}",
                None,
                (f"{prefix}{i + 2}",) if i < 2 else (),
            )
        )
    return out


def map_layout() -> list[LaneSpec]:
    """The lane segments of every generated map (ids are drawn per scenario)."""
    half = LANE_WIDTH / 2
    right = _road("R", 0.0, LANE_WIDTH, ("DASHED_WHITE", "SOLID_WHITE"), ("L", "B"))
    right[0] = LaneSpec(**{**vars(right[0]), "successors": ("R2", "T1")})
    left = _road("L", LANE_WIDTH, LANE_WIDTH, ("SOLID_YELLOW", "DASHED_WHITE"), (None, "R"))
    bike = _road("B", -half - BIKE_WIDTH / 2, BIKE_WIDTH, ("SOLID_WHITE", "SOLID_WHITE"), ("R", None), "BIKE")
    turn = LaneSpec(
        "T1",
        ((-BOX, 0.0), (-3.5, 0.0), (-half, -3.0), (-half, -BOX)),
        LANE_WIDTH,
        "VEHICLE",
        True,
        successors=("S3",),
    )
    return [*right, *left, *bike, turn, *_crossing("N", half, True, "S"), *_crossing("S", -half, False, "N")]


SPECS: dict[str, LaneSpec] = {s.name: s for s in map_layout()}


def _bezier(ctrl: Sequence[tuple[float, float]], n: int) -> np.ndarray:
    """``n`` points of the polyline (two control points) or cubic Bezier curve (four) through ``ctrl``."""
    c = np.asarray(ctrl, dtype=np.float64)
    t = np.linspace(0.0, 1.0, n)[:, None]
    if len(c) == 2:
        return c[0] + t * (c[1] - c[0])
    return (1 - t) ** 3 * c[0] + 3 * (1 - t) ** 2 * t * c[1] + 3 * (1 - t) * t**2 * c[2] + t**3 * c[3]


def _offset(line: np.ndarray, d: float) -> np.ndarray:
    """``line`` shifted ``d`` to its left (per-vertex normals)."""
    tang = np.gradient(line, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    return line + d * np.stack([-tang[:, 1], tang[:, 0]], axis=1)


def _points(line: np.ndarray, z: float) -> list[dict[str, float]]:
    return [
        {"x": round(float(x) + ORIGIN[0], 2), "y": round(float(y) + ORIGIN[1], 2), "z": z} for x, y in line
    ]


@functools.cache
def _geometry(name: str) -> tuple[list[dict[str, float]], ...]:
    """(centerline, left, right boundary) points of lane ``name``, as written (the same in every map)."""
    spec = SPECS[name]
    length = float(np.linalg.norm(np.diff(np.asarray(spec.center), axis=0), axis=1).sum())
    n = len(spec.center) * 4 if len(spec.center) > 2 else max(2, int(length // 5) + 1)
    center = _bezier(spec.center, n)
    half = spec.width / 2
    return _points(center, 0.0), _points(_offset(center, half), 10.0), _points(_offset(center, -half), 10.0)


def _segment(spec: LaneSpec, ids: dict[str, int]) -> dict[str, Any]:
    """One ``lane_segments`` entry, with AV2's keys in its order."""
    center, left, right = _geometry(spec.name)
    preds = [name for name, s in SPECS.items() if spec.name in s.successors]
    return {
        "centerline": center,
        "id": ids[spec.name],
        "is_intersection": spec.is_intersection,
        "lane_type": spec.lane_type,
        "left_lane_boundary": left,
        "left_lane_mark_type": spec.left_mark,
        "left_neighbor_id": ids.get(spec.left) if spec.left else None,
        "predecessors": sorted(ids[p] for p in preds),
        "right_lane_boundary": right,
        "right_lane_mark_type": spec.right_mark,
        "right_neighbor_id": ids.get(spec.right) if spec.right else None,
        "successors": sorted(ids[s] for s in spec.successors),
    }


def map_document(rng: np.random.Generator) -> dict[str, Any]:
    """The vector map of one scenario (lane ids drawn from ``rng``)."""
    base = int(rng.integers(10_000_000, 400_000_000))
    ids = {name: base + 3 * k for k, name in enumerate(sorted(SPECS))}
    lanes = {
        str(ids[name]): _segment(spec, ids) for name, spec in sorted(SPECS.items(), key=lambda kv: ids[kv[0]])
    }
    w = LANE_WIDTH
    area = [
        (-100, -w),
        (-BOX - 2, -w),
        (-2 * w, -60),
        (2 * w, -60),
        (BOX + 2, -w),
        (100, -w),
        (100, 2 * w),
        (BOX + 2, 2 * w),
        (2 * w, 60),
        (-2 * w, 60),
        (-BOX - 2, 2 * w),
        (-100, 2 * w),
    ]
    cross = {
        "edge1": _points(np.array([[-w, -4.0], [w, -4.0]]), 10.0),
        "edge2": _points(np.array([[-w, -7.0], [w, -7.0]]), 10.0),
        "id": base - 1,
    }
    return {
        "drivable_areas": {
            str(base - 2): {"area_boundary": _points(np.array(area, float), 10.0), "id": base - 2}
        },
        "lane_segments": lanes,
        "pedestrian_crossings": {str(base - 1): cross},
    }


# --- the traffic ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Route:
    """A straight path: ``start`` + s * ``direction`` for 0 <= s <= ``length``."""

    start: tuple[float, float]
    direction: tuple[float, float]
    length: float
    stop: float | None = None  # s of the stop line (crossing roads)


SIDEWALK_Y = -LANE_WIDTH / 2 - BIKE_WIDTH - 2.0
ROUTES: dict[str, Route] = {
    "R": Route((-100.0, 0.0), (1.0, 0.0), 200.0),
    "L": Route((-100.0, LANE_WIDTH), (1.0, 0.0), 200.0),
    "B": Route((-100.0, -LANE_WIDTH / 2 - BIKE_WIDTH / 2), (1.0, 0.0), 200.0),
    "N": Route((LANE_WIDTH / 2, -60.0), (0.0, 1.0), 120.0, stop=60.0 - BOX - 3.0),
    "S": Route((-LANE_WIDTH / 2, 60.0), (0.0, -1.0), 120.0, stop=60.0 - 9.0 - 1.0),
    "walk_east": Route((-100.0, SIDEWALK_Y), (1.0, 0.0), 200.0),
    "walk_west": Route((100.0, SIDEWALK_Y), (-1.0, 0.0), 200.0),
    "parked": Route((-100.0, SIDEWALK_Y - 2.0), (1.0, 0.0), 200.0),
}
DRIVEN = ("R", "L", "N", "S", "B")  # routes whose objects follow their leader with IDM


@dataclass
class Agent:
    """One simulated object: its route, arc position ``s`` (its front), speed, and recorded states
    (timestep, x, y, heading, vx, vy)."""

    track_id: str
    object_type: str
    route: str
    s: float
    v: float
    v0: float  # desired speed
    length: float = 4.6
    committed: bool = True  # a crossing vehicle has decided to go
    rows: list[tuple[int, float, float, float, float, float]] = field(default_factory=list)


def idm(gap: float, v: float, dv: float, v0: float) -> float:
    """Intelligent Driver Model acceleration (gap to the leader's rear, closing speed ``dv``)."""
    a_max, b, headway, s0 = 1.5, 2.0, 1.4, 2.0
    s_star = s0 + max(0.0, v * headway + v * dv / (2 * math.sqrt(a_max * b)))
    return a_max * (1 - (v / v0) ** 4 - (s_star / max(gap, 0.1)) ** 2)


def main_clear(agents: Sequence[Agent]) -> bool:
    """Whether no main-road vehicle is in the box or reaches it within CROSS_GAP s."""
    for a in agents:
        if a.route not in ("R", "L"):
            continue
        x = ROUTES[a.route].start[0] + a.s
        if x - a.length > BOX + 1:
            continue  # past the box
        if x >= -BOX - 1 or (-BOX - 1 - x) / max(a.v, 0.1) < CROSS_GAP:
            return False
    return True


def step(agents: Sequence[Agent]) -> None:
    """Advance every object by DT: IDM behind the leader on the same route (or a closed stop line)."""
    clear = main_clear(agents)
    for route in DRIVEN:
        lane = sorted((a for a in agents if a.route == route), key=lambda a: -a.s)
        stop = ROUTES[route].stop
        for k, a in enumerate(lane):
            if not a.committed and stop is not None and k == 0 and stop - a.s < 25.0 and clear:
                a.committed = True
            gap, dv = math.inf, 0.0
            if k > 0:
                gap, dv = lane[k - 1].s - lane[k - 1].length - a.s, a.v - lane[k - 1].v
            if not a.committed and stop is not None and stop - a.s < gap:
                gap, dv = stop - a.s, a.v
            a.v = max(0.0, a.v + DT * min(2.0, max(-6.0, idm(gap, a.v, dv, a.v0))))
            a.s += DT * a.v
    for a in agents:
        if a.route.startswith("walk"):
            a.s += DT * a.v


def record(agents: Sequence[Agent], t: int) -> None:
    """Append each object's state at timestep ``t`` while it is on its route (within the map)."""
    for a in agents:
        r = ROUTES[a.route]
        if 0.0 <= a.s <= r.length:
            dx, dy = r.direction
            a.rows.append(
                (t, r.start[0] + dx * a.s, r.start[1] + dy * a.s, math.atan2(dy, dx), dx * a.v, dy * a.v)
            )


def make_agents(rng: np.random.Generator, vehicles: int) -> list[Agent]:
    """The objects of one scenario: ``vehicles`` on the main road (one is the ego, ``AV``), one vehicle on
    each crossing lane, a cyclist, a pedestrian and a parked ``static`` object; track ids from ``rng``."""
    base = int(rng.integers(100_000, 900_000))
    ids = iter(str(base + k) for k in range(vehicles + 5))
    agents: list[Agent] = []
    ego_s = float(rng.uniform(15.0, 30.0))  # slow enough to stay on the map for all timesteps
    n_right = vehicles - vehicles // 2
    behind = min(1, n_right - 1)
    right = ego_s + np.cumsum(rng.uniform(16.0, 32.0, n_right - 1 - behind))
    starts = {
        "R": [*right[::-1], ego_s, *(ego_s - rng.uniform(16.0, 32.0, behind))],
        "L": list(150.0 - np.cumsum(rng.uniform(16.0, 32.0, vehicles // 2))),
    }
    for route, positions in starts.items():
        for s in positions:
            v0 = float(rng.uniform(9.0, 11.0) if s == ego_s else rng.uniform(9.0, 14.0))
            agents.append(Agent(next(ids), "vehicle", route, float(s), v0 * float(rng.uniform(0.6, 1.0)), v0))
    next(a for a in agents if a.route == "R" and a.s == ego_s).track_id = "AV"
    for route in ("N", "S"):
        s, v0 = float(rng.uniform(0.0, 30.0)), float(rng.uniform(9.0, 12.0))
        agents.append(Agent(next(ids), "vehicle", route, s, v0 * 0.8, v0, committed=False))
    v0 = float(rng.uniform(4.0, 5.5))
    agents.append(Agent(next(ids), "cyclist", "B", float(rng.uniform(0.0, 60.0)), v0, v0, 1.8))
    walk = "walk_east" if rng.random() < 0.5 else "walk_west"
    v0 = float(rng.uniform(1.1, 1.5))
    agents.append(Agent(next(ids), "pedestrian", walk, float(rng.uniform(40.0, 120.0)), v0, v0, 0.5))
    agents.append(Agent(next(ids), "static", "parked", float(rng.uniform(40.0, 160.0)), 0.0, 1.0, 4.5))
    return agents


def simulate(rng: np.random.Generator, vehicles: int) -> list[Agent]:
    """Warm up, then record STEPS timesteps; the agents carry their rows."""
    agents = make_agents(rng, vehicles)
    for _ in range(WARMUP):
        step(agents)
    for t in range(STEPS):
        record(agents, t)
        step(agents)
    return [a for a in agents if a.rows]


def categories(agents: Sequence[Agent], rng: np.random.Generator) -> tuple[dict[str, int], str]:
    """AV2's object_category per track (3 focal, 2 scored, 1 unscored, 0 fragment) and the focal id."""
    full = [a for a in agents if len(a.rows) == STEPS and a.object_type != "static"]
    picks = [a for a in full if a.object_type == "vehicle" and a.track_id != "AV"]
    if not picks:  # every vehicle left the map early: the longest-seen one is focal
        picks = sorted((a for a in agents if a.object_type == "vehicle"), key=lambda a: -len(a.rows))[:1]
    order = [picks[i] for i in rng.permutation(len(picks))]
    cat = {a.track_id: (1 if a in full else 0) for a in agents}
    for k, a in enumerate(order[:3]):
        cat[a.track_id] = 3 if k == 0 else 2
    return cat, order[0].track_id


def scenario_table(agents: Sequence[Agent], meta: dict[str, Any], test: bool):
    """The scenario's rows as a pyarrow table of ``scenario_schema()``, sorted by track_id, timestep."""
    import pyarrow as pa

    cat, focal = categories(agents, meta.pop("rng"))
    rows = [
        (a, r)
        for a in sorted(agents, key=lambda a: a.track_id)
        for r in a.rows
        if not test or r[0] < OBSERVED
    ]
    steps = OBSERVED if test else STEPS
    n = len(rows)
    cols: dict[str, Any] = {
        "observed": [r[0] < OBSERVED for _, r in rows],
        "track_id": [a.track_id for a, _ in rows],
        "object_type": [a.object_type for a, _ in rows],
        "object_category": [cat[a.track_id] for a, _ in rows],
        "timestep": [r[0] for _, r in rows],
        "position_x": [r[1] + ORIGIN[0] for _, r in rows],
        "position_y": [r[2] + ORIGIN[1] for _, r in rows],
        "heading": [r[3] for _, r in rows],
        "velocity_x": [r[4] for _, r in rows],
        "velocity_y": [r[5] for _, r in rows],
        "scenario_id": [meta["scenario_id"]] * n,
        "start_timestamp": [meta["start_ns"]] * n,
        "end_timestamp": [meta["start_ns"] + (steps - 1) * DT * 1e9] * n,
        "num_timestamps": [steps] * n,
        "focal_track_id": [focal] * n,
        "city": [meta["city"]] * n,
        "map_id": [meta["map_id"]] * n,
        "slice_id": [meta["slice_id"]] * n,
    }
    return pa.Table.from_pydict(cols, schema=scenario_schema())


def _uuid(rng: np.random.Generator) -> str:
    return str(uuidlib.UUID(bytes=rng.bytes(16), version=4))


def write_scenario(folder: Path, rng: np.random.Generator, vehicles: int, test: bool) -> tuple[str, int]:
    """Simulate one scenario and write its two files under ``folder/<scenario_id>/``; (id, rows)."""
    import pyarrow.parquet as pq

    sid = _uuid(rng)
    meta = {
        "scenario_id": sid,
        "city": CITIES[int(rng.integers(len(CITIES)))],
        "slice_id": _uuid(rng),
        "map_id": int(rng.integers(10_000, 100_000)),
        "start_ns": float(3.15e17 + int(rng.integers(0, 10**15))),
    }
    doc = map_document(rng)
    agents = simulate(rng, vehicles)
    table = scenario_table(agents, {**meta, "rng": rng}, test)
    out = folder / sid
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, out / f"scenario_{sid}.parquet", compression="snappy")
    (out / f"log_map_archive_{sid}.json").write_text(json.dumps(doc))
    return sid, table.num_rows


@dataclass(frozen=True)
class SynthResult:
    """What ``generate_argoverse2`` wrote: scenario ids per split folder ("" for none) and row counts."""

    scenarios: dict[str, list[str]]
    rows: int


def generate_argoverse2(
    out: str | Path,
    *,
    scenarios: int = 4,
    seed: int = 0,
    splits: Sequence[str] = ("train", "val"),
    vehicles: int = 8,
    progress: ProgressCallback | None = None,
) -> SynthResult:
    """Write ``scenarios`` scenarios under ``out`` (see the module docstring); deterministic for the
    arguments. Scenario i uses its own generator (seed, i), so adding scenarios keeps the first ones."""
    splits = check_splits(splits)
    written: dict[str, list[str]] = {}
    rows = 0
    for i in tracked(range(scenarios), progress, "synth argoverse2", total=scenarios):
        split = splits[i % len(splits)] if splits else ""
        rng = np.random.default_rng([seed, i])
        sid, n = write_scenario(Path(out) / split, rng, vehicles, split == "test")
        written.setdefault(split, []).append(sid)
        rows += n
    return SynthResult(written, rows)


def synth_stage(
    out_dir: Path, options: StageOptions, *, force: bool = False, progress: ProgressCallback | None = None
) -> StageResult:
    """Write the scenarios into ``out_dir`` as a stage output (skipped when up to date).

    ``counts``: ``scenarios``, ``rows`` and scenarios per split (``splits``); ``info``: the ``seed``.
    """
    refuse_foreign_folder(out_dir)
    stage = Stage(out_dir, STAGE, options.params(), inputs={})

    def write(run: StageRun) -> None:
        res = generate_argoverse2(
            run.path,
            scenarios=options.scenarios,
            seed=options.seed,
            splits=options.splits,
            vehicles=options.vehicles,
            progress=progress,
        )
        run.counts.update(
            {
                "scenarios": options.scenarios,
                "rows": res.rows,
                "splits": {k or "none": len(v) for k, v in sorted(res.scenarios.items())},
            }
        )

    return stage.run(write, force=force, info={"seed": options.seed})
