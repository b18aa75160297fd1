"""Relations between the participants of a frame: ``lon``, ``lat`` and ``int`` edges with distances.

Definitions (issue 4; i is the edge's tail, the participant that *hears* j; a, b are lanes i and j are
matched to, s_i, s_j their arc lengths on them, L_k the length of lane k):

Routes. A route from lane a follows successors. For two lanes the route is the *shortest* one: its
offset D(a, b) is the summed length of the lanes driven before b starts (D(a, a) = 0). On a cycle
(roundabout) the same lane also has a second route back to itself, the shortest loop, D_loop(a). All
searches are bounded by the maximum along-road distance, so cycles end.

- ``lon`` (j ahead of i on i's route): b is reached from a by following successors (or a == b), and
  d = D(a, b) + s_j - s_i > 0 (strictly ahead). The distance is along the centerlines, so a lateral
  offset does not change it. Across a merge (i's route reaches a MERGE point p with lane m, and j is
  at or past p on m or on a lane after m): d = d(i, p) + d(p, j). A pair still before the merge point
  is ``int``, not ``lon``.
- ``lat`` (neighbouring lanes): b is a left/right neighbour of a, or of a lane on a's route
  (a -> ... -> a' with b beside a'), or the other way round (a beside a lane on b's route, then j is
  behind). j is projected onto a' (an affine map between the neighbours' arc lengths, fitted once per
  neighbour pair by projecting b's end points onto a'), and d = D(a, a') + s_j' - s_i: positive when j
  is ahead, negative when behind, so e_ij = d and e_ji ~= -d. Neighbours without an allowed lane
  change count too unless ``lat_change_only``.
- ``int`` (routes that meet): a lane a' on a's route and a lane c on b's route conflict (CROSSING or
  MERGE) at p, and *neither* has reached p: d_i = D(a, a') + s_p - s_i > 0 and d_j > 0. The distance
  of e_ij is d_i (the tail's own distance to p); e_ji carries d_j.

Search bound: |d| <= ``max_distance`` for lon and lat; for int both d_i and d_j <= ``max_distance``.

Probabilities and selection. Every pair of lane matches (i on a with P(i, a), j on b with P(j, b)) is
considered; a candidate edge has P(e_ij) = P(i, a) * P(j, b). Per ordered pair (i, j) and type, the
most probable candidate is kept; among equally probable ones the shortest |d| (for int: the first
conflict point i meets). A pair can have edges of several types (e.g. lat and int between two lanes
that run beside each other and merge).

Speed. :class:`RelationIndex` turns a lane graph into one table of "candidate entries" per ordered lane
pair (a, b), once per graph: d = D + c_j * s_j - c_i * s_i, valid for s_j in [lo, hi), of one type.
A frame (or many frames at once, ``group``) is then a vectorised join of its lane matches with that
table: no Python loop over participants or pairs; the work grows with the number of matches times the
lanes related to theirs, plus the candidate pairs found.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import cast

import numpy as np

from sgpred.lanes.graph import ConflictKind, LaneGraph
from sgpred.scene.matching import LaneMatches, key_runs
from sgpred.scene.relation_params import RelationParams

LON, LAT, INT = 0, 1, 2


@dataclass(frozen=True)
class Edges:
    """Relation edges, M in all, sorted by (src, dst, type).

    - ``src``, ``dst`` (M,) int64: participant indices (the ``agent`` numbering of the LaneMatches);
      src = i hears dst = j
    - ``etype`` (M,) int8: LON, LAT or INT
    - ``prob`` (M,) float64: P(e_ij); ``dist`` (M,) float64: signed distance in metres
    - ``side`` (M,) int8: for LAT the side of j's lane as seen from i's route (+1 left, -1 right), 0
      for LON and INT (what ``k_nearest`` groups lat edges by, see :mod:`sgpred.scene.density`)
    """

    src: np.ndarray
    dst: np.ndarray
    etype: np.ndarray
    prob: np.ndarray
    dist: np.ndarray
    side: np.ndarray

    def __len__(self) -> int:
        return len(self.src)

    @classmethod
    def empty(cls) -> Edges:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), np.zeros(0, np.int8), np.zeros(0), np.zeros(0), np.zeros(0, np.int8))


# ----------------------------------------------------------------------------------------- precompute


def shortest_routes(lanes: LaneGraph, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Route offsets (src, dst, D) with D(src, dst) <= bound[src].

    One row (k, k, 0) per lane, one per lane reachable by successors with its shortest offset, and, for a
    lane on a cycle, a row (k, k, D_loop) with the shortest loop back to it. Dijkstra per source lane,
    bounded, so cycles end (once per lane graph, not per frame).
    """
    lengths = lanes.lengths
    src_l, dst_l, d_l = [], [], []
    for a in range(lanes.num_lanes):
        best: dict[int, float] = {a: 0.0}
        loop = np.inf
        heap = [(0.0, a)]
        while heap:
            d, u = heapq.heappop(heap)
            if d > best.get(u, np.inf):
                continue
            nd = d + lengths[u]
            if nd > bound[a]:
                continue
            for v in lanes.successors(u):
                v = int(v)
                if v == a:
                    loop = min(loop, nd)
                    continue
                if nd < best.get(v, np.inf):
                    best[v] = nd
                    heapq.heappush(heap, (nd, v))
        for v, d in best.items():
            src_l.append(a)
            dst_l.append(v)
            d_l.append(d)
        if np.isfinite(loop):
            src_l.append(a)
            dst_l.append(a)
            d_l.append(loop)
    return (
        np.asarray(src_l, dtype=np.int64),
        np.asarray(dst_l, dtype=np.int64),
        np.asarray(d_l, dtype=np.float64),
    )


