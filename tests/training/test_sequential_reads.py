"""Whole-tensor passes over a store advised MADV_RANDOM (larger than the memory room) get read-ahead:
``flatstore.sequential_reads`` advises MADV_SEQUENTIAL for the pass and the store's own advice after."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import pytest

from sgpred.scene.reader import open_graphs
from sgpred.synth.graphs import make_shard, write_graphs_folder
from sgpred.training import flatstore
from sgpred.training.data import load_flat


@pytest.fixture
def graphs(tmp_path, monkeypatch) -> Path:
    monkeypatch.delenv(flatstore.ENV_STORE, raising=False)
    monkeypatch.setattr(flatstore, "memory_room", lambda: 1024)  # "larger than memory": MADV_RANDOM
    return write_graphs_folder(tmp_path / "g" / "graphs", [make_shard(f"s{k}", 30, seed=k) for k in range(2)])


def _flags(name: str) -> set[str]:
    """VmFlags of this process's mappings of ``name`` (rr: random read, sr: sequential read)."""
    flags: set[str] = set()
    inside = False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        if line[:1] in "0123456789abcdef" and "-" in line.split()[0]:
            inside = line.endswith(name)
        elif inside and line.startswith("VmFlags:"):
            flags |= {" ".join(sorted(line.split()[1:]))}
    return flags


def test_a_pass_is_advised_sequential_and_the_random_advice_comes_back(graphs):
    if not Path("/proc/self/smaps").exists():
        pytest.skip("no /proc/self/smaps")
    flat = load_flat(open_graphs(graphs), ["s0", "s1"])
    name = "/edge_attr.npy"
    assert all("rr" in f.split() for f in _flags(name)) and _flags(name)
    x_before = flat.x.clone()
    with flatstore.sequential_reads(flat):
        flags = _flags(name)
        assert flags and all("sr" in f.split() and "rr" not in f.split() for f in flags)
        assert flat.x.equal(x_before)  # the same values
    assert all("rr" in f.split() and "sr" not in f.split() for f in _flags(name))


def test_training_fits_the_normalisation_inside_sequential_reads(graphs, tmp_path, monkeypatch):
    from sgpred.training import loop
    from sgpred.training.config import build_config

    calls = []
    real = loop.sequential_reads

    @contextmanager
    def spy(flat):
        with real(flat):
            calls.append(flat)
            yield

    monkeypatch.setattr(loop, "sequential_reads", spy)
    loop.train(
        build_config(epochs=1, batch_size=8, device="cpu", fractions=[0.5, 0.5, 0.0]), graphs, tmp_path
    )
    assert len(calls) == 1 and calls[0].prefetch is not None  # the mapped training split
