"""The forecasting model on synthetic cases: shapes, the place-free inputs, the WTA loss, learning."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from sgpred.forecast.model_data import forecast_samples, min_ade_fde
from sgpred.models import build_model, model_config
from sgpred.models.forecast import forecast_loss, place_free_columns
from sgpred.synth.graphs import make_shard
from sgpred.training.data import FlatGraphs

H, T, L, P = 4, 6, 3, 5


def synthetic_cases(shard, observed: int = H, horizon: int = T, every: int = 2) -> SimpleNamespace:
    """Cases in the contract's layout cut from a synthetic shard (tracks present for all frames)."""
    where = {}  # (track, frame) -> node
    for g in range(shard.num_graphs):
        for n in range(int(shard.node_ptr[g]), int(shard.node_ptr[g + 1])):
            where[(int(shard.track[n]), int(shard.frame[g]))] = (g, n)
    rows = []
    for (track, frame), (g, n) in sorted(where.items(), key=lambda kv: kv[1][1]):
        span = range(frame - observed + 1, frame + horizon + 1)
        if frame % every or not all((track, f) in where for f in span):
            continue
        pos = torch.stack([shard.pos[where[(track, f)][1]] for f in span])
        origin = pos[observed - 1]
        rows.append((frame, g, n, track, pos - origin))
    rel = torch.stack([r[4] for r in rows])  # heading 0 here: the target frame is the world's, shifted
    rel[:, observed:, 1] += 0.2 * torch.arange(1, horizon + 1) ** 2  # a bend constant velocity misses
    c = len(rows)
    lanes = torch.linspace(0, 40, P).view(1, 1, P, 1).expand(c, L, P, 1)
    return SimpleNamespace(
        scene=shard.scene,
        observed=observed,
        horizon=horizon,
        track_ids=shard.track_ids,
        frame=torch.tensor([r[0] for r in rows]),
        graph=torch.tensor([r[1] for r in rows]),
        node=torch.tensor([r[2] for r in rows]),
        track=torch.tensor([r[3] for r in rows]),
        history=rel[:, :observed].contiguous(),
        history_mask=torch.ones(c, observed, dtype=torch.bool),
        future=rel[:, observed:].contiguous(),
        future_mask=torch.ones(c, horizon, dtype=torch.bool),
        lanes=torch.cat([lanes, torch.zeros_like(lanes)], dim=-1),
        lane_prob=torch.tensor([[0.7, 0.3, 0.0]]).expand(c, L).contiguous(),
        lane_mask=torch.tensor([[True, True, False]]).expand(c, L).contiguous(),
    )


def _config(shard, **kw):
    extra = {"node_columns": place_free_columns(shard.node_features), "observed": H, "horizon": T}
    return model_config(
        "forecast", len(shard.node_features), len(shard.edge_features),
        forecast={**extra, "modes": 6, "period_s": 0.1}, **kw,
    )  # fmt: skip


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny tensors: more threads only wait for each other on a loaded machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def samples():
    shards = [make_shard(f"s{k}", 30, seed=k) for k in range(2)]
    flat = FlatGraphs.concat(shards)
    return forecast_samples(flat, [synthetic_cases(s) for s in shards]), shards[0]


def test_place_free_columns_leave_out_world_frame_features() -> None:
    names = ["type_car", "speed", "heading_sin", "heading_cos", "vx", "vy", "length"]
    assert place_free_columns(names) == [0, 1, 6]


def test_batch_picks_each_target_and_the_model_has_the_contract_shapes(samples) -> None:
    data, shard = samples
    batch = data.batch(torch.arange(len(data)))
    picked = batch.graphs.last_nodes.index_select(0, batch.target_pos)
    # the synthetic cases are cut every second frame: each picked node lies in such a frame
    assert (data.flat.frame[torch.searchsorted(data.flat.node_ptr, picked, right=True) - 1] % 2 == 0).all()
    torch.manual_seed(0)
    model = build_model(_config(shard))
    trajectories, logits = model(batch)
    assert trajectories.shape == (len(data), 6, T, 2) and logits.shape == (len(data), 6)
    assert "K=6" in repr(model)


