"""Shared pieces: input standardisation, the message-passing stack, and the output MLP phi."""

from __future__ import annotations

import torch
from torch import nn

from sgpred.models import ModelConfig
from sgpred.models.edge_outer import edge_outer_mean


class Standardize(nn.Module):
    """(x - mean) / std with statistics from the training split, kept as buffers (saved in state_dict).

    Binary columns (one-hot classes, edge types) are left as they are (mean 0, std 1), so the one-hot
    structure, and the paper's all-zero ablation input, stay meaningful.
    """

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, values: torch.Tensor) -> None:
        if len(values) == 0:
            return
        values = values.float()
        binary = torch.ones(values.shape[1:], dtype=torch.bool, device=values.device)
        for part in values.split(1 << 16):  # in slices: no temporaries the size of a memory-mapped split
            binary &= ((part == 0) | (part == 1)).all(dim=0)
        mean, std = values.mean(dim=0), values.std(dim=0, unbiased=False)
        std = torch.where(std < 1e-6, torch.ones_like(std), std)
        self.mean.copy_(torch.where(binary, torch.zeros_like(mean), mean))
        self.std.copy_(torch.where(binary, torch.ones_like(std), std))

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        return (values - self.mean) / self.std


# Inputs at most this wide take Linear's fast backward (below) when it is on.
SKINNY_INPUT = 16


