"""The course of the road ahead of a forecasting target: its lane hypotheses as centerline points.

A target is matched to lanes as build-graphs matches it (:class:`sgpred.scene.matching.MatchIndex`, the
same parameters). Each kept match (lane, arc position s, probability p) opens routes along the lanes'
successors: at a fork into k successors each branch gets p / k, so the routes of one match share its
probability. A route is followed until it is ``length`` metres long past s, or ends (no successor, or a
lane it already holds). The routes of all matches, ranked by probability (ties in match order), are the
hypotheses; the first ``max_routes`` are kept.

A hypothesis is sampled at ``points`` arc positions s, s + spacing, ..., on its joined centerline
(the first one is the target's projection onto the lane); before the start or past the end of the
route the polyline is extended along its first / last segment, so every hypothesis has all its points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgpred.lanes.graph import LaneGraph

MAX_ROUTES_PER_MATCH = 32  # bounds the walk at a lattice of forks (routes beyond it are dropped)


@dataclass(frozen=True)
class Route:
    """One lane hypothesis: ``lanes`` (lane indices in driving order) from arc position ``s`` of the
    first lane, with probability ``prob``."""

    prob: float
    lanes: tuple[int, ...]
    s: float


def routes_from(lanes: LaneGraph, lane: int, s: float, prob: float, length: float) -> list[Route]:
    """The routes of one match: lane ``lane`` at arc position ``s`` (probability ``prob``), each followed
    until it reaches ``length`` metres past s or ends (see the module docstring)."""
    lane_len = lanes.lengths
    done: list[Route] = []
    open_routes: list[tuple[float, tuple[int, ...], float]] = [
        (prob, (lane,), float(lane_len[lane]) - s)
    ]  # (p, lanes, metres covered past s)
    while open_routes and len(done) + len(open_routes) <= MAX_ROUTES_PER_MATCH:
        p, seq, covered = open_routes.pop(0)
        nxt = [int(k) for k in lanes.successors(seq[-1]) if int(k) not in seq]
        if covered >= length or not nxt:
            done.append(Route(p, seq, s))
            continue
        for k in nxt:
            open_routes.append((p / len(nxt), (*seq, k), covered + float(lane_len[k])))
    done.extend(Route(p, seq, s) for p, seq, _ in open_routes)
    return done


def rank_routes(routes: list[Route], max_routes: int) -> list[Route]:
    """The ``max_routes`` most probable routes, ties kept in their given order."""
    order = sorted(range(len(routes)), key=lambda i: -routes[i].prob)
    return [routes[i] for i in order[:max_routes]]


def route_polyline(lanes: LaneGraph, route: Route) -> tuple[np.ndarray, np.ndarray]:
    """(points (Q, 2), arc (Q,)) of a route's joined centerlines, arc measured from the first lane's
    start; repeated vertices (a lane starting where the previous one ends) dropped."""
    pts = np.concatenate([lanes.centerline(k) for k in route.lanes])
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.concatenate([[True], step > 1e-6])
    pts = pts[keep]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return pts, arc


def points_along(pts: np.ndarray, arc: np.ndarray, at: np.ndarray) -> np.ndarray:
    """(len(at), 2) points of the polyline (pts, arc) at arc positions ``at``, extended along the first /
    last segment outside [0, arc[-1]] (a polyline of one point gives that point)."""
    if len(pts) < 2:
        return np.repeat(pts[:1], len(at), axis=0)
    seg = np.clip(np.searchsorted(arc, at, side="right") - 1, 0, len(pts) - 2)
    t = (at - arc[seg]) / (arc[seg + 1] - arc[seg])
    return pts[seg] + t[:, None] * (pts[seg + 1] - pts[seg])


def sample_route(lanes: LaneGraph, route: Route, spacing: float, points: int) -> np.ndarray:
    """(points, 2) world positions every ``spacing`` metres along ``route`` from its start position."""
    pts, arc = route_polyline(lanes, route)
    return points_along(pts, arc, route.s + spacing * np.arange(points))


def lane_hypotheses(
    lanes: LaneGraph,
    match_lane: np.ndarray,
    match_s: np.ndarray,
    match_prob: np.ndarray,
    *,
    max_routes: int,
    spacing: float,
    points: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(world points (R, points, 2), probabilities (R,)) of one target's R <= ``max_routes`` hypotheses
    from its lane matches (arrays of equal length, any order: ranked here by probability)."""
    length = spacing * (points - 1)
    order = np.argsort(-np.asarray(match_prob), kind="stable")
    routes = [
        r
        for i in order
        for r in routes_from(lanes, int(match_lane[i]), float(match_s[i]), float(match_prob[i]), length)
    ]
    kept = rank_routes(routes, max_routes)
    if not kept:
        return np.zeros((0, points, 2)), np.zeros(0)
    return (
        np.stack([sample_route(lanes, r, spacing, points) for r in kept]),
        np.array([r.prob for r in kept]),
    )
