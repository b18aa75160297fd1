"""The Single Step layer is the paper's equations; edge direction; the no-edge-data ablation; devices."""

from __future__ import annotations

import pytest
import torch

from sgpred.models import build_model, model_config
from sgpred.training.data import FlatGraphs, make_samples
from tests.graph_shards import shard_from_frames

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA")),
]

# node 0 follows node 1 (edge (0, 1): 0 hears 1); node 2 hears both 0 and 1; node 1 hears nobody
X = torch.tensor([[1.0, 0.0, 5.0], [1.0, 0.0, 8.0], [0.0, 1.0, 2.0]])
EDGES = torch.tensor([[0, 2, 2], [1, 0, 1]])
EATTR = torch.tensor([[1.0, 0, 0, 0.9, 12.0], [0, 0, 1.0, 0.5, 7.0], [0, 1.0, 0, 0.7, -3.0]])


def _model(**kw):
    torch.manual_seed(0)
    return build_model(model_config("single", X.shape[1], EATTR.shape[1], **kw)).eval()


def paper_equations(model, x, edges, eattr):
    """m_i = mean_{j in N(i)} h_j theta_edge(e_ij); h_i' = h_i Theta + m_i (+ bias); a_i = phi(h_i')."""
    conv = model.encoder.convs[0]
    theta_edge = conv.nn
    n, f = x.shape
    out = []
    for i in range(n):
        msgs = []
        for k in range(edges.shape[1]):
            if int(edges[0, k]) == i:  # i hears j = edges[1, k]
                j = int(edges[1, k])
                w = theta_edge(eattr[k]).view(f, -1)  # |v| x 64 matrix of this edge
                msgs.append(x[j] @ w)
        m = torch.stack(msgs).mean(0) if msgs else torch.zeros(64)
        h = conv.lin(x[i]) + m + conv.bias  # lin: Theta (no bias in NNConv's root weight)
        out.append(model.phi(h))
    return torch.cat(out)


def test_single_layer_is_the_papers_equations():
    model = _model()
    with torch.no_grad():
        want = paper_equations(model, X, EDGES, EATTR)
        got = model.forward_graph(X, EDGES, EATTR)
    assert torch.allclose(got, want, atol=1e-5)
    assert model.encoder.convs[0].nn[2].out_features == X.shape[1] * 64  # a |v| x 64 matrix per edge
    assert model.encoder.convs[0].nn[0].out_features == 32
    assert model.phi[0].out_features == 128


@pytest.mark.parametrize("conv", ["nnconv", "gatv2"])
def test_the_follower_hears_its_leader(conv):
    model = _model(conv=conv)
    x2 = X.clone()
    x2[0, 2] += 10.0  # change the follower
    x3 = X.clone()
    x3[1, 2] += 10.0  # change the leader
    with torch.no_grad():
        base = model.forward_graph(X, EDGES, EATTR)
        follower_changed = model.forward_graph(x2, EDGES, EATTR)
        leader_changed = model.forward_graph(x3, EDGES, EATTR)
    assert torch.allclose(base[1], follower_changed[1])  # the leader does not hear its follower
    assert not torch.allclose(base[0], leader_changed[0])  # the follower hears its leader


def test_no_edge_data_zeroes_the_edge_attributes():
    ablation = _model(edge_data=False)
    with torch.no_grad():
        a = ablation.forward_graph(X, EDGES, EATTR)
        b = ablation.forward_graph(X, EDGES, torch.randn_like(EATTR))
        zero = paper_equations(ablation, X, EDGES, torch.zeros_like(EATTR))
    assert torch.allclose(a, b)
    assert torch.allclose(a, zero, atol=1e-5)
    with_edges = _model()
    with torch.no_grad():
        assert not torch.allclose(
            with_edges.forward_graph(X, EDGES, EATTR), with_edges.forward_graph(X, EDGES, 2 * EATTR)
        )


def test_more_steps_reach_two_hops():
    # chain 0 -> 1 -> 2: with two steps node 0 hears node 2 as well
    edges = torch.tensor([[0, 1], [1, 2]])
    eattr = EATTR[:2]
    x2 = X.clone()
    x2[2, 2] += 5.0
    one, two = _model(steps=1), _model(steps=2)
    with torch.no_grad():
        assert torch.allclose(one.forward_graph(X, edges, eattr)[0], one.forward_graph(x2, edges, eattr)[0])
        assert not torch.allclose(
            two.forward_graph(X, edges, eattr)[0], two.forward_graph(x2, edges, eattr)[0]
        )


