"""The aggregation at the heart of the paper's convolution: agg_i = mean over i's edges of x_j (x) r_e.

For node i with edges e = (i, j) (i hears j), node features x (n, F) and per-edge vectors r (m, U)::

    agg[i, f, u] = 1 / deg_i * sum_{e = (i, j)} x[j, f] * r[e, u]          -> (n, F * U), f-major

Written with tensor operations this needs the (m, F * U) outer products in memory; at a default batch
of the recurrent model (about 15k edges, F * U = 297) that is 15-25 MB, written and read again on the way
forward and back, and it cost about 9 ms of a 64 ms training step. On the CPU, edges sorted by i (as
the graphs are: build-graphs writes each graph's edges by their first node, loading re-sorts any that
are not, sgpred.training.data, and a batch concatenates graphs), two small compiled loops (numba)
accumulate per node in registers instead,
skipping zero features (the one-hot class columns are mostly zero, and x_j * 0 adds exactly nothing).
Elsewhere (CUDA, unsorted edges, numba missing) the tensor version runs; both give the same numbers up
to float rounding, and each node's sum runs in edge order, so either is deterministic.
"""

from __future__ import annotations

import functools

import torch


def _sorted(dst: torch.Tensor) -> bool:
    return len(dst) < 2 or bool((dst[1:] >= dst[:-1]).all())


@functools.cache
def _kernels():
    """The compiled forward and backward loops (over all nodes), or None where numba is missing."""
    try:
        import numba
    except ImportError:
        return None

    # One thread: numba's parallel layers were not used because its OpenMP layer shares torch's
    # OpenMP runtime and resets torch's thread count, and splitting the nodes over two Python threads
    # measured slower than one (about 1.3 ms forward and 0.8 ms backward at a default batch).
    jit = numba.njit(cache=True)

    @jit
    def forward(x, r, j, ptr, inv, out):  # out (n, F * U), zeros
        feats, width = x.shape[1], r.shape[1]
        for i in range(len(ptr) - 1):
            acc = out[i]
            for e in range(ptr[i], ptr[i + 1]):
                xj, re = x[j[e]], r[e]
                for f in range(feats):
                    xf = xj[f]
                    if xf != 0:
                        for u in range(width):
                            acc[f * width + u] += xf * re[u]
            for k in range(feats * width):
                acc[k] *= inv[i]

    @jit
    def backward(x, grad, j, ptr, inv, out):  # out (m, U), zeros: dL/dr
        feats, width = x.shape[1], out.shape[1]
        for i in range(len(ptr) - 1):
            gi = grad[i]
            for e in range(ptr[i], ptr[i + 1]):
                xj, oe = x[j[e]], out[e]
                for f in range(feats):
                    xf = xj[f]
                    if xf != 0:
                        for u in range(width):
                            oe[u] += gi[f * width + u] * xf
                for u in range(width):
                    oe[u] *= inv[i]

    return forward, backward


def _use_kernels(x: torch.Tensor, dst: torch.Tensor) -> bool:
    return x.device.type == "cpu" and _kernels() is not None and _sorted(dst)


class EdgeOuterMean(torch.autograd.Function):
    """(x (n, F), r (m, U), edge_index (2, m)) -> agg (n, F * U), as the module docstring defines it."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, r: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        dst, src = edge_index[0], edge_index[1]
        n = x.shape[0]
        x, r = x.detach().contiguous(), r.detach().contiguous()
        degree = torch.bincount(dst, minlength=n)  # (n,)
        inv = 1 / degree.clamp(min=1).to(r.dtype)
        # the loops give no gradient for x (only a layer after the first, --steps > 1, needs one)
        ctx.fast = not ctx.needs_input_grad[0] and _use_kernels(x, dst)
        if ctx.fast:
            ptr = torch.cat([degree.new_zeros(1), degree.cumsum(0)])  # (n + 1,) edges sorted by node
            agg = x.new_zeros(n, x.shape[1] * r.shape[1])
            _kernels()[0](x.numpy(), r.numpy(), src.numpy(), ptr.numpy(), inv.numpy(), agg.numpy())
            ctx.save_for_backward(x, r, src, ptr, inv)
            return agg
        outer = torch.einsum("ef,eu->efu", x.index_select(0, src), r).reshape(len(r), x.shape[1] * r.shape[1])
        agg = r.new_zeros(n, outer.shape[1]).index_add_(0, dst, outer).mul_(inv.unsqueeze(1))
        ctx.save_for_backward(x, r, src, dst, inv)
        return agg

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        grad = grad.contiguous()
        if ctx.fast:
            x, r, src, ptr, inv = ctx.saved_tensors
            grad_r = torch.zeros_like(r)
            _kernels()[1](x.numpy(), grad.numpy(), src.numpy(), ptr.numpy(), inv.numpy(), grad_r.numpy())
            return None, grad_r, None
        x, r, src, dst, inv = ctx.saved_tensors
        g = (grad * inv.unsqueeze(1)).index_select(0, dst).view(len(r), x.shape[1], r.shape[1])  # (m, F, U)
        grad_r = grad_x = None
        if ctx.needs_input_grad[1]:
            grad_r = torch.bmm(x.index_select(0, src).unsqueeze(1), g).squeeze(1)
        if ctx.needs_input_grad[0]:  # sum_u g[e, f, u] r[e, u], back to the senders j
            grad_xj = torch.bmm(g, r.unsqueeze(2)).squeeze(2)
            grad_x = torch.zeros_like(x).index_add_(0, src, grad_xj)
        return grad_x, grad_r, None


def edge_outer_mean(x: torch.Tensor, r: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
    """See EdgeOuterMean."""
    return EdgeOuterMean.apply(x, r, edge_index)
