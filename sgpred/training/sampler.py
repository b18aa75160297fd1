"""The order of the training samples in an epoch: plain shuffling, shuffled chunks of consecutive targets,
or (``order="block"``) a block-shuffled order for data read from disk.

A recurrent sample is the T frames ending at its target frame, so samples whose targets are close in
one scene share most of their frames. The batch builder computes the graph convolution once per
distinct frame of a batch (``Samples.batch``); chunking makes batches share frames: the samples are
cut, per scene and in target-frame order, into chunks of ``chunk`` consecutive samples, and the chunks
(not the samples) are shuffled each epoch. With B samples per batch and T frames per sample a batch
then holds about B / chunk * (chunk + T - 1) distinct frames instead of up to B * T.

``chunk = 1`` is plain shuffling and draws exactly the permutation the loop drew before chunking
existed (``torch.randperm(S, generator=...)``). Either way every sample comes exactly once per epoch,
and the order depends only on the generator's state (seeded, saved in ``last.pt`` for an exact resume).

**Block order** (``order="block"``, train's ``--order block``) is the order out-of-core loaders use
(WebDataset's shards and shuffle buffer, tf.data's interleave + shuffle): the chunks, in storage order
(scene, then target frame: the flat store's order), are grouped into blocks of about BLOCK_SAMPLES
consecutive samples; the blocks are shuffled, and the chunks of each run of WINDOW_BLOCKS consecutive
blocks of that shuffled list (a window) are shuffled together. An epoch thus walks the data window by
window: a window's samples lie in WINDOW_BLOCKS contiguous stretches of the store, which are read from
disk once and stay in memory while the window's batches use them (a few MB), where plain shuffling
touches pages all over the store in every batch, and under a memory cap reads most of them again and
again. A batch of B samples draws from WINDOW_BLOCKS * BLOCK_SAMPLES samples of WINDOW_BLOCKS regions
(about B / WINDOW_BLOCKS samples, or chunks, of each).

Several ranks (sgpred.training.distributed) draw the same permutation from the same generator and cut
each global batch into contiguous slices, one per rank (``rank_share``): contiguous, so that a rank's
samples keep the chunks' shared frames.
"""

from __future__ import annotations

import torch

from sgpred.training.config import SAMPLE_ORDERS
from sgpred.training.data import Samples, _ranges

# Block order: samples per block (consecutive in the store) and blocks per window (shuffled together).
# A window of 32 x 32 = 1,024 samples is 8 batches of 128 that each hold about 4 samples of every block.
BLOCK_SAMPLES = 32
WINDOW_BLOCKS = 32


class EpochSampler:
    """Per-epoch sample order for ``samples`` with chunks of ``chunk`` consecutive target frames;
    ``order="block"``: block-shuffled (see the module docstring)."""

    def __init__(self, samples: Samples, chunk: int = 1, order: str = "random"):
        if chunk < 1:
            raise ValueError("chunk must be at least 1")
        if order not in SAMPLE_ORDERS:
            raise ValueError(f"order must be one of {', '.join(SAMPLE_ORDERS)}")
        self.size = len(samples)
        self.chunk = int(chunk)
        self.order_kind = order
        if self.chunk == 1 and order == "random":
            return
        target = samples.seq[:, -1].cpu()  # (S,) graph id of each sample's target frame
        scene = samples.flat.graph_scene.cpu()[target]
        frame = samples.flat.frame.cpu()[target]
        by_frame = torch.argsort(frame, stable=True)
        by_scene = by_frame[torch.argsort(scene[by_frame], stable=True)]  # (S,) by scene, then frame
        sc = scene[by_scene]
        first = torch.ones(self.size, dtype=torch.bool)
        first[1:] = sc[1:] != sc[:-1]  # first sample of each scene run
        run_start = torch.cummax(torch.where(first, torch.arange(self.size), 0), 0).values
        pos = torch.arange(self.size) - run_start  # position inside its scene
        new_chunk = (pos % self.chunk) == 0
        chunk_id = torch.cumsum(new_chunk.long(), 0) - 1  # (S,)
        self.order = by_scene
        self.sizes = torch.bincount(chunk_id)  # (C,) samples per chunk
        self.starts = torch.cumsum(self.sizes, 0) - self.sizes
        # block order: consecutive chunks (storage order) per block, about BLOCK_SAMPLES samples
        self.block = torch.arange(len(self.sizes)) // max(1, BLOCK_SAMPLES // self.chunk)

    def epoch(self, generator: torch.Generator) -> torch.Tensor:
        """(S,) sample rows: a permutation of 0..S-1; advances ``generator``."""
        if self.order_kind == "block":
            p = self._block_chunks(generator)
        elif self.chunk == 1:
            return torch.randperm(self.size, generator=generator)
        else:
            p = torch.randperm(len(self.sizes), generator=generator)
        idx, _ = _ranges(self.starts[p], self.sizes[p])
        return self.order[idx]

    def _block_chunks(self, generator: torch.Generator) -> torch.Tensor:
        """(C,) the chunks in block order: windows of WINDOW_BLOCKS shuffled blocks, one after the other,
        their chunks shuffled within each window (a random key per chunk, sorted within its window)."""
        blocks = int(self.block[-1]) + 1
        position = torch.empty(blocks, dtype=torch.long)
        position[torch.randperm(blocks, generator=generator)] = torch.arange(blocks)
        window = (position // WINDOW_BLOCKS)[self.block].double()  # (C,) each chunk's window
        key = window + torch.rand(len(self.sizes), generator=generator, dtype=torch.float64)
        return torch.argsort(key, stable=True)


def rank_share(rows: torch.Tensor, rank: int, world: int) -> tuple[torch.Tensor, float]:
    """Rank ``rank``'s contiguous slice of the global batch ``rows`` (torch.tensor_split's blocks), and
    its weight: 1, or 0 when the batch has fewer rows than ranks and the slice is empty; the rank then
    trains on the batch's first row times zero, so that it still joins the gradient sum."""
    part = torch.tensor_split(rows, world)[rank]
    if len(part):
        return part, 1.0
    return rows[:1], 0.0
