"""Lane graphs from Lanelet2 maps: load once with lanelet2, keep numpy arrays, cache them per map.

What becomes a lane: every lanelet (and, for bidirectional lanelets, its inverted twin) that the German
vehicle traffic rules let a vehicle pass (``TrafficRules.canPass``). Crosswalks, walkways and other
lanelets for pedestrians or bicycles only are not vehicle lanes and are left out; areas (parking lots,
traffic islands) are not lanes either. A lane's id is the lanelet id, negated for an inverted twin.

Topology comes from lanelet2's ``RoutingGraph`` for vehicles:

- ``following`` -> successors (lanelet2 links lanelets only where they share point objects);
- ``left``/``right`` (lane change allowed) and ``adjacentLeft``/``adjacentRight`` (not allowed) ->
  ``left``/``right`` with ``left_change``/``right_change``;
- conflicts with precomputed points, see :func:`conflicts_of`.

Nothing here is called per agent or per frame: the arrays are built once per map and cached as ``.npz``
under ``cache_dir`` with a key made of the map file's content hash and :data:`CODE_VERSION`.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from sgpred.errors import DataError
from sgpred.lanes.graph import ConflictKind, LaneGraph, arc_lengths, cached_lanes, csr

CODE_VERSION = 2  # bump when the arrays built from a map change meaning or content
MAX_SEGMENT = 2.0  # m: centerlines are densified so that no segment is longer (tighter spatial index)
MIN_SEGMENT = 1e-3  # m: shorter segments (duplicate vertices) are dropped
JOIN_TOL = 0.5  # m: centerline ends closer than this are "the same point" (merges, forks)


def load_lanelet2_map(path: str | Path, cache_dir: Path | None = None) -> LaneGraph:
    """The lane graph of a Lanelet2 map (``.osm``, INTERACTION convention ``UtmProjector(Origin(0, 0))``).

    Map errors that lanelet2 tolerates are not fatal (see :func:`load_lanelet2_map_with_errors`); a file
    that is missing, does not parse, or has no vehicle lanelet raises :class:`DataError` naming it.
    """
    return load_lanelet2_map_with_errors(path, cache_dir)[0]


def load_lanelet2_map_with_errors(
    path: str | Path, cache_dir: Path | None = None
) -> tuple[LaneGraph, list[str]]:
    """(lane graph, lanelet2's list of load errors). Cached in ``cache_dir`` when given."""
    path = Path(path)
    if not path.is_file():
        raise DataError("lanelet2 map not found", path=path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    entry = (
        None
        if cache_dir is None
        else Path(cache_dir) / f"{path.stem.lstrip('.')}-{digest}-v{CODE_VERSION}.npz"
    )
    return cached_lanes(entry, lambda: _build(path), sidecar="errors")


def _build(path: Path) -> tuple[LaneGraph, list[str]]:
    import lanelet2
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector
    from lanelet2.routing import RoutingGraph
    from lanelet2.traffic_rules import Locations, Participants

    check_osm(path)  # lanelet2 crashes (segfaults) on some broken maps instead of reporting them
    try:
        lmap, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0, 0)))
    except RuntimeError as exc:
        raise DataError(f"not a readable lanelet2 map: {exc}", path=path) from exc
    rules = lanelet2.traffic_rules.create(Locations.Germany, Participants.Vehicle)
    lanelets = []
    for ll in lmap.laneletLayer:
        if rules.canPass(ll):
            lanelets.append(ll)
        inv = ll.invert()
        if rules.canPass(inv):
            lanelets.append(inv)
    if not lanelets:
        raise DataError("the map has no lanelet that vehicles may use", path=path)
    lanelets.sort(key=lambda ll: (ll.id, ll.inverted()))
    key = {(ll.id, ll.inverted()): k for k, ll in enumerate(lanelets)}
    graph = RoutingGraph(lmap, rules)

    def index(other) -> int | None:
        return key.get((other.id, other.inverted())) if hasattr(other, "inverted") else None

    lines = [
        clean_polyline(np.array([(p.x, p.y) for p in ll.centerline], dtype=np.float64)) for ll in lanelets
    ]
    succ: list[list[int]] = []
    left = np.full(len(lanelets), -1, dtype=np.int64)
    right = np.full(len(lanelets), -1, dtype=np.int64)
    left_change = np.zeros(len(lanelets), dtype=bool)
    right_change = np.zeros(len(lanelets), dtype=bool)
    conflicting: set[tuple[int, int]] = set()
    for k, ll in enumerate(lanelets):
        succ.append(sorted({i for o in graph.following(ll) if (i := index(o)) is not None}))
        for side, arr, change in (("left", left, left_change), ("right", right, right_change)):
            nb = getattr(graph, side)(ll)
            if nb is not None and (i := index(nb)) is not None:
                arr[k], change[k] = i, True
                continue
            nb = getattr(graph, "adjacent" + side.capitalize())(ll)
            if nb is not None and (i := index(nb)) is not None:
                arr[k], change[k] = i, False
        for o in graph.conflicting(ll):
            lanelet = o.lanelet if hasattr(o, "lanelet") else o  # ConstLaneletOrArea in some versions
            i = index(lanelet) if lanelet is not None else None
            if i is not None and i != k:
                conflicting.add((min(i, k), max(i, k)))

    bounds: list[np.ndarray] = []
    for ll in lanelets:
        for b in (ll.leftBound, ll.rightBound):
            bounds.append(np.array([(p.x, p.y) for p in b], dtype=np.float64).reshape(-1, 2))
    return (
        assemble(
            lane_ids=np.array([-ll.id if ll.inverted() else ll.id for ll in lanelets], dtype=np.int64),
            lines=lines,
            succ=succ,
            left=left,
            right=right,
            left_change=left_change,
            right_change=right_change,
            conflicting=conflicting,
            bounds=bounds,
            source=str(path),
        ),
        [str(e) for e in errors],
    )


