"""The common track table: one schema for every dataset, stored as hive-partitioned Parquet.

Layout of a track folder (``convert`` and ``dedup`` write one each)::

    tracks/
      manifest.json                      stage manifest (see sgpred.workspace)
      scenes.parquet                     one row per scene (SCENE_SCHEMA)
      dataset=<name>/scene=<id>/part-0.parquet   rows of one scene, sorted by track_id, frame

One row per (scene, track, frame). The schema version is stored in the Parquet metadata under
``sgpred.schema_version``; readers refuse other versions.

Every file has TRACK_SCHEMA's columns. EXTENSION_SCHEMA's columns (Argoverse 2's ``observed`` and
``track_category``) are optional: a file has them only when its dataset gives them (``to_table`` leaves
out an extension column that is absent or all null, so the other datasets' files are what they were),
and the readers add them as nulls to a file without them. ``TRACK_COLUMNS`` is both, as read.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Callable, Iterator, Sequence
from enum import StrEnum
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from sgpred.errors import DataError, SchemaError
from sgpred.workspace import record_path, recorded_path

SCHEMA_VERSION = 1
METADATA_KEY = b"sgpred.schema_version"


class AgentType(StrEnum):
    """Participant class. ``pedestrian_bicycle`` is INTERACTION's mixed ``pedestrian/bicycle``."""

    CAR = "car"
    TRUCK = "truck"
    BUS = "bus"
    MOTORCYCLE = "motorcycle"
    BICYCLE = "bicycle"
    PEDESTRIAN = "pedestrian"
    PEDESTRIAN_BICYCLE = "pedestrian_bicycle"
    OTHER = "other"


AGENT_TYPES: tuple[str, ...] = tuple(t.value for t in AgentType)
VEHICLE_TYPES: frozenset[str] = frozenset({"car", "truck", "bus", "motorcycle"})


class MotionState(StrEnum):
    """PandaSet's ``attributes.object_motion``; null when a dataset does not say."""

    PARKED = "parked"
    STOPPED = "stopped"
    MOVING = "moving"


class TrackCategory(StrEnum):
    """Argoverse 2's ``object_category``: the focal track (the one the benchmark predicts), the other
    scored tracks, the unscored ones, and fragments (short tracks); null when a dataset does not say."""

    FOCAL = "focal"
    SCORED = "scored"
    UNSCORED = "unscored"
    FRAGMENT = "fragment"


TRACK_CATEGORIES: tuple[str, ...] = tuple(c.value for c in TrackCategory)


class Split(StrEnum):
    TRAIN = "train"
    VAL = "val"
    TEST = "test"


# Columns every track table has, in order. ``dataset`` and ``scene`` live in the partition path on disk
# and come back as columns when read.
TRACK_SCHEMA = pa.schema(
    [
        pa.field("dataset", pa.string(), nullable=False),
        pa.field("scene", pa.string(), nullable=False),
        pa.field("location", pa.string(), nullable=False),  # map name; "" when there is no map
        pa.field("track_id", pa.string(), nullable=False),  # unique within a scene
        pa.field("frame", pa.int64(), nullable=False),
        pa.field("timestamp_ms", pa.int64(), nullable=False),
        pa.field("agent_type", pa.string(), nullable=False),  # one of AGENT_TYPES
        pa.field("x", pa.float64(), nullable=False),  # m
        pa.field("y", pa.float64(), nullable=False),  # m
        pa.field("heading", pa.float64(), nullable=False),  # rad from +x, in (-pi, pi]
        pa.field("vx", pa.float64(), nullable=False),  # m/s
        pa.field("vy", pa.float64(), nullable=False),  # m/s
        pa.field("speed", pa.float64(), nullable=False),  # m/s
        pa.field("length", pa.float64()),  # m, null when unknown
        pa.field("width", pa.float64()),  # m, null when unknown
        pa.field("motion_state", pa.string()),  # one of MotionState, null when unknown
        pa.field("is_ego", pa.bool_(), nullable=False),
        # Optional, dataset-specific; null elsewhere.
        pa.field("sensor_id", pa.int16()),  # PandaSet: 0 = 360-degree lidar, 1 = forward lidar, -1 = none
        pa.field("sibling_id", pa.string()),  # PandaSet: uuid of the other lidar's cuboid of this object
    ]
)
# Optional columns a dataset may add; written only when a table carries them (see the module docstring).
EXTENSION_SCHEMA = pa.schema(
    [
        pa.field("observed", pa.bool_()),  # Argoverse 2: the row lies in the observed part (timesteps 0-49)
        pa.field("track_category", pa.string()),  # Argoverse 2: one of TRACK_CATEGORIES
    ]
)
EXTENSION_COLUMNS: tuple[str, ...] = tuple(EXTENSION_SCHEMA.names)
TRACK_COLUMNS: tuple[str, ...] = (*TRACK_SCHEMA.names, *EXTENSION_COLUMNS)
OPTIONAL_COLUMNS: frozenset[str] = frozenset({"length", "width", "motion_state", "sensor_id", "sibling_id"})
PARTITION_COLUMNS = ("dataset", "scene")

