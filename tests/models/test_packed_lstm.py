"""The packed LSTM with its hand-written backward equals nn.LSTMCell run step by step under autograd."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sgpred.models import build_model, model_config
from sgpred.models.layers import Linear
from sgpred.models.packed_lstm import packed_lstm
from sgpred.training.data import FlatGraphs, make_samples
from tests.graph_shards import shard_from_frames

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA")),
]


def _reference_lstm(gates_x, weight_hh, sizes):
    """The same recurrence written with nn.LSTMCell's equations per participant, left to autograd."""
    hidden = weight_hh.shape[1]
    rows, start = [], 0
    for n in sizes:
        rows.append(gates_x[start : start + n])
        start += n
    last = []
    for rank in range(sizes[0]):
        h = c = gates_x.new_zeros(hidden)
        for k, n in enumerate(sizes):
            if rank >= n:
                break
            i, f, g, o = (rows[k][rank] + weight_hh @ h).chunk(4)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
        last.append(h)
    return torch.stack(last)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("sizes", [[4], [5, 5, 3, 3, 1], [2, 1, 1, 1], [6, 4]])
def test_forward_and_gradients_equal_the_step_by_step_reference(device, sizes):
    torch.manual_seed(0)
    hidden = 3
    gates_x = torch.randn(sum(sizes), 4 * hidden, dtype=torch.float64, device=device, requires_grad=True)
    weight = torch.randn(4 * hidden, hidden, dtype=torch.float64, device=device, requires_grad=True)
    out = packed_lstm(gates_x, weight, sizes)
    ref = _reference_lstm(gates_x, weight, sizes)
    assert torch.allclose(out, ref, atol=1e-12)
    probe = torch.randn_like(out)
    grads = torch.autograd.grad((out * probe).sum(), (gates_x, weight))
    ref_grads = torch.autograd.grad((ref * probe).sum(), (gates_x, weight))
    for got, want in zip(grads, ref_grads, strict=True):
        assert torch.allclose(got, want, atol=1e-10)