def project_onto_lane(lanes: LaneGraph, k: int, xy: np.ndarray) -> np.ndarray:
    """(n,) arc length of the projections of points ``xy`` (n, 2) onto lane k's centerline.

    Before the start / past the end the projection continues along the first / last segment (s < 0 or
    s > length) instead of clamping.
    """
    pts = lanes.centerline(k)
    arc = lanes.arc[lanes.point_ptr[k] : lanes.point_ptr[k + 1]]
    a, b = pts[:-1], pts[1:]
    seg = b - a
    seglen2 = np.maximum((seg**2).sum(axis=1), 1e-18)
    rel = xy[:, None, :] - a[None, :, :]
    t = (rel * seg[None]).sum(axis=2) / seglen2[None]
    lo = np.zeros_like(t)
    hi = np.ones_like(t)
    lo[:, 0] = -np.inf
    hi[:, -1] = np.inf
    tc = np.clip(t, lo, hi)
    near = a[None] + tc[..., None] * seg[None]
    dist2 = ((xy[:, None, :] - near) ** 2).sum(axis=2)
    best = np.argmin(dist2, axis=1)
    rows = np.arange(len(xy))
    return arc[best] + tc[rows, best] * np.sqrt(seglen2[best])


def neighbour_maps(lanes: LaneGraph, change_only: bool) -> tuple[np.ndarray, ...]:
    """Ordered neighbour pairs (x, n, alpha, beta, side): n is beside x, s on n maps to alpha + beta * s
    on x, and n lies on ``side`` of x (+1 left, -1 right; the first one the graph names wins)."""
    sides: dict[tuple[int, int], int] = {}
    for nbr, change, left in ((lanes.left, lanes.left_change, 1), (lanes.right, lanes.right_change, -1)):
        for x in range(lanes.num_lanes):
            n = int(nbr[x])
            if n >= 0 and n != x and (bool(change[x]) or not change_only):
                sides.setdefault((x, n), left)
                sides.setdefault((n, x), -left)  # symmetric even if the graph stores one side only
    pairs = sorted(sides)
    lengths = lanes.lengths
    alpha = np.zeros(len(pairs))
    beta = np.ones(len(pairs))
    for k, (x, n) in enumerate(pairs):
        line = lanes.centerline(n)
        s0, s1 = project_onto_lane(lanes, x, np.stack([line[0], line[-1]]))
        alpha[k] = s0
        beta[k] = (s1 - s0) / max(lengths[n], 1e-9)
    lane_x = np.asarray([p[0] for p in pairs], dtype=np.int64)
    lane_n = np.asarray([p[1] for p in pairs], dtype=np.int64)
    side = np.asarray([sides[p] for p in pairs], dtype=np.int8)
    return lane_x, lane_n, alpha, beta, side


