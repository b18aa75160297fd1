"""The paper's Single Step GNN: one message-passing step on the target frame's graph, then phi.

    m_i  = mean_{j in N(i)} h_j theta_edge(e_ij)      theta_edge: |e| -> 32 -> |v| x 64, ReLU
    h_i' = h_i Theta + m_i                            (state size 64)
    a_i  = phi(h_i')                                  phi: 64 -> 128 -> 1, ReLU

N(i) are the nodes j of i's edges (i, j): the follower hears its leader.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from sgpred.models import ModelConfig
from sgpred.models.layers import GraphEncoder, make_phi

if TYPE_CHECKING:
    from sgpred.training.data import Batch


class SingleStep(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = GraphEncoder(config)
        self.phi = make_phi(config.hidden, config.phi_hidden, config.outputs)

    def forward_graph(
        self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor
    ) -> torch.Tensor:
        """(n, F), (2, m), (m, E) -> (n,) predicted acceleration."""
        return self.phi(self.encoder(x, edge_index, edge_attr)).squeeze(-1)

    def forward(self, batch: Batch) -> torch.Tensor:
        if len(batch.step_ptr) != 2 or batch.take is not None:
            raise ValueError("the single-step model takes batches of one graph per sample")
        return self.forward_graph(batch.x, batch.edge_index, batch.edge_attr)
