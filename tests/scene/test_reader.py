"""The graphs reader as a user meets it: ``shard.graph(g)`` as a torch_geometric ``Data`` with what a
user needs beside the model's tensors (to_networkx with speeds), and short reprs of folders and shards."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from sgpred.scene.reader import open_graphs
from sgpred.scene.relation_types import BUILTIN_FEATURES, BUILTIN_NAMES
from sgpred.synth.graphs import make_shard, write_graphs_folder
from tests.graph_shards import with_int_edges


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    shards = [with_int_edges(make_shard(f"scene{k}", 40, seed=k, lat_edges=0.8)) for k in range(2)]
    return write_graphs_folder(tmp_path_factory.mktemp("reader") / "graphs", shards)


def _busy_graph(shard) -> int:
    """A graph of ``shard`` with edges of every type (the synthetic road has some)."""
    for g in range(shard.num_graphs):
        kinds = set(shard.edge_types(shard.edge_slice(g)).tolist())
        if kinds == {0, 1, 2}:
            return g
    raise AssertionError("no graph with lon, lat and int edges")


def test_a_graph_carries_speed_heading_ids_and_an_integer_edge_type(folder):
    shard = open_graphs(folder).shard("scene1")
    g = _busy_graph(shard)
    data = shard.graph(g)
    ns, es = shard.node_slice(g), shard.edge_slice(g)
    assert torch.equal(data.speed, shard.speed[ns]) and torch.equal(data.heading, shard.heading[ns])
    assert data.scene == "scene1" and data.dataset == "synth" and data.frame == int(shard.frame[g])
    assert data.track_id == [shard.track_ids[t] for t in shard.track[ns].tolist()]
    onehot = shard.edge_attr[es][:, [BUILTIN_FEATURES.index(t) for t in BUILTIN_NAMES]]
    assert data.edge_type.dtype == torch.int64 and torch.equal(data.edge_type, onehot.argmax(1))
    assert onehot[torch.arange(len(onehot)), data.edge_type].eq(1).all()  # the set column, per edge
    # the model's tensors are the shard's, unchanged
    assert torch.equal(data.x, shard.x[ns]) and torch.equal(data.edge_index, shard.edge_index[:, es])
    assert torch.equal(data.edge_attr, shard.edge_attr[es]) and torch.equal(data.y, shard.y[ns])


def test_to_networkx_takes_the_speed_and_the_edge_type(folder):
    from torch_geometric.utils import to_networkx

    shard = open_graphs(folder).shard("scene1")
    g = _busy_graph(shard)
    data = shard.graph(g)
    graph = to_networkx(data, node_attrs=["speed", "heading"], edge_attrs=["edge_type"])
    assert graph.number_of_nodes() == data.num_nodes
    assert [graph.nodes[n]["speed"] for n in graph.nodes] == pytest.approx(data.speed.tolist())
    assert {d["edge_type"] for _, _, d in graph.edges(data=True)} == {0, 1, 2}


def test_graphs_batch_with_a_plain_pyg_loader(folder):
    from torch_geometric.loader import DataLoader

    shard = open_graphs(folder).shard("scene0")
    batch = next(iter(DataLoader([shard.graph(g) for g in range(4)], batch_size=4)))
    assert batch.num_graphs == 4 and batch.scene == ["scene0"] * 4
    assert batch.frame.tolist() == shard.frame[:4].tolist() and len(batch.speed) == batch.num_nodes


def test_folder_and_shard_reprs_are_short(folder):
    graphs = open_graphs(folder)
    shard = graphs.shard("scene0")
    index = graphs.index
    assert repr(graphs) == (
        f"GraphsFolder(scenes=2, graphs={len(index)}, nodes={int(index['nodes'].sum())}, "
        f"edges={int(index['edges'].sum())}, path={str(folder)!r})"
    )
    assert repr(shard) == (
        f"GraphShard(dataset='synth', scene='scene0', graphs=40, nodes={int(shard.node_ptr[-1])}, "
        f"edges={int(shard.edge_ptr[-1])}, path={str(folder / 'shards' / 'scene0.pt')!r})"
    )
    assert "tensor" not in repr(graphs) + repr(shard) and str(shard) == repr(shard)
    assert "path" not in repr(make_shard("fresh", 5))  # made in memory: no file
