"""The paper's recurrent model: the graph convolution on each of the T scenes ending at the target frame,
per-participant hidden states carried through an LSTM across the sequence, then phi.

Participants are aligned across frames by their slot (sample, track). A participant that appears later
starts with a zero state; one that is absent from a frame keeps its state unchanged through that frame;
one that has left before the target frame still shaped its neighbours' states while it was present
(through the messages it sent them). Only participants present in the target (last) frame are predicted.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from sgpred.models import ModelConfig
from sgpred.models.layers import GraphEncoder, make_phi
from sgpred.models.packed_lstm import packed_lstm, truncated_packed_lstm

if TYPE_CHECKING:
    from sgpred.training.data import Batch


class Recurrent(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.encoder = GraphEncoder(config)
        self.lstm = nn.LSTMCell(config.hidden, config.hidden)
        self.phi = make_phi(config.hidden, config.phi_hidden, config.outputs)
        # Training only, set by the loop (sgpred.training.protocols.configure_backward), not part of the
        # model: None backpropagates through the input projection and packed_lstm under autograd (the
        # paper protocol's arithmetic); k >= 1 through truncated_packed_lstm, each participant's last k
        # updates (the forward pass is the same either way).
        self.backprop_window: int | None = None

    def forward(self, batch: Batch) -> torch.Tensor:
        """-> (nodes of the last step,) predicted acceleration.

        nn.LSTMCell's equations and parameters. The convolution and the LSTM's input projection run
        once per distinct frame of the batch (a frame's result depends on its graph only) and are then
        gathered into the packed layout (Batch.pack_take): the k-th update of every participant is one
        contiguous block, so the recurrence needs only the hidden-state product per block
        (sgpred.models.packed_lstm, which also writes the backward pass by hand).
        """
        z = self.encoder(batch.x, batch.edge_index, batch.edge_attr)  # each distinct frame once
        cell = self.lstm
        assert batch.pack_sizes is not None  # a recurrent batch is packed (Samples.batch)
        if self.backprop_window and torch.is_grad_enabled():
            last_h = truncated_packed_lstm(z, cell, batch.pack_sizes, batch.pack_take, self.backprop_window)
        else:
            gates_x = torch.nn.functional.linear(z, cell.weight_ih, cell.bias_ih + cell.bias_hh)
            # rows batch.pack_take of gates_x form the packed layout (see Batch)
            last_h = packed_lstm(gates_x, cell.weight_hh, batch.pack_sizes, batch.pack_take)  # (S, H) by rank
        return self.phi(last_h[batch.last_rank]).squeeze(-1)