class _SkinnyWeightGradLinear(torch.autograd.Function):
    """F.linear(x, W, b), x (n, in), whose weight gradient is computed as (x^T g)^T instead of
    autograd's g^T x: for a long batch of narrow rows (edges: (m, 5) -> 32, nodes: (n, 9) -> 64) BLAS
    takes 4-7x less time in that order (one thread, 99,000 x 5 -> 32: 1.3 ms against 9.3). The same
    sums, in another order: equal to rounding."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return nn.functional.linear(x, weight, bias)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        grad_x = grad @ weight if ctx.needs_input_grad[0] else None
        grad_w = torch.mm(x.t(), grad).t() if ctx.needs_input_grad[1] else None  # (out, in)
        grad_b = grad.sum(0) if ctx.has_bias and ctx.needs_input_grad[2] else None
        return grad_x, grad_w, grad_b


class Linear(nn.Linear):
    """nn.Linear (the same parameters and forward pass) with an optional faster backward for narrow
    inputs: ``fast_backward`` (set by the training protocol, sgpred.training.protocols; off, autograd's
    arithmetic bit for bit) takes _SkinnyWeightGradLinear's order for inputs of at most SKINNY_INPUT
    columns."""

    fast_backward = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (
            self.fast_backward
            and self.in_features <= SKINNY_INPUT
            and x.dim() == 2
            and torch.is_grad_enabled()
        ):
            return _SkinnyWeightGradLinear.apply(x, self.weight, self.bias)
        return super().forward(x)


class EdgeMatrixConv(nn.Module):
    """NNConv(aggr="mean", root_weight=True, flow="target_to_source"), computed in a cheaper order.

    h_i' = x_i Theta + b + mean_{j: (i, j)} x_j theta_edge(e_ij), where theta_edge ends in a Linear layer
    r -> W r + c (r = the hidden ReLU layer, 32) whose output is viewed as an in x out matrix. Because
    that last layer and the mean are linear, the per-edge matrices need not exist:

        mean_j x_j (sum_u r_iju W_u + C) = [mean_j x_j (x) (r_ij, 1)] . [W_1 .. W_U, C]

    so each edge contributes an in x (U+1) outer product, averaged per node (sgpred.models.edge_outer),
    and one matrix product per *node* maps it to the output. The same parameters (``nn``, ``lin``,
    ``bias``, as NNConv names them) and the same result as NNConv up to float rounding (a test checks
    it), about edges/node times fewer operations. Nodes without edges get m_i = 0.
    """

    def __init__(self, in_dim: int, out_dim: int, theta_edge: nn.Sequential):
        super().__init__()
        self.in_channels, self.out_channels = in_dim, out_dim
        self.nn = theta_edge
        self.lin = Linear(in_dim, out_dim, bias=False)
        self.bias = nn.Parameter(torch.zeros(out_dim))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for layer in self.nn:
            if hasattr(layer, "reset_parameters"):
                layer.reset_parameters()
        self.lin.reset_parameters()
        nn.init.zeros_(self.bias)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        first, last = self.nn[:-1], self.nn[-1]
        r = first(edge_attr)  # (m, U)
        r1 = torch.cat([r, r.new_ones(len(r), 1)], dim=1)  # (m, U + 1)
        u = r.shape[1]
        # last.weight: (in * out, U) -> (U, in, out); last.bias: (in * out,) -> (1, in, out)
        w = last.weight.t().reshape(u, self.in_channels, self.out_channels)
        w = torch.cat([w, last.bias.reshape(1, self.in_channels, self.out_channels)], dim=0)
        w = w.transpose(0, 1)  # (in, U + 1, out)
        senders = x
        live = _live_columns(x)
        if live is not None:  # all-zero input columns add exactly nothing: leave their blocks out
            senders, w = x.index_select(1, live), w.index_select(0, live)
        agg = edge_outer_mean(senders, r1, edge_index)  # (n, F * (U + 1)): mean over (i, j) of x_j (x) r1
        m = agg @ w.reshape(-1, self.out_channels)
        return self.lin(x) + m + self.bias


def _live_columns(x: torch.Tensor) -> torch.Tensor | None:
    """The columns of x that are not all zero, or None to keep them all.

    The first layer's input is mostly one-hot class columns, and a batch rarely holds every class
    (INTERACTION: cars only in most batches, 2 of 9 columns live), so about three quarters of the
    aggregated features and of the weight product that follows are exactly zero: leaving them out made
    a default Recurrent15 training step 3-6% faster (interleaved, 2 cores). Only on the CPU (on a GPU,
    finding the columns would wait for the device every step), where x needs no gradient (a dropped
    column's gradient would be lost), and when at least one column can go.
    """
    if x.device.type != "cpu" or x.requires_grad or x.shape[0] == 0:
        return None
    live = (x != 0).any(dim=0).nonzero().squeeze(1)
    if len(live) == x.shape[1]:
        return None
    return live if len(live) else live.new_zeros(1)  # keep one (zero) column: shapes stay valid


def make_conv(
    kind: str, in_dim: int, out_dim: int, edge_dim: int, edge_hidden: int, heads: int = 1
) -> nn.Module:
    """One message-passing layer in which node i aggregates from the nodes j of its edges (i, j).

    ``nnconv``: the paper's layer, h_i' = h_i Theta + mean_j h_j theta_edge(e_ij) (+ bias), theta_edge an
    MLP |e| -> edge_hidden -> in x out with ReLU, i.e. torch_geometric's NNConv(aggr="mean"), computed by
    EdgeMatrixConv (same parameters and result, cheaper); ``pyg-nnconv`` is NNConv itself. ``gatv2``: GATv2Conv with edge attributes in the attention.
    ``flow="target_to_source"`` because edge (i, j) means i hears j.
    """
    if kind in ("nnconv", "pyg-nnconv"):
        theta_edge = nn.Sequential(
            Linear(edge_dim, edge_hidden), nn.ReLU(), nn.Linear(edge_hidden, in_dim * out_dim)
        )
        if kind == "nnconv":
            return EdgeMatrixConv(in_dim, out_dim, theta_edge)  # no torch_geometric import (seconds)
        from torch_geometric.nn import NNConv

        # torch_geometric's own layer (same parameters): the reference EdgeMatrixConv is tested against
        return NNConv(in_dim, out_dim, theta_edge, aggr="mean", root_weight=True, flow="target_to_source")
    if kind == "gatv2":
        from torch_geometric.nn import GATv2Conv

        return GATv2Conv(
            in_dim, out_dim // heads, heads=heads, edge_dim=edge_dim, flow="target_to_source", concat=True
        )
    raise ValueError(f"unknown conv {kind!r}")


class GraphEncoder(nn.Module):
    """Standardise the inputs, then ``steps`` message-passing layers (ReLU between them, not after)."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.edge_data = config.edge_data
        self.node_norm = Standardize(config.node_dim)
        self.edge_norm = Standardize(config.edge_dim)
        dims = [config.node_dim] + [config.hidden] * config.steps
        self.convs = nn.ModuleList(
            make_conv(config.conv, a, b, config.edge_dim, config.edge_hidden, config.heads)
            for a, b in zip(dims[:-1], dims[1:], strict=True)
        )

    def fit_normalization(self, x: torch.Tensor, edge_attr: torch.Tensor) -> None:
        self.node_norm.fit(x)
        self.edge_norm.fit(edge_attr)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        h = self.node_norm(x)
        if self.edge_data:
            e = self.edge_norm(edge_attr)
        else:  # the paper's ablation: the graph's structure stays, its edge attributes are all zero
            e = torch.zeros_like(edge_attr)
        for k, conv in enumerate(self.convs):
            if k:
                h = torch.relu(h)
            h = conv(h, edge_index, e)
        return h


def make_phi(hidden: int, phi_hidden: int, outputs: int = 1) -> nn.Module:
    """phi: hidden -> phi_hidden -> outputs with ReLU (the acceleration, m/s^2; a multi-output run's
    label columns, one output each: the models' ``squeeze(-1)`` leaves (n, outputs) as it is)."""
    return nn.Sequential(nn.Linear(hidden, phi_hidden), nn.ReLU(), nn.Linear(phi_hidden, outputs))
