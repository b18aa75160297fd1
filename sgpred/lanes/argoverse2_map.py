"""Lane graphs from Argoverse 2 vector maps (``log_map_archive_<scenario_id>.json``), cached per map.

An AV2 map's ``lane_segments`` (a dict id -> segment) become the lanes, read with ``json`` (no ``av2``):

- **Which segments**: those whose ``lane_type`` is in ``lane_types`` (default all three, ``VEHICLE``,
  ``BUS`` and ``BIKE``). A lane's id is the segment id, its type is kept in ``LaneGraph.lane_type``
  (``LaneType``), so that matching puts vehicles on vehicle and bus lanes and cyclists on bike lanes where
  one is near (:mod:`sgpred.scene.matching`).
- **Centerline**: the segment's ``centerline`` (2D) when it has two or more points, else the midpoint line
  of its two boundaries (each resampled at equal arc-length fractions); zero-length segments dropped,
  densified to at most 2 m per segment (``lanelet2_map.clean_polyline``).
- **Successors**: ``successors`` that are lanes of this graph (ids outside the local map are dropped),
  between lanes of one kind only: AV2 links the bike paths across an intersection to the vehicle lanes
  before and after it, and a car's route must not run along a bike path (nor a cyclist's along the
  road), so vehicle lanes keep the topology of a vehicle-only graph. Such a link still keeps the two
  lanes from being a conflict where they touch.
- **Neighbours**: ``left_neighbor_id`` / ``right_neighbor_id`` when that segment is a lane of this graph
  and runs the same way (AV2 also names the oncoming lane across a yellow line as a neighbour; those are
  not lateral neighbours here). A change into the neighbour is allowed when the lane's own mark on that
  side is dashed where it faces the lane, or not painted (``NONE``): see ``change_allowed``.
- **Widths**: the median distance between the left and right boundary at the centerline vertices.
- **Conflicts**: AV2 has no conflict relation, so candidate pairs come from geometry (of all kept lanes,
  bike lanes included, so a bike lane gets conflicts with the vehicle lanes it crosses): lanes whose
  centerlines intersect, or whose ends lie within ``JOIN_TOL``, leaving out a lane and its own successor.
  ``lanelet2_map.conflicts_of`` then makes them MERGE (a common successor, or converging ends) or
  CROSSING (an intersection ahead that is not a shared start or a fork's common stretch).

``load_argoverse2_map_with_types`` also returns each lane's AV2 ``lane_type`` as a string. Cache: ``cache_dir/<map stem>-<sha256 of the file, 16 hex>-<lane types>-v<CODE_VERSION>.npz``
plus ``.lane_types.json``, as for Lanelet2 maps; a damaged entry is rebuilt.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sgpred.errors import DataError, OptionError
from sgpred.lanes.graph import LaneGraph, LaneType, cached_lanes
from sgpred.lanes.lanelet2_map import JOIN_TOL, assemble, clean_polyline

CODE_VERSION = 2  # bump when the arrays built from a map change meaning or content
LANE_TYPES: tuple[str, ...] = ("VEHICLE", "BUS", "BIKE")
MIDLINE_POINTS = 20  # samples per boundary when a segment has no centerline

# Lane marks, read from the lane's side: a two-line mark (``DASH_SOLID`` = dashed on the left, solid on the
# right, looking along the lane that owns it) allows a change only where its dashed line faces the lane.
DASHED_MARKS = frozenset({"DASHED_WHITE", "DASHED_YELLOW", "DOUBLE_DASH_WHITE", "DOUBLE_DASH_YELLOW", "NONE"})
DASHED_LEFT_MARKS = frozenset({"DASH_SOLID_WHITE", "DASH_SOLID_YELLOW"})  # dashed line on the left
DASHED_RIGHT_MARKS = frozenset({"SOLID_DASH_WHITE", "SOLID_DASH_YELLOW"})  # dashed line on the right


def change_allowed(mark: str | None, side: str) -> bool:
    """Whether a lane may change across its ``side`` ("left" / "right") boundary painted ``mark``.

    Dashed marks and unpainted boundaries (``NONE``) allow it; solid ones (``SOLID_*``, ``DOUBLE_SOLID_*``,
    ``SOLID_BLUE``) and ``UNKNOWN`` do not; of a two-line mark, the line nearer the lane decides (for the
    left boundary its right line, for the right boundary its left line).
    """
    mark = (mark or "UNKNOWN").upper()
    if mark in DASHED_MARKS:
        return True
    near_dashed = DASHED_RIGHT_MARKS if side == "left" else DASHED_LEFT_MARKS
    return mark in near_dashed


def load_argoverse2_map(
    path: str | Path, cache_dir: Path | None = None, *, lane_types: Sequence[str] = LANE_TYPES
) -> LaneGraph:
    """The lane graph of an AV2 vector map; DataError naming the file when it is missing, not JSON, has a
    malformed lane segment, or has no lane of ``lane_types``."""
    return load_argoverse2_map_with_types(path, cache_dir, lane_types=lane_types)[0]


def load_argoverse2_map_with_types(
    path: str | Path, cache_dir: Path | None = None, *, lane_types: Sequence[str] = LANE_TYPES
) -> tuple[LaneGraph, list[str]]:
    """(lane graph, AV2 lane_type of each lane). Cached in ``cache_dir`` when given."""
    path = Path(path)
    types = _check_types(lane_types)
    if not path.is_file():
        raise DataError("Argoverse 2 map not found", path=path)
    data = path.read_bytes()
    entry = None
    if cache_dir is not None:
        digest = hashlib.sha256(data).hexdigest()[:16]
        stem = f"{path.stem.lstrip('.')}-{digest}-{'.'.join(t.lower() for t in types)}-v{CODE_VERSION}"
        entry = Path(cache_dir) / f"{stem}.npz"

    def build() -> tuple[LaneGraph, list[str]]:
        return build_lanes(_parse(data, path), types, source=str(path), path=path)

    graph, kinds = cached_lanes(entry, build, sidecar="lane_types")
    return graph, list(kinds)


def _check_types(lane_types: Sequence[str]) -> tuple[str, ...]:
    if isinstance(lane_types, str) or not lane_types:
        raise OptionError("lane_types", f"must be a non-empty list of {', '.join(LANE_TYPES)}")
    unknown = [t for t in lane_types if t not in LANE_TYPES]
    if unknown:
        raise OptionError("lane_types", f"has {unknown[0]!r}; known: {', '.join(LANE_TYPES)}")
    return tuple(t for t in LANE_TYPES if t in lane_types)


def _parse(data: bytes, path: Path) -> list[dict[str, Any]]:
    """The lane segments of a map file, sorted by id."""
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"not valid JSON: {exc}", path=path) from exc
    segments = doc.get("lane_segments") if isinstance(doc, dict) else None
    if isinstance(segments, dict):
        segments = list(segments.values())
    if not isinstance(segments, list):
        raise DataError("not an Argoverse 2 map: no lane_segments", path=path)
    for k, seg in enumerate(segments):
        if not isinstance(seg, dict) or isinstance(seg.get("id"), bool) or not isinstance(seg.get("id"), int):
            raise DataError("lane segment without an integer id", path=path, key=f"lane_segments[{k}]")
    return sorted(segments, key=lambda s: s["id"])


def polyline(points: Any, path: Path, where: str) -> np.ndarray:
    """(P, 2) float64 from AV2's list of {x, y, z}; DataError for anything else or non-finite values."""
    try:
        line = np.array([(float(p["x"]), float(p["y"])) for p in points], dtype=np.float64).reshape(-1, 2)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"not a list of points with x and y ({exc})", path=path, key=where) from None
    if not np.isfinite(line).all():
        raise DataError("non-finite point", path=path, key=where)
    return line