def test_the_target_row_is_the_cases_node(samples) -> None:
    data, _ = samples
    rows = torch.tensor([3, 0, len(data) - 1])
    batch = data.batch(rows)
    picked = batch.graphs.last_nodes.index_select(0, batch.target_pos)
    last = data.windows.seq[data.case_window[rows], -1]
    expected = data.flat.node_ptr[last] + data.case_local[rows]
    assert torch.equal(picked, expected)


def test_an_untrained_model_predicts_constant_velocity(samples) -> None:
    data, shard = samples
    batch = data.batch(torch.arange(8))
    trajectories, _ = build_model(_config(shard))(batch)
    hist = batch.cases.history
    step = hist[:, -1] - hist[:, -2]
    expected = step.unsqueeze(1) * torch.arange(1, T + 1).view(1, -1, 1)
    assert torch.allclose(trajectories[:, 0], expected, atol=1e-5)


def test_wta_loss_regresses_only_the_best_mode() -> None:
    future = torch.zeros(1, T, 2)
    traj = torch.stack([torch.full((T, 2), 3.0), torch.full((T, 2), 0.5)]).unsqueeze(0).requires_grad_()
    logits = torch.zeros(1, 2, requires_grad=True)
    loss = forecast_loss(traj, logits, future, torch.ones(1, T, dtype=torch.bool))
    loss.backward()
    assert traj.grad[0, 0].abs().sum() == 0 and traj.grad[0, 1].abs().sum() > 0
    assert logits.grad[0, 1] < 0  # the best mode's probability goes up
    # smooth L1 of 0.5 per coordinate (0.125 each, two coordinates) + ln 2
    assert float(loss.detach()) == pytest.approx(2 * 0.125 + np.log(2), rel=1e-6)


def test_min_ade_fde_hand_computed() -> None:
    future = torch.zeros(1, 2, 2)
    traj = torch.tensor([[[[3.0, 4.0], [3.0, 4.0]], [[0.0, 1.0], [0.0, 3.0]]]])
    ade, fde = min_ade_fde(traj, future, torch.ones(1, 2, dtype=torch.bool))
    assert float(ade) == pytest.approx(2.0) and float(fde) == pytest.approx(3.0)


def test_the_model_learns_the_synthetic_futures(samples) -> None:
    data, shard = samples
    torch.manual_seed(0)
    model = build_model(_config(shard))
    model.fit_normalization(data.flat.x, data.flat.edge_attr)
    before = data.evaluate(model, 512)["l1"]
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(30):
        loss, _ = model.training_loss(data.batch(torch.arange(len(data))))
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = data.evaluate(model, 512)["l1"]
    assert after < 0.7 * before


def test_the_targets_only_lstm_equals_the_lstm_of_every_participant(samples) -> None:
    """The batch packs the LSTM over the targets' presences alone; the state is the one the full
    recurrent layout (every participant of the windows' last frames) gives the target."""
    from sgpred.models.packed_lstm import packed_lstm

    data, shard = samples
    torch.manual_seed(0)
    model = build_model(_config(shard)).eval()
    batch = data.batch(torch.tensor([5, 1, 7, 2, 11]))
    graphs = batch.graphs
    with torch.no_grad():
        z = model.encoder(graphs.x.index_select(1, model.node_columns), graphs.edge_index, graphs.edge_attr)
        cell = model.lstm
        gates = torch.nn.functional.linear(z, cell.weight_ih, cell.bias_ih + cell.bias_hh)
        every = packed_lstm(gates, cell.weight_hh, graphs.pack_sizes, graphs.pack_take)
        expected = every[graphs.last_rank[batch.target_pos]]
        assert torch.allclose(model.graph_state(batch), expected, atol=1e-6)
    assert len(batch.pack_take) < len(graphs.pack_take)  # fewer LSTM rows than every participant's