SCENE_SCHEMA = pa.schema(
    [
        pa.field("dataset", pa.string(), nullable=False),
        pa.field("scene", pa.string(), nullable=False),
        pa.field("location", pa.string(), nullable=False),
        # the map file, null when none; as the raw files of ``source`` (";"-separated), relative to the
        # track folder when inside its workspace, else absolute (sgpred.workspace.record_path);
        # read_scenes gives them as paths of this machine
        pa.field("map_path", pa.string()),
        pa.field("source", pa.string(), nullable=False),  # the raw file(s) the scene came from
        pa.field("split", pa.string()),  # train / val / test from an official list, null when none
        pa.field("tracks", pa.int64(), nullable=False),
        pa.field("rows", pa.int64(), nullable=False),
        pa.field("frames", pa.int64(), nullable=False),
    ]
)

_SAFE_ID = re.compile(r"[^A-Za-z0-9._-]+")


def safe_scene_id(*parts: str) -> str:
    """A file-name-safe scene id from its parts (no '/', '=' or spaces), e.g. ``DR_USA_Roundabout_FT_000``."""
    return "_".join(_SAFE_ID.sub("-", p).strip("-") for p in parts if p)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians into (-pi, pi]."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    w = np.where(w <= -np.pi, w + 2 * np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def to_table(df: pd.DataFrame, *, source: str | Path = "<tracks>") -> pa.Table:
    """Cast a DataFrame to TRACK_SCHEMA (missing optional columns become nulls) plus the extension columns
    it carries with a value (EXTENSION_SCHEMA), and validate it."""
    missing = [c for c in TRACK_SCHEMA.names if c not in df.columns and c not in OPTIONAL_COLUMNS]
    if missing:
        raise SchemaError(f"track table lacks columns {missing}", path=source)
    df = df.copy()
    for c in OPTIONAL_COLUMNS:
        if c not in df.columns:
            df[c] = None
    bad = ~df["agent_type"].isin(AGENT_TYPES)
    if bad.any():
        raise SchemaError(f"unknown agent_type {df.loc[bad, 'agent_type'].iloc[0]!r}", path=source)
    schema = table_schema(df, source)
    try:
        table = pa.Table.from_pandas(df[schema.names], schema=schema, preserve_index=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError) as exc:
        raise SchemaError(f"track table does not fit the schema: {exc}", path=source) from exc
    return table


def table_schema(df: pd.DataFrame, source: str | Path) -> pa.Schema:
    """TRACK_SCHEMA, plus the extension columns ``df`` has with at least one value (checked)."""
    extensions = [c for c in EXTENSION_COLUMNS if c in df.columns and df[c].notna().any()]
    if not extensions:
        return TRACK_SCHEMA
    if "track_category" in extensions:
        category = df["track_category"]
        bad = category.notna() & ~category.isin(TRACK_CATEGORIES)
        if bad.any():
            raise SchemaError(f"unknown track_category {category[bad].iloc[0]!r}", path=source)
    return pa.schema([*TRACK_SCHEMA, *(EXTENSION_SCHEMA.field(c) for c in extensions)])


def write_scene(table: pa.Table, root: str | Path, *, presorted: bool = False) -> Path:
    """Write the rows of one scene under ``root/dataset=/scene=/part-0.parquet``; returns the file.

    ``presorted=True`` promises the rows are already ordered by (track_id as text, frame) and skips the sort.
    """
    datasets = pc.unique(table["dataset"]).to_pylist()
    scenes = pc.unique(table["scene"]).to_pylist()
    if len(datasets) != 1 or len(scenes) != 1:
        raise ValueError(f"write_scene takes one scene, got {scenes} of {datasets}")
    if not presorted:
        table = table.sort_by([("track_id", "ascending"), ("frame", "ascending")])
    out = Path(root) / f"dataset={datasets[0]}" / f"scene={scenes[0]}" / "part-0.parquet"
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_KEY] = str(SCHEMA_VERSION).encode()
    body = table.drop_columns(list(PARTITION_COLUMNS)).replace_schema_metadata(meta)
    pq.write_table(body, out, compression="zstd")
    return out


SCENE_PATH_COLUMNS = ("map_path", "source")


def _scene_paths(rows: Sequence[dict], convert: Callable[[str], str]) -> list[dict]:
    """``rows`` with each file path of SCENE_PATH_COLUMNS (";"-separated in ``source``) converted."""
    out = []
    for row in rows:
        row = dict(row)
        for key in SCENE_PATH_COLUMNS:
            value = row.get(key)
            if isinstance(value, str) and value and not value.startswith("<"):
                row[key] = ";".join(convert(part) for part in value.split(";"))
        out.append(row)
    return out