def fork_artefacts(lanes: LaneGraph, tolerance: float) -> np.ndarray:
    """(C,) bool over the conflict entries: CROSSINGs of two lanes with a common predecessor at less than
    ``tolerance`` from both starts (see RelationParams.fork_tolerance)."""
    cl = np.repeat(np.arange(lanes.num_lanes), np.diff(lanes.conf_ptr))
    near = (
        (lanes.conf_kind == int(ConflictKind.CROSSING))
        & (lanes.conf_s < tolerance)
        & (lanes.conf_s_other < tolerance)
    )
    out = np.zeros(len(cl), dtype=bool)
    if near.any():
        preds: list[set[int]] = [set() for _ in range(lanes.num_lanes)]
        for u in range(lanes.num_lanes):
            for v in lanes.successors(u):
                preds[int(v)].add(u)
        for k in np.flatnonzero(near):
            out[k] = bool(preds[cl[k]] & preds[int(lanes.conf_lane[k])])
    return out


def _join(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (li, ri) with left[li] == right[ri] (an inner join on integer keys)."""
    order = np.argsort(right, kind="stable")
    rs = right[order]
    lo = np.searchsorted(rs, left, "left")
    hi = np.searchsorted(rs, left, "right")
    li, k = expand(hi - lo)
    return li, order[lo[li] + k]


def expand(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For counts (n,): (row, k) with row repeated counts[row] times and k = 0..counts[row]-1."""
    counts = np.asarray(counts, dtype=np.int64)
    row = np.repeat(np.arange(len(counts)), counts)
    start = np.cumsum(counts) - counts
    k = np.arange(len(row), dtype=np.int64) - np.repeat(start, counts)
    return row, k


def _feasible(a, b, etype, D, ci, cj, lo, hi, lengths, p: RelationParams) -> np.ndarray:
    """Entries that can give a valid edge for some s_i in [-slack, L_a + slack], s_j likewise in [lo, hi)."""
    si_lo, si_hi = -p.slack, lengths[a] + p.slack
    sj_lo = np.maximum(lo, -p.slack)
    sj_hi = np.minimum(hi, lengths[b] + p.slack)
    corners = np.stack([D + cj * sj - ci * si for sj in (sj_lo, sj_hi) for si in (si_lo, si_hi)], axis=0)
    dmin, dmax = corners.min(axis=0), corners.max(axis=0)
    low = np.where(etype == LAT, -p.max_distance, 0.0)
    return (sj_lo <= sj_hi) & (dmax > low) & (dmin <= p.max_distance)


# ------------------------------------------------------------------------------- candidate entries

Entries = tuple[np.ndarray, ...]
"""Candidate entries of one kind, as 9 columns (a, b, etype, D, ci, cj, lo, hi, side) of equal length."""


@dataclass(frozen=True)
class Routes:
    """Route offsets (``src``, ``dst``, ``D``) from :func:`shortest_routes`, bounded for the index.

    ``trivial``: the row (k, k, 0) of a lane to itself; ``near``: the offset is usable from i's lane
    (D - L_src <= max_distance + slack).
    """

    src: np.ndarray
    dst: np.ndarray
    D: np.ndarray
    trivial: np.ndarray
    near: np.ndarray


@dataclass(frozen=True)
class Conflicts:
    """The lane graph's conflicts, one row per lane and conflict (both directions), fork artefacts
    dropped: lane ``lane`` meets ``other`` (``kind``) at ``s`` on it and ``s_other`` on the other."""

    lane: np.ndarray
    other: np.ndarray
    kind: np.ndarray
    s: np.ndarray
    s_other: np.ndarray


def entries(a, b, etype, D, ci, cj, lo, hi, side=0) -> Entries:
    """One kind's entries as columns; scalars are broadcast to the length of ``a``. ``side`` (lat only):
    the side of j's lane seen from i's route (+1 left, -1 right); it is the last column, so that the
    table's order and its distinct candidates are those of the other eight."""
    n = len(a)
    full = lambda v: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))  # noqa: E731
    sides = np.broadcast_to(np.asarray(side, dtype=np.int8), (n,))
    return (a, b, np.full(n, etype, np.int8), full(D), full(ci), full(cj), full(lo), full(hi), sides)


