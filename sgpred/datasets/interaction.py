"""INTERACTION recordings -> the common track table.

Two layouts, told apart by the header (never by the file name; see ``interaction_csv``):

1. ``recorded_trackfiles/<location>/vehicle_tracks_NNN.csv`` (``track_id,frame_id,timestamp_ms,agent_type,
   x,y,vx,vy,psi_rad,length,width``) plus the matching ``pedestrian_tracks_NNN.csv`` (the same without
   ``psi_rad,length,width``; ids like ``P4``; type ``pedestrian/bicycle``). Vehicles and pedestrians of one
   NNN are one scene, ``<location>_<NNN>``.
2. v1.2 multi-agent files (``case_id,track_id,...``): one scene per case, ``<file stem>_case<N>``; their
   naming, reader and case cutting are ``interaction_v12``.

ROOT is a folder, a zip archive of one (read in place: ``sgpred.datasets.sources``) or one track file;
track files may be gzip- or zstd-compressed (``.csv.gz``, ``.csv.zst``) and read as their plain twins.

The work is split in two so that it parallelises over recordings: ``discover`` (cheap: headers, maps,
split list) returns a ``Plan`` of ``Job``s; ``convert_job`` reads one job's CSVs with pyarrow (explicit
column types), cleans them with vectorised numpy, and writes its scenes straight into the output folder:
read -> drop faulty rows -> sort -> drop duplicate rows -> map agent types -> cut cases -> write.

Row faults that lose nothing valid (NaN/empty positions or velocities, values beyond the physical
bounds of ``sgpred.datasets.bounds``, missing ids, exact duplicate rows) drop the row and are counted by
reason; everything else (a missing column, a non-numeric value, an
empty file, conflicting duplicate (track, frame) rows, no recordings at all) is a ``DataError`` naming
the file and the line or column.
"""

from __future__ import annotations

import os
import re
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from sgpred.datasets import bounds, sources
from sgpred.datasets import interaction_v12 as v12
from sgpred.datasets.base import ConvertSummary, DatasetAdapter, walk_files
from sgpred.datasets.interaction_csv import (
    Layout,
    TrackFile,
    csv_stem,
    detect_layout,
    is_csv_name,
    read_header,
    read_source,
)
from sgpred.datasets.interaction_options import AUTO, TEST_SCENARIO, ConvertOptions
from sgpred.errors import DataError
from sgpred.tracks import TRACK_SCHEMA, AgentType, Split, safe_scene_id, wrap_angle, write_scene
from sgpred.workspace import Workspace, files_fingerprint, fingerprint

DATASET = "interaction"

# Below this speed (m/s) the velocity direction is noise: a track without psi_rad (pedestrians) keeps the
# heading it last had while moving (leading slow rows take the first moving heading).
HEADING_MIN_SPEED = 0.1

TRACK_CODE = "track_code"  # a working column: track_id as an integer in text order (``with_track_codes``)

# Raw agent_type (lower-cased) -> AgentType. Anything else becomes ``other`` and is counted.
AGENT_TYPE_MAP: dict[str, AgentType] = {
    "car": AgentType.CAR,
    "truck": AgentType.TRUCK,
    "bus": AgentType.BUS,
    "truck_bus": AgentType.TRUCK,
    "motorcycle": AgentType.MOTORCYCLE,
    "motorbike": AgentType.MOTORCYCLE,
    "bicycle": AgentType.BICYCLE,
    "cyclist": AgentType.BICYCLE,
    "pedestrian": AgentType.PEDESTRIAN,
    "pedestrian/bicycle": AgentType.PEDESTRIAN_BICYCLE,
}


class DropReason(StrEnum):
    """Why a row was dropped; a row with several faults is counted under the first one listed."""

    MISSING_ID = "missing_id"  # empty track_id, frame_id, timestamp_ms or case_id
    NAN_POSITION = "nan_position"  # x or y empty / NaN / infinite
    NAN_VELOCITY = "nan_velocity"  # vx or vy empty / NaN / infinite
    POSITION_OUT_OF_RANGE = bounds.POSITION_OUT_OF_RANGE  # |x| or |y| > bounds.MAX_ABS_POSITION
    VELOCITY_OUT_OF_RANGE = bounds.VELOCITY_OUT_OF_RANGE  # hypot(vx, vy) > bounds.MAX_SPEED
    BAD_SIZE = bounds.BAD_SIZE  # length or width given but infinite or not in (0, bounds.MAX_SIZE]
    DUPLICATE_ROW = "duplicate_row"  # an exact repeat of an earlier (track, frame) row


