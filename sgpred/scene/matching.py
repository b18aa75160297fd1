"""Matching participants to lanes: P(i, lane) from lateral distance and heading difference.

Model. For participant i at position p with heading theta and a candidate lane l (any lane whose
centerline passes within the search distance of p: ``max_distance``, plus on lanes wider than
``lane_width`` the excess half-width), let d be the distance from p to the centerline and
dtheta the angle between theta and the lane direction at the projection. The score is::

    w(i, l) = exp(-d^2 / (2 sigma^2)) * exp(kappa * (cos(dtheta) - 1))

a Gaussian in distance times an (unnormalised, peak 1) von Mises term in angle. On a lane wider than
``lane_width``, sigma grows in proportion to its width (and the search distance by the extra half-width). Candidates with
|dtheta| > ``max_heading_diff`` are never matched (a lane in the opposite or crossing direction). The
scores over i's candidates are normalised, P(i, l) = w(i, l) / sum_l' w(i, l'); candidates with
P < ``keep`` are dropped (except each participant's best) and the rest renormalised, so several lanes can be kept where the situation is
ambiguous (before a fork, inside an intersection, between two lanes). A closer and better aligned lane
always gets the higher P: w decreases in both d and |dtheta|.

Projection. The projection is onto the lane's polyline; before the start or past the end it is
extrapolated along the first / last segment (s < 0 or s > length), and a candidate is accepted only
when that overshoot is at most ``max_overshoot``. A participant near a joint a -> b (b follows a) is
matched to one of the two halves only: to b when it is past a's end, to a when it is before b's start,
else (a joint on a curve) to the better-scoring one. Both halves are the same route hypothesis, and
splitting P between them would only weaken every edge of that participant.

Lane types. When the lane graph knows who its lanes are for (``LaneGraph.lane_type``, Argoverse 2) and
the caller says who each participant is (``kind``, :class:`MatchKind`), the candidates are filtered
before scoring: vehicles keep vehicle and bus lanes; a bicycle keeps the bike lanes among its candidates
when it has one (a bike lane within the search distance and heading limit), else the vehicle and bus lanes
(a cyclist rides on the road where there is no bike lane); lanes of unknown type (ANY) and participants
of kind ANY are never filtered. Graphs without lane types (Lanelet2, inferred) match as before.

Participants with a NaN position or heading are not matched; ``LaneMatches.invalid`` flags them so that
the caller can count them. Pedestrians are not matched to vehicle lanes: the caller passes only the
participants it wants matched (the graph builder matches vehicles and bicycles, see docs/lanes.md).

Performance. Participants are independent, so one call may hold all rows of a scene (every frame):
that is the fast way (about 200 000 rows/s per CPU-second at DR_USA_Roundabout_FT, against a fixed cost
of a few tenths of a ms per call). :class:`MatchIndex` builds a shapely STRtree over the segments' boxes
(grown by the search distance, end segments by the overshoot) once per lane graph; a frame is one tree
query plus numpy over the (participant, segment) candidate pairs (those beyond the lane's search radius
dropped first, see ``_project``); there is no Python loop over participants or lanes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from sgpred.lanes.graph import LaneGraph, LaneType


class MatchKind(IntEnum):
    """Who a participant is, for matching by lane type (see the module docstring)."""

    ANY = 0  # any lane
    VEHICLE = 1  # vehicle and bus lanes
    BICYCLE = 2  # bike lanes where one is near, else vehicle and bus lanes


@dataclass(frozen=True)
class LaneMatches:
    """The kept lane candidates of the participants of one frame, flat (K matches in all).

    - ``agent`` (K,) int64: participant index within the frame (0..n-1), sorted ascending
    - ``lane`` (K,) int64: lane index in the LaneGraph
    - ``s`` (K,) float64: arc length of the participant's projection on the lane's centerline; may be
      < 0 or > lane length when the participant is before the start / past the end (extrapolated)
    - ``offset`` (K,) float64: signed lateral offset from the centerline (m, left of driving direction > 0)
    - ``prob`` (K,) float64: P(i, lane); the kept matches of one participant sum to 1
    - ``invalid`` (n,) bool: participants that could not be matched because their position or heading
      is NaN (empty when not computed)
    Participants with no kept match do not appear.
    """

    agent: np.ndarray
    lane: np.ndarray
    s: np.ndarray
    offset: np.ndarray
    prob: np.ndarray
    invalid: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __len__(self) -> int:
        return len(self.agent)

    def matched(self, n: int) -> np.ndarray:
        """(n,) bool: which of the frame's n participants have at least one kept lane."""
        out = np.zeros(n, dtype=bool)
        out[self.agent] = True
        return out

    def best(self, n: int) -> np.ndarray:
        """(n,) int64: each participant's most probable lane, -1 when unmatched."""
        out = np.full(n, -1, dtype=np.int64)
        if len(self.agent):
            order = np.lexsort((-self.prob, self.agent))
            first = np.ones(len(order), dtype=bool)
            first[1:] = self.agent[order][1:] != self.agent[order][:-1]
            out[self.agent[order][first]] = self.lane[order][first]
        return out


