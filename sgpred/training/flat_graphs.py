"""``FlatGraphs``: the graphs of a split's scenes concatenated into one set of tensors, with global offsets.

Below everything that reads a split: the samples and batches (sgpred.training.data), the flat store
that maps these tensors from disk (sgpred.training.flatstore) and the relation filter
(sgpred.training.relations).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from sgpred.errors import DataError
from sgpred.scene.tensors import GraphShard


@dataclass
class FlatGraphs:
    """Many scenes' graphs concatenated. G graphs, N nodes, M edges; shapes as in GraphShard.

    ``track`` is made global (unique across scenes) so a (sample, track) pair names one participant;
    each graph's edges are sorted by their first node (see edges_by_hearer);
    ``graph_scene`` (G,) indexes ``scenes``; ``node_track_name`` recovers the original track id string.
    """

    scenes: list[str]
    datasets: list[str]
    track_names: list[str]  # global track index -> track id string
    frame: torch.Tensor  # (G,)
    graph_scene: torch.Tensor  # (G,)
    node_ptr: torch.Tensor  # (G+1,)
    edge_ptr: torch.Tensor  # (G+1,)
    x: torch.Tensor
    edge_index: torch.Tensor  # (2, M) local to each graph
    edge_attr: torch.Tensor
    y: torch.Tensor
    y_mask: torch.Tensor
    track: torch.Tensor  # (N,) global
    agent_type: torch.Tensor
    is_ego: torch.Tensor
    target_role: torch.Tensor  # (N,) int8, TARGET_ROLES codes (0 where a shard has none)
    # Mapped from a flat store too large for memory: asks the kernel to read the pages of graphs
    # (node starts, node ends, edge starts, edge ends) before a batch faults them in one by one.
    prefetch: Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], None] | None = None
    # The shards' label columns (build-graphs --horizons / --lateral, sgpred.scene.targets), else None
    targets: list[str] | None = None
    y_targets: torch.Tensor | None = None  # (N, K)
    y_targets_mask: torch.Tensor | None = None  # (N, K)
    # Set by ``select_labels`` for a multi-output run: the (N, K) columns it trains on and their masks
    # (``y`` / ``y_mask`` are then its primary column, which selects the target nodes)
    y_multi: torch.Tensor | None = None
    y_multi_mask: torch.Tensor | None = None

    @property
    def num_graphs(self) -> int:
        return len(self.frame)

    @property
    def num_tracks(self) -> int:
        return len(self.track_names)

    @classmethod
    def concat(cls, shards: list[GraphShard]) -> FlatGraphs:
        if not shards:
            raise DataError("no graphs to load")
        n_off, e_off, t_off = 0, 0, 0
        node_ptr, edge_ptr, tracks, names = (
            [torch.zeros(1, dtype=torch.int64)],
            [torch.zeros(1, dtype=torch.int64)],
            [],
            [],
        )
        for s in shards:
            node_ptr.append(s.node_ptr[1:] + n_off)
            edge_ptr.append(s.edge_ptr[1:] + e_off)
            tracks.append(s.track + t_off)
            names.extend(s.track_ids)
            n_off += int(s.node_ptr[-1])
            e_off += int(s.edge_ptr[-1])
            t_off += len(s.track_ids)
        cat = torch.cat
        edge_ptr = cat(edge_ptr)
        edge_index = cat([s.edge_index for s in shards], dim=1).long()
        edge_attr = cat([s.edge_attr for s in shards]).float()
        order = edges_by_hearer(edge_ptr, edge_index)
        if order is not None:
            edge_index, edge_attr = edge_index[:, order], edge_attr[order]
        return cls(
            scenes=[s.scene for s in shards],
            datasets=[s.dataset for s in shards],
            track_names=names,
            frame=cat([s.frame for s in shards]),
            graph_scene=cat(
                [torch.full((s.num_graphs,), k, dtype=torch.int64) for k, s in enumerate(shards)]
            ),
            node_ptr=cat(node_ptr),
            edge_ptr=edge_ptr,
            x=cat([s.x for s in shards]).float(),
            edge_index=edge_index,
            edge_attr=edge_attr,
            y=cat([s.y for s in shards]).float(),
            y_mask=cat([s.y_mask for s in shards]).bool(),
            track=cat(tracks).long(),
            agent_type=cat([s.agent_type for s in shards]).long(),
            is_ego=cat([s.is_ego for s in shards]).bool(),
            target_role=cat([s.roles() for s in shards]).to(torch.int8),
            **_label_columns(shards),
        )

    def to(self, device: torch.device | str) -> FlatGraphs:
        for name, value in vars(self).items():
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(device))
        if torch.device(device).type != "cpu":
            self.prefetch = None  # the tensors are copies now
        return self


def _label_columns(shards: list[GraphShard]) -> dict:
    """FlatGraphs' ``targets``, ``y_targets``, ``y_targets_mask`` of shards that have label columns."""
    names = [s.targets for s in shards]
    if all(n is None for n in names):
        return {}
    if any(n != names[0] for n in names):
        raise DataError("the shards hold different label columns (targets); rebuild the graphs")
    return {
        "targets": list(names[0] or []),
        "y_targets": torch.cat([s.y_targets for s in shards if s.y_targets is not None]).float(),
        "y_targets_mask": torch.cat(
            [s.y_targets_mask for s in shards if s.y_targets_mask is not None]
        ).bool(),
    }


def edges_by_hearer(edge_ptr: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor | None:
    """The order that sorts each graph's edges by their first node i (stable), or None if they are.

    build-graphs writes them so; sorted edges let the convolution sum each node's messages in one
    pass (sgpred.models.edge_outer), and batches keep the order because they concatenate graphs."""
    if edge_index.shape[1] < 2:
        return None
    graph = torch.repeat_interleave(torch.arange(len(edge_ptr) - 1), edge_ptr[1:] - edge_ptr[:-1])
    key = graph * (int(edge_index[0].max()) + 1) + edge_index[0]
    if bool((key[1:] >= key[:-1]).all()):
        return None
    return torch.argsort(key, stable=True)
