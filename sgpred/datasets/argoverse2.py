"""Argoverse 2 motion-forecasting scenarios -> the common track table (one scene per scenario).

The released layout is ``<split>/<scenario_id>/scenario_<scenario_id>.parquet`` beside
``log_map_archive_<scenario_id>.json`` (the scenario's own vector map), with ``<split>`` one of ``train``,
``val``, ``test``. Every ``scenario_*.parquet`` under ROOT (followed through symlinks) is one unit and one
scene; ROOT may also be a single scenario folder or file. The Parquet and JSON files are read directly
with pyarrow and json: the ``av2`` package would add torch, OpenCV, numba, polars and more, and its reader
turns the table into per-state Python objects that would only be turned back into a table here.

Per row (AV2 columns -> the track table, see ``docs/argoverse2.md``):

- ``track_id`` as written (``"AV"`` is the ego: ``is_ego``); ``frame = timestep`` (10 Hz);
  ``timestamp_ms = round(start_timestamp / 1e6) + 100 * timestep``;
- ``object_type`` -> ``agent_type`` by ``OBJECT_TYPES``. ``static``, ``background``, ``construction`` and
  ``unknown`` (``STATIC_TYPES``) are dropped (reason ``static``) unless ``keep_static``, then stored as
  ``other``; an object type AV2 does not define is stored as ``other`` and counted with a warning;
- ``position_x/y``, ``heading`` (wrapped into (-pi, pi]), ``velocity_x/y`` -> ``x, y, heading, vx, vy``;
  ``speed = hypot(vx, vy)``; AV2 has no box sizes (``length``/``width`` null) and no motion state;
- ``observed`` and ``track_category`` (``fragment``, ``unscored``, ``scored``, ``focal`` from
  ``object_category``) are the track table's optional extension columns (``EXTRA_COLUMNS``,
  ``sgpred.tracks.EXTENSION_SCHEMA``): build-graphs turns the category into each node's target role,
  which ``train --target focal|scored`` selects.

The scene's ``location`` is the city, ``map_path`` the scenario folder's ``log_map_archive_*.json`` and
``split`` the name of the folder that holds the scenario folder (``train``/``val``/``test``, else null).

Row faults (null ids, NaN or out-of-range positions, velocities or headings, exact repeats) drop the row,
counted by reason; a file that is not Parquet, lacks a column, has a wrongly typed column, no rows, a
scenario id other than its name's, or two different rows for one (track, timestep) is a ``DataError``
naming the file; so are two files of the same scenario.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.datasets import bounds
from sgpred.datasets.argoverse2_options import ConvertOptions
from sgpred.datasets.base import ConvertSummary, DatasetAdapter, UnitPlan, walk_files
from sgpred.datasets.bounds import DropTally
from sgpred.errors import DataError
from sgpred.tracks import AgentType, Split, safe_scene_id, to_table, wrap_angle, write_scene
from sgpred.workspace import files_fingerprint

DATASET = "argoverse2"
FRAME_MS = 100  # AV2 scenarios are sampled at 10 Hz
EGO_TRACK = "AV"
MAP_PREFIX = "log_map_archive_"
SCENARIO_FILE = re.compile(r"^scenario_(.+)\.parquet$")
SPLITS: frozenset[str] = frozenset(s.value for s in Split)

# AV2 object_type -> agent_type.
OBJECT_TYPES: dict[str, str] = {
    "vehicle": AgentType.CAR.value,
    "bus": AgentType.BUS.value,
    "motorcyclist": AgentType.MOTORCYCLE.value,
    "cyclist": AgentType.BICYCLE.value,
    "riderless_bicycle": AgentType.BICYCLE.value,
    "pedestrian": AgentType.PEDESTRIAN.value,
}
# Not traffic participants of a known class: dropped, or stored as ``other`` with keep_static.
STATIC_TYPES: frozenset[str] = frozenset({"static", "background", "construction", "unknown"})
# AV2 TrackCategory (object_category) -> track_category.
TRACK_CATEGORIES: dict[int, str] = {0: "fragment", 1: "unscored", 2: "scored", 3: "focal"}
EXTRA_COLUMNS = ("observed", "track_category")  # the track table's extension columns (sgpred.tracks)

NUMERIC_COLUMNS = (
    "timestep",
    "object_category",
    "position_x",
    "position_y",
    "heading",
    "velocity_x",
    "velocity_y",
    "start_timestamp",
)
TEXT_COLUMNS = ("track_id", "object_type", "scenario_id")
REQUIRED_COLUMNS = ("observed", *TEXT_COLUMNS, *NUMERIC_COLUMNS)
OPTIONAL_SOURCE_COLUMNS = ("city", "focal_track_id")
STATIC = "static"  # the drop reason of STATIC_TYPES rows
ROW_FAULTS = (
    "missing_id",
    "nan_position",
    bounds.POSITION_OUT_OF_RANGE,
    "nan_velocity",
    bounds.VELOCITY_OUT_OF_RANGE,
    "nan_heading",
)


@dataclass(frozen=True)
class Scenario:
    """One scenario file found by ``discover``: its id, its map (None: none found) and split."""

    path: Path
    scenario_id: str
    map_path: Path | None
    split: str | None


@dataclass
class ScenarioResult:
    """What one scenario contributed (picklable; travels back from worker processes)."""

    scene: dict[str, Any]  # a row of SCENE_SCHEMA
    rows_in: int = 0
    dropped: dict[str, int] = field(default_factory=dict)  # by reason, ``static`` included
    first_dropped: dict[str, str] = field(default_factory=dict)  # fault reason -> "file row N"
    object_types: dict[str, int] = field(default_factory=dict)  # rows read, by AV2 object_type
    agent_types: dict[str, int] = field(default_factory=dict)  # rows written, by agent_type
    unknown_object_types: dict[str, int] = field(default_factory=dict)
    categories: dict[str, int] = field(default_factory=dict)  # tracks written, by track_category


# --- discovery -------------------------------------------------------------------------------------


def find_scenarios(root: str | Path) -> list[Scenario]:
    """The scenario files under ``root`` (a folder, or one scenario file), sorted by path; DataError when
    there is none or when two files hold the same scenario id."""
    root = Path(root)
    if not root.exists():
        raise DataError("not found", path=root)
    if root.is_file():
        if SCENARIO_FILE.match(root.name) is None:
            raise DataError("not an Argoverse 2 scenario file (scenario_<id>.parquet)", path=root)
        files = [root]
    else:
        files = walk_files(root, lambda name: SCENARIO_FILE.match(name) is not None)
    if not files:
        raise DataError("no Argoverse 2 scenarios here (scenario_<id>.parquet)", path=root)
    seen: dict[str, Path] = {}
    out = []
    for path in files:
        sid = scenario_id_of(path)
        if sid in seen:
            raise DataError(f"scenario {sid} twice: also {seen[sid]}", path=path)
        seen[sid] = path
        out.append(Scenario(path, sid, find_map(path.parent, sid), split_of(path)))
    return out


def scenario_id_of(path: Path) -> str:
    match = SCENARIO_FILE.match(path.name)
    assert match is not None
    return match.group(1)


def find_map(folder: Path, scenario_id: str) -> Path | None:
    """``log_map_archive_<id>.json`` in the scenario's folder, else its only ``log_map_archive_*.json``."""
    exact = folder / f"{MAP_PREFIX}{scenario_id}.json"
    if exact.is_file():
        return exact.resolve()
    found = sorted(folder.glob(f"{MAP_PREFIX}*.json"))
    return found[0].resolve() if len(found) == 1 else None


