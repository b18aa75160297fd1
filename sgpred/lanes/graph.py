"""The lane-graph abstraction that matching and relations work on, whatever the lanes came from.

Lanes are indexed 0..L-1. Variable-length data (centerline vertices, successors, conflicts, bounds) is
stored CSR-style: a flat array plus ``*_ptr`` offsets of length L+1, so that lane k's part is
``flat[ptr[k]:ptr[k+1]]``. Everything is numpy, so a graph saves to one ``.npz`` and loads without
lanelet2, and relation code never calls into lanelet2 per agent per frame.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from sgpred.io import atomic_path, write_json

NO_LANE = -1
DEFAULT_LANE_WIDTH = 3.5  # m, used where a lane graph does not know a lane's width


class LaneType(IntEnum):
    """Who a lane is for (``LaneGraph.lane_type``); matching pairs participants with lanes by it."""

    ANY = 0  # unknown: every participant may match it
    VEHICLE = 1
    BUS = 2
    BIKE = 3


class ConflictKind(IntEnum):
    CROSSING = 0  # the two lanes' centerlines cross
    MERGE = 1  # the two lanes end in (or flow into) a common point / lane


@dataclass(frozen=True, eq=False)
class LaneGraph:
    """Lanes as centerline polylines with their topology.

    Shapes (L lanes, P centerline vertices in all, S successor links, C conflict entries):

    - ``lane_ids`` (L,) int64: the source's ids (lanelet ids; 0..L-1 for inferred lanes)
    - ``points`` (P, 2) float64: centerline vertices of all lanes, lane by lane, in driving direction
    - ``point_ptr`` (L+1,) int64: lane k's vertices are ``points[point_ptr[k]:point_ptr[k+1]]`` (>= 2 each)
    - ``arc`` (P,) float64: arc length of each vertex from its lane's start (0 at the first vertex)
    - ``succ`` (S,) int64, ``succ_ptr`` (L+1,): lanes that directly follow lane k
    - ``left`` / ``right`` (L,) int64: the lateral neighbour lane index, NO_LANE when none
    - ``left_change`` / ``right_change`` (L,) bool: whether a lane change into that neighbour is allowed
    - ``conf_lane`` (C,) int64, ``conf_ptr`` (L+1,): lanes conflicting with lane k
    - ``conf_kind`` (C,) int8 (ConflictKind); ``conf_s`` (C,) float64: arc length on lane k of the conflict
      point; ``conf_s_other`` (C,): arc length of the same point on the other lane. Conflicts are stored
      for both lanes (symmetric).
    - ``bound_points`` (Q, 2), ``bound_ptr`` (2L+1,): left bound of lane k at slot 2k, right at 2k+1;
      for drawing only, may be empty.
    - ``source``: where the graph came from (map path, or "inferred:<scene>").
    - ``width`` (L,) float64: typical (median) lane width in m; empty when unknown (see ``widths``).
    - ``lane_type`` (L,) int8 (LaneType): who each lane is for; empty when unknown (every lane ANY, see
      ``types``). Lanelet2 and inferred graphs leave it empty; it is saved only when set, so their files
      stay as they were, and files without it load as unknown.
    """

    lane_ids: np.ndarray
    points: np.ndarray
    point_ptr: np.ndarray
    arc: np.ndarray
    succ: np.ndarray
    succ_ptr: np.ndarray
    left: np.ndarray
    right: np.ndarray
    left_change: np.ndarray
    right_change: np.ndarray
    conf_lane: np.ndarray
    conf_ptr: np.ndarray
    conf_kind: np.ndarray
    conf_s: np.ndarray
    conf_s_other: np.ndarray
    bound_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    bound_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    source: str = ""
    width: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lane_type: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))

    @property
    def num_lanes(self) -> int:
        return len(self.lane_ids)

    @property
    def lengths(self) -> np.ndarray:
        """(L,) centerline length of each lane."""
        return self.arc[self.point_ptr[1:] - 1]

    def widths(self, default: float = DEFAULT_LANE_WIDTH) -> np.ndarray:
        """(L,) lane widths, ``default`` where unknown."""
        if len(self.width) == self.num_lanes:
            return np.where(np.isfinite(self.width) & (self.width > 0), self.width, default)
        return np.full(self.num_lanes, float(default))

    def types(self) -> np.ndarray:
        """(L,) int8 LaneType of each lane, ANY where unknown."""
        if len(self.lane_type) == self.num_lanes:
            return np.asarray(self.lane_type, dtype=np.int8)
        return np.zeros(self.num_lanes, dtype=np.int8)

    @property
    def has_types(self) -> bool:
        """Whether some lane has a type other than ANY (matching then filters by type)."""
        return bool((self.types() != LaneType.ANY).any())

    def predecessors(self, k: int) -> np.ndarray:
        """Lanes that lane k directly follows (computed from ``succ``)."""
        src = np.repeat(np.arange(self.num_lanes), np.diff(self.succ_ptr))
        return src[self.succ == k]

    def centerline(self, k: int) -> np.ndarray:
        return self.points[self.point_ptr[k] : self.point_ptr[k + 1]]

    def successors(self, k: int) -> np.ndarray:
        return self.succ[self.succ_ptr[k] : self.succ_ptr[k + 1]]

    def conflicts(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(other lanes, kinds, s on k, s on other) of lane k's conflicts."""
        sl = slice(self.conf_ptr[k], self.conf_ptr[k + 1])
        return self.conf_lane[sl], self.conf_kind[sl], self.conf_s[sl], self.conf_s_other[sl]

    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Centerline segments of all lanes: (start (S,2), end (S,2), lane (S,), arc at start (S,))."""
        lane_of_point = np.repeat(np.arange(self.num_lanes), np.diff(self.point_ptr))
        last = np.zeros(len(self.points), dtype=bool)
        last[self.point_ptr[1:] - 1] = True
        start_idx = np.flatnonzero(~last)
        return (
            self.points[start_idx],
            self.points[start_idx + 1],
            lane_of_point[start_idx],
            self.arc[start_idx],
        )

    def save(self, path: str | Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "source"}
        if not len(self.lane_type):
            del arrays["lane_type"]  # files of untyped graphs stay as they were before lane types
        np.savez_compressed(path, source=np.array(self.source), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> LaneGraph:
        with np.load(path, allow_pickle=False) as data:
            # fields added later (``width``, ``lane_type``) are optional in older files
            kwargs = {f.name: data[f.name] for f in fields(cls) if f.name != "source" and f.name in data}
            return cls(source=str(data["source"]), **kwargs)


def cached_lanes(
    entry: Path | None, build: Callable[[], tuple[LaneGraph, Any]], *, sidecar: str | None = None
) -> tuple[LaneGraph, Any]:
    """The lanes cache: (graph, what ``build`` returns beside it) read from ``entry`` (``<stem>.npz``,
    and ``<stem>.<sidecar>.json`` with a sidecar: lanelet2's load errors, AV2's lane types) when it loads,
    else built and written there atomically. A damaged entry is rebuilt; ``entry`` None: no cache."""
    if entry is None:
        return build()
    extra_file = entry.with_name(f"{entry.name.removesuffix('.npz')}.{sidecar}.json") if sidecar else None
    if entry.exists() and (extra_file is None or extra_file.exists()):
        try:
            return LaneGraph.load(entry), None if extra_file is None else json.loads(extra_file.read_text())
        except (OSError, ValueError, KeyError, TypeError):
            pass  # rebuilt below
    graph, extra = build()
    entry.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(entry) as tmp:
        graph.save(tmp)
    if extra_file is not None:
        write_json(extra_file, extra)
    return graph, extra


def csr(lists: list[list] | list[np.ndarray], dtype=np.int64) -> tuple[np.ndarray, np.ndarray]:
    """Flatten per-lane lists into (flat, ptr)."""
    lengths = np.array([len(x) for x in lists], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    flat = np.concatenate([np.asarray(x, dtype=dtype) for x in lists]) if len(lists) else np.zeros(0, dtype)
    return flat.astype(dtype), ptr


def arc_lengths(points: np.ndarray, point_ptr: np.ndarray) -> np.ndarray:
    """(P,) cumulative arc length per vertex, restarting at 0 at each lane's first vertex."""
    step = np.zeros(len(points))
    step[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1)
    step[point_ptr[:-1]] = 0.0
    cum = np.cumsum(step)
    return cum - np.repeat(cum[point_ptr[:-1]], np.diff(point_ptr))
