"""Distinct frames are convolved once per batch: the same predictions and gradients as per sample."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from sgpred.models import build_model, model_config
from sgpred.synth.graphs import make_shard
from sgpred.training import slots
from sgpred.training.data import FlatGraphs, make_samples


@pytest.fixture(scope="module")
def samples():
    shards = [make_shard(f"s{k}", 50, seed=k, spawn_every=6) for k in range(2)]
    return make_samples(FlatGraphs.concat(shards), seq=5, stride=2)


def _model(samples, conv="nnconv"):
    torch.manual_seed(0)
    flat = samples.flat
    model = build_model(model_config("recurrent", flat.x.shape[1], flat.edge_attr.shape[1], conv=conv))
    model.encoder.fit_normalization(flat.x, flat.edge_attr)
    return model


def _reference(model, flat, row: torch.Tensor) -> torch.Tensor:
    """One sample from the definition, frame by frame: the convolution on that frame's graph alone,
    nn.LSTMCell per track (zero state when it first appears, kept while absent), phi on the last frame."""
    zero = torch.zeros(1, model.config.hidden)
    h: dict[int, torch.Tensor] = {}
    c: dict[int, torch.Tensor] = {}
    for gid in row.tolist():
        a, b = int(flat.node_ptr[gid]), int(flat.node_ptr[gid + 1])
        ea, eb = int(flat.edge_ptr[gid]), int(flat.edge_ptr[gid + 1])
        z = model.encoder(flat.x[a:b], flat.edge_index[:, ea:eb], flat.edge_attr[ea:eb])
        tracks = flat.track[a:b].tolist()
        hs = torch.cat([h.get(t, zero) for t in tracks])
        cs = torch.cat([c.get(t, zero) for t in tracks])
        hn, cn = model.lstm(z, (hs, cs))
        for k, t in enumerate(tracks):
            h[t], c[t] = hn[k : k + 1], cn[k : k + 1]
    return model.phi(hn).squeeze(-1)


def _grads(model, pred: torch.Tensor, weight: torch.Tensor) -> list[torch.Tensor]:
    model.zero_grad(set_to_none=True)
    (pred * weight).sum().backward()
    return [p.grad.clone() for p in model.parameters()]


@pytest.fixture(params=["sorting", "tables"])
def numbering(request, monkeypatch):
    """Both ways a batch numbers its participants and their updates (sgpred.training.slots.SORT_BELOW)."""
    monkeypatch.setattr(slots, "SORT_BELOW", 1 << 30 if request.param == "sorting" else 0)
    return request.param


@pytest.mark.parametrize("conv", ["nnconv", "gatv2"])
def test_dedup_batch_equals_per_sample_definition(samples, conv, numbering):
    # overlapping samples of one scene, a sample of the other, and a repeated row
    second = int((samples.flat.graph_scene[samples.seq[:, -1]] == 1).nonzero()[0])
    rows = torch.tensor([3, 4, 5, 6, 7, second, second + 1, 4])
    model = _model(samples, conv)
    batch = samples.batch(rows)
    distinct = torch.unique(samples.seq[rows])
    assert batch.x.shape[0] == int(
        (samples.flat.node_ptr[distinct + 1] - samples.flat.node_ptr[distinct]).sum()
    )
    assert len(distinct) < rows.numel() * samples.seq_len  # frames really are shared
    pred = model(batch)
    ref = torch.cat([_reference(model, samples.flat, samples.seq[r]) for r in rows])
    assert pred.shape == ref.shape
    torch.testing.assert_close(pred, ref, rtol=1e-5, atol=1e-5)
    weight = torch.linspace(-1.0, 2.0, len(pred))
    for g_batch, g_ref in zip(_grads(model, pred, weight), _grads(model, ref, weight), strict=True):
        torch.testing.assert_close(g_batch, g_ref, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("span", [8, 0])  # 0: every sample's track range counts as too wide
def test_both_numberings_give_identical_batches(samples, monkeypatch, span):
    monkeypatch.setattr(slots, "DENSE_TRACK_SPAN", span)
    gen = torch.Generator().manual_seed(5)
    for size in (1, 3, 17, len(samples)):
        rows = torch.randperm(len(samples), generator=gen)[:size]
        monkeypatch.setattr(slots, "SORT_BELOW", 1 << 30)
        a = samples.batch(rows)
        monkeypatch.setattr(slots, "SORT_BELOW", 0)
        b = samples.batch(rows)
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            assert torch.equal(va, vb) if isinstance(va, torch.Tensor) else va == vb, (size, f.name)


def test_participants_are_numbered_in_sample_then_track_order(numbering):
    sample = torch.tensor([0, 0, 1, 1, 0, 2, 1, 0])
    track = torch.tensor([7, 5, 5, 9, 7, 3, 5, 6])
    ids, count = slots.participants(sample, track, 3, 10)
    # pairs in order: (0,5) (0,6) (0,7) (1,5) (1,9) (2,3)
    assert count == 6 and ids.tolist() == [2, 0, 3, 4, 2, 5, 3, 1]


def test_batch_labels_and_nodes_follow_the_samples(samples):
    rows = torch.tensor([10, 11, 12])
    batch = samples.batch(rows)
    flat = samples.flat
    last = torch.cat(
        [
            torch.arange(int(flat.node_ptr[g]), int(flat.node_ptr[g + 1]))
            for g in samples.seq[rows, -1].tolist()
        ]
    )
    assert torch.equal(batch.last_nodes, last)
    assert torch.equal(batch.y, flat.y[last])
    # each position's convolution row is a node of the same flat node
    assert torch.equal(batch.x[batch.take], flat.x[batch.node])


def test_loading_sorts_each_graphs_edges_by_their_first_node():
    """Edges come out sorted by (graph, i), each with its own attributes (the convolution's fast path)."""
    from tests.graph_shards import shard_from_frames

    x = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
    frames = [
        {
            "tracks": [0, 1, 2],
            "x": x,
            "edges": [[2, 0], [0, 1], [1, 2], [0, 2]],
            "edge_attr": [[1.0], [2.0], [3.0], [4.0]],
        },
        {"tracks": [0, 1], "x": x[:2], "edges": [[1, 0], [0, 1]], "edge_attr": [[5.0], [6.0]]},
    ]
    flat = FlatGraphs.concat([shard_from_frames(frames)])
    assert flat.edge_ptr.tolist() == [0, 4, 6]
    assert flat.edge_index.t().tolist() == [[0, 1], [0, 2], [1, 2], [2, 0], [0, 1], [1, 0]]
    assert flat.edge_attr.squeeze(1).tolist() == [2.0, 4.0, 3.0, 1.0, 6.0, 5.0]


def _with_roles(shard, roles_of_track: dict[int, int]):
    """``shard`` with a target_role per node from its track (the rest 0)."""
    roles = torch.tensor([roles_of_track.get(int(t), 0) for t in shard.track], dtype=torch.int8)
    return dataclasses.replace(shard, target_role=roles)


@pytest.mark.parametrize("target, roles", [("focal", (2,)), ("scored", (1, 2)), ("all", (0, 1, 2))])
def test_focal_and_scored_targets_select_by_role(target, roles):
    from sgpred.training.data import resolve_target

    with_roles = _with_roles(make_shard("av", 40, seed=3), {0: 2, 1: 1})
    plain = make_shard("inter", 40, seed=4)  # no target_role: all zeros
    flat = FlatGraphs.concat([with_roles, plain])
    assert (
        flat.target_role.dtype == torch.int8
        and int((flat.target_role[with_roles.x.shape[0] :] != 0).sum()) == 0
    )
    s = make_samples(flat, target=resolve_target(target, ["argoverse2"]))
    want = flat.y_mask & torch.isin(flat.target_role, torch.tensor(roles, dtype=torch.int8))
    assert torch.equal(s.target_mask, want) and bool(want.any())
    frames_with_target = torch.unique(torch.repeat_interleave(
        torch.arange(flat.num_graphs), flat.node_ptr[1:] - flat.node_ptr[:-1])[want])  # fmt: skip
    assert torch.equal(s.seq[:, -1].sort().values, frames_with_target)


def test_auto_target_stays_all_for_argoverse2_and_focal_needs_roles():
    from sgpred.errors import DataError
    from sgpred.training.data import resolve_target

    assert (
        resolve_target("auto", ["argoverse2"]) == "all" and resolve_target("focal", ["pandaset"]) == "focal"
    )
    flat = FlatGraphs.concat([make_shard("inter", 30, seed=1)])
    with pytest.raises(DataError, match="target scored needs graphs with target roles") as info:
        make_samples(flat, target="scored")
    assert "\n" not in str(info.value) and "synth" in str(info.value)