@pytest.mark.parametrize("device", DEVICES)
def test_batched_graphs_predict_as_separate_graphs(device):
    """A batch is a disjoint union: each graph's prediction equals the graph alone."""
    frames = [
        {"tracks": [0, 1, 2], "x": X, "edges": EDGES.t().tolist(), "edge_attr": EATTR},
        {"tracks": [0, 1], "x": X[:2] * 2, "edges": [[0, 1]], "edge_attr": EATTR[:1]},
    ]
    flat = FlatGraphs.concat([shard_from_frames(frames)]).to(device)
    samples = make_samples(flat)
    model = _model().to(device)
    with torch.no_grad():
        together = model(samples.batch(torch.arange(2, device=device)))
        alone = torch.cat([model(samples.batch(torch.tensor([k], device=device))) for k in range(2)])
    assert torch.allclose(together, alone, atol=1e-5)
    assert together.device.type == device


@pytest.mark.parametrize("in_dim", [3, 64])
@pytest.mark.parametrize(
    "first_layer, dead", [(True, "none"), (True, "some"), (True, "all"), (False, "none"), (False, "some")]
)
def test_edge_matrix_conv_equals_torch_geometric_nnconv(in_dim, first_layer, dead):
    """The cheaper evaluation order gives NNConv(aggr="mean", flow="target_to_source")'s result.

    first_layer: input without a gradient and edges sorted by their first node, as in training (the
    compiled loops where numba is installed); otherwise as in a second step (the tensor version).
    dead: which input columns are all zero (absent classes), left out of the product where x needs
    no gradient."""
    from sgpred.models import edge_outer
    from sgpred.models.layers import _live_columns, make_conv

    torch.manual_seed(2)
    ours, pyg = make_conv("nnconv", in_dim, 64, 5, 32), make_conv("pyg-nnconv", in_dim, 64, 5, 32)
    pyg.load_state_dict(ours.state_dict())
    x = torch.randn(40, in_dim)
    if dead == "some":
        x[:, 1::2] = 0  # column 1 of 3, every second of 64
    elif dead == "all":
        x.zero_()
    x.requires_grad_(not first_layer)
    live = _live_columns(x)
    if first_layer and dead != "none":
        assert live is not None and len(live) == {"some": in_dim - in_dim // 2, "all": 1}[dead]
    else:
        assert live is None
    edges = torch.randint(0, 30, (2, 120))  # nodes 30..39 have no edges
    if first_layer:
        edges = edges[:, torch.argsort(edges[0], stable=True)]
        assert edge_outer._use_kernels(x, edges[0]) == (edge_outer._kernels() is not None)
    eattr = torch.randn(120, 5)
    a, b = ours(x, edges, eattr), pyg(x, edges, eattr)
    assert torch.allclose(a, b, atol=1e-5)
    names = sorted(dict(ours.named_parameters()))
    assert names == sorted(dict(pyg.named_parameters()))
    inputs = [] if first_layer else [x]
    ga = torch.autograd.grad(a.square().sum(), [dict(ours.named_parameters())[k] for k in names] + inputs)
    gb = torch.autograd.grad(b.square().sum(), [dict(pyg.named_parameters())[k] for k in names] + inputs)
    for name, u, v in zip([*names, "x"], ga, gb, strict=False):
        assert u.shape == v.shape and torch.allclose(u, v, rtol=1e-4, atol=1e-4), name


def test_a_batch_without_edges_trains():
    """No edge anywhere (single pedestrians): messages are zero and the backward pass still runs."""
    from sgpred.models.layers import make_conv

    conv = make_conv("nnconv", 3, 64, 5, 32)
    x = torch.randn(4, 3, requires_grad=True)
    out = conv(x, torch.zeros(2, 0, dtype=torch.long), torch.zeros(0, 5))
    assert torch.allclose(out, conv.lin(x) + conv.bias)
    out.square().sum().backward()
    assert x.grad is not None and conv.nn[0].weight.grad is not None


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize(
    ("inputs", "outputs", "bias"),
    [(5, 32, True), (9, 64, False), (64, 32, True)],
    ids=["edge-mlp", "root-weight", "wide-input"],
)
def test_linear_fast_backward_is_the_same_layer_and_gradient(device, inputs, outputs, bias):
    """sgpred's Linear is nn.Linear; its fast backward (narrow inputs only) the same gradient to rounding."""
    from sgpred.models.layers import Linear

    torch.manual_seed(0)
    layer = Linear(inputs, outputs, bias=bias).double().to(device)
    x = torch.randn(300, inputs, dtype=torch.float64, device=device, requires_grad=True)
    probe = torch.randn(300, outputs, dtype=torch.float64, device=device)
    plain = layer(x)
    grads = torch.autograd.grad((plain * probe).sum(), (x, *layer.parameters()))
    layer.fast_backward = True
    fast = layer(x)
    assert torch.equal(fast, plain)
    assert (fast.grad_fn.name() == "_SkinnyWeightGradLinearBackward") == (inputs <= 16)
    fast_grads = torch.autograd.grad((fast * probe).sum(), (x, *layer.parameters()))
    for got, want in zip(fast_grads, grads, strict=True):
        assert torch.allclose(got, want, atol=1e-12)
    assert set(layer.state_dict()) == set(torch.nn.Linear(inputs, outputs, bias=bias).state_dict())
