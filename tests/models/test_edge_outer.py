"""The compiled aggregation loops give the tensor version's numbers, values and gradients."""

from __future__ import annotations

import pytest
import torch

from sgpred.models import edge_outer
from sgpred.models.edge_outer import edge_outer_mean

pytest.importorskip("numba")


def _graph(dtype=torch.float32, n=30, m=150, seed=0):
    """Edges sorted by their first node, nodes 25..29 without edges, one-hot-like x (mostly zeros)."""
    g = torch.Generator().manual_seed(seed)
    dst = torch.randint(0, 25, (m,), generator=g).sort().values
    src = torch.randint(0, n, (m,), generator=g)
    x = torch.zeros(n, 5, dtype=dtype)
    x[torch.arange(n), torch.randint(0, 4, (n,), generator=g)] = 1.0
    x[:, 4] = torch.randn(n, generator=g, dtype=dtype)
    r = torch.randn(m, 7, generator=g, dtype=dtype, requires_grad=True)
    return x, r, torch.stack([dst, src])


def _tensor_version(monkeypatch, *args):
    with monkeypatch.context() as patch:
        patch.setattr(edge_outer, "_use_kernels", lambda x, dst: False)
        return edge_outer_mean(*args)


def test_sorted_cpu_edges_take_the_compiled_loops():
    x, r, edges = _graph()
    assert edge_outer._use_kernels(x, edges[0])
    assert not edge_outer._use_kernels(x, edges[0].flip(0))  # unsorted: the tensor version


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_compiled_loops_equal_the_tensor_version(monkeypatch, dtype):
    x, r, edges = _graph(dtype)
    grad = torch.randn(30, 35, dtype=dtype)
    fast = edge_outer_mean(x, r, edges)
    (g_fast,) = torch.autograd.grad(fast, r, grad)
    slow = _tensor_version(monkeypatch, x, r, edges)
    (g_slow,) = torch.autograd.grad(slow, r, grad)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert fast.shape == (30, 35) and torch.allclose(fast, slow, atol=tol)
    assert torch.allclose(g_fast, g_slow, atol=tol)
    assert fast[25:].abs().max() == 0  # nodes without edges aggregate nothing


def test_compiled_loops_match_the_definition():
    """agg[i, f * U + u] = mean over i's edges (i, j) of x[j, f] * r[e, u], written as loops."""
    x, r, edges = _graph(torch.float64)
    agg = edge_outer_mean(x, r, edges)
    want = torch.zeros(30, 5, 7, dtype=torch.float64)
    deg = torch.zeros(30)
    for e in range(edges.shape[1]):
        i, j = int(edges[0, e]), int(edges[1, e])
        want[i] += torch.outer(x[j], r[e].detach())
        deg[i] += 1
    want /= deg.clamp(min=1).view(-1, 1, 1).double()
    assert torch.allclose(agg, want.reshape(30, 35), atol=1e-12)


def test_compiled_backward_passes_gradcheck():
    x, r, edges = _graph(torch.float64, n=12, m=30, seed=3)
    edges[0] = edges[0].clamp(max=9).sort().values
    assert edge_outer._use_kernels(x, edges[0])
    assert torch.autograd.gradcheck(lambda r: edge_outer_mean(x, r, edges), (r,))


def test_a_gradient_for_x_uses_the_tensor_version():
    """The loops have no gradient for x; with one asked for, the result is still right."""
    x, r, edges = _graph(torch.float64)
    x.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x, r: edge_outer_mean(x, r, edges), (x, r))