_TRACK_FILE = re.compile(r"^(?:vehicle|pedestrian)_tracks_(\d+)$")
_VAL_ENTRY = re.compile(r"^vehicle_tracks_(\d+)(?:\.csv)?$")
_VAL_LIST = re.compile(r"validation-set-list.*\.txt\Z", re.S)

RECORDING_NAMES = "*.csv, *.csv.gz, *.csv.zst"  # what ROOT is searched for (``interaction_csv.CSV_SUFFIXES``)


@dataclass(frozen=True)
class Job:
    """One unit of parallel work: one recording (vehicles + pedestrians) or one v1.2 file."""

    files: tuple[TrackFile, ...]
    scene: str  # the scene id (layout 1) or the scene id prefix (v1.2: ``<prefix>_case<N>``)
    location: str
    map_path: str | None
    split: str | None
    out: Path | None = None  # the track folder to write into; set by the caller


@dataclass(frozen=True)
class SceneInfo:
    """One row of scenes.parquet."""

    dataset: str
    scene: str
    location: str
    map_path: str | None
    source: str
    split: str | None
    tracks: int
    rows: int
    frames: int


@dataclass(frozen=True)
class JobResult:
    scenes: tuple[SceneInfo, ...]
    rows_in: int
    rows_out: int
    dropped: dict[str, int]
    first_dropped: dict[str, str]  # reason -> "file line N" of its first dropped row
    unknown_agent_types: dict[str, int]


@dataclass(frozen=True)
class Plan:
    root: Path
    jobs: tuple[Job, ...]
    maps: dict[str, str | None]  # location -> map path (None when not found)
    split_file: Path | None
    warnings: tuple[str, ...] = ()
    map_members: dict[str, Path] = field(default_factory=dict)  # location -> archive member its map is from

    @property
    def files(self) -> list[Path]:
        return [f.path for job in self.jobs for f in job.files]

    @property
    def units(self) -> tuple[Job, ...]:
        return self.jobs

    @property
    def sources(self) -> list[Path]:
        return self.files


# --------------------------------------------------------------------------------------------- discovery


def parse_validation_list(path: Path) -> frozenset[tuple[str, str]]:
    """The official list: a location line, then its ``vehicle_tracks_NNN`` lines -> {(location, NNN)}."""
    entries: set[tuple[str, str]] = set()
    location = None
    text = sources.read_bytes(Path(path)).decode("utf-8", errors="replace")
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        m = _VAL_ENTRY.match(line)
        if m is None:
            location = line
        elif location is None:
            raise DataError("recording listed before any location line", path=path, key=f"line {n}")
        else:
            entries.add((location, m.group(1)))
    return frozenset(entries)


def find_map(location: str, near: Path, root: Path, maps_dir: Path | None) -> Path | None:
    """``maps_dir/<location>.osm``, else ``maps/<location>.osm`` in a folder from ``near`` up to root's parent.

    The folders are walked as named (a symlinked location folder is looked up beside its link, not its
    target); the path returned has its folders resolved. Inside a zip archive the walk goes through the
    archive's folders to the archive's own folder, and may return a member (``sources.member_of``).
    """
    if not location:
        return None
    if maps_dir is not None:
        candidate = maps_dir / f"{location}.osm"
        return candidate.resolve() if candidate.is_file() else None
    stop = Path(os.path.abspath(root)).parent
    folder = Path(os.path.abspath(near))
    while True:
        candidate = folder / "maps" / f"{location}.osm"
        if sources.is_source_file(candidate):
            return Path(os.path.realpath(folder)) / "maps" / f"{location}.osm"
        if folder == stop or folder.parent == folder:
            return None
        folder = folder.parent


class _MapLookup:
    """``find_map`` remembered per location: the first folder that asks for a location decides its map.

    A map inside a zip archive is extracted to ``cache/maps/`` (lanelet2 reads maps by path) and
    remembered in ``members``."""

    def __init__(self, base: Path, maps_dir: Path | None, cache: Path | None = None):
        self.base, self.maps_dir, self.cache = base, maps_dir, cache
        self.found: dict[str, str | None] = {}
        self.members: dict[str, Path] = {}

    def exists(self, location: str, near: Path) -> bool:
        return find_map(location, near, self.base, self.maps_dir) is not None

    def __call__(self, location: str, near: Path) -> str | None:
        if location not in self.found:
            path = find_map(location, near, self.base, self.maps_dir)
            if path is not None and sources.member_of(path) is not None:
                self.members[location] = path
                path = sources.extract(path, _cache_folder(self.cache) / "maps").resolve()
            self.found[location] = None if path is None else str(path)
        return self.found[location]


def _cache_folder(cache: Path | None) -> Path:
    """``cache``, else the default workspace's ``cache/`` (when discover is called without the stage)."""
    if cache is not None:
        return cache

    return Workspace.resolve().root / "cache"


