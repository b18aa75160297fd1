"""Lane graphs from Lanelet2 maps: tiny maps written with lanelet2 here, and the 16 real maps."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sgpred.errors import DataError
from sgpred.lanes.graph import ConflictKind, LaneGraph
from sgpred.lanes.lanelet2_map import (
    CODE_VERSION,
    check_osm,
    load_lanelet2_map,
    load_lanelet2_map_with_errors,
)

X0, Y0 = 1000.0, 1000.0  # keep the toy map where the INTERACTION maps are (UTM with origin 0, 0)


def _write_map(path: Path, lanes: dict[str, tuple[list, list, str]], bidirectional: frozenset = frozenset()):
    """Write lanelets named in ``lanes``: name -> (left bound pts, right bound pts, lanelet subtype).

    Bounds given as lists of (x, y) or as ``("shared", name, side)`` to reuse another lanelet's bound.
    Points with identical coordinates are the same point object, so successor links exist.
    """
    import lanelet2
    from lanelet2.core import AttributeMap, Lanelet, LaneletMap, LineString3d, Point3d, getId
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    pts: dict[tuple[float, float], Point3d] = {}

    def point(xy):
        key = (round(xy[0] + X0, 6), round(xy[1] + Y0, 6))
        if key not in pts:
            pts[key] = Point3d(getId(), key[0], key[1], 0.0)
        return pts[key]

    bounds: dict[tuple, LineString3d] = {}

    def line(coords, kind):
        key = tuple(map(tuple, coords))
        if key not in bounds:
            attrs = {"type": "line_thin", "subtype": kind}
            bounds[key] = LineString3d(getId(), [point(c) for c in coords], AttributeMap(attrs))
        return bounds[key]

    lmap = LaneletMap()
    ids = {}
    for name, (left, right, subtype) in lanes.items():
        one_way = "no" if name in bidirectional else "yes"
        attrs = {"type": "lanelet", "subtype": subtype, "location": "urban", "one_way": one_way}
        ll = Lanelet(getId(), line(left, "dashed"), line(right, "solid"), AttributeMap(attrs))
        lmap.add(ll)
        ids[name] = ll.id
    lanelet2.io.write(str(path), lmap, UtmProjector(Origin(0, 0)))
    return ids


def _straight(x0, x1, y_right, width=3.5, n=5):
    xs = np.linspace(x0, x1, n)
    return [(x, y_right + width) for x in xs], [(x, y_right) for x in xs]


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> tuple[LaneGraph, dict[str, int]]:
    """A: two lanelets in a row (A1 -> A2) with a left neighbour B1 across a dashed line (change
    allowed); M1 and M2 merge into M3; C1 and C2 cross at right angles; W is a walkway."""
    path = tmp_path_factory.mktemp("map") / "toy.osm"
    a1l, a1r = _straight(0, 20, 0)
    a2l, a2r = _straight(20, 40, 0)
    b1l, _ = _straight(0, 20, 3.5)
    m3l, m3r = _straight(120, 140, 0)
    m1l, m1r = _straight(100, 120, 0)
    ys = np.linspace(6, 0, 5)  # M2 converges from 6 m to the left onto M3's start
    m2l = [(100 + 5 * i, y + 3.5) for i, y in enumerate(ys)]
    m2r = [(100 + 5 * i, y) for i, y in enumerate(ys)]
    c1l, c1r = _straight(200, 240, 48.25, n=9)
    c2l = [(220 - 1.75, y) for y in np.linspace(30, 70, 9)]
    c2r = [(220 + 1.75, y) for y in np.linspace(30, 70, 9)]
    wl, wr = _straight(0, 20, -10, width=2)
    lanes = {
        "A1": (a1l, a1r, "road"),
        "A2": (a2l, a2r, "road"),
        "B1": (b1l, a1l, "road"),
        "M1": (m1l, m1r, "road"),
        "M2": (m2l, m2r, "road"),
        "M3": (m3l, m3r, "road"),
        "C1": (c1l, c1r, "road"),
        "C2": (c2l, c2r, "road"),
        "W": (wl, wr, "walkway"),
    }
    # B1 shares A1's left bound as its right bound: reuse the same line object (dashed, change allowed)
    ids = _write_map(path, lanes)
    graph = load_lanelet2_map(path)
    index = {int(lid): k for k, lid in enumerate(graph.lane_ids)}
    return graph, {name: index[ids[name]] for name in ids if ids[name] in index}


def test_only_vehicle_lanelets_become_lanes(toy):
    graph, k = toy
    assert "W" not in k  # walkway: pedestrians only
    assert graph.num_lanes == 8


def test_centerlines_lengths_and_successors(toy):
    graph, k = toy
    assert graph.lengths[k["A1"]] == pytest.approx(20.0, abs=1e-3)
    c = graph.centerline(k["A1"])
    np.testing.assert_allclose(c[0], [X0, Y0 + 1.75], atol=1e-3)
    assert np.all(np.linalg.norm(np.diff(c, axis=0), axis=1) > 0)  # no zero-length segment
    assert np.all(np.linalg.norm(np.diff(c, axis=0), axis=1) <= 2.0 + 1e-9)  # densified
    assert list(graph.successors(k["A1"])) == [k["A2"]]
    assert list(graph.successors(k["M1"])) == [k["M3"]]
    assert list(graph.successors(k["M2"])) == [k["M3"]]
    assert sorted(graph.predecessors(k["M3"])) == sorted([k["M1"], k["M2"]])
    assert len(graph.successors(k["A2"])) == 0


def test_neighbours(toy):
    graph, k = toy
    assert graph.left[k["A1"]] == k["B1"] and graph.left_change[k["A1"]]
    assert graph.right[k["B1"]] == k["A1"]
    assert graph.right[k["A1"]] == -1 and graph.left[k["A2"]] == -1


def test_crossing_and_merge_conflict_points(toy):
    graph, k = toy
    lanes, kinds, s, s_other = graph.conflicts(k["C1"])
    assert list(lanes) == [k["C2"]] and kinds[0] == ConflictKind.CROSSING
    assert s[0] == pytest.approx(20.0, abs=0.01) and s_other[0] == pytest.approx(20.0, abs=0.01)
    lanes, kinds, s, s_other = graph.conflicts(k["M1"])
    assert list(lanes) == [k["M2"]] and kinds[0] == ConflictKind.MERGE
    assert s[0] == pytest.approx(graph.lengths[k["M1"]]) and s_other[0] == pytest.approx(
        graph.lengths[k["M2"]]
    )
    lanes, kinds, s, s_other = graph.conflicts(k["M2"])  # symmetric
    assert list(lanes) == [k["M1"]] and s[0] == pytest.approx(graph.lengths[k["M2"]])
    assert len(graph.conflicts(k["A1"])[0]) == 0  # neighbours are not conflicts


def test_widths_and_bounds(toy):
    graph, k = toy
    assert graph.widths()[k["A1"]] == pytest.approx(3.5, abs=1e-3)
    assert len(graph.bound_ptr) == 2 * graph.num_lanes + 1
    assert graph.bound_ptr[-1] == len(graph.bound_points) > 0


def test_bidirectional_lanelet_gives_two_lanes(tmp_path):
    left, right = _straight(0, 30, 0)
    ids = _write_map(tmp_path / "bi.osm", {"R": (left, right, "road")}, bidirectional=frozenset({"R"}))
    graph = load_lanelet2_map(tmp_path / "bi.osm")
    assert sorted(graph.lane_ids.tolist()) == [-ids["R"], ids["R"]]
    fwd, bwd = (graph.centerline(int(np.flatnonzero(graph.lane_ids == i)[0])) for i in (ids["R"], -ids["R"]))
    np.testing.assert_allclose(fwd, bwd[::-1], atol=1e-6)


def test_cache_round_trip(tmp_path, toy):
    left, right = _straight(0, 30, 0)
    _write_map(tmp_path / "one.osm", {"R": (left, right, "road")})
    cache = tmp_path / "cache"
    g1, e1 = load_lanelet2_map_with_errors(tmp_path / "one.osm", cache)
    files = sorted(p.name for p in cache.iterdir())
    assert len(files) == 2 and files[0].endswith(f"-v{CODE_VERSION}.errors.json")
    g2, e2 = load_lanelet2_map_with_errors(tmp_path / "one.osm", cache)
    assert e1 == e2
    for name in ("points", "point_ptr", "arc", "succ", "conf_lane", "width", "bound_points"):
        np.testing.assert_array_equal(getattr(g1, name), getattr(g2, name))
    assert g2.source == g1.source


def test_bad_maps_raise_data_error(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_lanelet2_map(tmp_path / "missing.osm")
    bad = tmp_path / "bad.osm"
    bad.write_text("this is not xml")
    with pytest.raises(DataError) as err:
        load_lanelet2_map(bad)
    assert "bad.osm" in str(err.value)
    empty = tmp_path / "empty.osm"
    empty.write_text("<?xml version='1.0'?><osm version='0.6' generator='lanelet2'></osm>")
    with pytest.raises(DataError, match="no lanelet"):
        load_lanelet2_map(empty)


@pytest.mark.realdata
def test_all_real_maps_load(interaction_root, tmp_path):
    maps = sorted((interaction_root / "maps").glob("*.osm"))
    assert len(maps) == 16  # 15 locations + the official test scenario (a dotfile)
    for path in maps:
        graph, errors = load_lanelet2_map_with_errors(path, tmp_path)
        assert graph.num_lanes >= 2, path.name
        assert np.isfinite(graph.points).all() and np.all(graph.lengths > 0)
        assert np.all((graph.succ >= 0) & (graph.succ < graph.num_lanes))
        assert np.all(graph.conf_s >= -1e-9) and np.all(
            graph.conf_s
            <= graph.lengths[np.repeat(np.arange(graph.num_lanes), np.diff(graph.conf_ptr))] + 1e-6
        )
        cached = LaneGraph.load(next(tmp_path.glob(f"{path.stem.lstrip('.')}-*.npz")))
        np.testing.assert_array_equal(cached.conf_s, graph.conf_s)


@pytest.mark.realdata
def test_misspelt_tag_map_loads(interaction_root):
    path = interaction_root / "maps" / "DR_Roundabout_RW.osm"
    assert "regin" in path.read_text()
    graph, errors = load_lanelet2_map_with_errors(path)
    assert graph.num_lanes == 30 and errors == []
    assert (graph.conf_kind == ConflictKind.MERGE).sum() > 0


@pytest.mark.realdata
def test_real_roundabout_topology(interaction_root):
    graph = load_lanelet2_map(interaction_root / "maps" / "DR_USA_Roundabout_FT.osm")
    # every lane continues or ends at the map border; merges of the roundabout entries are found
    assert len(graph.succ) == 49
    assert (graph.conf_kind == ConflictKind.MERGE).sum() >= 10
    assert graph.widths().max() > 10  # the wide roundabout lanelets


def test_synthetic_interaction_map(tmp_path):
    """Helper map of sgpred.synth: two-lane road, on-ramp merge, crossing road, crosswalk, sidewalks."""
    from sgpred.synth.interaction_map import write_map

    synth = write_map(tmp_path / "syn.osm")
    graph = load_lanelet2_map(synth.path)
    k = {
        name: int(np.flatnonzero(graph.lane_ids == lid)[0])
        for name, lid in synth.lanelets.items()
        if lid in graph.lane_ids
    }
    assert not {"sidewalk_south", "sidewalk_north", "crosswalk"} & set(k)  # not vehicle lanes
    assert graph.left[k["main_right_1"]] == k["main_left_1"] and graph.left_change[k["main_right_1"]]
    assert list(graph.successors(k["ramp"])) == [k["main_right_2"]]
    lanes, kinds, s, s_other = graph.conflicts(k["ramp"])
    assert list(lanes) == [k["main_right_1"]] and kinds[0] == ConflictKind.MERGE
    assert s[0] == pytest.approx(graph.lengths[k["ramp"]]) and s_other[0] == pytest.approx(80.0, abs=0.01)
    lanes, kinds, s, s_other = graph.conflicts(k["crossing_2"])
    assert sorted(lanes) == sorted([k["main_right_3"], k["main_left_3"]])
    assert set(kinds.tolist()) == {int(ConflictKind.CROSSING)}
    on_main = s_other[list(lanes).index(k["main_right_3"])]
    assert on_main == pytest.approx(1070.0 - 1040.0, abs=0.01)  # the crossing road's centre, x = 1070


def test_fork_touching_again_is_not_a_crossing():
    """Lanes leaving one point: touching on their common stretch is the fork, a later crossing is real."""
    from sgpred.lanes.lanelet2_map import assemble

    a = np.array([[0.0, 0.0], [20.0, 0.0]])
    b = np.array([[0.0, 0.0], [2.0, 0.2], [4.0, -0.2], [20.0, -8.0]])  # wiggles across a at x = 3
    c = np.array([[0.0, 0.0], [5.0, -3.0], [10.0, 3.0], [15.0, 6.0]])  # away by 3 m, back across at x = 7.5
    graph = assemble(
        lane_ids=np.arange(3), lines=[a, b, c], succ=[[], [], []], left=np.full(3, -1), right=np.full(3, -1),
        left_change=np.zeros(3, bool), right_change=np.zeros(3, bool), conflicting={(0, 1), (0, 2)},
    )  # fmt: skip
    lanes, kinds, s, _ = graph.conflicts(0)
    assert list(lanes) == [2] and kinds[0] == ConflictKind.CROSSING
    assert s[0] == pytest.approx(7.5, abs=1e-6)


# ------------------------------------------------------------------------------------------ broken maps


def _without_way(text: str, way: int) -> str:
    return re.sub(rf'\s*<way id="{way}".*?</way>', "", text, flags=re.S)


# Damage done to the synthetic map (lanelet 31 = main_right_1: left bound way 20, right bound way 10),
# each of which makes lanelet2 segfault (or silently misplace a point), and the error that names it.
DAMAGE = {
    "deleted bound way": (lambda t: _without_way(t, 20), "lanelet 31: its left bound, way 20, is not in the map"),
    "deleted node": (lambda t: re.sub(r'\s*<node id="11" [^>]*/>', "", t), "way 20: node 11 is not in the map"),
    "no left bound": (
        lambda t: t.replace('<member type="way" ref="20" role="left" />', ""), "lanelet 31 has 0 left bounds"
    ),
    "bound is a node": (
        lambda t: t.replace('<member type="way" ref="20" role="left" />', '<member type="node" ref="11" role="left" />'),
        "lanelet 31: its left bound 11 is a node, not a way",
    ),
    "empty bound": (
        lambda t: re.sub(r'(<way id="20"[^>]*>)(.*?)(<tag)', r"\1\3", t, count=1, flags=re.S),
        "lanelet 31: its left bound, way 20, has 0 node(s)",
    ),
    "two ways, one id": (lambda t: t.replace('<way id="20"', '<way id="10"', 1), "two ways with id 10"),
    "reference not a number": (
        lambda t: t.replace('<nd ref="11" />', '<nd ref="x11" />', 1),
        "way 20 has a reference that is not an integer ('x11')",
    ),
    "node without lat": (
        lambda t: re.sub(r'(<node id="11" [^>]*) lat="[^"]*"', r"\1", t), "node 11 has no finite lat (none given)"
    ),
    "not well-formed": (lambda t: t[: len(t) // 2], "not a readable lanelet2 map: not well-formed XML"),
}  # fmt: skip


@pytest.fixture(scope="module")
def synth_map_text(tmp_path_factory) -> str:
    from sgpred.synth.interaction_map import write_map

    synth = write_map(tmp_path_factory.mktemp("synmap") / "syn.osm")
    assert synth.lanelets["main_right_1"] == 31
    text = synth.path.read_text()
    assert '<member type="way" ref="20" role="left" />' in text
    return text


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_broken_maps_are_one_data_error_naming_map_and_element(tmp_path, synth_map_text, damage):
    edit, message = DAMAGE[damage]
    path = tmp_path / "broken.osm"
    path.write_text(edit(synth_map_text))
    with pytest.raises(DataError) as err:
        check_osm(path)
    assert message in err.value.message and err.value.path == str(path)
    assert "\n" not in str(err.value)


def test_tolerated_map_errors_stay_tolerated(tmp_path, synth_map_text):
    """A regulatory element that refers to a missing way: lanelet2 skips it and reports it."""
    extra = (
        '<relation id="99999" visible="true" version="1"><member type="way" ref="888888" role="refers" />'
        '<tag k="type" v="regulatory_element" /><tag k="subtype" v="right_of_way" /></relation>\n</osm>'
    )
    path = tmp_path / "tolerated.osm"
    path.write_text(synth_map_text.replace("</osm>", extra))
    check_osm(path)
    graph, errors = load_lanelet2_map_with_errors(path)
    assert graph.num_lanes == 10 and any("888888" in e for e in errors)


def test_a_deleted_bound_way_does_not_crash_the_loader(tmp_path, synth_map_text):
    """Before the check, lanelet2's RoutingGraph segfaulted here (exit -11): run it in a subprocess."""
    path = tmp_path / "SYN.osm"
    path.write_text(_without_way(synth_map_text, 20))
    code = (
        "import sys\nfrom sgpred.errors import DataError\nfrom sgpred.lanes.lanelet2_map import load_lanelet2_map\n"
        f"try:\n    load_lanelet2_map({str(path)!r})\nexcept DataError as exc:\n    print(exc)\n    sys.exit(3)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    assert r.stdout.strip() == f"{path}: lanelet 31: its left bound, way 20, is not in the map"


def test_build_graphs_refuses_a_broken_map_or_infers_lanes(tmp_path):
    from sgpred import api

    raw, ws = tmp_path / "raw", tmp_path / "ws"
    api.synth("interaction", raw, recordings=1, duration=5, seed=0)
    map_file = raw / "maps" / "SYN_Merge_Crossing.osm"
    map_file.write_text(_without_way(map_file.read_text(), 20))
    api.convert("interaction", raw, workspace=ws)
    with pytest.raises(DataError) as err:
        api.build_graphs(workspace=ws)
    assert str(map_file) in str(err.value) and "lanelet 31: its left bound, way 20" in str(err.value)
    assert not (ws / "graphs").exists() and not [p for p in ws.iterdir() if p.name.startswith(".graphs")]
    result = api.build_graphs(workspace=ws, allow_missing_maps=True)
    assert result.status == "done" and result.counts["graphs"] > 0
    assert any("lanelet 31" in w and "lanes inferred from the tracks" in w for w in result.warnings)