@dataclass(frozen=True)
class MatchParams:
    """Matching parameters (defaults in brackets are what build-graphs uses unless told otherwise).

    - ``sigma`` [1.0 m]: standard deviation of the Gaussian in distance to the centerline (about a
      quarter of a lane width: a participant on the lane marking scores exp(-1.9) relative to one on the
      centerline)
    - ``kappa`` [4.0]: von Mises concentration in heading difference (30 deg -> 0.58, 60 deg -> 0.14)
    - ``max_distance`` [3.0 m]: search radius around the participant for candidate lanes
    - ``max_heading_diff`` [pi/2]: candidates pointing further away from the heading are never matched
    - ``max_overshoot`` [2.0 m]: how far before a lane's start / past its end a projection may lie
    - ``keep`` [0.1]: candidates with a normalised P below this are dropped (then P is renormalised)
    - ``lane_width`` [3.5 m]: the width for which ``sigma`` and ``max_distance`` hold; on a wider lane
      (a roundabout lanelet of 6 to 18 m at DR_USA_Roundabout_FT) sigma is multiplied by
      width / lane_width and the search distance grows by (width - lane_width) / 2, so a vehicle near the
      outer edge of a wide lane is still matched to it
    """

    sigma: float = 1.0
    kappa: float = 4.0
    max_distance: float = 3.0
    max_heading_diff: float = float(np.pi / 2)
    max_overshoot: float = 2.0
    keep: float = 0.1
    lane_width: float = 3.5