def _walk(root: Path, match: Callable[[str], bool]) -> list[Path]:
    """The files whose name ``match``es under a folder (symlinked folders followed) or in a zip archive."""
    return sources.walk_archive(root, match) if sources.is_archive(root) else walk_files(root, match)


def _track_csvs(root: Path) -> list[Path]:
    """``root`` itself when it is a track file, else every track file under it or in it (an archive);
    DataError when there is none."""
    csvs = [root] if _is_single_file(root) else _walk(root, is_csv_name)
    if not csvs:
        raise DataError(f"no INTERACTION recordings ({RECORDING_NAMES}) found", path=root)
    return csvs


def _is_single_file(root: Path) -> bool:
    """ROOT names one track file (not a folder, not an archive)."""
    return root.is_file() and not sources.is_archive(root)


def _split_file(root: Path, split: str | Path | None) -> Path | None:
    """The validation list to use: ``"auto"`` takes the first ``validation-set-list*.txt`` under root."""
    if split == AUTO:
        lists = [] if _is_single_file(root) else _walk(root, lambda name: _VAL_LIST.match(name) is not None)
        return lists[0] if lists else None
    if split is None:
        return None
    split_file = Path(split)
    if not sources.is_source_file(split_file):
        raise DataError("split list not found", path=split_file)
    return split_file


def _group_files(csvs: Sequence[Path]) -> tuple[dict[tuple[Path, str], dict[Layout, Path]], list[TrackFile]]:
    """v1.x files by recording ((folder, NNN) -> layout -> file), and the v1.2 files on their own."""
    recordings: dict[tuple[Path, str], dict[Layout, Path]] = {}
    singles: list[TrackFile] = []
    for path in csvs:
        layout = detect_layout(read_header(path), path)
        if layout is Layout.MULTI_AGENT:
            singles.append(TrackFile(path, layout))
            continue
        stem = csv_stem(path)
        m = _TRACK_FILE.match(stem)
        key = (path.parent, m.group(1) if m else stem)
        slot = recordings.setdefault(key, {})
        if layout in slot:
            raise DataError(f"two {layout} files for one recording (also {slot[layout]})", path=path)
        slot[layout] = path
    return recordings, singles


def _recording_jobs(
    recordings: dict[tuple[Path, str], dict[Layout, Path]],
    val: frozenset[tuple[str, str]] | None,
    maps: _MapLookup,
) -> list[Job]:
    """One job per v1.x recording, in folder and number order; the split from the validation list."""
    jobs = []
    for (folder, number), slot in sorted(recordings.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])):
        location = folder.name
        files = tuple(TrackFile(slot[lay], lay) for lay in (Layout.VEHICLE, Layout.PEDESTRIAN) if lay in slot)
        split_value: Split | None = None
        if val is not None:
            split_value = Split.VAL if (location, number) in val else Split.TRAIN
        scene = safe_scene_id(location, number)
        jobs.append(Job(files, scene, location, maps(location, folder), split_value))
    return jobs


def _v12_jobs(singles: Sequence[TrackFile], maps: _MapLookup, warnings: list[str]) -> list[Job]:
    """One job per v1.2 file, named by ``interaction_v12.name_v12_file``."""
    jobs = []
    for tf in singles:
        near = tf.path.parent
        name = v12.name_v12_file(tf.path, partial(maps.exists, near=near))
        if name.warning is not None:
            warnings.append(name.warning)
        jobs.append(Job((tf,), name.scene, name.location, maps(name.location, near), name.split))
    return jobs


def _check_unique_scenes(jobs: Sequence[Job]) -> None:
    seen: dict[str, Path] = {}
    for job in jobs:
        if job.scene in seen:
            raise DataError(
                f"scene id {job.scene!r} also comes from {seen[job.scene]}", path=job.files[0].path
            )
        seen[job.scene] = job.files[0].path