def check_osm(path: Path) -> None:
    """DataError (one line naming the map and the element) for an OSM file that lanelet2 cannot load
    safely: XML that does not parse; a node, way or relation without an integer id, or with the id of
    another of its kind; a node without finite lat/lon; a way's node or a member that is not an integer
    reference; a way's node that is not in the map; a lanelet without exactly one left and one right
    bound, or whose bound is not a way of the map with at least two nodes. (With a deleted bound
    lanelet2's RoutingGraph segfaults.) Members of other relations (areas, regulatory elements) that are
    missing are left to lanelet2, which skips them and reports them in its list of errors."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise DataError(f"not a readable lanelet2 map: not well-formed XML ({exc})", path=path) from None
    if root.tag != "osm":
        raise DataError(f"not a lanelet2 map: the root element is <{root.tag}>, not <osm>", path=path)
    nodes = _osm_ids(root, "node", path)
    for node in root.iter("node"):
        for coord in ("lat", "lon"):
            value = node.get(coord)
            if not math.isfinite(_osm_float(value)):
                given = "none given" if value is None else repr(value)
                raise DataError(f"node {node.get('id')} has no finite {coord} ({given})", path=path)
    ways = _osm_ids(root, "way", path)
    way_nodes: dict[int, int] = {}
    for way in root.iter("way"):
        refs = [_osm_ref(nd.get("ref"), f"way {way.get('id')}", path) for nd in way.iter("nd")]
        missing = [r for r in refs if r not in nodes]
        if missing:
            raise DataError(f"way {way.get('id')}: node {missing[0]} is not in the map", path=path)
        way_nodes[int(way.get("id", ""))] = len(refs)
    _osm_ids(root, "relation", path)
    for rel in root.iter("relation"):
        members = [(m.get("type"), m.get("role"), m.get("ref")) for m in rel.iter("member")]
        for kind, _, ref in members:
            if kind not in ("node", "way", "relation"):
                raise DataError(f"relation {rel.get('id')}: member of type {kind!r}", path=path)
            _osm_ref(ref, f"relation {rel.get('id')}", path)
        tags = {t.get("k"): t.get("v") for t in rel.iter("tag")}
        if tags.get("type") == "lanelet":
            _check_lanelet(rel.get("id", ""), members, ways, way_nodes, path)


def _check_lanelet(
    lanelet: str, members: list[tuple], ways: set[int], way_nodes: dict[int, int], path: Path
) -> None:
    for side in ("left", "right"):
        bounds = [(kind, int(ref)) for kind, role, ref in members if role == side]
        if len(bounds) != 1:
            raise DataError(f"lanelet {lanelet} has {len(bounds)} {side} bounds, not one", path=path)
        kind, ref = bounds[0]
        if kind != "way":
            raise DataError(f"lanelet {lanelet}: its {side} bound {ref} is a {kind}, not a way", path=path)
        if ref not in ways:
            raise DataError(f"lanelet {lanelet}: its {side} bound, way {ref}, is not in the map", path=path)
        if way_nodes[ref] < 2:
            raise DataError(
                f"lanelet {lanelet}: its {side} bound, way {ref}, has {way_nodes[ref]} node(s), not >= 2",
                path=path,
            )


def _osm_ids(root, tag: str, path: Path) -> set[int]:
    """The integer ids of the ``tag`` elements; DataError for one without an integer id or a repeated id."""
    seen: set[int] = set()
    for element in root.iter(tag):
        i = _osm_ref(element.get("id"), f"a {tag}", path, what="an id")
        if i in seen:
            raise DataError(f"two {tag}s with id {i}", path=path)
        seen.add(i)
    return seen


def _osm_ref(value: str | None, owner: str, path: Path, what: str = "a reference") -> int:
    try:
        return int(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        given = "none given" if value is None else repr(value)
        raise DataError(f"{owner} has {what} that is not an integer ({given})", path=path) from None


def _osm_float(value: str | None) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def clean_polyline(line: np.ndarray, max_segment: float = MAX_SEGMENT) -> np.ndarray:
    """(P, 2) -> (P', 2): zero-length segments dropped, segments longer than ``max_segment`` split."""
    line = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    if len(line) == 0:
        return line
    keep = np.ones(len(line), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(line, axis=0), axis=1) > MIN_SEGMENT
    line = line[keep]
    if len(line) < 2:
        return line
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(seg / max_segment).astype(int))
    out = [line[:1]]
    for a, b, n in zip(line[:-1], line[1:], pieces, strict=True):
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def assemble(
    *,
    lane_ids: np.ndarray,
    lines: list[np.ndarray],
    succ: list[list[int]],
    left: np.ndarray,
    right: np.ndarray,
    left_change: np.ndarray,
    right_change: np.ndarray,
    conflicting: set[tuple[int, int]],
    bounds: list[np.ndarray] | None = None,
    width: np.ndarray | None = None,
    source: str = "",
) -> LaneGraph:
    """A LaneGraph from per-lane lists; conflict points are computed here (shared by map and inference).

    Lanes whose cleaned centerline has fewer than two vertices are a data error upstream; they are kept
    as a degenerate two-vertex line so that indices stay aligned with the source.
    """
    lines = [ln if len(ln) >= 2 else np.vstack([ln[:1], ln[:1] + 1e-3]) for ln in lines]
    points, point_ptr = _stack(lines)
    arc = arc_lengths(points, point_ptr)
    succ_flat, succ_ptr = csr(succ)
    entries = conflicts_of(lines, succ, conflicting)
    per_lane: list[list[tuple[int, int, float, float]]] = [[] for _ in lines]
    for a, b, kind, sa, sb in entries:
        per_lane[a].append((b, kind, sa, sb))
        per_lane[b].append((a, kind, sb, sa))
    for lst in per_lane:
        lst.sort()
    conf_lane, conf_ptr = csr([[e[0] for e in lst] for lst in per_lane])
    conf_kind = np.array([e[1] for lst in per_lane for e in lst], dtype=np.int8)
    conf_s = np.array([e[2] for lst in per_lane for e in lst], dtype=np.float64)
    conf_s_other = np.array([e[3] for lst in per_lane for e in lst], dtype=np.float64)
    if bounds:
        bound_points, bound_ptr = _stack(bounds)
    else:
        bound_points, bound_ptr = np.zeros((0, 2)), np.zeros(1, dtype=np.int64)
    return LaneGraph(
        lane_ids=np.asarray(lane_ids, dtype=np.int64),
        points=points,
        point_ptr=point_ptr,
        arc=arc,
        succ=succ_flat,
        succ_ptr=succ_ptr,
        left=np.asarray(left, dtype=np.int64),
        right=np.asarray(right, dtype=np.int64),
        left_change=np.asarray(left_change, dtype=bool),
        right_change=np.asarray(right_change, dtype=bool),
        conf_lane=conf_lane,
        conf_ptr=conf_ptr,
        conf_kind=conf_kind,
        conf_s=conf_s,
        conf_s_other=conf_s_other,
        bound_points=bound_points,
        bound_ptr=bound_ptr,
        source=source,
        width=_widths(lines, bounds) if width is None else np.asarray(width, dtype=np.float64),
    )


