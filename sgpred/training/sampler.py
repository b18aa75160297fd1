"""The order of the training samples in an epoch: plain shuffling, or shuffled chunks of consecutive targets.

A recurrent sample is the T frames ending at its target frame, so samples whose targets are close in
one scene share most of their frames. The batch builder computes the graph convolution once per
distinct frame of a batch (``Samples.batch``); chunking makes batches share frames: the samples are
cut, per scene and in target-frame order, into chunks of ``chunk`` consecutive samples, and the chunks
(not the samples) are shuffled each epoch. With B samples per batch and T frames per sample a batch
then holds about B / chunk * (chunk + T - 1) distinct frames instead of up to B * T.

``chunk = 1`` is plain shuffling and draws exactly the permutation the loop drew before chunking
existed (``torch.randperm(S, generator=...)``). Either way every sample comes exactly once per epoch,
and the order depends only on the generator's state (seeded, saved in ``last.pt`` for an exact resume).

Several ranks (sgpred.training.distributed) draw the same permutation from the same generator and cut
each global batch into contiguous slices, one per rank (``rank_share``): contiguous, so that a rank's
samples keep the chunks' shared frames.
"""

from __future__ import annotations

import torch

from sgpred.training.data import Samples, _ranges


class EpochSampler:
    """Per-epoch sample order for ``samples`` with chunks of ``chunk`` consecutive target frames."""

    def __init__(self, samples: Samples, chunk: int = 1):
        if chunk < 1:
            raise ValueError("chunk must be at least 1")
        self.size = len(samples)
        self.chunk = int(chunk)
        if self.chunk == 1:
            return
        target = samples.seq[:, -1].cpu()  # (S,) graph id of each sample's target frame
        scene = samples.flat.graph_scene.cpu()[target]
        frame = samples.flat.frame.cpu()[target]
        by_frame = torch.argsort(frame, stable=True)
        order = by_frame[torch.argsort(scene[by_frame], stable=True)]  # (S,) by scene, then frame
        sc = scene[order]
        first = torch.ones(self.size, dtype=torch.bool)
        first[1:] = sc[1:] != sc[:-1]  # first sample of each scene run
        run_start = torch.cummax(torch.where(first, torch.arange(self.size), 0), 0).values
        pos = torch.arange(self.size) - run_start  # position inside its scene
        new_chunk = (pos % self.chunk) == 0
        chunk_id = torch.cumsum(new_chunk.long(), 0) - 1  # (S,)
        self.order = order
        self.sizes = torch.bincount(chunk_id)  # (C,) samples per chunk
        self.starts = torch.cumsum(self.sizes, 0) - self.sizes

    @property
    def num_chunks(self) -> int:
        return self.size if self.chunk == 1 else len(self.sizes)

    def epoch(self, generator: torch.Generator) -> torch.Tensor:
        """(S,) sample rows: a permutation of 0..S-1; advances ``generator``."""
        if self.chunk == 1:
            return torch.randperm(self.size, generator=generator)
        p = torch.randperm(len(self.sizes), generator=generator)
        idx, _ = _ranges(self.starts[p], self.sizes[p])
        return self.order[idx]


def rank_share(rows: torch.Tensor, rank: int, world: int) -> tuple[torch.Tensor, float]:
    """Rank ``rank``'s contiguous slice of the global batch ``rows`` (torch.tensor_split's blocks), and
    its weight: 1, or 0 when the batch has fewer rows than ranks and the slice is empty; the rank then
    trains on the batch's first row times zero, so that it still joins the gradient sum."""
    part = torch.tensor_split(rows, world)[rank]
    if len(part):
        return part, 1.0
    return rows[:1], 0.0