def split_of(path: Path) -> str | None:
    """The released split: the name of the folder that holds the scenario's folder, if train/val/test."""
    name = path.parent.parent.name
    return name if name in SPLITS else None


def missing_map_warning(scenarios: Sequence[Scenario]) -> list[str]:
    missing = [s for s in scenarios if s.map_path is None]
    if not missing:
        return []
    return [
        f"{len(missing)} scenario(s) without a {MAP_PREFIX}*.json beside them (build-graphs needs the map; "
        f"first: {missing[0].path})"
    ]


# --- reading -----------------------------------------------------------------------------------------


def read_scenario(path: Path) -> pd.DataFrame:
    """The scenario table's columns this adapter reads, type-checked; DataError naming the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"not a readable Parquet file ({exc})", path=path) from exc
    missing = [c for c in REQUIRED_COLUMNS if c not in schema.names]
    if missing:
        raise DataError(f"scenario table lacks column(s) {', '.join(missing)}", path=path)
    for name in NUMERIC_COLUMNS:
        kind = schema.field(name).type
        if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)):
            raise DataError(f"column {name} holds {kind}, not numbers", path=path, key=name)
    if not pa.types.is_boolean(schema.field("observed").type):
        raise DataError(f"column observed holds {schema.field('observed').type}, not booleans", path=path)
    columns = [*REQUIRED_COLUMNS, *(c for c in OPTIONAL_SOURCE_COLUMNS if c in schema.names)]
    try:
        table = pq.read_table(path, columns=columns)
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"not a readable Parquet file ({exc})", path=path) from exc
    if table.num_rows == 0:
        raise DataError("scenario table has no rows", path=path)
    for name in (*TEXT_COLUMNS, *OPTIONAL_SOURCE_COLUMNS):
        if name in columns:
            try:  # ids written as numbers become text
                text = table.column(name).cast(pa.string())
            except pa.ArrowException:
                raise DataError(
                    f"column {name} holds {schema.field(name).type}, not text", path=path
                ) from None
            table = table.set_column(table.schema.get_field_index(name), name, text)
    return table.to_pandas()


def check_scenario_id(df: pd.DataFrame, scenario_id: str, path: Path) -> None:
    ids = sorted(str(v) for v in df["scenario_id"].dropna().unique())
    if ids != [scenario_id]:
        raise DataError(f"scenario_id column holds {ids[:3]}, not the file name's {scenario_id}", path=path)


def row_faults(df: pd.DataFrame) -> np.ndarray:
    """(N,) int: index into ROW_FAULTS of each row's first fault, -1 for a good row."""
    x, y = df["position_x"].to_numpy(np.float64), df["position_y"].to_numpy(np.float64)
    vx, vy = df["velocity_x"].to_numpy(np.float64), df["velocity_y"].to_numpy(np.float64)
    checks = [  # in ROW_FAULTS order
        df["track_id"].isna().to_numpy() | df["timestep"].isna().to_numpy(),
        ~(np.isfinite(x) & np.isfinite(y)),
        ~bounds.position_in_range(x, y),
        ~(np.isfinite(vx) & np.isfinite(vy)),
        ~bounds.speed_in_range(vx, vy),
        ~np.isfinite(df["heading"].to_numpy(np.float64)),
    ]
    fault: np.ndarray = np.full(len(df), -1, dtype=np.int64)
    for code in range(len(checks) - 1, -1, -1):  # the first listed fault wins
        fault[checks[code]] = code
    return fault