def _widths(lines: list[np.ndarray], bounds: list[np.ndarray] | None) -> np.ndarray:
    """(L,) median distance between a lane's left and right bound, sampled at its centerline vertices."""
    if not bounds or len(bounds) != 2 * len(lines):
        return np.zeros(0)
    import shapely

    out = np.zeros(len(lines))
    for k, line in enumerate(lines):
        lb, rb = bounds[2 * k], bounds[2 * k + 1]
        if len(lb) < 2 or len(rb) < 2:
            continue
        pts = shapely.points(line)
        gap = shapely.distance(pts, shapely.LineString(lb)) + shapely.distance(pts, shapely.LineString(rb))
        out[k] = float(np.median(gap))
    return out


def _stack(lines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    if not lines:
        return np.zeros((0, 2)), np.zeros(1, dtype=np.int64)
    lengths = np.array([len(x) for x in lines], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    pts = np.concatenate([np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in lines])
    return pts, ptr


def conflicts_of(
    lines: list[np.ndarray], succ: list[list[int]], conflicting: set[tuple[int, int]]
) -> list[tuple[int, int, int, float, float]]:
    """Conflict entries (a, b, kind, s on a, s on b) with a < b, one per pair.

    - MERGE: the two lanes flow into a common point. Either they share a successor (topology), or they
      are conflicting and their centerlines end within JOIN_TOL of each other. The point is where they
      join: the end of each lane (s = its length).
    - CROSSING: a conflicting pair whose centerlines intersect (not only at a shared start, which is a
      fork). The point is the intersection; with several, the one reached first (least s_a + s_b).
      For lanes that start at the same point (a fork), intersections on their common stretch (the
      centerlines still within JOIN_TOL of each other since the start) are not crossings: diverging
      lanelet2 centerlines often touch again a few metres after the fork.
    Conflicting pairs that neither merge nor cross (a fork whose lanes overlap only near their common
    start, or areas that overlap beside each other) get no entry: there is no point where their routes
    meet ahead.
    """
    from shapely import LineString, Point

    n = len(lines)
    lengths = [float(np.linalg.norm(np.diff(ln, axis=0), axis=1).sum()) for ln in lines]
    preds: list[list[int]] = [[] for _ in range(n)]
    for a, ss in enumerate(succ):
        for b in ss:
            preds[b].append(a)
    merging: set[tuple[int, int]] = set()
    for ps in preds:
        for i, a in enumerate(ps):
            for b in ps[i + 1 :]:
                if a != b:
                    merging.add((min(a, b), max(a, b)))
    for a, b in conflicting:
        if np.linalg.norm(lines[a][-1] - lines[b][-1]) < JOIN_TOL:
            merging.add((a, b))
    out: list[tuple[int, int, int, float, float]] = []
    for a, b in sorted(merging):
        out.append((a, b, int(ConflictKind.MERGE), lengths[a], lengths[b]))
    geoms: dict[int, LineString] = {}
    for a, b in sorted(conflicting - merging):
        la = geoms.setdefault(a, LineString(lines[a]))
        lb = geoms.setdefault(b, LineString(lines[b]))
        inter = la.intersection(lb)
        pts = _points_of(inter)
        fork = np.linalg.norm(lines[a][0] - lines[b][0]) < JOIN_TOL
        best = None
        for x, y in pts:
            p = Point(x, y)
            sa, sb = float(la.project(p)), float(lb.project(p))
            if sa < JOIN_TOL and sb < JOIN_TOL:
                continue  # the shared start of a fork
            if fork and _together(lines[a], lb, sa):
                continue  # still on the fork's common stretch: diverging centerlines that touch again
            if best is None or sa + sb < best[0] + best[1]:
                best = (sa, sb)
        if best is not None:
            out.append((a, b, int(ConflictKind.CROSSING), best[0], best[1]))
    return out


def _together(line: np.ndarray, other, upto: float) -> bool:
    """Whether ``line`` stays within JOIN_TOL of the LineString ``other`` from its start to arc ``upto``."""
    import shapely

    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    t = np.append(np.arange(0.0, upto, 0.25), upto)
    pts = np.stack([np.interp(t, arc, line[:, 0]), np.interp(t, arc, line[:, 1])], axis=1)
    return bool(np.all(shapely.distance(shapely.points(pts), other) < JOIN_TOL))


def _points_of(geom) -> list[tuple[float, float]]:
    """The points of a shapely intersection result (overlapping pieces contribute their first point)."""
    if geom.is_empty:
        return []
    kind = geom.geom_type
    if kind == "Point":
        return [(geom.x, geom.y)]
    if kind == "LineString":
        return [tuple(geom.coords[0])]
    if kind.startswith("Multi") or kind == "GeometryCollection":
        return [p for g in geom.geoms for p in _points_of(g)]
    return []
