"""The synthetic INTERACTION-style map: a two-lane road with an on-ramp merge, a crosswalk and a crossing road.

All coordinates are metres in the map frame, around (1000, 1000) like the INTERACTION maps. The map is
built and written with lanelet2 itself (``UtmProjector(Origin(0, 0))``, the INTERACTION convention), so
loading it with that projector gives these coordinates back. Consecutive lanelets share the point
objects of their bounds (lanelet2 only links lanelets whose bounds share points, not merely coordinates)::

              north sidewalk                      crossing road C3 (northbound)
    ======================================|=|==============|=====|=====  y = 1005.25  left border
    main_left_1 ->  | main_left_2 ->    |Z|   main_left_3  | C2  |   ->
    - - - - - - - - + - - - - - - - - - |Z| - - - - - - - -|     |- - -  y = 1001.75  dashed: lane change
    main_right_1 -> | main_right_2 ->   |Z|   main_right_3 |     |   ->
    ================+===================|Z|================|=====|=====  y = 998.25   right border
          ramp ->  /    south sidewalk  crosswalk          | C1  |
    x = 900      980                   1020               1070        1100

The traffic model (sgpred.synth.interaction_traffic) drives along ``PATHS``: centerlines through these
lanelets, so every simulated position lies on the map.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

LOCATION = "SYN_Merge_Crossing"
LANE_WIDTH = 3.5
X_START, X_MERGE, X_SEG3, X_END = 900.0, 980.0, 1040.0, 1100.0
Y_RIGHT = 1000.0  # centre of the right lane
Y_LEFT = Y_RIGHT + LANE_WIDTH
Y_BORDER_R = Y_RIGHT - LANE_WIDTH / 2  # 998.25
Y_MIDDLE = Y_RIGHT + LANE_WIDTH / 2  # 1001.75
Y_BORDER_L = Y_LEFT + LANE_WIDTH / 2  # 1005.25
RAMP_X0, RAMP_DROP = 880.0, 20.0  # the ramp centre: y = Y_RIGHT - RAMP_DROP * ((X_MERGE - x) / 100)^2
X_CROSSWALK, CROSSWALK_WIDTH = 1020.0, 4.0
X_CROSSING = 1070.0  # centre of the northbound crossing road
Y_CROSS_START, Y_CROSS_END = 950.0, 1050.0
Y_BOX_S, Y_BOX_N = Y_BORDER_R - 1.0, Y_BORDER_L + 1.0  # the crossing road's middle lanelet (the box)
SIDEWALK = 4.0
Y_WALK_S = Y_BORDER_R - SIDEWALK / 2  # centre of the south sidewalk (996.25)
Y_WALK_N = Y_BORDER_L + SIDEWALK / 2  # centre of the north sidewalk (1007.25)
X_WALK0, X_WALK1 = 1000.0, 1040.0
SPACING = 10.0  # m between bound vertices on straight bounds

ROAD_TAGS = {"type": "lanelet", "subtype": "road", "location": "urban", "one_way": "yes", "region": "de"}


def ramp_centerline(n: int = 15) -> np.ndarray:
    """(n, 2) centre of the on-ramp from RAMP_X0 to the merge point, tangent to the right lane there."""
    x = np.linspace(RAMP_X0, X_MERGE, n)
    return np.column_stack([x, Y_RIGHT - RAMP_DROP * ((X_MERGE - x) / (X_MERGE - RAMP_X0)) ** 2])


def _offset(line: np.ndarray, d: float) -> np.ndarray:
    """(n, 2) polyline shifted by ``d`` to its left (vertex normals from neighbouring segments)."""
    t = np.gradient(line, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return line + d * np.column_stack([-t[:, 1], t[:, 0]])


def _straight(a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
    n = max(2, int(np.ceil(np.hypot(b[0] - a[0], b[1] - a[1]) / SPACING)) + 1)
    return np.column_stack([np.linspace(a[0], b[0], n), np.linspace(a[1], b[1], n)])


# Centerline paths the simulated participants follow (polylines, in driving/walking direction).
PATHS: dict[str, np.ndarray] = {
    "main_right": _straight((X_START, Y_RIGHT), (X_END, Y_RIGHT)),
    "main_left": _straight((X_START, Y_LEFT), (X_END, Y_LEFT)),
    "ramp": np.vstack([ramp_centerline(), _straight((X_MERGE, Y_RIGHT), (X_END, Y_RIGHT))[1:]]),
    "crossing": _straight((X_CROSSING, Y_CROSS_START), (X_CROSSING, Y_CROSS_END)),
    "walk_north": np.array(
        [[X_WALK0, Y_WALK_S], [X_CROSSWALK, Y_WALK_S], [X_CROSSWALK, Y_WALK_N], [X_WALK1, Y_WALK_N]]
    ),
    "walk_south": np.array(
        [[X_WALK1, Y_WALK_N], [X_CROSSWALK, Y_WALK_N], [X_CROSSWALK, Y_WALK_S], [X_WALK0, Y_WALK_S]]
    ),
}


@dataclass(frozen=True)
class SynthMap:
    """The written map: its path and the lanelet id of each named lanelet (also its ``name`` tag)."""

    path: Path
    lanelets: dict[str, int]


BORDER = {"type": "road_border"}
DASHED = {"type": "line_thin", "subtype": "dashed"}
SOLID = {"type": "line_thin", "subtype": "solid"}
CURB = {"type": "curbstone", "subtype": "low"}
ZEBRA = {"type": "zebra_marking"}
WALK_TAGS = {"type": "lanelet", "subtype": "walkway", "location": "urban", "one_way": "no", "region": "de"}


def write_map(path: str | Path) -> SynthMap:
    """Build the map with lanelet2 and write it to ``path`` (.osm). Ids are deterministic (from 1).

    The steps create the primitives in a fixed order (main road, on-ramp, crossing road, walkways), so the
    ids, and the written file, are the same every time.
    """
    from lanelet2.core import LaneletMap
    from lanelet2.io import Origin, write
    from lanelet2.projection import UtmProjector

    builder = _MapBuilder()
    _add_main_road(builder)
    _add_ramp(builder)
    _add_crossing_road(builder)
    _add_walkways(builder)
    lmap = LaneletMap()
    for ll in builder.lanelets.values():
        lmap.add(ll)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write(str(path), lmap, UtmProjector(Origin(0.0, 0.0)))
    return SynthMap(path, {name: ll.id for name, ll in builder.lanelets.items()})


class _MapBuilder:
    """Creates lanelet2 points, line strings and named lanelets with consecutive ids (from 1)."""

    def __init__(self) -> None:
        self.counter = iter(range(1, 1_000_000))
        self.shared: dict[tuple[float, float], Any] = {}  # coordinate -> Point3d
        self.lanelets: dict[str, Any] = {}  # name -> Lanelet

    def point(self, x: float, y: float, share: bool = True):
        """A point; with ``share`` one object per coordinate, so bounds that meet there share it."""
        from lanelet2.core import Point3d

        key = (round(float(x), 6), round(float(y), 6))
        if share and key in self.shared:
            return self.shared[key]
        p = Point3d(next(self.counter), key[0], key[1], 0.0)
        if share:
            self.shared[key] = p
        return p

    def line(self, xy: np.ndarray, tags: dict[str, str], shared_ends: bool = True):
        """A line string through ``xy``; its end points are shared unless ``shared_ends`` is False."""
        from lanelet2.core import AttributeMap, LineString3d

        pts = [self.point(x, y, share=shared_ends and i in (0, len(xy) - 1)) for i, (x, y) in enumerate(xy)]
        return LineString3d(next(self.counter), pts, AttributeMap(tags))

    def lanelet(self, name: str, left, right, tags: dict[str, str]) -> None:
        from lanelet2.core import AttributeMap, Lanelet

        self.lanelets[name] = Lanelet(next(self.counter), left, right, AttributeMap({**tags, "name": name}))


def _add_main_road(b: _MapBuilder) -> None:
    """Three sections, each a right and a left lane sharing the dashed middle line."""
    xs = [X_START, X_MERGE, X_SEG3, X_END]
    for k in range(3):
        x0, x1 = xs[k], xs[k + 1]
        right_border = b.line(_straight((x0, Y_BORDER_R), (x1, Y_BORDER_R)), BORDER)
        middle = b.line(_straight((x0, Y_MIDDLE), (x1, Y_MIDDLE)), DASHED)
        left_border = b.line(_straight((x0, Y_BORDER_L), (x1, Y_BORDER_L)), BORDER)
        b.lanelet(f"main_right_{k + 1}", middle, right_border, {**ROAD_TAGS, "speed_limit": "50"})
        b.lanelet(f"main_left_{k + 1}", left_border, middle, {**ROAD_TAGS, "speed_limit": "50"})


def _add_ramp(b: _MapBuilder) -> None:
    """The on-ramp: its bounds end on the very points where main_right_1 ends, so both precede main_right_2."""
    centre = ramp_centerline()
    ramp_left = _offset(centre, LANE_WIDTH / 2)
    ramp_right = _offset(centre, -LANE_WIDTH / 2)
    ramp_left[-1], ramp_right[-1] = (X_MERGE, Y_MIDDLE), (X_MERGE, Y_BORDER_R)
    b.lanelet(
        "ramp", b.line(ramp_left, SOLID), b.line(ramp_right, BORDER), {**ROAD_TAGS, "speed_limit": "50"}
    )


def _add_crossing_road(b: _MapBuilder) -> None:
    """The crossing road, northbound (left bound on the west side), in three lanelets; the middle one crosses."""
    xl, xr = X_CROSSING - LANE_WIDTH / 2, X_CROSSING + LANE_WIDTH / 2
    ys = [Y_CROSS_START, Y_BOX_S, Y_BOX_N, Y_CROSS_END]
    for k in range(3):
        y0, y1 = ys[k], ys[k + 1]
        kind = SOLID if k == 1 else BORDER
        left = b.line(_straight((xl, y0), (xl, y1)), kind)
        right = b.line(_straight((xr, y0), (xr, y1)), kind)
        b.lanelet(f"crossing_{k + 1}", left, right, {**ROAD_TAGS, "speed_limit": "30"})


def _add_walkways(b: _MapBuilder) -> None:
    """A sidewalk on each side of the main road (own curb lines) and a crosswalk across it."""
    for name, yc in (("sidewalk_south", Y_WALK_S), ("sidewalk_north", Y_WALK_N)):
        left = b.line(_straight((X_WALK0, yc + SIDEWALK / 2), (X_WALK1, yc + SIDEWALK / 2)), CURB, False)
        right = b.line(_straight((X_WALK0, yc - SIDEWALK / 2), (X_WALK1, yc - SIDEWALK / 2)), CURB, False)
        b.lanelet(name, left, right, WALK_TAGS)
    cw0, cw1 = X_CROSSWALK - CROSSWALK_WIDTH / 2, X_CROSSWALK + CROSSWALK_WIDTH / 2
    y0, y1 = Y_WALK_S - SIDEWALK / 2, Y_WALK_N + SIDEWALK / 2
    b.lanelet(
        "crosswalk",
        b.line(np.array([[cw0, y0], [cw0, y1]]), ZEBRA, False),
        b.line(np.array([[cw1, y0], [cw1, y1]]), ZEBRA, False),
        {**WALK_TAGS, "subtype": "crosswalk"},
    )