def drop_faults(df: pd.DataFrame, path: Path, drops: DropTally) -> pd.DataFrame:
    """The rows without a fault (``row_faults``); the others are counted in ``drops`` by reason."""
    fault = row_faults(df)
    for code in np.unique(fault[fault >= 0]):
        rows = np.flatnonzero(fault == code)
        drops.add(ROW_FAULTS[code], len(rows), f"{path} row {rows[0]}")
    return df[fault < 0]


def drop_repeats(df: pd.DataFrame, path: Path, drops: DropTally) -> pd.DataFrame:
    """Exact repeats of a (track, timestep) row dropped (``duplicate_row``); different rows for one
    (track, timestep) are a DataError."""
    key = ["track_id", "timestep"]
    if not df.duplicated(key).any():
        return df
    same = df.duplicated(keep="first")
    if same.any():
        drops.add("duplicate_row", int(same.sum()), f"{path} row {df.index[np.flatnonzero(same)[0]]}")
        df = df[~same.to_numpy()]
    clash = df.duplicated(key, keep=False)
    if clash.any():
        first = df[clash.to_numpy()].iloc[0]
        raise DataError(
            f"two different rows for track {first['track_id']} at timestep {int(first['timestep'])}",
            path=path,
        )
    return df


def agent_types(df: pd.DataFrame, keep_static: bool, drops: DropTally) -> tuple[pd.DataFrame, Counter[str]]:
    """Rows with ``agent_type`` mapped (static types dropped unless ``keep_static``), and the object
    types AV2 does not define (stored as ``other``)."""
    raw = df["object_type"].fillna("").str.lower()
    static = raw.isin(STATIC_TYPES).to_numpy()
    if not keep_static and static.any():
        drops.counts[STATIC] += int(static.sum())  # the documented rule, not a fault: no warning
        df, raw = df[~static], raw[~static]
    unknown = ~raw.isin(OBJECT_TYPES.keys()) & ~raw.isin(STATIC_TYPES)
    mapped = raw.map(OBJECT_TYPES).fillna(AgentType.OTHER.value)
    return df.assign(agent_type=mapped.astype(str).to_numpy()), Counter(raw[unknown].tolist())