class MatchIndex:
    """A spatial index over a lane graph's centerline segments, built once and reused for every frame."""

    def __init__(self, lanes: LaneGraph, params: MatchParams | None = None):
        p = params or MatchParams()
        self.lanes = lanes
        self.params = p
        a, b, lane, arc0 = lanes.segments()
        vec = b - a
        seglen = np.linalg.norm(vec, axis=1)
        seglen = np.where(seglen > 0, seglen, 1e-9)
        self.a, self.lane, self.arc0, self.seglen = a, lane, arc0, seglen
        self.unit = vec / seglen[:, None]
        # per coordinate, contiguous: the projection gathers them per candidate pair (see _project)
        self.ax, self.ay = np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1])
        self.ux, self.uy = np.ascontiguousarray(self.unit[:, 0]), np.ascontiguousarray(self.unit[:, 1])
        # first / last segment of each lane: those may be extrapolated before the start / past the end
        self.first = np.zeros(len(a), dtype=bool)
        self.last = np.zeros(len(a), dtype=bool)
        nseg = np.diff(lanes.point_ptr) - 1
        seg_ptr = np.concatenate([[0], np.cumsum(nseg)])
        self.first[seg_ptr[:-1]] = True
        self.last[seg_ptr[1:] - 1] = True
        self.width = lanes.widths()
        self.lengths = lanes.lengths
        self.types = lanes.types()
        self.typed = lanes.has_types
        self._tree = None
        self._tree_key: tuple[float, float, float] | None = None
        self._scale_radius: tuple[np.ndarray, np.ndarray] | None = None

    @staticmethod
    def xy_columns(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The x and y columns of (n, 2) positions, contiguous."""
        return np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])

    def tree(self, p: MatchParams):
        """STRtree over each segment's box, grown by its lane's search radius (rebuilt if p needs more)."""
        from shapely import STRtree, box

        key = (p.max_distance, p.lane_width, p.max_overshoot)
        if self._tree is None or self._tree_key != key:
            ext_a = np.where(self.first, p.max_overshoot, 0.0)[:, None]
            ext_b = np.where(self.last, p.max_overshoot, 0.0)[:, None]
            ga = self.a - self.unit * ext_a
            gb = self.a + self.unit * (self.seglen[:, None] + ext_b)
            r = search_radius(self.width, p)[self.lane][:, None]
            lo = np.minimum(ga, gb) - r
            hi = np.maximum(ga, gb) + r
            self._tree = STRtree(box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))
            self._tree_key = key
            self._scale_radius = (lane_scale(self.width, p), search_radius(self.width, p))
        return self._tree

    def match(
        self,
        xy: np.ndarray,
        heading: np.ndarray,
        params: MatchParams | None = None,
        kind: np.ndarray | None = None,
    ) -> LaneMatches:
        """Lane matches of n participants: ``xy`` (n, 2) m, ``heading`` (n,) rad from +x, ``kind`` (n,)
        MatchKind (None: every participant ANY)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        heading = np.asarray(heading, dtype=np.float64).reshape(-1)
        if kind is not None:
            kind = np.asarray(kind, dtype=np.int8).reshape(-1)
            if kind.shape != heading.shape:
                raise ValueError(f"kind has shape {kind.shape}, expected {heading.shape}")
        return _match(self, xy, heading, params or self.params, kind if self.typed else None)


def match_frame(
    lanes: LaneGraph | MatchIndex,
    xy: np.ndarray,
    heading: np.ndarray,
    params: MatchParams | None = None,
    kind: np.ndarray | None = None,
) -> LaneMatches:
    """P(i, lane) for the n participants of one frame. Pass a :class:`MatchIndex` to reuse its tree."""
    params = params or MatchParams()
    index = lanes if isinstance(lanes, MatchIndex) else MatchIndex(lanes, params)
    return index.match(xy, heading, params, kind)


def type_allowed(lane_type: np.ndarray, kind: np.ndarray, agent: np.ndarray, n: int) -> np.ndarray:
    """(K,) bool: which candidates (participant ``agent`` of kind ``kind`` on a lane of ``lane_type``, one
    entry per candidate) survive the lane-type filter (see the module docstring)."""
    bike = lane_type == LaneType.BIKE
    road = (lane_type == LaneType.VEHICLE) | (lane_type == LaneType.BUS)
    cyclist = kind == MatchKind.BICYCLE
    near_bike: np.ndarray = np.zeros(n, dtype=bool)
    near_bike[agent[cyclist & bike]] = True
    allowed = (lane_type == LaneType.ANY) | (kind == MatchKind.ANY)
    allowed |= (kind == MatchKind.VEHICLE) & road
    allowed |= cyclist & np.where(near_bike[agent], bike, road)
    return allowed


def lane_scale(width: np.ndarray, p: MatchParams) -> np.ndarray:
    """(L,) factor on sigma for each lane: width / lane_width, at least 1."""
    return np.maximum(1.0, np.asarray(width) / p.lane_width)


def search_radius(width: np.ndarray, p: MatchParams) -> np.ndarray:
    """(L,) candidate search distance: max_distance, plus the half-width a lane has beyond lane_width."""
    return p.max_distance + np.maximum(0.0, (np.asarray(width) - p.lane_width) / 2)


def _empty(invalid: np.ndarray) -> LaneMatches:
    z = np.zeros(0, dtype=np.int64)
    f = np.zeros(0, dtype=np.float64)
    return LaneMatches(agent=z, lane=z.copy(), s=f, offset=f.copy(), prob=f.copy(), invalid=invalid)


def _match(
    index: MatchIndex, xy: np.ndarray, heading: np.ndarray, p: MatchParams, kind: np.ndarray | None
) -> LaneMatches:
    from shapely import points

    n = len(xy)
    if heading.shape != (n,):
        raise ValueError(f"heading has shape {heading.shape}, expected ({n},)")
    invalid = ~(np.isfinite(xy).all(axis=1) & np.isfinite(heading))
    valid = np.flatnonzero(~invalid)
    if len(valid) == 0 or len(index.a) == 0:
        return _empty(invalid)
    overshoot = p.max_overshoot
    pairs = index.tree(p).query(points(xy[valid]))  # box hits; exact distances below
    assert index._scale_radius is not None  # index.tree(p) set it
    scale, radius = index._scale_radius
    agent, seg = valid[pairs[0]], pairs[1]
    if len(agent) == 0:
        return _empty(invalid)

    agent, seg, t, dist, offset = _project(index, xy, agent, seg, overshoot, radius)
    s = index.arc0[seg] + t
    lane = index.lane[seg]

    # nearest segment per (participant, lane): the projection onto the lane's polyline
    first = _nearest_per_lane(agent, lane, seg, dist, index.lanes.num_lanes)
    agent, lane, seg, dist, offset, s, t = (x[first] for x in (agent, lane, seg, dist, offset, s, t))

    # lane direction at the projection; at an interior vertex the bisector of its two segments
    u = index.unit[seg]
    at_end = (t >= index.seglen[seg]) & ~index.last[seg]
    at_start = (t <= 0.0) & ~index.first[seg]
    u = np.where(at_end[:, None], u + index.unit[np.minimum(seg + 1, len(index.a) - 1)], u)
    u = np.where(at_start[:, None], u + index.unit[np.maximum(seg - 1, 0)], u)
    dtheta = _wrap(heading[agent] - np.arctan2(u[:, 1], u[:, 0]))
    length = index.lengths[lane]
    ok = (dist <= radius[lane]) & (np.abs(dtheta) <= p.max_heading_diff)
    if kind is not None:
        ok[ok] = type_allowed(index.types[lane[ok]], kind[agent[ok]], agent[ok], n)
    agent, lane, dist, offset, s, dtheta, length = (
        x[ok] for x in (agent, lane, dist, offset, s, dtheta, length)
    )
    w = np.exp(-0.5 * (dist / (p.sigma * scale[lane])) ** 2) * np.exp(p.kappa * (np.cos(dtheta) - 1.0))

    # a participant at a joint a -> b is matched to one of the two halves (see _joint_drops)
    keep = ~_joint_drops(index, agent, lane, s, w)
    agent, lane, offset, s, w = (x[keep] for x in (agent, lane, offset, s, w))
    prob = w / _group_sum(agent, w, n)[agent]
    best = np.zeros(n)
    np.maximum.at(best, agent, prob)
    keep = (prob >= p.keep) | (prob >= best[agent])  # a participant's best lane is always kept
    agent, lane, offset, s, w = (x[keep] for x in (agent, lane, offset, s, w))
    prob = w / _group_sum(agent, w, n)[agent]
    return LaneMatches(agent=agent, lane=lane, s=s, offset=offset, prob=prob, invalid=invalid)


def _project(
    index: MatchIndex,
    xy: np.ndarray,
    agent: np.ndarray,
    seg: np.ndarray,
    overshoot: float,
    radius: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """(agent, seg, t, dist, offset) of the candidate pairs whose segment lies within its lane's search
    radius: the projection of each participant onto each candidate segment (extrapolated at the lane
    ends by up to ``overshoot``), t along it, the distance to it and the signed offset (> 0 left).

    Only a segment within the radius can give a kept match (``ok`` in ``_match``), so the others are
    dropped before the sort: where a (participant, lane)'s nearest segment is that near it stays the
    nearest, and where it is not, the pair is dropped either way. Same matches, a few times less work.
    The arithmetic is that of the (K, 2) form, per coordinate (the same operations in the same order).
    """
    x, y = index.xy_columns(xy)
    x, y = x[agent], y[agent]
    relx, rely = x - index.ax[seg], y - index.ay[seg]
    ux, uy = index.ux[seg], index.uy[seg]
    t = relx * ux + rely * uy
    first, last = index.first[seg], index.last[seg]
    lo = np.where(first, -overshoot, 0.0)
    hi = index.seglen[seg] + np.where(last, overshoot, 0.0)
    beyond = (t < lo) & first | (t > hi) & last  # overshoot too large
    t = np.clip(t, lo, hi)
    dx = x - (index.ax[seg] + t * ux)
    dy = y - (index.ay[seg] + t * uy)
    dist = np.where(beyond, np.inf, np.sqrt(dx * dx + dy * dy))
    near = np.flatnonzero(dist <= radius[index.lane[seg]])
    ux, uy, relx, rely = ux[near], uy[near], relx[near], rely[near]
    offset = ux * rely - uy * relx  # cross(u, rel): > 0 left of the lane
    return agent[near], seg[near], t[near], dist[near], offset


def key_runs(sorted_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(start, size) of each run of equal values in ``sorted_keys`` (K,), a non-empty sorted array:
    the groups that a per-group minimum (``np.minimum.reduceat(values, start)``) or rank works over."""
    start = np.flatnonzero(np.concatenate([[True], sorted_keys[1:] != sorted_keys[:-1]]))
    return start, np.diff(np.append(start, len(sorted_keys)))


def _nearest_per_lane(
    agent: np.ndarray, lane: np.ndarray, seg: np.ndarray, dist: np.ndarray, num_lanes: int
) -> np.ndarray:
    """Index of each (participant, lane)'s nearest candidate segment (of equally near ones the lowest
    segment), ordered by (participant, lane): the first of each group in the order of
    ``np.lexsort((seg, dist, lane, agent))``, found with one integer sort and group minima instead of
    that four-key sort (the costliest step of matching)."""
    if len(agent) == 0:
        return np.zeros(0, dtype=np.int64)
    key = agent * num_lanes + lane
    order = np.argsort(key, kind="stable")
    start, size = key_runs(key[order])
    d, sg = dist[order], seg[order]
    nearest = d == np.repeat(np.minimum.reduceat(d, start), size)
    lowest = np.minimum.reduceat(np.where(nearest, sg, np.iinfo(sg.dtype).max), start)
    return order[nearest & (sg == np.repeat(lowest, size))]  # one per group: segments differ


def _joint_drops(
    index: MatchIndex, agent: np.ndarray, lane: np.ndarray, s: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """(K,) bool: candidates to drop because the participant is also matched to the lane before/after.

    For every pair of candidates of one participant on lanes a -> b (b a successor of a), one is
    dropped: a when the projection on a is past its end, else b when the projection on b is before its
    start, else the lower-scoring of the two (a joint on a curve, where both projections are inside).
    Lanes that fork or merge stay distinct matches otherwise.
    """
    lanes = index.lanes
    num = lanes.num_lanes
    drop = np.zeros(len(agent), dtype=bool)
    if len(agent) < 2:
        return drop
    keys = agent * num + lane
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    counts = lanes.succ_ptr[lane + 1] - lanes.succ_ptr[lane]
    row = np.repeat(np.arange(len(agent)), counts)
    if len(row) == 0:
        return drop
    within = np.arange(len(row)) - np.repeat(np.cumsum(counts) - counts, counts)
    nxt = lanes.succ[np.repeat(lanes.succ_ptr[lane], counts) + within]
    q = agent[row] * num + nxt
    pos = np.minimum(np.searchsorted(sorted_keys, q), len(keys) - 1)
    hit = sorted_keys[pos] == q
    a_row, b_row = row[hit], order[pos[hit]]
    past_end = s[a_row] > index.lengths[lane[a_row]]
    before_start = ~past_end & (s[b_row] < 0.0)
    a_loses = past_end | (~before_start & (w[a_row] < w[b_row]))
    drop[a_row[a_loses]] = True
    drop[b_row[~a_loses]] = True
    return drop


def _group_sum(agent: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(agent, weights=w, minlength=n)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(a + np.pi, 2 * np.pi) - np.pi
