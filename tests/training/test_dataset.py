"""``SplitDataset``: a split of a graphs folder as a map-style torch Dataset with a collate per model kind
(single frames, recurrent sequences), holding exactly the samples and tensors sgpred's training uses."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from sgpred.errors import OptionError
from sgpred.scene.reader import open_graphs
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training.config import build_config
from sgpred.training.dataset import SplitDataset
from sgpred.training.loop import prepare, samples_for


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("dataset") / "graphs", scenes=5, frames=30, seed=4)


def _train_samples(graphs: Path, split: str, **options):
    """The samples ``sgpred train`` makes with these options (its own code)."""
    cfg = build_config(None, **options)
    folder, splits, resolved, _ = prepare(cfg, graphs)
    return samples_for(folder, splits[split], cfg, resolved["target_resolved"], split), splits


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_single_frames_are_train_s_samples_and_batch_as_its_batches(graphs, split):
    samples, splits = _train_samples(graphs, split, seed=3)
    dataset = SplitDataset(graphs, split, seed=3)
    assert len(dataset) == len(samples) and dataset.seq_len == 1 and dataset.scenes == splits[split]
    loader = DataLoader(dataset, batch_size=8, shuffle=False, collate_fn=dataset.collate)
    batch = next(iter(loader))
    ours = samples.batch(torch.arange(min(8, len(samples))))  # what the Single Step model consumes
    assert batch.num_graphs == ours.num_graphs
    assert torch.equal(batch.x, ours.x) and torch.equal(batch.edge_index, ours.edge_index)
    assert torch.equal(batch.edge_attr, ours.edge_attr) and torch.equal(batch.y, ours.y)
    assert torch.equal(batch.target, ours.target) and set(batch.scene) <= set(splits[split])
    total = sum(int(b.target.sum()) for b in loader)
    assert total == int(sum(samples.batch(torch.tensor([i])).target.sum() for i in range(len(samples))))


def test_an_item_is_the_shard_s_graph_with_the_target_nodes(graphs):
    from torch_geometric.utils import to_networkx

    dataset = SplitDataset(graphs, "train")
    data = dataset[5]
    shard = open_graphs(graphs).shard(data.scene)
    g = int((shard.frame == data.frame).nonzero())
    same = shard.graph(g)
    for name in ("x", "y", "y_mask", "speed", "heading", "pos", "agent_type", "is_ego"):
        assert torch.equal(getattr(data, name), getattr(same, name)), name
    assert data.track_id == same.track_id and torch.equal(data.target, same.y_mask)  # target all: labelled
    assert sorted(data.edge_type.tolist()) == sorted(same.edge_type.tolist())
    graph = to_networkx(data, node_attrs=["speed"])
    assert [graph.nodes[n]["speed"] for n in graph.nodes] == pytest.approx(data.speed.tolist())


def test_recurrent_sequences_are_seq_consecutive_frames_of_one_scene(graphs):
    samples, _ = _train_samples(graphs, "train", model="recurrent", seq=3, stride=2)
    dataset = SplitDataset(graphs, "train", model="recurrent", seq=3, stride=2)
    assert len(dataset) == len(samples) and dataset.seq_len == 3
    steps = dataset[0]
    assert len(steps) == 3 and len({d.scene for d in steps}) == 1
    assert [d.frame - steps[-1].frame for d in steps] == [-4, -2, 0]
    loader = DataLoader(dataset, batch_size=4, shuffle=True, collate_fn=dataset.collate)
    batch = next(iter(loader))
    assert len(batch) == 3 and all(b.num_graphs == 4 for b in batch)
    ours = samples.batch(torch.arange(4))  # the recurrent model's batch: targets of the last step
    first = dataset.collate([dataset[i] for i in range(4)])
    assert torch.equal(first[-1].y[first[-1].target], ours.y[ours.target])
    # a participant is (sample, track) at every step: the last step's tracks were seen before
    last = set(zip(first[-1].batch.tolist(), first[-1].track.tolist(), strict=True))
    earlier = set(zip(first[0].batch.tolist(), first[0].track.tolist(), strict=True))
    assert last & earlier


def test_a_run_s_own_split_and_options(graphs, tmp_path):
    from sgpred import api
    from sgpred.training.predict import load_run_split, predict_run

    run = api.train(graphs=graphs, runs=tmp_path, model="recurrent", seq=2, every=2, epochs=1, threads=1)
    dataset = SplitDataset.of_run(run.output, "test")
    assert dataset.scenes == load_run_split(run.output)["test"] and dataset.seq_len == 2
    predicted = predict_run(run.output)
    assert sum(int(dataset[i][-1].target.sum()) for i in range(len(dataset))) == len(predicted)


def test_bad_options_are_refused_as_train_refuses_them(graphs):
    with pytest.raises(OptionError) as err:
        SplitDataset(graphs, "train", seq=0, model="recurrent")
    assert err.value.key == "seq"
    with pytest.raises(OptionError) as err:
        SplitDataset(graphs, "validation")
    assert err.value.key == "split"
    assert repr(SplitDataset(graphs, "val")).startswith("SplitDataset(split='val', samples=")
