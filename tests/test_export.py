"""sgpred.export: one typed networkx edge per relation (two types between one pair give two edges), GraphML
and node-link JSON that networkx reads back, ranges as a disjoint union, and errors by key or folder."""

from __future__ import annotations

import json

import networkx as nx
import pytest
import torch

from sgpred import api
from sgpred.errors import DataError, OptionError
from sgpred.export import graph_to_networkx
from sgpred.synth.graphs import write_graphs_folder
from tests.graph_shards import shard_from_frames


def _frame(frame: int) -> dict:
    """Three participants; 0 hears 1 by lat and by int (two relation types, one pair), 1 hears 2 by lon."""
    return {
        "frame": frame,
        "tracks": [0, 1, 2],
        "x": [[1.0, 10.0], [0.0, 12.5], [0.0, 0.0]],
        "edges": [(0, 1), (0, 1), (1, 2)],
        "edge_attr": [[0, 1, 0, 0.8, -4.5], [0, 0, 1, 0.5, 12.25], [1, 0, 0, 1.0, 20.0]],
        "y": [0.5, -1.0, 0.0],
        "y_mask": [True, True, False],
        "is_ego": [True, False, False],
    }


@pytest.fixture
def shard():
    s = shard_from_frames([_frame(7), _frame(8)], scene="toy")
    s.pos = torch.tensor([[1.0, 2.0], [3.5, 4.0], [5.0, 6.0]] * 2)
    s.speed = torch.tensor([10.0, 12.5, 0.0] * 2)
    return s


@pytest.fixture
def graphs_dir(tmp_path, shard):
    return write_graphs_folder(tmp_path / "graphs", [shard])


def test_two_relation_types_between_one_pair_are_two_edges(shard):
    graph = graph_to_networkx(shard, 0)
    assert isinstance(graph, nx.MultiDiGraph)
    assert sorted(graph.nodes) == ["t0", "t1", "t2"]
    assert graph.number_of_edges("t0", "t1") == 2 and graph.number_of_edges("t1", "t0") == 0
    assert graph.edges["t0", "t1", "lat"] == {
        "type": "lat",
        "distance": -4.5,
        "probability": pytest.approx(0.8),
    }
    assert graph.edges["t0", "t1", "int"]["distance"] == 12.25
    assert graph.edges["t1", "t2", "lon"]["type"] == "lon"
    node = graph.nodes["t0"]
    assert node["track_id"] == "t0" and node["frame"] == 7 and node["agent_type"] == "car"
    assert node["is_ego"] is True and (node["pos_x"], node["pos_y"]) == (1.0, 2.0)
    assert (node["feat_f0"], node["feat_f1"], node["speed"]) == (1.0, 10.0, 10.0)
    assert node["label"] == 0.5 and node["labelled"] is True
    assert graph.nodes["t2"]["labelled"] is False
    assert graph.graph["scene"] == "toy" and graph.graph["first_frame"] == 7


def test_graphml_round_trip(graphs_dir, tmp_path):
    res = api.export("toy", 7, workspace=tmp_path / "ws", graphs=graphs_dir)
    assert res.output == tmp_path / "ws" / "exports" / "toy_7.graphml" and res.info["format"] == "graphml"
    assert res.counts == {"graphs": 1, "nodes": 3, "edges": 3, "edges_lon": 1, "edges_lat": 1, "edges_int": 1}
    back = nx.read_graphml(res.output)
    assert isinstance(back, nx.MultiDiGraph)
    assert sorted(back.edges(keys=True)) == [("t0", "t1", "int"), ("t0", "t1", "lat"), ("t1", "t2", "lon")]
    assert back.edges["t0", "t1", "int"] == {"type": "int", "distance": 12.25, "probability": 0.5}
    assert back.nodes["t1"]["pos_x"] == 3.5 and back.nodes["t0"]["is_ego"] is True
    assert back.graph["scene"] == "toy" and back.graph["dataset"] == "synth"
    assert not [p for p in res.output.parent.iterdir() if p.name.startswith(".")]  # no temporary left


def test_json_and_a_range(graphs_dir, tmp_path):
    res = api.export(
        "toy", frames="7:8", graphs=graphs_dir, workspace=tmp_path / "ws", out=tmp_path / "g.json"
    )
    assert res.info["format"] == "json" and res.counts["graphs"] == 2 and res.counts["edges"] == 6
    back = nx.node_link_graph(json.loads(res.output.read_text()), edges="edges")
    assert back.is_multigraph() and back.is_directed()
    assert back.number_of_edges("8/t0", "8/t1") == 2 and back.nodes["8/t0"]["frame"] == 8
    assert {n for n, d in back.nodes(data=True) if d["frame"] == 7} == {"7/t0", "7/t1", "7/t2"}


def test_stdout_and_errors(graphs_dir, tmp_path):
    ws = tmp_path / "ws"
    res = api.export("toy", 8, workspace=ws, graphs=graphs_dir, out="-", format="json")
    assert res.info["stdout"] and json.loads(res.info["text"])["graph"]["first_frame"] == 8
    assert not (ws / "exports").exists()
    for kwargs, key in [
        ({"format": "xml"}, "format"),
        ({"out": tmp_path / "g.txt"}, "format"),
        ({"frames": "8:7"}, "frames"),
    ]:
        with pytest.raises(OptionError) as err:
            api.export("toy", 7, workspace=ws, graphs=graphs_dir, **kwargs)
        assert err.value.key == key
    with pytest.raises(DataError) as err:
        api.export("toy", 99, workspace=ws, graphs=graphs_dir)
    assert err.value.path == str(graphs_dir) and "frames 7..8" in str(err.value)
    (tmp_path / "afile").write_text("")
    with pytest.raises(DataError, match="is a file, not a folder"):
        api.export("toy", 7, workspace=ws, graphs=graphs_dir, out=tmp_path / "afile" / "g.graphml")
