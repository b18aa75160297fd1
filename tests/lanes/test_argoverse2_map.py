"""Lane graphs from Argoverse 2 vector maps: the real map, generated maps, marks, cache, bad files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sgpred.errors import DataError, OptionError
from sgpred.lanes.argoverse2_map import (
    CODE_VERSION,
    LANE_TYPES,
    change_allowed,
    load_argoverse2_map,
    load_argoverse2_map_with_types,
    midline,
)
from sgpred.lanes.graph import ConflictKind, LaneGraph, LaneType
from sgpred.synth.argoverse2 import SPECS, generate_argoverse2

REAL_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"


@pytest.fixture(scope="module")
def real_map(shared_data) -> Path:
    return shared_data / "argoverse2" / "forecasting" / REAL_ID / f"log_map_archive_{REAL_ID}.json"


@pytest.fixture(scope="module")
def gen_map(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("av2-map")
    generate_argoverse2(root, scenarios=1, seed=0, splits=())
    return next(root.glob("*/log_map_archive_*.json"))


def _pairs(lanes: LaneGraph, kind: ConflictKind) -> set[tuple[int, int]]:
    out = set()
    for k in range(lanes.num_lanes):
        for other, kd, _, _ in zip(*lanes.conflicts(k), strict=True):
            if kd == kind:
                out.add((min(k, int(other)), max(k, int(other))))
    return out


def _named(lanes: LaneGraph, path: Path) -> list[str]:
    """The generator's lane names (R1, N2, ...) of a generated map's lanes (ids are base + 3 * rank)."""
    ids = sorted(int(i) for i in json.loads(path.read_text())["lane_segments"])
    names = dict(zip(ids, sorted(SPECS), strict=True))
    return [names[int(i)] for i in lanes.lane_ids]


def test_real_map_topology_widths_and_conflicts(real_map):
    lanes = load_argoverse2_map(real_map, lane_types=("VEHICLE", "BUS"))
    doc = json.loads(real_map.read_text())["lane_segments"]
    vehicle = {int(k) for k, s in doc.items() if s["lane_type"] == "VEHICLE"}
    assert lanes.num_lanes == 34 and set(lanes.lane_ids.tolist()) == vehicle
    assert len(lanes.succ) == 33 and lanes.source == str(real_map)
    for k, lid in enumerate(lanes.lane_ids):  # every successor in the map between vehicle lanes is kept
        want = {s for s in doc[str(lid)]["successors"] if s in vehicle}
        assert set(lanes.lane_ids[lanes.successors(k)].tolist()) == want
    assert lanes.width.min() > 2.0 and lanes.width.max() < 6.0
    crossing, merge = _pairs(lanes, ConflictKind.CROSSING), _pairs(lanes, ConflictKind.MERGE)
    assert len(crossing) == 10 and len(merge) == 7
    inter = {k for k, lid in enumerate(lanes.lane_ids) if doc[str(lid)]["is_intersection"]}
    assert all(a in inter and b in inter for a, b in crossing)  # crossings lie in intersections


def test_real_map_neighbours_run_the_same_way_and_marks_decide(real_map):
    lanes = load_argoverse2_map(real_map, lane_types=("VEHICLE", "BUS"))
    idx = {int(lid): k for k, lid in enumerate(lanes.lane_ids)}
    # 205119390's AV2 left neighbour is the oncoming lane across a double yellow line: not a neighbour here
    k = idx[205119390]
    assert lanes.left[k] == -1 and lanes.right[k] == idx[205119623] and lanes.right_change[k]  # dashed white
    k = idx[205119377]
    assert lanes.left[k] == idx[205119494] and not lanes.left_change[k]  # solid white
    for k in range(lanes.num_lanes):
        for side in (lanes.left, lanes.right):
            if side[k] >= 0:
                a, b = lanes.centerline(k), lanes.centerline(int(side[k]))
                assert np.dot(a[-1] - a[0], b[-1] - b[0]) > 0
    assert (lanes.left >= 0).sum() == 7 and (lanes.right >= 0).sum() == 7


def test_real_map_with_bike_lanes(real_map):
    lanes, kinds = load_argoverse2_map_with_types(real_map, lane_types=LANE_TYPES)
    assert lanes.num_lanes == 71 and kinds.count("BIKE") == 37 and kinds.count("VEHICLE") == 34
    bike = np.array(kinds) == "BIKE"
    assert 1.0 < lanes.width[bike].min() and lanes.width[bike].max() < 4.0
    assert np.array_equal(lanes.lane_type == LaneType.BIKE, bike) and lanes.has_types
    assert np.array_equal(load_argoverse2_map(real_map).lane_type, lanes.lane_type)  # the default: all three


def test_real_map_bike_lanes_conflict_with_the_vehicle_lanes_they_cross(real_map):
    """Measured: 36 crossings (12 bike lanes, 9 vehicle lanes, all in the intersection) and 8 merges between
    a bike lane and a vehicle lane; the vehicle lanes among themselves keep the 10 crossings and 7 merges
    of a vehicle-only graph, and no successor links a bike lane with a vehicle lane. So a cyclist on a
    bike lane and a car whose routes cross get ``int``."""
    lanes = load_argoverse2_map(real_map)
    bike = lanes.lane_type == LaneType.BIKE
    mixed = {(a, b) for a, b in _pairs(lanes, ConflictKind.CROSSING) if bike[a] != bike[b]}
    assert len(mixed) == 36 and len({a if bike[a] else b for a, b in mixed}) == 12
    assert len({p for p in _pairs(lanes, ConflictKind.MERGE) if bike[p[0]] != bike[p[1]]}) == 8
    vehicle = {p for p in _pairs(lanes, ConflictKind.CROSSING) if not bike[p[0]] and not bike[p[1]]}
    assert len(vehicle) == 10 and all(
        bike[j] == bike[k] for k in range(lanes.num_lanes) for j in lanes.successors(k)
    )


def test_generated_map_has_the_designed_graph(gen_map):
    lanes = load_argoverse2_map(gen_map, lane_types=("VEHICLE", "BUS"))
    name = _named(lanes, gen_map)
    k = {n: i for i, n in enumerate(name)}
    assert sorted(name) == sorted(n for n, s in SPECS.items() if s.lane_type == "VEHICLE")
    assert {name[int(j)] for j in lanes.successors(k["R1"])} == {"R2", "T1"}
    assert name[lanes.left[k["R1"]]] == "L1" and lanes.left_change[k["R1"]]
    assert lanes.left[k["N1"]] == -1 and lanes.left[k["S3"]] == -1  # oncoming lanes are not neighbours
    crossing = {tuple(sorted((name[a], name[b]))) for a, b in _pairs(lanes, ConflictKind.CROSSING)}
    merge = {tuple(sorted((name[a], name[b]))) for a, b in _pairs(lanes, ConflictKind.MERGE)}
    assert crossing == {("L2", "N2"), ("L2", "S2"), ("N2", "R2"), ("R2", "S2")} and merge == {("S2", "T1")}
    assert np.allclose(lanes.width, 3.5, atol=0.05)


def test_generated_map_with_bike_lanes(gen_map):
    lanes, kinds = load_argoverse2_map_with_types(gen_map, lane_types=("VEHICLE", "BIKE"))
    name = _named(lanes, gen_map)
    crossing = {tuple(sorted((name[a], name[b]))) for a, b in _pairs(lanes, ConflictKind.CROSSING)}
    assert {("B2", "N2"), ("B2", "S2"), ("B2", "T1")} <= crossing and len(crossing) == 7
    assert [kinds[i] for i, n in enumerate(name) if n.startswith("B")] == ["BIKE"] * 3
    b1 = name.index("B1")
    assert name[lanes.left[b1]] == "R1" and not lanes.left_change[b1]


def test_cache_is_keyed_by_content_and_lane_types(gen_map, tmp_path):
    first = load_argoverse2_map(gen_map, cache_dir=tmp_path, lane_types=("VEHICLE", "BUS"))
    entries = sorted(p.name for p in tmp_path.iterdir())
    assert len(entries) == 2 and entries[0].endswith(f"-vehicle.bus-v{CODE_VERSION}.lane_types.json")
    again = load_argoverse2_map(gen_map, cache_dir=tmp_path, lane_types=("VEHICLE", "BUS"))
    assert np.array_equal(first.points, again.points) and np.array_equal(first.conf_lane, again.conf_lane)
    assert np.array_equal(first.lane_type, again.lane_type) and (again.lane_type == LaneType.VEHICLE).all()
    load_argoverse2_map(gen_map, cache_dir=tmp_path, lane_types=LANE_TYPES)
    assert len(list(tmp_path.iterdir())) == 4
    npz = next(tmp_path.glob("*-vehicle.bus-*.npz"))
    npz.write_bytes(b"damaged")
    rebuilt = load_argoverse2_map(gen_map, cache_dir=tmp_path, lane_types=("VEHICLE", "BUS"))
    assert np.array_equal(rebuilt.succ, first.succ) and LaneGraph.load(npz).num_lanes == first.num_lanes


def test_change_allowed_by_mark():
    for mark in ("DASHED_WHITE", "DASHED_YELLOW", "DOUBLE_DASH_WHITE", "NONE"):
        assert change_allowed(mark, "left") and change_allowed(mark, "right")
    for mark in ("SOLID_WHITE", "DOUBLE_SOLID_YELLOW", "SOLID_BLUE", "UNKNOWN", None):
        assert not change_allowed(mark, "left") and not change_allowed(mark, "right")
    assert change_allowed("SOLID_DASH_WHITE", "left") and not change_allowed("SOLID_DASH_WHITE", "right")
    assert change_allowed("DASH_SOLID_YELLOW", "right") and not change_allowed("DASH_SOLID_YELLOW", "left")


def _map(tmp_path: Path, segments: list[dict]) -> Path:
    path = tmp_path / "log_map_archive_x.json"
    path.write_text(json.dumps({"lane_segments": {str(s["id"]): s for s in segments}}))
    return path


def _segment(lid: int, y: float, **kw) -> dict:
    pts = lambda dy: [{"x": x, "y": y + dy, "z": 0.0} for x in (0.0, 10.0, 20.0)]  # noqa: E731
    seg = {"id": lid, "lane_type": "VEHICLE", "is_intersection": False, "centerline": pts(0.0),
           "left_lane_boundary": pts(1.5), "right_lane_boundary": pts(-1.5), "successors": [], "predecessors": [],
           "left_neighbor_id": None, "right_neighbor_id": None, "left_lane_mark_type": "NONE",
           "right_lane_mark_type": "NONE"}  # fmt: skip
    seg.update(kw)
    return seg


def test_centerline_from_the_boundaries_when_absent(tmp_path):
    lanes = load_argoverse2_map(_map(tmp_path, [_segment(7, 2.0, centerline=[])]))
    assert np.allclose(lanes.centerline(0)[:, 1], 2.0) and lanes.lengths[0] == pytest.approx(20.0)
    assert lanes.width[0] == pytest.approx(3.0)
    line = midline(np.array([[0.0, 1.0], [10.0, 1.0]]), np.array([[0.0, -1.0], [4.0, -1.0], [10.0, -1.0]]))
    assert np.allclose(line[:, 1], 0.0) and np.allclose(line[[0, -1], 0], [0.0, 10.0])


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"drivable_areas": {}}), "no lane_segments"),
        (json.dumps({"lane_segments": {"1": {"id": "one"}}}), "lane segment without an integer id"),
    ],
)
def test_bad_map_files(tmp_path, content, message):
    path = tmp_path / "log_map_archive_bad.json"
    path.write_text(content)
    with pytest.raises(DataError, match=message) as info:
        load_argoverse2_map(path)
    assert info.value.path == str(path)


def test_bad_lanes_and_options(tmp_path):
    with pytest.raises(DataError, match="map not found"):
        load_argoverse2_map(tmp_path / "missing.json")
    with pytest.raises(DataError, match="no lane of type VEHICLE / BUS / BIKE"):
        load_argoverse2_map(_map(tmp_path, [_segment(1, 0.0, lane_type="NON_VEHICLE")]))
    bad = _segment(1, 0.0, centerline=[{"x": 0.0}, {"x": 1.0}])
    with pytest.raises(DataError, match="not a list of points") as info:
        load_argoverse2_map(_map(tmp_path, [bad]))
    assert info.value.key == "lane 1 centerline"
    with pytest.raises(OptionError, match="lane_types"):
        load_argoverse2_map(_map(tmp_path, [_segment(1, 0.0)]), lane_types=("CAR",))


def _roundtrip(lanes: LaneGraph, path: Path) -> LaneGraph:
    lanes.save(path)
    return LaneGraph.load(path)


def test_lane_graph_round_trip_with_and_without_lane_types(gen_map, tmp_path):
    typed = load_argoverse2_map(gen_map)
    again = _roundtrip(typed, tmp_path / "typed.npz")
    assert again.lane_type.dtype == np.int8 and np.array_equal(again.lane_type, typed.lane_type)
    assert set(again.types().tolist()) == {LaneType.VEHICLE, LaneType.BIKE} and again.has_types
    untyped = dataclasses.replace(typed, lane_type=np.zeros(0, dtype=np.int8))
    old = _roundtrip(untyped, tmp_path / "untyped.npz")
    assert "lane_type" not in np.load(tmp_path / "untyped.npz").files  # untyped files are unchanged
    assert len(old.lane_type) == 0 and not old.has_types and (old.types() == LaneType.ANY).all()
    assert np.array_equal(old.conf_lane, typed.conf_lane) and np.array_equal(old.width, typed.width)
