"""nn.LSTMCell's recurrence over packed sequences, with a hand-written backward pass.

The recurrent model's LSTM runs T steps over a few thousand participants. Left to autograd, each step
records a dozen small operations whose backward passes (a zero-padded copy per slice, a weight-gradient
product per step, a broadcast per gate) cost more than the forward pass. Here the forward pass keeps
the activations it needs, the backward pass walks the steps in reverse with plain tensor operations,
and the gradient of the recurrent weight is one product over all steps at the end.

Packed layout (as ``torch.nn.utils.rnn.PackedSequence``): participants are ranked by their number of
updates, longest first; update k of every participant that has one is row ``offsets[k] + rank`` of the
input, so the k-th block holds ranks ``0 .. sizes[k] - 1`` and ``sizes`` is non-increasing. A
participant starts from a zero state at its first update.
"""

from __future__ import annotations

import torch


def _offsets(sizes: list[int]) -> list[int]:
    out, total = [], 0
    for n in sizes:
        out.append(total)
        total += n
    return out + [total]


def _tanh_(t: torch.Tensor) -> torch.Tensor:
    """In place: tanh(x) = 2 sigmoid(2x) - 1; on this CPU build sigmoid is about twice as fast as tanh."""
    return t.mul_(2).sigmoid_().mul_(2).sub_(1)


def _gate_activations(gates: torch.Tensor, hidden: int) -> None:
    """In place: sigmoid on the i, f and o columns, tanh on g (nn.LSTMCell's order i, f, g, o).

    One sigmoid over the whole contiguous block, with g's columns scaled so that 2 sigmoid(2x) - 1 = tanh.
    """
    g = gates[:, 2 * hidden : 3 * hidden]
    g.mul_(2)
    gates.sigmoid_()
    g.mul_(2).sub_(1)


class PackedLSTM(torch.autograd.Function):
    """(gates_x (n, 4H), weight_hh (4H, H), sizes) -> each participant's last hidden state (sizes[0], H).

    ``gates_x`` is the input projection with both biases, W_ih x + b_ih + b_hh, in the packed layout;
    ``weight_hh`` is nn.LSTMCell's. Row r of the result is the participant of rank r.
    """

    @staticmethod
    def forward(ctx, gates_x: torch.Tensor, weight_hh: torch.Tensor, sizes: list[int]) -> torch.Tensor:
        hidden = weight_hh.shape[1]
        off = _offsets(sizes)
        acts = torch.empty_like(gates_x)  # (n, 4H) i, f, g, o after their activations
        cells = gates_x.new_empty(len(gates_x), hidden)  # (n, H) c after each update
        tanh_c = torch.empty_like(cells)
        hs = torch.empty_like(cells)  # (n, H) h after each update
        last = gates_x.new_empty(sizes[0] if sizes else 0, hidden)
        w = weight_hh.t()
        for k, n in enumerate(sizes):
            a, b = off[k], off[k + 1]
            act, c = acts[a:b], cells[a:b]
            if k == 0:
                act.copy_(gates_x[a:b])
            else:
                torch.addmm(gates_x[a:b], hs[off[k - 1] : off[k - 1] + n], w, out=act)
            _gate_activations(act, hidden)
            i, f, g, o = act.chunk(4, dim=1)
            torch.mul(i, g, out=c)
            if k:
                c.addcmul_(f, cells[off[k - 1] : off[k - 1] + n])
            _tanh_(tanh_c[a:b].copy_(c))
            torch.mul(o, tanh_c[a:b], out=hs[a:b])
            keep = sizes[k + 1] if k + 1 < len(sizes) else 0
            last[keep:n] = hs[a + keep : b]  # participants whose last update this is
        ctx.sizes = sizes
        ctx.save_for_backward(weight_hh, acts, cells, tanh_c, hs)
        return last

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_last: torch.Tensor):
        weight_hh, acts, cells, tanh_c, hs = ctx.saved_tensors
        sizes = ctx.sizes
        hidden = weight_hh.shape[1]
        off = _offsets(sizes)
        d_gates = torch.empty_like(acts)  # (n, 4H): the gradient of gates_x, in the packed layout
        dh = acts.new_zeros(sizes[0] if sizes else 0, hidden)  # dL/dh of the current update, by rank
        dc = torch.zeros_like(dh)
        one = acts.new_ones(())
        for k in range(len(sizes) - 1, -1, -1):
            n, a, b = sizes[k], off[k], off[k + 1]
            keep = sizes[k + 1] if k + 1 < len(sizes) else 0
            dh[keep:n] = grad_last[keep:n]  # their last update: only the output's gradient
            dc[keep:n] = 0
            act, tc, d = acts[a:b], tanh_c[a:b], d_gates[a:b]
            i, f, g, o = act.chunk(4, dim=1)
            di, df, dg, do = d.chunk(4, dim=1)
            dhk, dck = dh[:n], dc[:n]
            torch.mul(dhk, tc, out=do)  # dL/do
            dck.addcmul_(dhk, torch.addcmul(o, o * tc, tc, value=-1))  # += dL/dh o tanh'(c)
            torch.mul(dck, g, out=di)
            torch.mul(dck, i, out=dg)
            if k:
                torch.mul(dck, cells[off[k - 1] : off[k - 1] + n], out=df)
            else:
                df.zero_()
            dck.mul_(f)  # -> dL/dc of the previous update
            # through the activations: sigmoid' = s (1 - s) (all four blocks at once), tanh' = 1 - t^2
            slope = torch.addcmul(act, act, act, value=-1)
            torch.addcmul(one, g, g, value=-1, out=slope[:, 2 * hidden : 3 * hidden])
            d.mul_(slope)
            if k:
                torch.mm(d, weight_hh, out=dhk)  # -> dL/dh of the previous update
        grad_w = None
        if ctx.needs_input_grad[1] and len(sizes) > 1:
            # gates_k = gates_x_k + h_{k-1}[:n_k] W^T for k >= 1: dW = sum_k d_gates_k^T h_{k-1}[:n_k]
            prev = torch.cat([hs[off[k - 1] : off[k - 1] + sizes[k]] for k in range(1, len(sizes))])
            grad_w = d_gates[off[1] :].t() @ prev
        elif ctx.needs_input_grad[1]:
            grad_w = torch.zeros_like(weight_hh)
        return d_gates, grad_w, None


def packed_lstm(gates_x: torch.Tensor, weight_hh: torch.Tensor, sizes: list[int]) -> torch.Tensor:
    """See PackedLSTM: the last hidden state of each participant, by rank."""
    return PackedLSTM.apply(gates_x, weight_hh, list(sizes))
