"""nn.LSTMCell's recurrence over packed sequences, with a hand-written backward pass.

The recurrent model's LSTM runs T steps over a few thousand participants. Left to autograd, each step
records a dozen small operations whose backward passes (a zero-padded copy per slice, a weight-gradient
product per step, a broadcast per gate) cost more than the forward pass. Here the forward pass keeps
the activations it needs, and the backward pass walks the steps in reverse with plain tensor
operations, step by step so that each step's rows are still in cache (computing the slopes for all
steps at once was measured slower: full-size temporaries do not fit in cache).

Few operations per step: tanh is written as tanh(x) = 1 - 2 sigmoid(-2x). On this CPU build sigmoid is
about twice as fast as tanh, and with g's pre-activation scaled by -2 in advance, one sigmoid covers all
four gates and the products that use g or tanh(c) become single ``addcmul`` calls.

Packed layout (as ``torch.nn.utils.rnn.PackedSequence``): participants are ranked by their number of
updates, longest first; update k of every participant that has one is row ``offsets[k] + rank`` of the
input, so the k-th block holds ranks ``0 .. sizes[k] - 1`` and ``sizes`` is non-increasing. A
participant starts from a zero state at its first update.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

# From this many packed gate values (1 MiB of float32) on, rows are gathered from gates_x and their
# gradients summed back block by block, while the block is in cache: at a default recurrent batch
# (about 16k rows x 256) a training step measured 4% (separate runs) to 10% (interleaved in one
# process) faster; below it (batch size 1, about 120 rows) one gather and one sum are cheaper than one
# per step (per step, batch size 1 measured 7% slower).
BLOCKWISE_FROM = 1 << 18


def _offsets(sizes: list[int]) -> list[int]:
    out, total = [], 0
    for n in sizes:
        out.append(total)
        total += n
    return out + [total]


def _recur(
    acts: torch.Tensor,
    weight_hh: torch.Tensor,
    sizes: list[int],
    fill: Callable[[int, int, torch.Tensor], None] | None = None,
) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    """The forward recurrence: -> (last hidden state by rank (sizes[0], H), the activations the
    backward passes keep: acts, cells, u, hs).

    ``acts`` (n, 4H) holds the packed input projection with g's columns times -2 (W_ih x + b), or is
    empty and ``fill(a, b, acts[a:b])`` writes block a:b's just before its step (while in cache); it
    receives the activations."""
    hidden = weight_hh.shape[1]
    g_cols = slice(2 * hidden, 3 * hidden)
    off = _offsets(sizes)
    w = weight_hh.clone()
    w[g_cols] *= -2
    w = w.t()
    cells = acts.new_empty(len(acts), hidden)  # (n, H) c after each update
    u = torch.empty_like(cells)  # (n, H) sigmoid(-2c): tanh(c) = 1 - 2u
    hs = torch.empty_like(cells)  # (n, H) h after each update
    last = acts.new_empty(sizes[0] if sizes else 0, hidden)
    for k, n in enumerate(sizes):
        a, b = off[k], off[k + 1]
        act, c, uk = acts[a:b], cells[a:b], u[a:b]
        if fill is not None:
            fill(a, b, act)
        if k:
            act.addmm_(hs[off[k - 1] : off[k - 1] + n], w)
        act.sigmoid_()
        i, f, s_g, o = act.chunk(4, dim=1)
        torch.addcmul(i, i, s_g, value=-2, out=c)  # i tanh(g) = i (1 - 2 s_g)
        if k:
            c.addcmul_(f, cells[off[k - 1] : off[k - 1] + n])
        torch.mul(c, -2, out=uk).sigmoid_()
        torch.addcmul(o, o, uk, value=-2, out=hs[a:b])  # o tanh(c)
        keep = sizes[k + 1] if k + 1 < len(sizes) else 0
        if keep < n:
            last[keep:n] = hs[a + keep : b]  # participants whose last update this is
    return last, (acts, cells, u, hs)


def _gate_gradients(
    d: torch.Tensor,
    act: torch.Tensor,
    uk: torch.Tensor,
    dhk: torch.Tensor,
    dck: torch.Tensor,
    c_prev: torch.Tensor | None,
    zero: torch.Tensor,
) -> None:
    """One update's backward through the gates, in place: ``d`` (n, 4H) <- dL/d(gates_x + h W^T) from
    dL/dh ``dhk`` and dL/dc ``dck`` (n, H); ``dck`` <- dL/dc of the previous update (``c_prev``: its
    cells, None at a first update)."""
    i, f, s_g, o = act.chunk(4, dim=1)
    di, df, dg, do = d.chunk(4, dim=1)
    torch.addcmul(dhk, dhk, uk, value=-2, out=do)  # dL/do = dh tanh(c) = dh (1 - 2u)
    # dL/dc += dh o tanh'(c), tanh'(c) = 4 u (1 - u)
    dck.addcmul_(dhk, torch.addcmul(uk, uk, uk, value=-1).mul_(o), value=4)
    torch.addcmul(dck, dck, s_g, value=-2, out=di)  # dc tanh(g)
    torch.addcmul(zero, dck, i, value=4, out=dg)  # dc i, times the 4 of tanh' = 4 s_g (1 - s_g)
    if c_prev is not None:
        torch.mul(dck, c_prev, out=df)
    else:
        df.zero_()
    dck.mul_(f)  # -> dL/dc of the previous update
    d.mul_(torch.addcmul(act, act, act, value=-1))  # through the sigmoids: s (1 - s)


class PackedLSTM(torch.autograd.Function):
    """(gates_x (u, 4H), weight_hh (4H, H), sizes, take) -> each participant's last hidden state
    (sizes[0], H).

    ``gates_x`` is the input projection with both biases, W_ih x + b_ih + b_hh; ``take`` (n,) picks its
    rows into the packed layout (None: ``gates_x`` already is in it, u = n). Gathering here saves a copy
    of the packed rows, and the backward pass sums their gradients back into gates_x's rows.
    ``weight_hh`` is nn.LSTMCell's (gate order i, f, g, o). Row r of the result is the participant of
    rank r.
    """

    @staticmethod
    def forward(
        ctx, gates_x: torch.Tensor, weight_hh: torch.Tensor, sizes: list[int], take: torch.Tensor | None
    ) -> torch.Tensor:
        hidden = weight_hh.shape[1]
        g_cols = slice(2 * hidden, 3 * hidden)
        # acts: (n, 4H) sigmoid(i), sigmoid(f), s_g = sigmoid(-2 g_pre), sigmoid(o); tanh(g_pre) = 1 - 2 s_g
        scaled = gates_x.clone(memory_format=torch.contiguous_format)
        scaled[:, g_cols] *= -2
        blockwise = take is not None and len(take) * scaled.shape[1] >= BLOCKWISE_FROM
        if take is None:
            acts = scaled
        elif blockwise:  # gathered block by block (below): each block is in cache for its step
            acts = scaled.new_empty(len(take), scaled.shape[1])
        else:
            acts = scaled.index_select(0, take)

        def gather(start: int, end: int, act: torch.Tensor) -> None:
            assert take is not None  # blockwise
            torch.index_select(scaled, 0, take[start:end], out=act)

        last, saved = _recur(acts, weight_hh, sizes, gather if blockwise else None)
        ctx.sizes, ctx.rows, ctx.blockwise = sizes, len(gates_x), blockwise
        ctx.save_for_backward(weight_hh, *saved, take)
        return last

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_last: torch.Tensor):
        weight_hh, acts, cells, u, hs, take = ctx.saved_tensors
        sizes = ctx.sizes
        hidden = weight_hh.shape[1]
        off = _offsets(sizes)
        blockwise = ctx.blockwise
        if blockwise:  # summed into gates_x's rows block by block, while each block is in cache
            d_gates = acts.new_zeros(ctx.rows, acts.shape[1])
            d_block = acts.new_empty(sizes[0] if sizes else 0, acts.shape[1])
        else:
            d_gates = torch.empty_like(acts)  # (n, 4H): the gradient of gates_x, packed layout
        dh = acts.new_zeros(sizes[0] if sizes else 0, hidden)  # dL/dh of the current update, by rank
        dc = torch.zeros_like(dh)
        grad_w = torch.zeros_like(weight_hh)
        zero = acts.new_zeros(())
        # Step by step, so that each step's rows are still in the cache; the recurrent weight's
        # gradient is accumulated per step for the same reason (measured faster than one product).
        for k in range(len(sizes) - 1, -1, -1):
            n, a, b = sizes[k], off[k], off[k + 1]
            keep = sizes[k + 1] if k + 1 < len(sizes) else 0
            if keep < n:
                dh[keep:n] = grad_last[keep:n]  # their last update: only the output's gradient
                dc[keep:n] = 0
            d = d_block[:n] if blockwise else d_gates[a:b]
            c_prev = cells[off[k - 1] : off[k - 1] + n] if k else None
            _gate_gradients(d, acts[a:b], u[a:b], dh[:n], dc[:n], c_prev, zero)
            if k:
                h_prev = hs[off[k - 1] : off[k - 1] + n]
                torch.mm(d, weight_hh, out=dh[:n])  # -> dL/dh of the previous update
                grad_w.addmm_(d.t(), h_prev)  # gates_k = gates_x_k + h_{k-1}[:n] W^T
            if blockwise:  # back from the packed layout to the rows of gates_x
                d_gates.index_add_(0, take[a:b], d)
        if take is not None and not blockwise:
            d_gates = d_gates.new_zeros(ctx.rows, d_gates.shape[1]).index_add_(0, take, d_gates)
        return d_gates, grad_w if ctx.needs_input_grad[1] else None, None, None


class TruncatedPackedLSTM(torch.autograd.Function):
    """(z (u, D), weight_ih (4H, D), bias (4H,), weight_hh (4H, H), sizes, take, window) -> each
    participant's last hidden state (sizes[0], H), as PackedLSTM of z W_ih^T + bias, with the gradient
    truncated to each participant's last ``window`` updates (module docstring).

    The input projection is inside so that its backward sums over the active rows only: per block,
    dz[take] += d W_ih and dW_ih += d^T z[take], while the block is in cache."""

    @staticmethod
    def forward(
        ctx,
        z: torch.Tensor,
        weight_ih: torch.Tensor,
        bias: torch.Tensor,
        weight_hh: torch.Tensor,
        sizes: list[int],
        take: torch.Tensor | None,
        window: int,
    ) -> torch.Tensor:
        hidden = weight_hh.shape[1]
        g_cols = slice(2 * hidden, 3 * hidden)
        w_ih, b = weight_ih.clone(), bias.clone()
        w_ih[g_cols] *= -2  # times a power of two: the same values as scaling the product
        b[g_cols] *= -2
        acts = z.new_empty(len(z) if take is None else len(take), 4 * hidden)
        w_t = w_ih.t()
        scaled = torch.addmm(b, z, w_t) if take is not None and len(take) > len(z) else None

        def fill(start: int, end: int, act: torch.Tensor) -> None:
            if scaled is not None and take is not None:  # rows repeat: each projected once, gathered
                torch.index_select(scaled, 0, take[start:end], out=act)
            else:  # block by block, in cache: no (rows, 4H) temporary, a gather 4H / D narrower
                rows = z[start:end] if take is None else z.index_select(0, take[start:end])
                torch.addmm(b, rows, w_t, out=act)

        last, saved = _recur(acts, weight_hh, sizes, fill)
        ctx.sizes, ctx.window = sizes, window
        ctx.save_for_backward(z, weight_ih, weight_hh, *saved, take)
        return last

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_last: torch.Tensor):
        z, weight_ih, weight_hh, acts, cells, u, hs, take = ctx.saved_tensors
        sizes, window = ctx.sizes, ctx.window
        hidden = weight_hh.shape[1]
        off = _offsets(sizes)
        d_block = acts.new_empty(sizes[0] if sizes else 0, acts.shape[1])
        dz = torch.zeros_like(z)
        grad_ih, grad_b, grad_hh = (
            torch.zeros_like(weight_ih),
            acts.new_zeros(acts.shape[1]),
            torch.zeros_like(weight_hh),
        )
        dh = acts.new_zeros(sizes[0] if sizes else 0, hidden)  # dL/dh of the current update, by rank
        dc = torch.zeros_like(dh)
        zero = acts.new_zeros(())

        def first_active(k: int) -> int:  # ranks below it are outside their window at update k
            return sizes[k + window] if k + window < len(sizes) else 0

        for k in range(len(sizes) - 1, -1, -1):
            n, a, lo = sizes[k], off[k], first_active(k)
            keep = sizes[k + 1] if k + 1 < len(sizes) else 0
            if keep < n:
                dh[keep:n] = grad_last[keep:n]  # their last update: only the output's gradient
                dc[keep:n] = 0
            d = d_block[lo:n]
            c_prev = cells[off[k - 1] + lo : off[k - 1] + n] if k else None
            _gate_gradients(d, acts[a + lo : a + n], u[a + lo : a + n], dh[lo:n], dc[lo:n], c_prev, zero)
            rows = take[a + lo : a + n] if take is not None else None
            z_k = z[a + lo : a + n] if rows is None else z.index_select(0, rows)
            grad_ih.addmm_(d.t(), z_k)
            grad_b += d.sum(0)
            if rows is None:
                dz[a + lo : a + n].addmm_(d, weight_ih)
            else:
                dz.index_add_(0, rows, d @ weight_ih)
            if k:
                grad_hh.addmm_(d.t(), hs[off[k - 1] + lo : off[k - 1] + n])
                prev = first_active(k - 1)  # dL/dh of the previous update, where it is in the window
                torch.mm(d[prev - lo :], weight_hh, out=dh[prev:n])
        return dz, grad_ih, grad_b, grad_hh, None, None, None


def packed_lstm(
    gates_x: torch.Tensor, weight_hh: torch.Tensor, sizes: list[int], take: torch.Tensor | None = None
) -> torch.Tensor:
    """See PackedLSTM: the last hidden state of each participant, by rank."""
    return PackedLSTM.apply(gates_x, weight_hh, list(sizes), take)


def truncated_packed_lstm(
    z: torch.Tensor, cell: torch.nn.LSTMCell, sizes: list[int], take: torch.Tensor | None, window: int
) -> torch.Tensor:
    """The last hidden state of each participant, by rank, of ``cell`` over inputs ``z`` (rows picked
    by ``take`` into the packed layout), backpropagating through each one's last ``window`` updates
    only (TruncatedPackedLSTM)."""
    bias = cell.bias_ih + cell.bias_hh
    return TruncatedPackedLSTM.apply(z, cell.weight_ih, bias, cell.weight_hh, list(sizes), take, window)