def track_rows(df: pd.DataFrame, start_ms: int, scene: str, location: str) -> pd.DataFrame:
    """The track table's rows (TRACK_COLUMNS plus EXTRA_COLUMNS) of cleaned scenario rows."""
    step = df["timestep"].to_numpy().astype(np.int64)
    vx, vy = df["velocity_x"].to_numpy(np.float64), df["velocity_y"].to_numpy(np.float64)
    out = pd.DataFrame(
        {
            "dataset": DATASET,
            "scene": scene,
            "location": location,
            "track_id": df["track_id"].to_numpy(),
            "frame": step,
            "timestamp_ms": start_ms + FRAME_MS * step,
            "agent_type": df["agent_type"].to_numpy(),
            "x": df["position_x"].to_numpy(np.float64),
            "y": df["position_y"].to_numpy(np.float64),
            "heading": wrap_angle(df["heading"].to_numpy(np.float64)),
            "vx": vx,
            "vy": vy,
            "speed": np.hypot(vx, vy),
            "length": np.nan,
            "width": np.nan,
            "motion_state": None,
            "is_ego": df["track_id"].to_numpy() == EGO_TRACK,
            "observed": df["observed"].to_numpy(bool),
            "track_category": category_names(df["object_category"]),
        }
    )
    return out.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)


def category_names(category: pd.Series) -> np.ndarray:
    """(N,) object: TRACK_CATEGORIES' name of each AV2 object_category, None for other values."""
    names = np.array([None, *(TRACK_CATEGORIES[k] for k in sorted(TRACK_CATEGORIES))], dtype=object)
    code = pd.to_numeric(category, errors="coerce").to_numpy(np.float64)
    known = np.isin(code, list(TRACK_CATEGORIES))
    return names[np.where(known, np.nan_to_num(code) + 1, 0).astype(np.int64)]


def start_ms(df: pd.DataFrame, path: Path) -> int:
    """The scenario's first timestamp in ms (AV2 stores ns, as float64)."""
    values = pd.to_numeric(df["start_timestamp"], errors="coerce").to_numpy(np.float64)
    first = values[0]
    if not np.isfinite(first) or not (values == first).all():
        raise DataError("start_timestamp is not one finite value", path=path, key="start_timestamp")
    return int(np.rint(first / 1e6))


def value_counts(values: pd.Series) -> dict[str, int]:
    return {str(k): int(n) for k, n in sorted(values.value_counts().items())}


def convert_scenario(scenario: Scenario, opts: ConvertOptions) -> tuple[pd.DataFrame, ScenarioResult]:
    """One scenario as track rows and its counts; nothing is written.

    read -> check the id -> drop faulty rows -> drop repeats -> map (and drop static) types -> rows.
    """
    path = scenario.path
    df = read_scenario(path)
    check_scenario_id(df, scenario.scenario_id, path)
    res = ScenarioResult(scene={}, rows_in=len(df))
    res.object_types = value_counts(df["object_type"].fillna("(null)"))
    first_ms = start_ms(df, path)
    cities = df["city"].dropna().unique() if "city" in df.columns else []
    location = str(cities[0]) if len(cities) else ""
    drops = DropTally()
    df = drop_repeats(drop_faults(df, path, drops), path, drops)
    df, unknown = agent_types(df, opts.keep_static, drops)
    scene = safe_scene_id(scenario.scenario_id)
    out = track_rows(df, first_ms, scene, location)
    res.dropped, res.first_dropped = dict(sorted(drops.counts.items())), dict(sorted(drops.first.items()))
    res.unknown_object_types = dict(sorted(unknown.items()))
    res.agent_types = value_counts(out["agent_type"])
    res.categories = value_counts(out.drop_duplicates("track_id")["track_category"].fillna("(none)"))
    res.scene = {
        "dataset": DATASET,
        "scene": scene,
        "location": location,
        "map_path": None if scenario.map_path is None else str(scenario.map_path),
        "source": str(path.resolve()),
        "split": scenario.split,
        "tracks": int(out["track_id"].nunique()),
        "rows": len(out),
        "frames": int(out["frame"].nunique()),
    }
    return out, res


# --- the adapter -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """One scenario to convert into ``out`` (a track folder being written)."""

    scenario: Scenario
    out: Path
    opts: ConvertOptions