def discover(
    root: str | Path,
    *,
    maps_dir: str | Path | None = None,
    split: str | Path | None = AUTO,
    include_test_scenario: bool = False,
    cache: str | Path | None = None,
) -> Plan:
    """Find every INTERACTION track file under ``root`` (a folder or a zip archive of one), or ``root``
    itself when it is a track file.

    ``split``: ``"auto"`` uses an official ``validation-set-list*.txt`` under ``root`` when there is one;
    a path uses that file; ``None`` sets no split (v1.2 files still take theirs from the file name).
    The devkit's test recording (``TEST_SCENARIO``) is left out with a warning unless
    ``include_test_scenario`` or ``root`` lies in its folder. Maps found inside an archive are extracted
    to ``cache/maps/`` (default: the default workspace's ``cache/``).
    """
    root = Path(root)
    if not root.exists():
        raise DataError("input not found", path=root)
    maps_folder = None if maps_dir is None else Path(maps_dir)
    if maps_folder is not None and not maps_folder.is_dir():
        raise DataError("maps folder not found", path=maps_folder)
    warnings: list[str] = []
    csvs = _track_csvs(root)
    if not include_test_scenario and TEST_SCENARIO not in Path(os.path.abspath(root)).parts:
        csvs = _leave_out_test_scenario(root, csvs, warnings)
    base = root.parent if _is_single_file(root) else root
    split_file = _split_file(root, split)
    val = parse_validation_list(split_file) if split_file is not None else None
    recordings, singles = _group_files(csvs)
    maps = _MapLookup(base, maps_folder, None if cache is None else Path(cache))
    jobs = _recording_jobs(recordings, val, maps) + _v12_jobs(singles, maps, warnings)
    _check_unique_scenes(jobs)
    warnings.extend(_missing_map_warnings(maps, base))
    found = {k: v for k, v in maps.found.items() if k}
    return Plan(root, tuple(jobs), found, split_file, tuple(warnings), dict(maps.members))


def _leave_out_test_scenario(root: Path, csvs: list[Path], warnings: list[str]) -> list[Path]:
    """``csvs`` less the files of the devkit's test recording (a warning says so); DataError when
    nothing else is left."""
    kept = [p for p in csvs if p.parent.name != TEST_SCENARIO]
    if len(kept) < len(csvs):
        warnings.append(
            f"left out {len(csvs) - len(kept)} file(s) of {TEST_SCENARIO}, the devkit's synthetic test "
            "recording (not traffic); convert with --include-test-scenario to keep it"
        )
    if not kept:
        raise DataError(
            f"no INTERACTION recordings ({RECORDING_NAMES}) found besides the devkit's {TEST_SCENARIO} "
            "(convert with --include-test-scenario to convert it)",
            path=root,
        )
    return kept


def _missing_map_warnings(maps: _MapLookup, base: Path) -> list[str]:
    """One warning per location without a map, saying where it was looked for and how to give one."""
    warnings = []
    for location, path in sorted(maps.found.items()):
        if location and path is None:
            if maps.maps_dir is not None:
                where = f"{maps.maps_dir / (location + '.osm')} does not exist"
            else:
                where = f"no maps/{location}.osm in the recordings' folder or above it, up to {base.parent}"
            warnings.append(
                f"no Lanelet2 map found for location {location!r} ({where}); build-graphs needs one: "
                "give a maps folder (--maps), or build with --allow-missing-maps to infer lanes"
            )
    return warnings


# ------------------------------------------------------------------------------------------------ reading


def read_recording(files: tuple[TrackFile, ...]) -> pa.Table:
    """A v1.x recording (its vehicle file and/or pedestrian file) as one typed table.

    Vehicles and pedestrians of one recording share the scene's id space: a pedestrian id that is also
    a vehicle id is a DataError.
    """
    parts = [read_source(tf, src) for src, tf in enumerate(files)]
    if len(parts) == 2:
        clash = pc.is_in(parts[1]["track_id"], value_set=pc.unique(parts[0]["track_id"]))
        if pc.any(clash).as_py():
            i = int(np.flatnonzero(clash.to_numpy(zero_copy_only=False))[0])
            raise DataError(
                f"track id {parts[1]['track_id'][i].as_py()!r} is also a vehicle id in {files[0].path}",
                path=str(files[1].path),
                key=f"line {i + 2}",
            )
    return pa.concat_tables(parts, promote_options="permissive") if len(parts) > 1 else parts[0]


def whole_recording(table: pa.Table, scene: str, path: str) -> tuple[np.ndarray, list[str]]:
    """A v1.x recording is one scene: row bounds [0, N] and its id."""
    return np.array([0, table.num_rows]), [scene]


@dataclass(frozen=True)
class LayoutReader:
    """How a job's files become one table, the keys that group its rows before track_id, and how the
    cleaned table is cut into scenes."""

    read: Callable[[tuple[TrackFile, ...]], pa.Table]
    group_keys: tuple[str, ...]
    cut: Callable[[pa.Table, str, str], tuple[np.ndarray, list[str]]]


V1_READER = LayoutReader(read_recording, (), whole_recording)
V12_READER = LayoutReader(v12.read_v12_cases, v12.GROUP_KEYS, v12.cut_cases)


def reader_for(job: Job) -> LayoutReader:
    return V12_READER if job.files[0].layout is Layout.MULTI_AGENT else V1_READER


# ---------------------------------------------------------------------------------------------- cleaning


def _finite(col: pa.ChunkedArray) -> np.ndarray:
    """(N,) bool: not null and finite."""
    return np.isfinite(col.to_numpy(zero_copy_only=False).astype(np.float64, copy=False))


