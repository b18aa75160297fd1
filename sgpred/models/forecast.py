"""The forecasting model: K trajectories of T positions, with a probability each, for one target.

Three encoders read the scene as the target sees it at its last observed step (the target frame: x
forward along its heading, y to its left), so nothing in the input names the place:

    z^t      = GNN(x^t[:, place-free columns], relations^t)     the recurrent NNConv of Recurrent, on
    h_graph  = LSTM(z^1 .. z^H)[target]                          each of the H observed frames' graphs
    h_hist   = MLP(history / 10 m, velocity steps, history_mask)       the target's own H positions
    l_j      = MLP([max_p MLP(lane point p of lane j), prob_j])        PointNet over each lane polyline
    c        = sum_j softmax_j(q(h) . l_j / sqrt(D)) l_j, max_j l_j     over the present lanes (masked)
    f        = MLP([h_graph, h_hist, c])
    Y_k      = CV + W_y f   (K, T, 2),   pi = softmax(W_pi f)   (K,)

CV is the constant-velocity extrapolation of the history's last step, so the decoder learns the
deviation from it (converges in few epochs). The graph's node features are standardised and
world-frame columns (heading_sin/cos, vx/vy) are left out (``place_free_columns``); the edges carry only
relative quantities (gaps, probabilities, distances). Loss (``forecast_loss``): winner-takes-all smooth
L1 on the mode with the least ADE plus the cross-entropy of pi to that mode.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import torch
from torch import nn

from sgpred.models import ForecastModelConfig
from sgpred.models.layers import GraphEncoder
from sgpred.models.packed_lstm import packed_lstm

if TYPE_CHECKING:
    from sgpred.forecast.model_data import ForecastBatch

# node feature columns given in the world frame: they would tell the model where (which way) it is
WORLD_FRAME_FEATURES = frozenset({"heading_sin", "heading_cos", "vx", "vy"})
POSITION_SCALE = 10.0  # m: positions and lane points enter as multiples of this
LANE_DIM = 64
DEFAULT_MODES = 6


def place_free_columns(node_features: list[str]) -> list[int]:
    """Indices of the node features that hold no world-frame quantity (kept as the GNN's input)."""
    return [k for k, name in enumerate(node_features) if name not in WORLD_FRAME_FEATURES]


def _mlp(*dims: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        if k:
            layers.append(nn.ReLU())
        layers.append(nn.Linear(a, b))
    return nn.Sequential(*layers)


class LaneEncoder(nn.Module):
    """(C, L, P, 2) lane points, (C, L) probabilities -> (C, L, D): a PointNet per polyline (points and
    their step to the next point, max-pooled over P), then its match probability."""

    def __init__(self, dim: int = LANE_DIM):
        super().__init__()
        self.points = _mlp(4, dim, dim)
        self.lane = _mlp(dim + 1, dim, dim)

    def forward(self, lanes: torch.Tensor, lane_prob: torch.Tensor) -> torch.Tensor:
        pts = lanes / POSITION_SCALE
        step = torch.diff(pts, dim=2, append=pts[:, :, -1:])
        per_point = self.points(torch.cat([pts, step], dim=-1))  # (C, L, P, D)
        pooled = per_point.max(dim=2).values
        return self.lane(torch.cat([torch.relu(pooled), lane_prob.unsqueeze(-1)], dim=-1))


class ForecastModel(nn.Module):
    """See the module docstring. ``config``: the graph encoder's keys plus ``node_columns``,
    ``observed`` H, ``horizon`` T, ``modes`` K, ``period_s`` (ForecastModelConfig)."""

    def __init__(self, config: ForecastModelConfig):
        super().__init__()
        self.config = config
        hidden, width = config.hidden, config.phi_hidden
        self.modes, self.horizon = int(config.modes), int(config.horizon)
        self.observed, self.period_s = int(config.observed), float(config.period_s)
        self.register_buffer("node_columns", torch.tensor(config.node_columns, dtype=torch.int64))
        self.encoder = GraphEncoder(replace(config, node_dim=len(config.node_columns)))
        self.lstm = nn.LSTMCell(hidden, hidden)
        self.history = _mlp(5 * self.observed, width, hidden)
        self.lanes = LaneEncoder()
        self.query = nn.Linear(2 * hidden, LANE_DIM)
        self.fuse = _mlp(2 * hidden + 2 * LANE_DIM, width, width)
        self.trajectories = nn.Linear(width, self.modes * self.horizon * 2)
        self.logits = nn.Linear(width, self.modes)
        nn.init.zeros_(self.trajectories.weight)  # start at constant velocity
        nn.init.zeros_(self.trajectories.bias)

    def fit_normalization(self, x: torch.Tensor, edge_attr: torch.Tensor) -> None:
        self.encoder.fit_normalization(x.index_select(1, self.node_columns.to(x.device)), edge_attr)

    def forward(self, batch: ForecastBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """ForecastBatch of C cases -> (trajectories (C, K, T, 2) m in the target frame, logits (C, K)).

        h_graph: the target's LSTM state after the H frames (Recurrent's packed LSTM); the rest as in
        the module docstring."""
        cases = batch.cases
        h_graph = self.graph_state(batch)  # (C, hidden)
        h_hist = self.history(self._history_features(cases.history, cases.history_mask))  # (C, hidden)
        agent = torch.cat([h_graph, torch.relu(h_hist)], dim=1)
        context = self._lane_context(agent, cases.lanes, cases.lane_prob, cases.lane_mask)  # (C, 2D)
        f = torch.relu(self.fuse(torch.cat([agent, context], dim=1)))
        c = len(f)
        offsets = self.trajectories(f).view(c, self.modes, self.horizon, 2)
        return self._constant_velocity(cases.history).unsqueeze(1) + offsets, self.logits(f)

    def training_loss(self, batch: ForecastBatch) -> tuple[torch.Tensor, int]:
        """(forecast_loss of the batch, its cases): the training loop's step calls this."""
        trajectories, logits = self(batch)
        return forecast_loss(trajectories, logits, batch.cases.future, batch.cases.future_mask), len(logits)

    def graph_state(self, batch: ForecastBatch) -> torch.Tensor:
        """The LSTM state of each target after its last observed frame: (C, hidden). The convolution
        runs on every distinct frame's graph, the LSTM over the targets' presences only."""
        graphs = batch.graphs
        x = graphs.x.index_select(1, self.node_columns)
        z = self.encoder(x, graphs.edge_index, graphs.edge_attr)  # each distinct frame once
        cell = self.lstm
        gates_x = torch.nn.functional.linear(z, cell.weight_ih, cell.bias_ih + cell.bias_hh)
        last_h = packed_lstm(gates_x, cell.weight_hh, batch.pack_sizes, batch.pack_take)
        return last_h.index_select(0, batch.case_rank)

    def _history_features(self, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(C, H, 2), (C, H) -> (C, 5H): positions, per-step velocities (m/s), the mask; masked to 0."""
        m = mask.unsqueeze(-1).float()
        pos = history * m / POSITION_SCALE
        vel = torch.diff(history, dim=1, prepend=history[:, :1]) / self.period_s
        vel = vel * m * torch.cat([m[:, :1] * 0, m[:, :-1]], dim=1) / POSITION_SCALE
        return torch.cat([pos.flatten(1), vel.flatten(1), mask.float()], dim=1)

    def _lane_context(
        self, agent: torch.Tensor, lanes: torch.Tensor, prob: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        """Attention and max-pooling over the present lanes -> (C, 2 LANE_DIM); zeros without lanes."""
        emb = self.lanes(lanes, prob)  # (C, L, D)
        score = (emb * self.query(agent).unsqueeze(1)).sum(-1) / math.sqrt(LANE_DIM)
        score = score.masked_fill(~mask, -1e9)
        any_lane = mask.any(dim=1, keepdim=True).float()
        attended = (torch.softmax(score, dim=1).unsqueeze(-1) * emb).sum(1) * any_lane
        pooled = emb.masked_fill(~mask.unsqueeze(-1), -1e9).max(dim=1).values * any_lane
        return torch.cat([attended, pooled], dim=1)

    def _constant_velocity(self, history: torch.Tensor) -> torch.Tensor:
        """(C, H, 2) -> (C, T, 2): the last observed step's velocity held for T steps."""
        step = history[:, -1] - history[:, -2] if history.shape[1] > 1 else torch.zeros_like(history[:, -1])
        ticks = torch.arange(1, self.horizon + 1, device=history.device, dtype=history.dtype)
        return history[:, -1:].clone() + ticks.view(1, -1, 1) * step.unsqueeze(1)

    def __repr__(self) -> str:
        c = self.config
        return (
            f"{type(self).__name__}(graph: {c.conv} x{c.steps} + LSTM {c.hidden} over H="
            f"{self.observed}, nodes {len(c.node_columns)} place-free columns, edge_data="
            f"{c.edge_data}; lanes: PointNet {LANE_DIM} + attention; K={self.modes} x T={self.horizon})"
        )


def mode_errors(trajectories: torch.Tensor, future: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(C, K, T, 2), (C, T, 2), (C, T) -> (C, K, T) Euclidean error per step, 0 where unobserved."""
    err = (trajectories - future.unsqueeze(1)).norm(dim=-1)
    return err * mask.unsqueeze(1).to(err.dtype)


def forecast_loss(
    trajectories: torch.Tensor, logits: torch.Tensor, future: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Winner-takes-all smooth L1 (mean over the observed future steps' coordinates of the mode with
    the least ADE) + cross-entropy of the mode logits to that mode."""
    m = mask.to(trajectories.dtype)
    with torch.no_grad():
        ade = mode_errors(trajectories, future, mask).sum(-1) / m.sum(-1, keepdim=True).clamp_min(1)
        best = ade.argmin(dim=1)  # (C,)
    chosen = trajectories[torch.arange(len(best), device=best.device), best]  # (C, T, 2)
    reg = nn.functional.smooth_l1_loss(chosen, future, reduction="none").sum(-1)  # (C, T)
    reg = (reg * m).sum() / m.sum().clamp_min(1)
    return reg + nn.functional.cross_entropy(logits, best)
