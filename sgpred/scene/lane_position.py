"""Lane-relative position of each node, the ``lane_position`` node-feature group (opt-in).

- ``lateral_offset`` (m): the signed offset of the participant from the centerline of its most probable
  lane match (> 0 left of the driving direction, as ``LaneMatches.offset``); 0 when it has no lane.
- ``to_conflict`` (m): the distance along the lanes from the participant to the next conflict point
  ahead (a CROSSING or MERGE of :class:`sgpred.lanes.graph.ConflictKind`, the fork artefacts left out,
  as for ``int`` edges) on any route from that lane match: min over conflicts p on lanes a' reached
  from a of D(a, a') + s_p - s_i, counting only points strictly ahead (> 0). Capped at the relation
  search distance (``--max-distance``), which is also the value when no conflict lies within it or
  the participant has no lane (tell the two apart with the ``lanes`` group).

Both come from the match and the lane graph alone, not from the other participants: a participant on
a lane that crosses another has a small ``to_conflict`` whether or not anyone is coming.
"""

from __future__ import annotations

import weakref

import numpy as np

from sgpred.scene.matching import LaneMatches
from sgpred.scene.relations import RelationIndex, _join

_OFFSETS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # conflict_offsets per RelationIndex


def conflict_offsets(index: RelationIndex) -> tuple[np.ndarray, np.ndarray]:
    """(ptr (L + 1,), offset): for each lane a, ``offset[ptr[a]:ptr[a + 1]]`` holds, ascending, the
    along-road offset D(a, a') + s_p from a's start of every conflict point p on a lane a' on a route
    from a (a itself included; routes as far as the relation index searched, which covers the cap).
    Computed once per index."""
    if index in _OFFSETS:
        return _OFFSETS[index]
    routes, conf = index.routes, index.conflicts
    li, ci = _join(routes.dst, conf.lane)
    lane, offset = routes.src[li], routes.D[li] + conf.s[ci]
    order = np.lexsort((offset, lane))
    ptr = np.searchsorted(lane[order], np.arange(index.lanes.num_lanes + 1)).astype(np.int64)
    _OFFSETS[index] = (ptr, offset[order])
    return _OFFSETS[index]


def best_match_rows(m: LaneMatches) -> np.ndarray:
    """Index into ``m`` of each matched participant's most probable match, ordered by participant (the
    same choice as ``LaneMatches.best``: of equally probable ones the first)."""
    if len(m.agent) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((-m.prob, m.agent))
    first = np.ones(len(order), dtype=bool)
    first[1:] = m.agent[order][1:] != m.agent[order][:-1]
    return order[first]


def distance_to_conflict(index: RelationIndex, lane: np.ndarray, s: np.ndarray, cap: float) -> np.ndarray:
    """(K,) distance from arc length ``s`` on ``lane`` to the next conflict point strictly ahead, at most
    ``cap`` (also when there is none)."""
    ptr, offset = conflict_offsets(index)
    out = np.full(len(lane), float(cap))
    for a in np.unique(lane):
        rows = np.flatnonzero(lane == a)
        ahead = offset[ptr[a] : ptr[a + 1]]
        pos = np.searchsorted(ahead, s[rows], side="right")  # first offset > s
        found = pos < len(ahead)
        dist = ahead[np.minimum(pos, len(ahead) - 1)] - s[rows] if len(ahead) else np.zeros(len(rows))
        out[rows] = np.where(found, np.minimum(dist, cap), cap)
    return out


def lane_position(index: RelationIndex, m: LaneMatches, n: int, cap: float) -> dict[str, np.ndarray]:
    """The ``lane_position`` columns (n,) of ``n`` rows from their lane matches (``m.agent`` indexes the
    rows): ``lateral_offset`` and ``to_conflict`` (module docstring)."""
    best = best_match_rows(m)
    agent = m.agent[best]
    offset = np.zeros(n)
    offset[agent] = m.offset[best]
    to_conflict = np.full(n, float(cap))
    if len(best) and index.lanes.num_lanes:
        to_conflict[agent] = distance_to_conflict(index, m.lane[best], m.s[best], cap)
    return {"lateral_offset": offset, "to_conflict": to_conflict}