def _bools(col: pa.ChunkedArray) -> np.ndarray:
    return col.to_numpy(zero_copy_only=False).astype(bool, copy=False)


def _repeat(values: Sequence[str], counts: Sequence[int] | np.ndarray) -> pa.Array:
    """A string array holding ``values[k]`` ``counts[k]`` times, without building Python lists of rows."""
    if len(values) == 1:
        return _constant(values[0], int(counts[0]))
    return pa.array(list(values), pa.string()).take(pa.array(np.repeat(np.arange(len(values)), counts)))


def _constant(value: str, n: int) -> pa.Array:
    """``n`` times ``value`` as a string array, built from its buffers (``pa.repeat`` is far slower)."""
    data = value.encode()
    if n * len(data) >= 2**31 - 1:  # beyond 32-bit offsets
        return pa.array([value], pa.string()).take(pa.array(np.zeros(n, dtype=np.int32)))
    offsets: np.ndarray = np.arange(n + 1, dtype=np.int32) * len(data)
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data * n))


def _floats(col: pa.ChunkedArray) -> np.ndarray:
    """(N,) float64 with nulls as NaN."""
    return pc.fill_null(col, np.nan).to_numpy().astype(np.float64, copy=False)


def _row_faults(table: pa.Table, group_keys: Sequence[str] = ()) -> np.ndarray:
    """(N,) int8: index into DropReason of each row's first fault, -1 for a good row."""
    n = table.num_rows
    reason = np.full(n, -1, dtype=np.int8)
    missing = (
        _bools(pc.equal(pc.utf8_trim_whitespace(table["track_id"]), ""))
        | _bools(table["frame_id"].is_null())
        | _bools(table["timestamp_ms"].is_null())
    )
    for key in group_keys:
        missing |= ~_finite(table[key])
    x, y, vx, vy = (_floats(table[c]) for c in ("x", "y", "vx", "vy"))
    checks = [  # in DropReason order
        missing,
        ~(np.isfinite(x) & np.isfinite(y)),
        ~(np.isfinite(vx) & np.isfinite(vy)),
        ~bounds.position_in_range(x, y),
        ~bounds.speed_in_range(vx, vy),
        ~(bounds.size_ok(_floats(table["length"])) & bounds.size_ok(_floats(table["width"]))),
    ]
    for code in range(len(checks) - 1, -1, -1):  # the first listed reason wins
        reason[checks[code]] = code
    return reason