def write_scenes_table(rows: Sequence[dict], root: str | Path, *, home: str | Path | None = None) -> Path:
    """Write ``scenes.parquet`` (SCENE_SCHEMA) into a track folder, its file paths (absolute or relative
    to the working folder, as read) recorded as ``record_path`` does for the folder's final place
    ``home`` (default ``root``; a stage writes into a temporary folder first)."""
    base = Path(root if home is None else home)
    rows = _scene_paths(rows, lambda p: record_path(p, base))
    table = pa.Table.from_pylist(rows, schema=SCENE_SCHEMA)
    out = Path(root) / "scenes.parquet"
    pq.write_table(table.sort_by([("dataset", "ascending"), ("scene", "ascending")]), out)
    return out


def read_scene_table(root: str | Path) -> pa.Table:
    """A track folder's ``scenes.parquet`` as written (its own schema), file paths as this machine's:
    a relative one (a movable workspace) joined to ``root``, an absolute one (older folders) as it is."""
    path = Path(root) / "scenes.parquet"
    if not path.exists():
        raise DataError("not a track folder (no scenes.parquet); run `sgpred convert` first", path=root)
    with unreadable_parquet(path):
        table = pq.read_table(path)
    for name in SCENE_PATH_COLUMNS:
        if name in table.column_names:
            rows = _scene_paths(
                [{name: v} for v in table.column(name).to_pylist()], lambda p: str(recorded_path(p, root))
            )
            column = pa.array([r[name] for r in rows], type=table.schema.field(name).type)
            table = table.set_column(table.column_names.index(name), table.schema.field(name), column)
    return table


def read_scene_rows(root: str | Path) -> list[dict]:
    """The rows of a track folder's ``scenes.parquet`` as dicts (file paths as ``read_scene_table``'s)."""
    return read_scene_table(root).to_pylist()


def read_scenes(root: str | Path) -> pd.DataFrame:
    """The scene table of a track folder (file paths as ``read_scene_table``'s)."""
    return read_scene_table(root).to_pandas()


@contextlib.contextmanager
def unreadable_parquet(path: Path) -> Iterator[None]:
    """A damaged Parquet file (truncated, overwritten) as one DataError naming it, not pyarrow's text."""
    try:
        yield
    except (pa.ArrowException, OSError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataError(f"unreadable track file ({first}); convert again with --force", path=path) from exc


def scene_file(root: str | Path, dataset: str, scene: str) -> Path:
    return Path(root) / f"dataset={dataset}" / f"scene={scene}" / "part-0.parquet"


def read_scene(
    root: str | Path, dataset: str, scene: str, columns: Sequence[str] | None = None
) -> pd.DataFrame:
    """Read one scene without touching the others. Adds back ``dataset`` and ``scene`` columns, and the
    extension columns (requested, or all) as nulls when the file has none."""
    path = scene_file(root, dataset, scene)
    if not path.exists():
        raise DataError(f"scene {scene!r} of dataset {dataset!r} not found", path=root)
    with unreadable_parquet(path):
        pf = pq.ParquetFile(path)
        _check_version(pf.schema_arrow.metadata, path)
        have = set(pf.schema_arrow.names)
        wanted = TRACK_COLUMNS if columns is None else columns
        absent = [c for c in wanted if c in EXTENSION_COLUMNS and c not in have]
        cols = (
            None
            if columns is None
            else [c for c in columns if c not in PARTITION_COLUMNS and c not in absent]
        )
        df = pf.read(columns=cols).to_pandas()
    for c in absent:
        df[c] = None
    if columns is None or "dataset" in columns:
        df.insert(0, "dataset", dataset)
    if columns is None or "scene" in columns:
        df.insert(1 if "dataset" in df.columns else 0, "scene", scene)
    return df


def read_tracks(root: str | Path, scenes: Sequence[str] | None = None) -> pd.DataFrame:
    """Read a whole track folder (or the named scenes) into one DataFrame in TRACK_COLUMNS order."""
    root = Path(root)
    table = read_scenes(root)
    if scenes is not None:
        table = table[table["scene"].isin(list(scenes))]
    parts = [read_scene(root, r.dataset, r.scene) for r in table.itertuples()]
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in TRACK_COLUMNS})
    return pd.concat(parts, ignore_index=True)[list(TRACK_COLUMNS)]


def _check_version(metadata: dict | None, path: Path) -> None:
    version = (metadata or {}).get(METADATA_KEY)
    if version is None or int(version) != SCHEMA_VERSION:
        raise SchemaError(
            f"track table schema version {version and version.decode()} (this sgpred reads {SCHEMA_VERSION})",
            path=path,
        )