def midline(left: np.ndarray, right: np.ndarray, n: int = MIDLINE_POINTS) -> np.ndarray:
    """The midpoint line of two boundaries, each resampled at ``n`` equal arc-length fractions."""
    return (_resample(left, n) + _resample(right, n)) / 2


def _resample(line: np.ndarray, n: int) -> np.ndarray:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    if arc[-1] <= 0:
        return np.repeat(line[:1], n, axis=0)
    t = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(t, arc, line[:, 0]), np.interp(t, arc, line[:, 1])], axis=1)


def segment_geometry(seg: dict[str, Any], path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centerline, left boundary, right boundary) of one lane segment, cleaned."""
    where = f"lane {seg['id']}"
    left = polyline(seg.get("left_lane_boundary", []), path, f"{where} left_lane_boundary")
    right = polyline(seg.get("right_lane_boundary", []), path, f"{where} right_lane_boundary")
    center = polyline(seg.get("centerline") or [], path, f"{where} centerline")
    if len(center) < 2:
        if len(left) < 2 or len(right) < 2:
            raise DataError("no centerline and no two boundaries to derive it from", path=path, key=where)
        center = midline(left, right)
    line = clean_polyline(center)
    if len(line) < 2:
        raise DataError("centerline of zero length", path=path, key=where)
    return line, left, right


def build_lanes(
    segments: list[dict[str, Any]], lane_types: Sequence[str], *, source: str, path: Path
) -> tuple[LaneGraph, list[str]]:
    """The LaneGraph of the segments of ``lane_types`` (see the module docstring) and their lane types."""
    chosen = [s for s in segments if str(s.get("lane_type", "")).upper() in lane_types]
    if not chosen:
        raise DataError(f"the map has no lane of type {' / '.join(lane_types)}", path=path)
    index = {s["id"]: k for k, s in enumerate(chosen)}
    geometry = [segment_geometry(s, path) for s in chosen]
    lines = [g[0] for g in geometry]
    succ = [sorted({index[i] for i in _ids(s.get("successors")) if i in index}) for s in chosen]
    bike = [str(s["lane_type"]).upper() == "BIKE" for s in chosen]
    own = [[j for j in ss if bike[j] == bike[k]] for k, ss in enumerate(succ)]  # see the module docstring
    sides = {side: neighbours(chosen, index, lines, side) for side in ("left", "right")}
    bounds = [b for g in geometry for b in (g[1], g[2])]
    graph = assemble(
        lane_ids=np.array([s["id"] for s in chosen], dtype=np.int64),
        lines=lines,
        succ=own,
        left=sides["left"][0],
        right=sides["right"][0],
        left_change=sides["left"][1],
        right_change=sides["right"][1],
        conflicting=candidate_conflicts(lines, succ),
        bounds=bounds,
        source=source,
    )
    kinds = [str(s["lane_type"]).upper() for s in chosen]
    codes = np.array([LaneType[k] for k in kinds], dtype=np.int8)
    return dataclasses.replace(graph, lane_type=codes), kinds


def _ids(value: Any) -> Iterable[int]:
    if not isinstance(value, list):
        return ()
    return (v for v in value if isinstance(v, int) and not isinstance(v, bool))


def neighbours(
    segments: list[dict[str, Any]], index: dict[int, int], lines: list[np.ndarray], side: str
) -> tuple[np.ndarray, np.ndarray]:
    """(neighbour lane or -1, change allowed) on ``side`` of each lane: AV2's neighbour when it is a lane
    here and runs the same way (direction at the point nearest the lane's middle)."""
    lane: np.ndarray = np.full(len(segments), -1, dtype=np.int64)
    change: np.ndarray = np.zeros(len(segments), dtype=bool)
    for k, seg in enumerate(segments):
        other = seg.get(f"{side}_neighbor_id")
        j = index.get(other) if isinstance(other, int) and not isinstance(other, bool) else None
        if j is None or j == k or not same_direction(lines[k], lines[j]):
            continue
        lane[k] = j
        change[k] = change_allowed(seg.get(f"{side}_lane_mark_type"), side)
    return lane, change


def same_direction(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether polyline ``b`` runs the way ``a`` does where it passes ``a``'s middle vertex."""
    mid = a[len(a) // 2]
    k = int(np.argmin(np.linalg.norm(b - mid, axis=1)))
    da = a[min(len(a) // 2 + 1, len(a) - 1)] - a[max(len(a) // 2 - 1, 0)]
    db = b[min(k + 1, len(b) - 1)] - b[max(k - 1, 0)]
    return float(da @ db) > 0


def candidate_conflicts(lines: list[np.ndarray], succ: list[list[int]]) -> set[tuple[int, int]]:
    """Pairs (a < b) whose centerlines intersect or whose ends lie within JOIN_TOL, except a lane and its
    own successor (they touch where one ends and the other starts)."""
    import shapely

    geoms = np.array([shapely.LineString(ln) for ln in lines], dtype=object)
    tree = shapely.STRtree(geoms)
    left, right = tree.query(geoms, predicate="intersects")
    pairs = {(int(a), int(b)) for a, b in zip(left, right, strict=True) if a < b}
    ends = np.array([ln[-1] for ln in lines])
    near = np.linalg.norm(ends[:, None, :] - ends[None, :, :], axis=2) < JOIN_TOL
    pairs |= {(int(a), int(b)) for a, b in zip(*np.nonzero(near), strict=True) if a < b}
    linked = {(min(a, b), max(a, b)) for a, ss in enumerate(succ) for b in ss}
    return pairs - linked


def is_argoverse2_map(path: str | Path) -> bool:
    """Whether ``path`` is named like an AV2 vector map (``*.json``), the rule to choose this builder."""
    return Path(path).suffix.lower() == ".json"