def _heading(psi: np.ndarray, vx: np.ndarray, vy: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(N,) heading in (-pi, pi] for rows sorted by track, frame; ``starts`` are the track start rows.

    psi_rad where given; otherwise the velocity direction when moving (>= HEADING_MIN_SPEED); otherwise the
    last moving heading of the same track, or its first one for leading slow rows, or atan2(vy, vx) for a
    track that never moves.
    """
    n = len(psi)
    known = np.isfinite(psi)
    if known.all():  # vehicles: psi_rad everywhere
        return np.asarray(wrap_angle(psi))
    moving_dir = np.arctan2(vy, vx)
    heading = np.where(known, psi, moving_dir)
    valid = known | (np.hypot(vx, vy) >= HEADING_MIN_SPEED)
    if not valid.all():
        track_of = np.cumsum(np.isin(np.arange(n), starts)) - 1  # (N,) track index of each row
        start_of = starts[track_of]
        end_of = np.append(starts[1:], n)[track_of] - 1
        idx = np.arange(n)
        last = np.maximum.accumulate(np.where(valid, idx, -1))
        nxt = np.minimum.accumulate(np.where(valid, idx, n)[::-1])[::-1]
        src = np.where(last >= start_of, last, np.where(nxt <= end_of, nxt, idx))
        heading = heading[src]
    return np.asarray(wrap_angle(heading))


def with_track_codes(table: pa.Table) -> pa.Table:
    """The table with ``TRACK_CODE`` (int64): the rank of each row's track_id among the distinct ids in
    text order. Sorting and comparing ids is then integer work, after one dictionary encoding per job."""
    enc = table["track_id"].combine_chunks().dictionary_encode()
    names = enc.dictionary.to_numpy(zero_copy_only=False).astype(str)
    rank: np.ndarray = np.empty(len(names), dtype=np.int64)
    rank[np.argsort(names, kind="stable")] = np.arange(len(names))
    return table.append_column(TRACK_CODE, pa.array(rank[enc.indices.to_numpy()]))


def _sort_order(table: pa.Table, group_keys: Sequence[str] = ()) -> np.ndarray:
    """(N,) row order by (group keys,) track_id as text, frame_id: the order write_scene stores
    (``TRACK_CODE`` is the text order of the ids)."""
    keys = [table["frame_id"].to_numpy(), table[TRACK_CODE].to_numpy()]
    keys.extend(table[key].to_numpy() for key in group_keys)
    return np.lexsort(keys)


def _duplicates(table: pa.Table, path_of: Sequence[str], group_keys: Sequence[str] = ()) -> np.ndarray:
    """(N,) bool: rows repeating the (group keys, track, frame) of the row before them (table sorted by it).

    Conflicting repeats (other values differ) are a DataError: there is no way to tell which one is right.
    """
    n = table.num_rows
    codes = table[TRACK_CODE].to_numpy()
    frame = table["frame_id"].to_numpy()
    same = np.zeros(n, dtype=bool)
    same[1:] = (codes[1:] == codes[:-1]) & (frame[1:] == frame[:-1])
    for key in group_keys:
        group = table[key].to_numpy()
        same[1:] &= group[1:] == group[:-1]
    if not same.any():
        return same
    rows = np.flatnonzero(same)
    for name in ("timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad", "length", "width"):
        if name not in table.column_names:
            continue
        a = table[name].take(pa.array(rows)).to_numpy(zero_copy_only=False)
        b = table[name].take(pa.array(rows - 1)).to_numpy(zero_copy_only=False)
        equal = a == b
        if a.dtype.kind == "f":
            equal |= np.isnan(a) & np.isnan(b)
        if not equal.all():
            i = rows[np.flatnonzero(~equal)[0]]
            src = table["src"][i].as_py()
            track, fr, line = table["track_id"][i].as_py(), frame[i], table["line"][i].as_py()
            first = table["line"][i - 1].as_py()
            raise DataError(
                f"duplicate rows for track {track!r} frame {fr} disagree in {name} (also line {first})",
                path=path_of[src],
                key=f"line {line}",
            )
    return same


def _tally(
    drops: bounds.DropTally, reason: str, rows: np.ndarray, table: pa.Table, paths: Sequence[str]
) -> None:
    """Count ``rows`` of ``table`` as dropped for ``reason``, the first of them as "file line N"."""
    r = int(rows[0])
    drops.add(reason, len(rows), f"{paths[table['src'][r].as_py()]} line {table['line'][r].as_py()}")


def drop_faulty_rows(
    table: pa.Table, group_keys: Sequence[str], drops: bounds.DropTally, paths: Sequence[str]
) -> pa.Table:
    """The rows without a fault (``_row_faults``); the others are counted in ``drops``."""
    fault = _row_faults(table, group_keys)
    if not (fault >= 0).any():
        return table
    reasons = list(DropReason)
    for code in np.unique(fault[fault >= 0]):
        _tally(drops, reasons[code], np.flatnonzero(fault == code), table, paths)
    return table.filter(pa.array(fault < 0))


def drop_duplicate_rows(
    table: pa.Table, group_keys: Sequence[str], drops: bounds.DropTally, paths: Sequence[str]
) -> pa.Table:
    """A sorted table less its exact repeats (counted in ``drops``); conflicting repeats are a DataError."""
    dup = _duplicates(table, paths, group_keys)
    if not dup.any():
        return table
    _tally(drops, DropReason.DUPLICATE_ROW, np.flatnonzero(dup), table, paths)
    return table.filter(pa.array(~dup))


def map_agent_types(table: pa.Table) -> tuple[pa.Array, Counter[str]]:
    """Each row's AgentType value (AGENT_TYPE_MAP, case and spaces ignored; ``other`` for anything else)
    and the count of each unknown raw type. Maps the few distinct raw names, not the rows."""
    enc = table["agent_type"].combine_chunks().dictionary_encode()
    raw_names = pc.utf8_lower(pc.utf8_trim_whitespace(enc.dictionary)).to_pylist()
    mapped = [AGENT_TYPE_MAP.get(raw, AgentType.OTHER).value for raw in raw_names]
    per_name = np.bincount(enc.indices.to_numpy(), minlength=len(raw_names))
    unknown: Counter[str] = Counter()
    for raw, n in zip(raw_names, per_name, strict=True):
        if raw not in AGENT_TYPE_MAP and n:
            unknown[raw] += int(n)
    return pa.array(mapped, pa.string()).take(enc.indices), unknown


# ------------------------------------------------------------------------------------------------ convert


def _track_starts(table: pa.Table, cuts: np.ndarray) -> np.ndarray:
    """(N,) bool: the first row of each track (a track never spans two scenes)."""
    codes = table[TRACK_CODE].to_numpy()
    new_track: np.ndarray = np.ones(len(codes), dtype=bool)
    new_track[1:] = codes[1:] != codes[:-1]
    new_track[cuts[:-1]] = True
    return new_track


def track_table(
    table: pa.Table,
    location: str,
    scene_ids: list[str],
    cuts: np.ndarray,
    new_track: np.ndarray,
    agent_type: pa.Array,
) -> pa.Table:
    """The cleaned, sorted rows in TRACK_SCHEMA (headings filled in, speed from the velocity)."""
    vx, vy = _floats(table["vx"]), _floats(table["vy"])
    starts = np.flatnonzero(new_track)
    heading = _heading(_floats(table["psi_rad"]), vx, vy, starts)
    n = table.num_rows
    return pa.table(
        {
            "dataset": _repeat([DATASET], [n]),
            "scene": _repeat(scene_ids, np.diff(cuts)),
            "location": _repeat([location], [n]),
            "track_id": table["track_id"],
            "frame": table["frame_id"],
            "timestamp_ms": table["timestamp_ms"],
            "agent_type": agent_type,
            "x": table["x"],
            "y": table["y"],
            "heading": heading,
            "vx": vx,
            "vy": vy,
            "speed": np.hypot(vx, vy),
            "length": table["length"],
            "width": table["width"],
            "motion_state": pa.nulls(n, pa.string()),
            "is_ego": np.zeros(n, dtype=bool),
            "sensor_id": pa.nulls(n, pa.int16()),
            "sibling_id": pa.nulls(n, pa.string()),
        },
        schema=TRACK_SCHEMA,
    )


def write_scenes(
    out: pa.Table, job: Job, scene_ids: list[str], cuts: np.ndarray, new_track: np.ndarray
) -> list[SceneInfo]:
    """Write each scene's slice of ``out`` into ``job.out``; its scenes.parquet rows."""
    assert job.out is not None
    scenes = []
    source = ";".join(str(f.path) for f in job.files)
    for scene, a, b in zip(scene_ids, cuts[:-1], cuts[1:], strict=True):
        part = out.slice(a, b - a)
        write_scene(part, job.out, presorted=True)
        scenes.append(
            SceneInfo(
                dataset=DATASET,
                scene=scene,
                location=job.location,
                map_path=job.map_path,
                source=source,
                split=None if job.split is None else str(job.split),
                tracks=int(new_track[a:b].sum()),
                rows=int(b - a),
                frames=len(pc.unique(part["frame"])),
            )
        )
    return scenes


def convert_job(job: Job) -> JobResult:
    """Read, clean and write the scenes of one job into ``job.out``; returns what was written."""
    if job.out is None:
        raise ValueError("job.out is not set")
    reader = reader_for(job)
    paths = [str(f.path) for f in job.files]
    table = with_track_codes(reader.read(job.files))
    rows_in = table.num_rows
    drops = bounds.DropTally()
    table = drop_faulty_rows(table, reader.group_keys, drops, paths)
    table = table.take(_sort_order(table, reader.group_keys))
    table = drop_duplicate_rows(table, reader.group_keys, drops, paths)
    agent_type, unknown = map_agent_types(table)
    cuts, scene_ids = reader.cut(table, job.scene, paths[0])
    new_track = _track_starts(table, cuts)
    out = track_table(table, job.location, scene_ids, cuts, new_track, agent_type)
    scenes = write_scenes(out, job, scene_ids, cuts, new_track)
    rows_out = sum(s.rows for s in scenes)
    if rows_out != rows_in - sum(drops.counts.values()):  # the accounting is part of the contract
        raise AssertionError(
            f"{';'.join(paths)}: {rows_out} rows out, {rows_in} in, {sum(drops.counts.values())} dropped"
        )
    return JobResult(
        scenes=tuple(scenes),
        rows_in=rows_in,
        rows_out=rows_out,
        dropped={str(k): v for k, v in sorted(drops.counts.items())},
        first_dropped={str(k): v for k, v in sorted(drops.first.items())},
        unknown_agent_types=dict(sorted(unknown.items())),
    )


@dataclass
class Totals:
    """Counts over all jobs, for the summary table and the manifest."""

    scenes: int = 0
    tracks: int = 0
    rows_in: int = 0
    rows_out: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    unknown_agent_types: Counter[str] = field(default_factory=Counter)
    per_location: dict[str, dict[str, int]] = field(default_factory=dict)
    splits: Counter[str] = field(default_factory=Counter)

    def add(self, result: JobResult) -> None:
        self.rows_in += result.rows_in
        self.rows_out += result.rows_out
        self.dropped.update(result.dropped)
        self.unknown_agent_types.update(result.unknown_agent_types)
        for s in result.scenes:
            self.scenes += 1
            self.tracks += s.tracks
            loc = self.per_location.setdefault(s.location or "(none)", {"scenes": 0, "tracks": 0, "rows": 0})
            loc["scenes"] += 1
            loc["tracks"] += s.tracks
            loc["rows"] += s.rows
            self.splits[s.split or "none"] += 1

    def counts(self) -> dict[str, Any]:
        return {
            "scenes": self.scenes,
            "tracks": self.tracks,
            "rows_in": self.rows_in,
            "rows_out": self.rows_out,
            "rows_dropped": sum(self.dropped.values()),
            "rows_dropped_by_reason": dict(sorted(self.dropped.items())),
            "unknown_agent_types": dict(sorted(self.unknown_agent_types.items())),
            "splits": dict(sorted(self.splits.items())),
            "per_location": dict(sorted(self.per_location.items())),
        }


def with_out(jobs: Sequence[Job], out: Path) -> list[Job]:
    return [replace(job, out=Path(out)) for job in jobs]


def input_fingerprints(plan: Plan) -> dict[str, str]:
    """Fingerprints of exactly the files a plan reads (recordings, maps, split list), not all of ROOT:
    by names relative to the files' common folder and contents, so a dataset moved or copied whole keeps
    them (``sgpred.workspace.files_fingerprint``; archive members by their directory entry)."""
    inputs = {"recordings": files_fingerprint(plan.files, stamp=_fingerprint)}
    map_files = [plan.map_members.get(loc, Path(p)) for loc, p in plan.maps.items() if p]
    if map_files:
        inputs["maps"] = files_fingerprint(map_files, stamp=_fingerprint)
    if plan.split_file is not None:
        inputs["split"] = _fingerprint(plan.split_file)
    return inputs


def _fingerprint(path: Path) -> str:
    """An archive member's from the zip directory (name, size, CRC), a file's from name, size and content."""
    member = sources.member_fingerprint(path)
    return fingerprint(path) if member is None else member


def result_warnings(result: JobResult) -> Iterator[str]:
    """The warnings of one job: rows dropped (by reason, with the first place) and unknown agent types."""
    yield from bounds.DropTally(Counter(result.dropped), result.first_dropped).warnings("row")
    for raw, n in result.unknown_agent_types.items():
        yield f"{n} row(s) of unknown agent_type {raw!r} stored as 'other'"


# ------------------------------------------------------------------------------------------------ adapter


class InteractionAdapter:
    """INTERACTION as a ``sgpred.datasets.base.DatasetAdapter``: one unit per recording or v1.2 file."""

    name = DATASET
    options_type = ConvertOptions
    convert_unit = staticmethod(convert_job)
    map_hint = "convert with --maps naming its folder of <location>.osm maps"

    def params(self, root: Path, options: ConvertOptions) -> dict[str, Any]:
        """The parameters; for an archive also the cache its maps are extracted to (their paths are in
        scenes.parquet)."""
        split = options.split
        params = {
            "dataset": DATASET,
            "root": str(Path(root).resolve()),
            "maps": None if options.maps is None else str(options.maps.resolve()),
            "split": "none" if options.no_split else (AUTO if split == AUTO else str(Path(split).resolve())),
            "include_test_scenario": options.include_test_scenario,
        }
        if sources.is_archive(Path(root)) and options.maps is None:
            params["cache"] = str(_cache_folder(options.cache).resolve())
        return params

    def discover(self, root: Path, options: ConvertOptions) -> Plan:
        return discover(
            root,
            maps_dir=options.maps,
            split=options.split_list,
            include_test_scenario=options.include_test_scenario,
            cache=options.cache,
        )

    def input_fingerprints(self, plan: Plan) -> dict[str, str]:
        return input_fingerprints(plan)

    def jobs(self, plan: Plan, out: Path, options: ConvertOptions) -> list[Job]:
        return with_out(plan.jobs, out)

    def scene_rows(self, result: JobResult) -> list[dict[str, Any]]:
        return [vars(s) for s in result.scenes]

    def summarize(self, plan: Plan, options: ConvertOptions, results: Sequence[JobResult]) -> ConvertSummary:
        totals = Totals()
        warnings: list[str] = []
        for result in results:
            totals.add(result)
            warnings.extend(result_warnings(result))
        missing = sorted(loc for loc, p in plan.maps.items() if p is None)
        counts = {
            **totals.counts(),
            "maps_found": len(plan.maps) - len(missing),
            "maps_missing": len(missing),
        }
        info = {
            "maps": dict(sorted(plan.maps.items())),
            "maps_missing": missing,
            "split_file": None if plan.split_file is None else str(plan.split_file.resolve()),
            "warnings": list(plan.warnings),
        }
        return ConvertSummary(counts, info, tuple(warnings))


ADAPTER: DatasetAdapter[ConvertOptions, Plan, Job, JobResult] = InteractionAdapter()
