"""The forecasting model's samples: cases (sgpred.forecast.cases) joined to the graphs they were cut from.

A case is one target at one frame; what the model reads of it is (a) the H observed graphs ending at
that frame (the recurrent model's window, ``Samples`` of ``seq = H``) with the target's node in the
last one, and (b) its case tensors (history, lanes, and for the loss the future). Cases of one frame
share one window: the windows are the distinct last frames, so a batch runs the graph convolution
once per distinct frame and the LSTM once per participant of each window (``Samples.batch``), and each
case's target is found in its window's last step (``ForecastBatch.target_pos``). Only the targets' LSTM
states are needed, so the batch lays out the packed LSTM over the targets' presences alone
(``pack_take``: about a tenth of a window's participants), and the epochs take cases in chunks of
consecutive cases (``seq``: the cases of one frame are neighbours), so a batch holds fewer windows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from sgpred.errors import DataError
from sgpred.models.forecast import mode_errors
from sgpred.training.data import Batch, FlatGraphs, Samples
from sgpred.training.slots import pack

# the case fields the model reads (inputs) and the loss compares with (future)
CASE_TENSORS = ("history", "history_mask", "lanes", "lane_prob", "lane_mask", "future", "future_mask")


@dataclass
class CaseTensors:
    """The CASE_TENSORS of C cases (shapes as in the forecast contract; float32 and bool)."""

    history: torch.Tensor  # (C, H, 2)
    history_mask: torch.Tensor  # (C, H)
    lanes: torch.Tensor  # (C, L, P, 2)
    lane_prob: torch.Tensor  # (C, L)
    lane_mask: torch.Tensor  # (C, L)
    future: torch.Tensor  # (C, T, 2)
    future_mask: torch.Tensor  # (C, T)

    @classmethod
    def of(cls, shards: Sequence[Any], keep: Sequence[np.ndarray] | None = None) -> CaseTensors:
        """The tensors of case shards concatenated (rows ``keep[k]`` of shard k; all when None)."""

        def part(shard: Any, name: str, k: int) -> torch.Tensor:
            value = torch.as_tensor(getattr(shard, name))
            return value if keep is None else value[torch.from_numpy(keep[k])]

        out = {}
        for name in CASE_TENSORS:
            dtype = torch.bool if name.endswith("mask") else torch.float32
            out[name] = torch.cat([part(s, name, k).to(dtype) for k, s in enumerate(shards)])
        return cls(**out)

    def take(self, rows: torch.Tensor) -> CaseTensors:
        return CaseTensors(**{f.name: getattr(self, f.name).index_select(0, rows) for f in fields(self)})

    def to(self, device: torch.device | str) -> CaseTensors:
        return CaseTensors(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


@dataclass
class ForecastBatch:
    """C cases: their windows' graphs (a recurrent ``Batch``), the row of each case's target among the
    windows' last-step nodes, and the case tensors."""

    graphs: Batch
    target_pos: torch.Tensor  # (C,) into graphs' last-step positions
    cases: CaseTensors
    # the packed LSTM over the targets' own presences (sgpred.training.slots.pack): rows of the
    # convolution output, updates per step, and each case's rank in that layout
    pack_take: torch.Tensor
    pack_sizes: list[int]
    case_rank: torch.Tensor  # (C,)