def route_table(lanes: LaneGraph, p: RelationParams) -> Routes:
    """Shortest routes far enough for every entry kind (a lane's length, the search bound and slack,
    and the longest lane, past which a partner lane may start)."""
    lengths = lanes.lengths
    reach_bound = lengths + p.max_distance + p.slack + (lengths.max() if lanes.num_lanes else 0.0)
    rs, rd, rD = shortest_routes(lanes, reach_bound)
    trivial = (rs == rd) & (rD == 0.0)
    near = rD - lengths[rs] <= p.max_distance + p.slack  # route offsets usable from i's lane
    return Routes(rs, rd, rD, trivial, near)


def real_conflicts(lanes: LaneGraph, p: RelationParams) -> Conflicts:
    """Conflicts, stored per lane (both directions), without the fork artefacts."""
    cl = np.repeat(np.arange(lanes.num_lanes), np.diff(lanes.conf_ptr))
    real = ~fork_artefacts(lanes, p.fork_tolerance)
    return Conflicts(
        cl[real], lanes.conf_lane[real], lanes.conf_kind[real], lanes.conf_s[real], lanes.conf_s_other[real]
    )


def lon_entries(routes: Routes) -> Entries:
    """lon along successors: b on a's route at offset D, j ahead of i."""
    return entries(routes.src, routes.dst, LON, routes.D, 1.0, 1.0, -np.inf, np.inf)


def merge_entries(lanes: LaneGraph, routes: Routes, conf: Conflicts, p: RelationParams) -> Entries:
    """lon across a merge: a ->(D1) a' ~merge~ m ->(D2) b, j at or past the merge point on m's route."""
    rs, rd, rD, lengths = routes.src, routes.dst, routes.D, lanes.lengths
    cs, cso = conf.s, conf.s_other
    merge_rows = np.flatnonzero(conf.kind == int(ConflictKind.MERGE))
    near_rows = np.flatnonzero(routes.near)
    li, ci_ = _join(rd[near_rows], conf.lane[merge_rows])
    route_i, c = near_rows[li], merge_rows[ci_]
    keep = rD[route_i] + cs[c] - lengths[rs[route_i]] <= p.max_distance + p.slack
    route_i, c = route_i[keep], c[keep]
    li, route_j = _join(conf.other[c], rs)  # routes from m (to m itself and on)
    route_i, c = route_i[li], c[li]
    D = rD[route_i] + cs[c] + rD[route_j] - cso[c]
    keep = D - lengths[rs[route_i]] <= p.max_distance + p.slack
    return entries(
        rs[route_i][keep], rd[route_j][keep], LON, D[keep], 1.0, 1.0, (cso[c] - rD[route_j])[keep], np.inf
    )


def lat_entries(lanes: LaneGraph, routes: Routes, p: RelationParams) -> tuple[Entries, Entries]:
    """lat, forward (b beside a lane a' on a's route: j projected onto a') and reverse (a beside a lane
    b' on b's route: the same offset, negated, j behind)."""
    rs, rd, rD = routes.src, routes.dst, routes.D
    nx, nn, alpha, beta, side = neighbour_maps(lanes, p.lat_change_only)
    all_rows = np.arange(len(rs))
    li, ni = _join(rd, nx)
    route = all_rows[li]
    forward = entries(rs[route], nn[ni], LAT, rD[route] + alpha[ni], 1.0, beta[ni], -np.inf, np.inf, side[ni])
    rev_rows = np.flatnonzero(~routes.trivial)
    li, ni = _join(rd[rev_rows], nx)
    route = rev_rows[li]
    reverse = entries(  # i's lane is on side[ni] of j's, so j is on the other side of i's
        nn[ni], rs[route], LAT, -(rD[route] + alpha[ni]), beta[ni], 1.0, -np.inf, np.inf, -side[ni]
    )
    return forward, reverse


def int_entries(lanes: LaneGraph, routes: Routes, conf: Conflicts, p: RelationParams) -> Entries:
    """int: a ->(D1) a' conflicts with c <-(D2) b, neither at the point yet; valid for s_j in
    [d_j0 - max_distance, d_j0) where d_j0 = D2 + s_p on c."""
    rs, rd, rD, lengths = routes.src, routes.dst, routes.D, lanes.lengths
    near_rows = np.flatnonzero(routes.near)
    li, c = _join(rd[near_rows], conf.lane)
    route_i = near_rows[li]
    di0 = rD[route_i] + conf.s[c]
    keep = di0 - lengths[rs[route_i]] <= p.max_distance + p.slack
    route_i, c, di0 = route_i[keep], c[keep], di0[keep]
    li, rj = _join(conf.other[c], rd)
    route_i, c, di0, route_j = route_i[li], c[li], di0[li], rj
    dj0 = rD[route_j] + conf.s_other[c]
    keep = dj0 - lengths[rs[route_j]] <= p.max_distance + p.slack
    return entries(
        rs[route_i][keep], rs[route_j][keep], INT, di0[keep], 1.0, 0.0, dj0[keep] - p.max_distance, dj0[keep]
    )