def convert_job(job: Job) -> ScenarioResult:
    """Convert one scenario and write its scene file (top-level: runs in worker processes)."""
    df, res = convert_scenario(job.scenario, job.opts)
    write_scene(to_table(df, source=job.scenario.path), job.out, presorted=True)
    return res


def input_fingerprint(paths: Sequence[Path]) -> str:
    """Fingerprint of the scenario and map files, by name (relative to their common folder), size and
    content (``sgpred.workspace.files_fingerprint``: a dataset moved or copied whole keeps it)."""
    return files_fingerprint(paths)


def totals(results: Sequence[ScenarioResult]) -> dict[str, Any]:
    """Counts over all scenarios, for the manifest and the summary (``rows_out = rows_in - rows_dropped``)."""
    sums: dict[str, Counter[str]] = {
        k: Counter() for k in ("dropped", "object_types", "agent_types", "unknown_object_types", "categories")
    }
    splits: Counter[str] = Counter()
    for r in results:
        for key, counter in sums.items():
            counter.update(getattr(r, key))
        splits[r.scene["split"] or "none"] += 1
    return {
        "scenes": len(results),
        "tracks": sum(r.scene["tracks"] for r in results),
        "frames": sum(r.scene["frames"] for r in results),
        "rows_in": sum(r.rows_in for r in results),
        "rows_out": sum(r.scene["rows"] for r in results),
        "rows_dropped": sum(sums["dropped"].values()),
        "rows_dropped_by_reason": dict(sorted(sums["dropped"].items())),
        "object_types": dict(sorted(sums["object_types"].items())),
        "agent_types": dict(sorted(sums["agent_types"].items())),
        "unknown_object_types": dict(sorted(sums["unknown_object_types"].items())),
        "track_categories": dict(sorted(sums["categories"].items())),
        "splits": dict(sorted(splits.items())),
        "maps_found": sum(r.scene["map_path"] is not None for r in results),
        "maps_missing": sum(r.scene["map_path"] is None for r in results),
    }


def result_warnings(results: Sequence[ScenarioResult]) -> list[str]:
    """Rows dropped for a fault (by reason, first place) per scenario; unknown object types overall."""
    out = [
        f"{r.scene['scene']}: {line}"
        for r in results
        for line in DropTally(Counter(r.dropped), r.first_dropped).warnings("row")
    ]
    unknown: Counter[str] = Counter()
    for r in results:
        unknown.update(r.unknown_object_types)
    out += [f"{n} row(s) of unknown object_type {t!r} stored as 'other'" for t, n in sorted(unknown.items())]
    return out


class Argoverse2Adapter:
    """Argoverse 2 as a ``sgpred.datasets.base.DatasetAdapter``: one unit per scenario file."""

    name = DATASET
    options_type = ConvertOptions
    convert_unit = staticmethod(convert_job)
    map_hint = f"put its {MAP_PREFIX}<scenario id>.json beside its scenario file and convert again"

    def params(self, root: Path, options: ConvertOptions) -> dict[str, Any]:
        return {
            "dataset": DATASET,
            "root": str(Path(root).resolve()),
            "keep_static": options.keep_static,
            "columns": list(EXTRA_COLUMNS),  # stored since they joined the track table: older folders rebuild
        }

    def discover(self, root: Path, options: ConvertOptions) -> UnitPlan:
        scenarios = find_scenarios(root)
        maps = [s.map_path for s in scenarios if s.map_path is not None]
        sources = (*(s.path for s in scenarios), *maps)
        return UnitPlan(Path(root), tuple(scenarios), sources, tuple(missing_map_warning(scenarios)))

    def input_fingerprints(self, plan: UnitPlan) -> dict[str, str]:
        return {
            "scenarios": input_fingerprint([s.path for s in plan.units]),
            "maps": input_fingerprint([s.map_path for s in plan.units if s.map_path is not None]),
        }

    def jobs(self, plan: UnitPlan, out: Path, options: ConvertOptions) -> list[Job]:
        return [Job(s, Path(out), options) for s in plan.units]

    def scene_rows(self, result: ScenarioResult) -> list[dict[str, Any]]:
        return [result.scene]

    def summarize(
        self, plan: UnitPlan, options: ConvertOptions, results: Sequence[ScenarioResult]
    ) -> ConvertSummary:
        return ConvertSummary(totals(results), {}, tuple(result_warnings(results)))


ADAPTER: DatasetAdapter[ConvertOptions, UnitPlan, Job, ScenarioResult] = Argoverse2Adapter()