@dataclass
class ForecastSamples:
    """The cases of one split joined to their windows; ``batch(rows)`` cuts C of them."""

    windows: Samples  # (W, H) graph ids: one window per distinct last frame
    case_window: torch.Tensor  # (C,) the window of each case
    case_local: torch.Tensor  # (C,) the target's node index inside its last graph
    cases: CaseTensors
    forecast = True  # the training loop's switch to the forecast loss and validation metric

    def __len__(self) -> int:
        return len(self.case_window)

    @property
    def seq(self) -> torch.Tensor:
        """(C, H) each case's window (the EpochSampler orders and chunks cases by its last frame)."""
        return self.windows.seq.index_select(0, self.case_window)

    @property
    def flat(self) -> FlatGraphs:
        return self.windows.flat

    @property
    def seq_len(self) -> int:
        return self.windows.seq_len

    def to(self, device: torch.device | str) -> ForecastSamples:
        self.windows.to(device)
        self.case_window, self.case_local = self.case_window.to(device), self.case_local.to(device)
        self.cases = self.cases.to(device)
        return self

    def batch(self, rows: torch.Tensor) -> ForecastBatch:
        """The batch of cases ``rows`` (C,): each distinct window once, the target rows into its last step."""
        windows, inv = torch.unique(self.case_window.index_select(0, rows), return_inverse=True)
        graphs = self.windows.batch(windows)
        flat = self.flat
        last = self.windows.seq.index_select(0, windows)[:, -1]  # (W,) last graph of each window
        sizes = flat.node_ptr.index_select(0, last + 1) - flat.node_ptr.index_select(0, last)
        start = torch.cumsum(sizes, 0) - sizes  # each window's first last-step position
        pos = start.index_select(0, inv) + self.case_local.index_select(0, rows)
        take, sizes, rank = target_pack(graphs, pos)
        return ForecastBatch(graphs, pos, self.cases.take(rows), take, sizes, rank)

    @torch.no_grad()
    def evaluate(self, model: torch.nn.Module, batch_size: int) -> dict[str, float]:
        """Validation: {"l1": minADE_K (m), "min_fde": minFDE_K (m), "nodes": cases}; ``l1`` is what the
        loop's plateau, early stop and best.pt follow (the key the other models' L1 has)."""
        model.eval()
        ade_sum = fde_sum = 0.0
        rows = torch.arange(len(self), device=self.case_window.device)
        for chunk in rows.split(max(1, batch_size // self.seq_len)):
            batch = self.batch(chunk)
            trajectories, _ = model(batch)
            ade, fde = min_ade_fde(trajectories, batch.cases.future, batch.cases.future_mask)
            ade_sum += float(ade.sum())
            fde_sum += float(fde.sum())
        n = max(len(self), 1)
        return {"l1": ade_sum / n, "min_fde": fde_sum / n, "nodes": len(self)}


def target_pack(graphs: Batch, target_pos: torch.Tensor) -> tuple[torch.Tensor, list[int], torch.Tensor]:
    """The packed LSTM layout of the C targets alone: (rows of the convolution output (n,), updates per
    step, each case's rank (C,)). A target's presences are the positions of its slot (window, track)."""
    slot = graphs.slot
    target_slot = slot.index_select(0, graphs.step_ptr[-2] + target_pos)  # (C,) distinct
    case_of_slot = torch.full((graphs.num_slots,), -1, dtype=torch.int64, device=slot.device)
    case_of_slot[target_slot] = torch.arange(len(target_pos), device=slot.device)
    case = case_of_slot.index_select(0, slot)
    positions = torch.nonzero(case >= 0).squeeze(1)  # step-major
    src, sizes, rank = pack(case.index_select(0, positions), len(target_pos))
    rows = positions.index_select(0, src)
    take = rows if graphs.take is None else graphs.take.index_select(0, rows)
    return take, sizes, rank


def min_ade_fde(
    trajectories: torch.Tensor, future: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(C,) minADE and minFDE over the K modes (FDE at each case's last observed future step), for
    the validation metric; the reported metrics are sgpred.forecast.metrics'."""
    err = mode_errors(trajectories, future, mask)  # (C, K, T)
    steps = mask.sum(-1).clamp_min(1).to(err.dtype)  # (C,)
    ade = err.sum(-1) / steps.unsqueeze(1)
    last = (mask.long() * torch.arange(mask.shape[1], device=mask.device)).argmax(dim=1)  # (C,)
    fde = err.gather(2, last.view(-1, 1, 1).expand(-1, err.shape[1], 1)).squeeze(2)
    return ade.min(dim=1).values, fde.min(dim=1).values


def forecast_samples(
    flat: FlatGraphs, shards: Sequence[Any], *, every: int = 1, split: str = "?"
) -> ForecastSamples:
    """The cases of ``shards`` (CaseShard-like: scene, observed, frame, graph, node, track and the
    CASE_TENSORS) joined to ``flat`` (the graphs of their scenes, loaded by ``load_flat``).

    ``every``: keep the cases of every ``every``-th distinct case frame of a scene (train's ``--every``:
    the cases are already cut at a stride, so the frames are thinned in their own spacing)."""
    scene_of = {name: k for k, name in enumerate(flat.scenes)}
    graph_start = _scene_starts(flat)
    last, local, keep = [], [], []
    for shard in shards:
        if shard.scene not in scene_of:
            raise DataError(f"cases of scene {shard.scene} have no graphs; rebuild the cases")
        k = scene_of[shard.scene]
        rank = np.unique(np.asarray(shard.frame), return_inverse=True)[1].reshape(-1)
        rows = np.nonzero(rank % every == 0)[0]
        gid = graph_start[k] + torch.as_tensor(shard.graph)[rows]
        node = int(flat.node_ptr[graph_start[k]]) + torch.as_tensor(shard.node)[rows]
        _check_join(flat, shard, gid, node, rows)
        last.append(gid)
        local.append(node - flat.node_ptr.index_select(0, gid))
        keep.append(rows)
    if not last or sum(len(g) for g in last) == 0:
        raise DataError(f"the {split} split has no forecast cases")
    observed = int(shards[0].observed)
    windows, case_window = torch.unique(torch.cat(last), return_inverse=True)
    seq = window_graphs(flat, windows, observed, split)
    target_mask = torch.zeros(len(flat.x), dtype=torch.bool)  # the graphs' acceleration labels: unused
    return ForecastSamples(
        windows=Samples(flat=flat, seq=seq, target_mask=target_mask),
        case_window=case_window,
        case_local=torch.cat(local),
        cases=CaseTensors.of(shards, keep),
    )


def _scene_starts(flat: FlatGraphs) -> list[int]:
    """The first graph id of each scene of ``flat`` (its graphs are concatenated scene by scene)."""
    counts = torch.bincount(flat.graph_scene, minlength=len(flat.scenes))
    return (torch.cumsum(counts, 0) - counts).tolist()


def _check_join(
    flat: FlatGraphs, shard: Any, gid: torch.Tensor, node: torch.Tensor, rows: np.ndarray
) -> None:
    """Each case's graph holds its frame, and its node lies in that graph and is its track."""
    bad = (flat.frame.index_select(0, gid) != torch.as_tensor(shard.frame)[rows]) | (
        node >= flat.node_ptr.index_select(0, gid + 1)
    )
    if not bool(bad.any()):
        names = [flat.track_names[int(t)] for t in flat.track.index_select(0, node)]
        ids = [shard.track_ids[int(t)] for t in torch.as_tensor(shard.track)[rows]]
        bad_names = [a != b for a, b in zip(names, ids, strict=True)]
        if not any(bad_names):
            return
    raise DataError(
        f"the cases of scene {shard.scene} do not match its graphs (rebuilt since?); rebuild the cases"
    )


def window_graphs(flat: FlatGraphs, last: torch.Tensor, length: int, split: str = "?") -> torch.Tensor:
    """(W, length) graph ids: the ``length`` consecutive frames of one scene ending at graphs ``last``."""
    scene, frame = flat.graph_scene.numpy(), flat.frame.numpy().astype(np.int64)
    span = int(frame.max() - frame.min()) + length + 1
    key = scene.astype(np.int64) * span + (frame - int(frame.min()) + length)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    lags = np.arange(length - 1, -1, -1)
    want = key[last.numpy()][:, None] - lags[None, :]  # (W, length)
    pos = np.minimum(np.searchsorted(sorted_key, want), len(sorted_key) - 1)
    if not bool((sorted_key[pos] == want).all()):
        raise DataError(
            f"the {split} split has a case without a graph for each of its {length} observed frames"
        )
    return torch.from_numpy(order[pos]).long()