def entry_table(parts: list[Entries], lengths: np.ndarray, p: RelationParams) -> np.recarray:
    """All kinds' entries, the infeasible ones dropped, exact duplicates dropped, ordered by (a, b)."""
    cols = [np.concatenate([part[c] for part in parts]) for c in range(9)]
    a, b, etype, D, ci, cj, lo, hi, _side = cols
    keep = _feasible(a, b, etype, D, ci, cj, lo, hi, lengths, p)
    table = np.rec.fromarrays([c[keep] for c in cols])
    return cast(np.recarray, np.unique(table))  # np.unique keeps the recarray (its stub says ndarray)


class RelationIndex:
    """Candidate-entry table of one lane graph, built once and used for every frame of every scene on it.

    Entries (E in all), sorted by (a, b): ``a``, ``b`` lanes; ``etype``; ``D``, ``ci``, ``cj``; ``lo``,
    ``hi``; ``side`` (lat: j's lane left +1 / right -1 of i's route). A match pair (i on a at s_i, j
    on b at s_j) gives d = D + cj * s_j - ci * s_i, valid when lo <= s_j < hi, |d| <= max_distance,
    and d > 0 for lon and int. ``pair_*`` is the CSR over distinct (a, b): lane a's partner lanes are
    ``pair_b[pair_ptr[a]:pair_ptr[a+1]]`` and the entries of pair p are ``entry_ptr[p]:entry_ptr[p+1]``.
    """

    def __init__(self, lanes: LaneGraph, params: RelationParams | None = None):
        self.lanes = lanes
        self.params = p = params or RelationParams()
        routes = route_table(lanes, p)
        conf = real_conflicts(lanes, p)
        parts = [
            lon_entries(routes),
            merge_entries(lanes, routes, conf, p),
            *lat_entries(lanes, routes, p),
            int_entries(lanes, routes, conf, p),
        ]
        table = entry_table(parts, lanes.lengths, p)
        self.a = table.f0.astype(np.int64)
        self.b = table.f1.astype(np.int64)
        self.etype = table.f2.astype(np.int8)
        self.D, self.ci, self.cj, self.lo, self.hi = (
            np.ascontiguousarray(getattr(table, f"f{k}")) for k in range(3, 8)
        )
        self.side = table.f8.astype(np.int8)
        self.positive = self.etype != LAT
        self.routes, self.conflicts = routes, conf  # for the lane-position features (scene.lane_position)
        self._index_lane_pairs(lanes.num_lanes)

    def _index_lane_pairs(self, num_lanes: int) -> None:
        """The CSR over distinct (a, b) of the sorted entries: ``entry_ptr``, ``pair_a/b``, ``pair_ptr``."""
        pair_key = self.a * num_lanes + self.b
        new = np.ones(len(pair_key), dtype=bool)
        new[1:] = pair_key[1:] != pair_key[:-1]
        starts = np.flatnonzero(new)
        self.entry_ptr = np.append(starts, len(pair_key)).astype(np.int64)
        self.pair_a = self.a[starts]
        self.pair_b = self.b[starts]
        self.pair_ptr = np.searchsorted(self.pair_a, np.arange(num_lanes + 1)).astype(np.int64)

    @property
    def num_entries(self) -> int:
        return len(self.a)

    def relations(self, matches: LaneMatches, group: np.ndarray | None = None) -> Edges:
        """The edges among the matched participants. ``group`` (n,) puts participants into separate
        frames (only participants of the same group relate); omitted, all are one frame."""
        return find_relations(self, matches, group)


# ------------------------------------------------------------------------------------------ per frame


