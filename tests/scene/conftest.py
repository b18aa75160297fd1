"""The scene tests' fixtures: hand-built lane graphs (``make_lanes``) and lane matches (``matches``) for the
relation and graph-building tests, and a slow, obviously-correct reference implementation of the relations
(``reference_relations``: loops over pairs, routes by brute force) to compare ``edge_set``s with."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sgpred.lanes.graph import ConflictKind, LaneGraph, arc_lengths, csr
from sgpred.scene.matching import LaneMatches
from sgpred.scene.relations import INT, LAT, LON, RelationParams, project_onto_lane


def _make_lanes(
    lines: list,
    succ: list[list[int]] | None = None,
    left: list[int] | None = None,
    right: list[int] | None = None,
    conflicts: list[tuple[int, int, int, float, float]] = (),
    change: bool = True,
) -> LaneGraph:
    """A LaneGraph from centerlines and explicit topology; conflicts are (a, b, kind, s on a, s on b)."""
    lines = [np.asarray(ln, dtype=np.float64) for ln in lines]
    n = len(lines)
    points, point_ptr = csr([ln.tolist() for ln in lines], dtype=np.float64)
    points = points.reshape(-1, 2)
    point_ptr = np.concatenate([[0], np.cumsum([len(ln) for ln in lines])]).astype(np.int64)
    succ_flat, succ_ptr = csr(succ or [[] for _ in range(n)])
    per: list[list[tuple]] = [[] for _ in range(n)]
    for a, b, kind, sa, sb in conflicts:
        per[a].append((b, kind, sa, sb))
        per[b].append((a, kind, sb, sa))
    conf_lane, conf_ptr = csr([[e[0] for e in p] for p in per])
    left = np.asarray(left if left is not None else [-1] * n, dtype=np.int64)
    right = np.asarray(right if right is not None else [-1] * n, dtype=np.int64)
    return LaneGraph(
        lane_ids=np.arange(n, dtype=np.int64),
        points=points,
        point_ptr=point_ptr,
        arc=arc_lengths(points, point_ptr),
        succ=succ_flat,
        succ_ptr=succ_ptr,
        left=left,
        right=right,
        left_change=np.full(n, change),
        right_change=np.full(n, change),
        conf_lane=conf_lane,
        conf_ptr=conf_ptr,
        conf_kind=np.array([e[1] for p in per for e in p], dtype=np.int8),
        conf_s=np.array([e[2] for p in per for e in p], dtype=np.float64),
        conf_s_other=np.array([e[3] for p in per for e in p], dtype=np.float64),
        source="test",
    )


def _matches(rows: list[tuple[int, int, float, float]]) -> LaneMatches:
    """LaneMatches from (agent, lane, s, prob) rows."""
    rows = sorted(rows)
    arr = np.array(rows, dtype=np.float64).reshape(-1, 4)
    return LaneMatches(
        agent=arr[:, 0].astype(np.int64),
        lane=arr[:, 1].astype(np.int64),
        s=arr[:, 2],
        offset=np.zeros(len(arr)),
        prob=arr[:, 3],
    )


# ------------------------------------------------------------------------------- reference (slow)


def _brute_routes(lanes: LaneGraph, bound: float) -> dict[tuple[int, int], float]:
    """Shortest route offset per (src, dst) by a depth-first search over walks with offset <= bound that
    only goes on from a lane when it reached it shorter than before (label correcting).

    (k, k) holds the shortest loop back to k (a walk of at least one step); the trivial route of a
    lane to itself (offset 0) is not in the dict.
    """
    lengths = lanes.lengths
    best: dict[tuple[int, int], float] = {}

    def dfs(src: int, u: int, d: float) -> None:
        nd = d + lengths[u]
        if nd > bound:
            return
        for v in lanes.successors(u):
            v = int(v)
            key = (src, v)
            if nd < best.get(key, np.inf):
                best[key] = nd
                if v != src:
                    dfs(src, v, nd)

    for a in range(lanes.num_lanes):
        dfs(a, a, 0.0)
    return best


def _route_offsets(routes: dict, a: int, b: int, with_trivial: bool = True) -> list[float]:
    out = [0.0] if (a == b and with_trivial) else []
    if (a, b) in routes:
        out.append(routes[(a, b)])
    return out


def _reference_relations(lanes: LaneGraph, m: LaneMatches, params: RelationParams) -> set[tuple]:
    """{(i, j, type, prob, dist)} by the definitions, one loop per pair of matches, lanes and routes."""
    maxd = params.max_distance
    routes = _brute_routes(lanes, bound=float(lanes.lengths.max()) * 2 + 2 * maxd + 100.0)
    L = lanes.num_lanes
    nbrs = []  # ordered neighbour pairs (x, n)
    for x in range(L):
        for side, ch in ((lanes.left, lanes.left_change), (lanes.right, lanes.right_change)):
            n = int(side[x])
            if n >= 0 and (ch[x] or not params.lat_change_only):
                nbrs += [(x, n), (n, x)]
    nbrs = set(nbrs)

    def proj(n: int, x: int, s: float) -> float:
        """s on lane n mapped onto neighbour x through the projection of n's end points."""
        line = lanes.centerline(n)
        s0, s1 = project_onto_lane(lanes, x, np.stack([line[0], line[-1]]))
        return s0 + (s1 - s0) * s / lanes.lengths[n]

    def fork_sibling(k: int, o: int) -> bool:
        return any(k in lanes.successors(u) and o in lanes.successors(u) for u in range(L))

    conflicts = [
        (k, int(o), int(kind), float(cs), float(co))
        for k in range(L)
        for o, kind, cs, co in zip(*lanes.conflicts(k), strict=True)
        if not (
            kind == ConflictKind.CROSSING
            and cs < params.fork_tolerance
            and co < params.fork_tolerance
            and fork_sibling(k, int(o))
        )
    ]
    cand: dict[tuple[int, int, int], list[tuple[float, float]]] = {}
    for x, y in itertools.product(range(len(m.agent)), repeat=2):
        i, j = int(m.agent[x]), int(m.agent[y])
        if i == j:
            continue
        a, b, si, sj = int(m.lane[x]), int(m.lane[y]), float(m.s[x]), float(m.s[y])
        p = float(m.prob[x] * m.prob[y])
        found: list[tuple[int, float]] = []
        # lon along successors
        for D in _route_offsets(routes, a, b):
            d = D + sj - si
            if 0 < d <= maxd:
                found.append((LON, d))
        # lon across a merge
        for k, o, kind, cs, co in conflicts:
            if kind != ConflictKind.MERGE:
                continue
            for D1 in _route_offsets(routes, a, k):
                for D2 in _route_offsets(routes, o, b):
                    if D2 + sj - co >= 0:
                        d = (D1 + cs - si) + (D2 + sj - co)
                        if 0 < d <= maxd:
                            found.append((LON, d))
        # lat
        for x2 in range(L):
            if (x2, b) in nbrs:
                for D in _route_offsets(routes, a, x2):
                    d = D + proj(b, x2, sj) - si
                    if abs(d) <= maxd:
                        found.append((LAT, d))
            if (x2, a) in nbrs:
                for D in _route_offsets(routes, b, x2, with_trivial=False):
                    d = -(D + proj(a, x2, si) - sj)
                    if abs(d) <= maxd:
                        found.append((LAT, d))
        # int
        for k, o, _kind, cs, co in conflicts:
            for D1 in _route_offsets(routes, a, k):
                for D2 in _route_offsets(routes, b, o):
                    di, dj = D1 + cs - si, D2 + co - sj
                    if 0 < di <= maxd and 0 < dj <= maxd:
                        found.append((INT, di))
        for t, d in found:
            cand.setdefault((i, j, t), []).append((p, d))
    out = set()
    for (i, j, t), lst in cand.items():
        p, d = min(lst, key=lambda pd: (-pd[0], abs(pd[1])))
        out.add((i, j, t, round(p, 9), round(d, 6)))
    return out


def _edge_set(edges) -> set[tuple]:
    return {
        (int(i), int(j), int(t), round(float(p), 9), round(float(d), 6))
        for i, j, t, p, d in zip(edges.src, edges.dst, edges.etype, edges.prob, edges.dist, strict=True)
    }


# -------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def make_lanes():
    """``make_lanes(lines, succ=None, left=None, right=None, conflicts=(), change=True)`` -> LaneGraph."""
    return _make_lanes


@pytest.fixture(scope="session")
def matches():
    """``matches([(agent, lane, s, prob), ...])`` -> LaneMatches."""
    return _matches


@pytest.fixture(scope="session")
def reference_relations():
    """``reference_relations(lanes, matches, params)`` -> {(i, j, type, prob, dist)}, by the definitions."""
    return _reference_relations


@pytest.fixture(scope="session")
def edge_set():
    """``edge_set(edges)`` -> {(i, j, type, prob, dist)}, rounded as ``reference_relations`` gives them."""
    return _edge_set
