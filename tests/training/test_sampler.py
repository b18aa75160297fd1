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


def _num_chunks(sampler: EpochSampler) -> int:
    """The units an epoch shuffles: single samples for plain shuffling, else the chunks."""
    return sampler.size if sampler.chunk == 1 and sampler.order_kind == "random" else len(sampler.sizes)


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
    if _num_chunks(sampler) > 5:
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


# --- block order (--order block) ---------------------------------------------------------------------------


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 4 samples, windows of 3 blocks: the fixture's ~100 samples make many windows."""
    from sgpred.training import sampler

    monkeypatch.setattr(sampler, "BLOCK_SAMPLES", 4)
    monkeypatch.setattr(sampler, "WINDOW_BLOCKS", 3)
    return 4, 3


@pytest.mark.parametrize("chunk", [1, 2, 4])
def test_block_order_every_sample_once_and_seeded(samples, small_blocks, chunk):
    sampler = EpochSampler(samples, chunk, "block")
    gen = _gen(5)
    first, second = sampler.epoch(gen), sampler.epoch(gen)
    for order in (first, second):
        assert torch.equal(torch.sort(order).values, torch.arange(len(samples)))
    assert torch.equal(first, EpochSampler(samples, chunk, "block").epoch(_gen(5)))
    gen = _gen(5)
    sampler.epoch(gen)
    assert torch.equal(second, sampler.epoch(gen))  # the generator's state decides (exact resume)
    assert not torch.equal(first, second)
    assert not torch.equal(first, sampler.epoch(_gen(6)))
    assert not torch.equal(first, EpochSampler(samples, chunk).epoch(_gen(5)))  # not the random order


def test_block_order_walks_windows_of_contiguous_blocks(samples, small_blocks):
    block, window = small_blocks
    sampler = EpochSampler(samples, 1, "block")
    order = sampler.epoch(_gen(0))
    rank = torch.empty_like(sampler.order)
    rank[sampler.order] = torch.arange(len(order))  # each sample's position in storage order
    blocks = (rank[order] // block).tolist()  # the block of each sample, in epoch order
    size = torch.bincount(torch.tensor(blocks)).tolist()
    # cut the epoch into windows: a window ends once it holds `window` blocks, all of them complete
    seen: dict[int, int] = {}
    windows = 0
    for b in blocks:
        seen[b] = seen.get(b, 0) + 1
        assert len(seen) <= window  # a sample of a block outside the window
        if len(seen) == window and all(seen[k] == size[k] for k in seen):
            windows, seen = windows + 1, {}
    assert all(seen[k] == size[k] for k in seen)  # the last window's blocks are complete too
    assert windows >= 5
    # and shuffled within the window, not block after block
    assert sum(a != b for a, b in zip(blocks, blocks[1:], strict=False)) > 2 * len(size)


def test_block_order_keeps_chunks_whole(samples, small_blocks):
    sampler = EpochSampler(samples, 2, "block")
    order = sampler.epoch(_gen(1))
    rank = torch.empty_like(sampler.order)
    rank[sampler.order] = torch.arange(len(order))
    r = rank[order]
    # every chunk of the sampler appears as one run of consecutive storage positions
    for start, size in zip(sampler.starts.tolist(), sampler.sizes.tolist(), strict=True):
        at = int(torch.nonzero(r == start)[0])
        assert r[at : at + size].tolist() == list(range(start, start + size))


def test_block_order_batches_touch_few_stretches_of_the_store(samples):
    """With the real constants: a batch of a window's samples lies in a few stretches of storage order."""
    from sgpred.training.sampler import BLOCK_SAMPLES

    big = make_samples(FlatGraphs.concat([make_shard(f"s{k}", 400, seed=k) for k in range(4)]), seq=1)

    def stretches(order, size=64):
        rank = torch.empty_like(order)
        rank[torch.sort(big.seq[:, -1]).indices] = torch.arange(len(order))
        return sum(len(torch.unique(rank[rows] // BLOCK_SAMPLES)) for rows in order.split(size))

    plain = stretches(EpochSampler(big, 1).epoch(_gen(0)))
    block = stretches(EpochSampler(big, 1, "block").epoch(_gen(0)))
    assert block < 0.7 * plain


def test_bad_order_is_refused(samples):
    from sgpred.errors import OptionError
    from sgpred.training.config import build_config

    with pytest.raises(ValueError):
        EpochSampler(samples, 1, "sorted")
    with pytest.raises(OptionError, match="order"):
        build_config(order="sorted")


def test_order_random_keeps_identity_and_name_block_changes_them():
    from sgpred.training.config import build_config, identity

    plain = build_config(model="single").to_dict()
    assert "order" not in plain  # config.json and identity of runs made before --order
    assert identity(build_config(order="random").to_dict()) == identity(plain)
    block = build_config(order="block")
    assert block.to_dict()["order"] == "block" and identity(block.to_dict()) != identity(plain)
    assert block.default_name() == "single-block"
    assert build_config(model="single").default_name() == "single"


def test_block_order_reaches_the_training_loop(tmp_path):
    """A run with --order block trains on another sample order (fails if the option is ignored), and
    is reproducible."""
    import json

    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import build_config
    from sgpred.training.loop import train

    graphs = make_graphs_folder(tmp_path / "graphs", scenes=4, frames=50, seed=2)

    def run(name, **kw):
        cfg = build_config(epochs=2, batch_size=8, seed=1, device="cpu", name=name, **kw)
        res = train(cfg, graphs, tmp_path / "runs")
        return [r["train_l1"] for r in json.loads((res.run_dir / "metrics.json").read_text())["epochs"]]

    plain, block, again = run("plain"), run("block", order="block"), run("again", order="block")
    assert block != plain
    assert block == again
    config = json.loads((tmp_path / "runs" / "block" / "config.json").read_text())
    assert config["train"]["order"] == "block"
