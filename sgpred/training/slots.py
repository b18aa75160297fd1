"""The recurrent model's per-track LSTM state in a batch: slots, and their packed update order.

A *slot* is one participant of one sample: the pair (sample, track). The recurrent model keeps one LSTM
state per slot: a track's nodes in the T frames of a sample are the successive inputs of that slot's
state (zero where the track first appears, kept unchanged while it is absent), so one track in two
samples of a batch is two slots with two independent states. ``participants`` numbers the slots of a
batch's positions (sample, step, node).

Only slots present in the last step matter (the others' states never reach a prediction; they shaped
their neighbours through the convolution, which sees every node), so ``recurrent_slots`` keeps those,
the *live* slots, and lays out their updates for the packed LSTM (sgpred.models.packed_lstm): ranking
live slots by their number of updates, longest first, makes the k-th updates of all of them a prefix
of ``pack_sizes[k]`` rows, so the LSTM runs step k on one contiguous block, with no per-step gather or
scatter of states.

Two equivalent ways number slots and updates: sorting (fewer operations, small batches) and tables
(no sort, large batches); ``SORT_BELOW`` picks one, and both give identical batches.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Below this many positions a batch numbers its participants and their updates by sorting (fewer
# operations), from it on with tables. Recurrent15 batches on the real INTERACTION graphs, ms per batch
# sorting / tables: batch size 1 (about 90 positions) 0.87 / 0.97, 16 (2,100) 1.28 / 1.31, 32 (3,900)
# 1.70 / 1.66, 128 (19,000) 2.60 / 2.10. Both give identical batches.
SORT_BELOW = 3072
# participants' table per sample spans the track ids present together; beyond this many entries per
# position (tracks of very different ids in one sample) sorting is cheaper.
DENSE_TRACK_SPAN = 8


@dataclass(frozen=True)
class RecurrentSlots:
    """The slots of a recurrent batch's positions (n of them, step-major) and their packed layout."""

    slot: torch.Tensor  # (n,) slot of each position, shared by a participant's nodes across steps
    num_slots: int
    packed: torch.Tensor  # (n_live,) the position of each packed row (live slots only)
    pack_sizes: list[int]  # (K,) live slots with more than k updates, K <= T
    last_rank: torch.Tensor  # (n_last,) rank of the slot of each last-step position


def participants(
    sample: torch.Tensor, track: torch.Tensor, num_samples: int, num_tracks: int
) -> tuple[torch.Tensor, int]:
    """Number the distinct (sample, track) pairs of positions (n,) in (sample, track) order -> (id of
    each position (n,), number of pairs).

    Large batches avoid ``torch.unique``'s sort (about 1 ms at a default recurrent batch) with a table
    per sample over its range of track ids, which is short: tracks present in one window have nearby
    ids."""
    n = len(sample)
    if n >= SORT_BELOW:
        lo = torch.full((num_samples,), num_tracks, dtype=track.dtype, device=track.device)
        lo.scatter_reduce_(0, sample, track, "amin")
        hi = torch.full_like(lo, -1).scatter_reduce_(0, sample, track, "amax")
        span = (hi - lo + 1).clamp_min_(0)  # (B,) 0 for a sample without positions
        total = int(span.sum())
        if total <= DENSE_TRACK_SPAN * n:
            cell = (torch.cumsum(span, 0) - span - lo).index_select(0, sample) + track  # (n,) table entry
            present = torch.zeros(total, dtype=torch.int64, device=track.device).index_fill_(0, cell, 1)
            ids = torch.cumsum(present, 0) - 1
            return ids.index_select(0, cell), int(ids[-1]) + 1
    uniq, ids = torch.unique(sample * num_tracks + track, return_inverse=True)
    return ids, len(uniq)


def pack(
    slot: torch.Tensor, num_slots: int, step: torch.Tensor | None = None, num_steps: int = 0
) -> tuple[torch.Tensor, list[int], torch.Tensor]:
    """Packed order of positions ``slot`` (n,) (step-major, so a slot's positions are in step order).

    ``step`` (n,), each position's step of ``num_steps``, lets the update index come from a (S, T)
    table instead of a sort (see SORT_BELOW); None sorts.
    Returns (position of each packed row (n,), rows per update index (K,), rank of each slot (S,))."""
    n = len(slot)
    if step is None:
        length = torch.bincount(slot, minlength=num_slots)  # (S,) updates per slot
        by_slot = torch.argsort(slot, stable=True)  # positions grouped by slot, in step order
        first = torch.cumsum(length, 0) - length
        grouped = slot.index_select(0, by_slot)
        k = torch.empty_like(slot).index_copy_(  # (n,) update index
            0, by_slot, torch.arange(n, device=slot.device) - first.index_select(0, grouped)
        )
    else:
        cell = slot * num_steps + step
        seen = torch.zeros(num_slots * num_steps, dtype=torch.int64, device=slot.device)
        updates = seen.index_fill_(0, cell, 1).view(num_slots, num_steps).cumsum(1)  # (S, T)
        k = updates.view(-1).index_select(0, cell) - 1  # (n,) the slot's presences up to this step, minus one
        length = updates[:, -1]  # (S,) updates per slot
    ranked = torch.argsort(-length, stable=True)  # slots, most updates first
    rank = torch.empty_like(ranked).index_copy_(0, ranked, torch.arange(num_slots, device=slot.device))
    sizes = torch.bincount(length, minlength=int(length.max()) + 1 if n else 1)
    sizes = (sizes.sum() - torch.cumsum(sizes, 0))[:-1]  # (K,) slots with more than k updates
    off = torch.cumsum(sizes, 0) - sizes
    row = off.index_select(0, k) + rank.index_select(0, slot)
    src = torch.empty_like(slot).index_copy_(0, row, torch.arange(n, device=slot.device))
    return src, sizes.tolist(), rank


def recurrent_slots(
    sample: torch.Tensor,
    track: torch.Tensor,
    num_samples: int,
    num_tracks: int,
    per_step: torch.Tensor,
    last_start: int,
) -> RecurrentSlots:
    """Slots of positions with samples ``sample`` (n,) and global tracks ``track`` (n,), step-major
    with ``per_step`` (T,) positions per step, the last step's from ``last_start`` on."""
    slot, num_slots = participants(sample, track, num_samples, num_tracks)
    last_slot = slot[last_start:]
    live = torch.zeros(num_slots, dtype=torch.bool, device=slot.device).index_fill_(0, last_slot, True)
    live_pos = torch.nonzero(live.index_select(0, slot)).squeeze(1)  # (n_live,) positions, still step-major
    live_id = torch.cumsum(live, 0) - 1  # slot -> its number among the live slots
    step = None
    t = len(per_step)
    if len(live_pos) >= SORT_BELOW:  # each position's step: update indices from a table
        step = torch.repeat_interleave(torch.arange(t, device=slot.device), per_step, output_size=len(slot))
        step = step.index_select(0, live_pos)
    pack_rel, pack_sizes, rank = pack(
        live_id.index_select(0, slot.index_select(0, live_pos)), int(live.sum()), step, t
    )
    return RecurrentSlots(
        slot=slot,
        num_slots=num_slots,
        packed=live_pos.index_select(0, pack_rel),
        pack_sizes=pack_sizes,
        last_rank=rank.index_select(0, live_id.index_select(0, last_slot)),
    )