def _key_ranges(skey: np.ndarray, want: np.ndarray, first: int, span: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of every ``want`` in the sorted int keys ``skey``: ``searchsorted`` left and right.

    Every key and query lies in ``first`` .. ``first + span - 1`` (frames x lanes of a chunk). Where that
    range is not much larger than the queries, a table of counts per key answers each query by two
    lookups instead of two binary searches; same result.
    """
    if span > 4 * (len(want) + len(skey)):
        return np.searchsorted(skey, want, "left"), np.searchsorted(skey, want, "right")
    counts = np.bincount(skey - first, minlength=span)
    starts = np.cumsum(counts) - counts
    rel = want - first
    lo = starts[rel]
    return lo, lo + counts[rel]


def find_relations(
    index: RelationIndex,
    matches: LaneMatches,
    group: np.ndarray | None = None,
    stats: dict | None = None,
) -> Edges:
    """Vectorised join of lane matches with the index's entries; see the module docstring.

    ``stats``, when given, receives the sizes of the intermediate joins (``lane_pairs``, ``match_pairs``,
    ``candidates``) so that tests and benchmarks can check how the work grows.
    """
    agent = np.asarray(matches.agent, dtype=np.int64)
    if len(agent) == 0 or index.num_entries == 0:
        return Edges.empty()
    lane = np.asarray(matches.lane, dtype=np.int64)
    s = np.asarray(matches.s, dtype=np.float64)
    prob = np.asarray(matches.prob, dtype=np.float64)
    L = index.lanes.num_lanes
    g = np.zeros(len(agent), np.int64) if group is None else np.asarray(group, np.int64)[agent]
    mkey = g * L + lane
    order = np.argsort(mkey, kind="stable")
    skey = mkey[order]

    # match i x partner lanes of its lane
    p0 = index.pair_ptr[lane]
    mi, k = expand(index.pair_ptr[lane + 1] - p0)
    pair = p0[mi] + k
    # x matches j on the partner lane in the same group
    want = g[mi] * L + index.pair_b[pair]
    lo, hi = _key_ranges(skey, want, int(g.min()) * L, (int(g.max()) - int(g.min()) + 1) * L)
    r, k = expand(hi - lo)
    mi, pair = mi[r], pair[r]
    mj = order[lo[r] + k]
    other = agent[mi] != agent[mj]
    mi, mj, pair = mi[other], mj[other], pair[other]
    # x entries of the lane pair
    e0 = index.entry_ptr[pair]
    r, k = expand(index.entry_ptr[pair + 1] - e0)
    e = e0[r] + k
    mi, mj = mi[r], mj[r]

    if stats is not None:
        stats["lane_pairs"] = stats.get("lane_pairs", 0) + len(want)
        stats["match_pairs"] = stats.get("match_pairs", 0) + len(pair)
        stats["candidates"] = stats.get("candidates", 0) + len(e)
    si, sj = s[mi], s[mj]
    d = index.D[e] + index.cj[e] * sj - index.ci[e] * si
    maxd = index.params.max_distance
    ok = (sj >= index.lo[e]) & (sj < index.hi[e]) & (np.abs(d) <= maxd) & (~index.positive[e] | (d > 0))
    if not ok.any():
        return Edges.empty()
    mi, mj, e, d = mi[ok], mj[ok], e[ok], d[ok]
    src, dst, etype = agent[mi], agent[mj], index.etype[e].astype(np.int64)
    pe = prob[mi] * prob[mj]
    n = int(agent.max()) + 1
    sel = _best_per_key((src * n + dst) * 3 + etype, pe, np.abs(d))
    chosen = e[sel]
    return Edges(src[sel], dst[sel], index.etype[chosen], pe[sel], d[sel], index.side[chosen])


def _best_per_key(key: np.ndarray, prob: np.ndarray, absd: np.ndarray) -> np.ndarray:
    """Index of each key's selected candidate, ordered by key: the most probable, then the shortest,
    then the first; i.e. the first of each key in the order of ``np.lexsort((absd, -prob, key))``, found
    with one integer sort and group extrema instead of that three-key sort."""
    if len(key) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(key, kind="stable")
    start, size = key_runs(key[order])
    p, a = prob[order], absd[order]
    best = p == np.repeat(np.maximum.reduceat(p, start), size)
    best &= a == np.repeat(np.minimum.reduceat(np.where(best, a, np.inf), start), size)
    at = np.flatnonzero(best)  # in key order, and within a key in candidate order (stable sort)
    group = np.repeat(np.arange(len(start)), size)[at]
    return order[at[np.concatenate([[True], group[1:] != group[:-1]])]]