@pytest.mark.parametrize("blockwise", [False, True])
def test_gathering_rows_equals_passing_them_gathered(monkeypatch, blockwise):
    """``take`` (rows may repeat, as frames shared by samples do) gathers inside, and its backward sums;
    at once or block by block (large batches)."""
    from sgpred.models import packed_lstm as module

    monkeypatch.setattr(module, "BLOCKWISE_FROM", 1 if blockwise else 10**9)
    torch.manual_seed(3)
    sizes = [4, 3, 3, 1]
    rows = torch.randn(5, 8, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(8, 2, dtype=torch.float64, requires_grad=True)
    take = torch.tensor([0, 1, 1, 4, 2, 0, 3, 3, 2, 4, 0])
    out = packed_lstm(rows, weight, sizes, take)
    ref = packed_lstm(rows[take], weight, sizes)
    assert torch.equal(out, ref)
    probe = torch.randn_like(out)
    grads = torch.autograd.grad((out * probe).sum(), (rows, weight))
    ref_grads = torch.autograd.grad((ref * probe).sum(), (rows, weight))
    for got, want in zip(grads, ref_grads, strict=True):
        assert torch.allclose(got, want, atol=1e-12)
    assert torch.autograd.gradcheck(lambda r, w: packed_lstm(r, w, sizes, take), (rows, weight))


def test_gradcheck():
    torch.manual_seed(1)
    gates_x = torch.randn(9, 8, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(8, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda g, w: packed_lstm(g, w, [4, 3, 2]), (gates_x, weight))


def _random_frames(seed: int, frames: int = 12, tracks: int = 7) -> list[dict]:
    """Tracks that come, go and come back (gaps), with random features and edges."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(frames):
        present = np.flatnonzero(rng.random(tracks) < 0.7)
        n = len(present)
        pairs = [(i, j) for i in range(n) for j in range(n) if i != j and rng.random() < 0.4]
        out.append(
            {
                "tracks": present.tolist(),
                "x": rng.normal(size=(n, 3)).tolist(),
                "edges": pairs,
                "edge_attr": rng.normal(size=(len(pairs), 5)).tolist(),
                "y": rng.normal(size=n).tolist(),
            }
        )
    return out


def _reference_model(model, batch):
    """The recurrent model per step with nn.LSTMCell: absent participants keep their state."""
    z = model.encoder(batch.x, batch.edge_index, batch.edge_attr)
    h = z.new_zeros(batch.num_slots, model.lstm.hidden_size)
    c = torch.zeros_like(h)
    for t in range(len(batch.step_ptr) - 1):
        a, b = batch.step_ptr[t], batch.step_ptr[t + 1]
        slots = batch.slot[a:b]
        h_new, c_new = model.lstm(z[batch.take[a:b]], (h[slots], c[slots]))
        h, c = h.index_copy(0, slots, h_new), c.index_copy(0, slots, c_new)
    return model.phi(h[batch.slot[batch.step_ptr[-2] :]]).squeeze(-1)


@pytest.mark.parametrize("window", [None, 5], ids=["autograd", "fast-kernels"])
def test_the_recurrent_model_equals_an_lstm_cell_loop(window):
    flat = FlatGraphs.concat([shard_from_frames(_random_frames(3))])
    samples = make_samples(flat, seq=5)
    batch = samples.batch(torch.arange(len(samples)))  # overlapping windows share frames
    assert len(set(batch.pack_sizes)) > 1  # participants with different numbers of updates
    # some participants left before their sample's last frame: they stay out of the LSTM
    assert batch.pack_sizes[0] < batch.num_slots
    torch.manual_seed(2)
    model = build_model(model_config("recurrent", 3, 5)).double()
    model.backprop_window = window  # 5: all of a sample's scenes (the fast protocol's default)
    for module in model.modules():
        if isinstance(module, Linear):
            module.fast_backward = window is not None
    batch.x, batch.edge_attr = batch.x.double(), batch.edge_attr.double()
    out, ref = model(batch), _reference_model(model, batch)
    assert torch.allclose(out, ref, atol=1e-10)
    grads = torch.autograd.grad(out.square().sum(), list(model.parameters()))
    ref_grads = torch.autograd.grad(ref.square().sum(), list(model.parameters()))
    for got, want in zip(grads, ref_grads, strict=True):
        assert torch.allclose(got, want, atol=1e-9)


def _reference_truncated(z, cell, sizes, take, window):
    """nn.LSTMCell per participant, its state detached before its last ``window`` updates."""
    gates_x = torch.nn.functional.linear(z, cell.weight_ih, cell.bias_ih + cell.bias_hh)
    rows = gates_x if take is None else gates_x[take]
    off = [sum(sizes[:k]) for k in range(len(sizes))]
    last = []
    for rank in range(sizes[0]):
        length = sum(1 for n in sizes if rank < n)
        h = c = z.new_zeros(cell.hidden_size)
        for k in range(length):
            if k == length - window:
                h, c = h.detach(), c.detach()
            i, f, g, o = (rows[off[k] + rank] + cell.weight_hh @ h).chunk(4)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
        last.append(h)
    return torch.stack(last)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("window", [1, 2, 3, 10], ids=lambda w: f"window{w}")
@pytest.mark.parametrize(
    "sizes, take",
    [
        ([5, 5, 3, 3, 1], None),
        ([2, 1, 1, 1], None),
        ([4, 3, 3, 1], [0, 1, 1, 4, 2, 0, 3, 3, 2, 4, 0]),  # rows repeat, as frames shared by samples do
        ([4, 3, 3, 1], [11, 2, 7, 0, 5, 9, 1, 4, 10, 3, 6]),  # fewer packed rows than rows: per block
    ],
    ids=["packed", "one-long", "gathered-repeats", "gathered-per-block"],
)
def test_truncated_gradient_equals_a_reference_detached_before_the_window(device, window, sizes, take):
    from sgpred.models.packed_lstm import truncated_packed_lstm

    torch.manual_seed(4)
    cell = torch.nn.LSTMCell(3, 2).double().to(device)
    take_t = None if take is None else torch.tensor(take, device=device)
    z = torch.randn(
        sum(sizes) if take is None else max(take) + 1,
        3,
        dtype=torch.float64,
        device=device,
        requires_grad=True,
    )
    out = truncated_packed_lstm(z, cell, sizes, take_t, window)
    full = packed_lstm(
        torch.nn.functional.linear(z, cell.weight_ih, cell.bias_ih + cell.bias_hh),
        cell.weight_hh,
        sizes,
        take_t,
    )
    assert torch.equal(out, full)  # the forward pass is not truncated
    ref = _reference_truncated(z, cell, sizes, take_t, window)
    params = (z, *cell.parameters())
    probe = torch.randn_like(out)
    grads = torch.autograd.grad((out * probe).sum(), params)
    ref_grads = torch.autograd.grad((ref * probe).sum(), params)
    for got, want in zip(grads, ref_grads, strict=True):
        assert torch.allclose(got, want, atol=1e-10)
    if window >= len(sizes):  # the whole history: the full gradient
        full_grads = torch.autograd.grad((full * probe).sum(), params)
        for got, want in zip(grads, full_grads, strict=True):
            assert torch.allclose(got, want, atol=1e-12)
    elif window == 1:  # truncated: the inputs' gradient is not the full one
        assert not torch.equal(grads[0], torch.autograd.grad((full * probe).sum(), params)[0])
