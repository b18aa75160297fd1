"""The epoch order: every sample once, seeded, chunks of consecutive target frames of one scene."""

from __future__ import annotations

import pytest
import torch

from sgpred.synth.graphs import make_shard
from sgpred.training.data import FlatGraphs, make_samples
from sgpred.training.sampler import EpochSampler


@pytest.fixture(scope="module")
def samples():
    # scenes of different lengths, so that the last chunk of a scene is short
    shards = [make_shard(f"s{k}", n, seed=k) for k, n in enumerate((90, 37, 61))]
    return make_samples(FlatGraphs.concat(shards), seq=4, every=2)


def _gen(seed):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("chunk", [1, 3, 8, 1000])
def test_every_sample_exactly_once_and_seeded(samples, chunk):
    sampler = EpochSampler(samples, chunk)
    gen = _gen(5)
    first, second = sampler.epoch(gen), sampler.epoch(gen)
    for order in (first, second):
        assert torch.equal(torch.sort(order).values, torch.arange(len(samples)))
    assert torch.equal(first, EpochSampler(samples, chunk).epoch(_gen(5)))  # same seed, same order
    gen = _gen(5)
    sampler.epoch(gen)
    assert torch.equal(second, sampler.epoch(gen))  # the generator's state decides (exact resume)
    if sampler.num_chunks > 5:
        assert not torch.equal(first, second)
        assert not torch.equal(first, sampler.epoch(_gen(6)))


def test_chunk_one_is_plain_shuffling(samples):
    assert torch.equal(
        EpochSampler(samples, 1).epoch(_gen(3)), torch.randperm(len(samples), generator=_gen(3))
    )


def test_chunks_are_consecutive_targets_of_one_scene(samples):
    chunk = 3
    flat = samples.flat
    order = EpochSampler(samples, chunk).epoch(_gen(0))
    target = samples.seq[order, -1]
    scene, frame = flat.graph_scene[target].tolist(), flat.frame[target].tolist()
    per_scene = torch.bincount(flat.graph_scene[samples.seq[:, -1]]).tolist()
    # walk the order: each run starts a chunk; a run is `chunk` long except a scene's last chunk
    k, runs = 0, {s: [] for s in range(len(per_scene))}
    while k < len(order):
        n = 1
        while (
            n < chunk and k + n < len(order) and scene[k + n] == scene[k] and frame[k + n] == frame[k] + 2 * n
        ):
            n += 1
        runs[scene[k]].append((frame[k], n))
        k += n
    for s, total in enumerate(per_scene):
        sizes = [n for _, n in sorted(runs[s])]
        assert sum(sizes) == total
        assert sizes == [chunk] * (total // chunk) + ([total % chunk] if total % chunk else [])


def test_chunked_batches_share_frames(samples):
    samples = make_samples(samples.flat, seq=4)  # every frame a target: neighbours share 3 of 4 frames

    def distinct(order, size=12):
        return sum(len(torch.unique(samples.seq[rows])) for rows in order.split(size))

    plain = distinct(EpochSampler(samples, 1).epoch(_gen(0)))
    chunked = distinct(EpochSampler(samples, 4).epoch(_gen(0)))
    assert chunked < 0.7 * plain


def test_bad_chunk_is_refused(samples):
    with pytest.raises(ValueError):
        EpochSampler(samples, 0)


def test_default_chunk_only_where_neighbours_share_frames():
    from sgpred.training.config import DEFAULT_BATCH_CHUNK, LONG_WINDOW_CHUNK, auto_batch_chunk

    assert auto_batch_chunk(1) == 1  # single step: samples share nothing
    assert auto_batch_chunk(5) == auto_batch_chunk(10) == auto_batch_chunk(15, 1, 5) == DEFAULT_BATCH_CHUNK
    assert auto_batch_chunk(5, 1, 10) == auto_batch_chunk(15, 1, 10) == 1  # thinned targets
    assert auto_batch_chunk(5, 4, 10) == auto_batch_chunk(15, 1, 2) == DEFAULT_BATCH_CHUNK
    # windows of 15 target spacings or more: longer chunks
    assert auto_batch_chunk(15) == auto_batch_chunk(5, 3) == auto_batch_chunk(15, 2, 2) == LONG_WINDOW_CHUNK


def test_identity_keeps_plain_shuffling_runs_and_tells_chunked_ones_apart():
    from sgpred.training.config import build_config, identity

    def ident(**kw):
        body = build_config(**kw).to_dict()
        return identity(body), identity({k: v for k, v in body.items() if k != "batch_chunk"})

    # runs made before --batch-chunk existed (no such key) = plain shuffling
    for kw in (
        dict(model="single"),
        dict(model="recurrent", batch_chunk=1),
        dict(model="recurrent", every=10),
    ):
        with_key, without = ident(**kw)
        assert with_key == without
    chunked, old = ident(model="recurrent")
    assert chunked != old
    assert ident(model="recurrent", batch_chunk=8)[0] == chunked
    assert build_config(model="recurrent", batch_chunk=4).default_name() == "recurrent5-chunk4"
