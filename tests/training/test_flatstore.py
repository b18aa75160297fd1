"""The memory-mapped flat store: the tensors of FlatGraphs.concat, training and predictions bit-identical
to the in-RAM path, reused while its inputs match, rebuilt when they change or the store is damaged."""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sgpred.errors import DataError
from sgpred.scene.reader import open_graphs
from sgpred.synth.graphs import make_graphs_folder, make_shard, write_graphs_folder
from sgpred.training import flatstore
from sgpred.training.config import build_config
from sgpred.training.data import FlatGraphs, load_flat
from sgpred.training.loop import train
from sgpred.training.predict import predict_run
from sgpred.workspace import lock_file, set_lock_wait
from tests.graph_shards import shard_from_frames


def _unsorted_shard(scene: str):
    """Edges not sorted by hearer: the store must sort them as concat does."""
    x = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
    frames = [
        {
            "tracks": [0, 1, 2],
            "x": x,
            "edges": [[2, 0], [0, 1], [1, 2], [0, 2]],
            "edge_attr": [[1.0], [2.0], [3.0], [4.0]],
        },
        {"tracks": [0, 1], "x": x[:2], "edges": [[1, 0], [0, 1]], "edge_attr": [[5.0], [6.0]], "frame": 1},
    ]
    return shard_from_frames(frames, scene=scene)


@pytest.fixture
def graphs(tmp_path, monkeypatch) -> Path:
    monkeypatch.delenv(flatstore.ENV_STORE, raising=False)
    shards = [make_shard(f"scene{k:02d}", 40, seed=k) for k in range(4)]
    roles = torch.tensor([2 if int(t) == 0 else 0 for t in shards[1].track], dtype=torch.int8)
    shards[1] = dataclasses.replace(shards[1], target_role=roles)
    return write_graphs_folder(tmp_path / "g" / "graphs", shards)


def _assert_same(a: FlatGraphs, b: FlatGraphs) -> None:
    for f in dataclasses.fields(FlatGraphs):
        if f.name == "prefetch":  # the mapped store's page hints, not data
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, torch.Tensor):
            assert (x.dtype, x.shape, x.stride()) == (y.dtype, y.shape, y.stride()), f.name
            assert torch.equal(x, y), f.name
        else:
            assert x == y, f.name


def _stores(graphs: Path) -> list[Path]:
    root = graphs.parent / "cache" / "flat"
    return sorted(p for p in root.iterdir() if p.is_dir()) if root.exists() else []


def _mapped_files() -> set[str]:
    return {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines() if ".npy" in line}


def test_the_store_holds_exactly_the_concatenated_tensors(graphs):
    folder = open_graphs(graphs)
    scenes = ["scene03", "scene01@5:30", "scene00", "scene01@31:39", "scene02"]
    in_ram = load_flat(folder, scenes, store=False)
    mapped = load_flat(folder, scenes)
    _assert_same(in_ram, mapped)
    (store,) = _stores(graphs)
    assert {
        str(store / "x.npy"),
        str(store / "edge_attr.npy"),
        str(store / "edge_index.npy"),
    } <= _mapped_files()
    assert np.array_equal(np.load(store / "edge_index.npy"), in_ram.edge_index.numpy())  # plain .npy files
    _assert_same(in_ram, load_flat(folder, scenes))  # reused


def test_edges_are_sorted_by_hearer_as_concat_sorts_them(tmp_path, monkeypatch):
    monkeypatch.delenv(flatstore.ENV_STORE, raising=False)
    graphs = write_graphs_folder(tmp_path / "graphs", [_unsorted_shard("a"), _unsorted_shard("b")])
    folder = open_graphs(graphs)
    mapped = load_flat(folder, ["b", "a"])
    assert mapped.edge_index.t().tolist() == [[0, 1], [0, 2], [1, 2], [2, 0], [0, 1], [1, 0]] * 2
    assert mapped.edge_attr.squeeze(1).tolist() == [2.0, 4.0, 3.0, 1.0, 6.0, 5.0] * 2
    _assert_same(FlatGraphs.concat([folder.part("b"), folder.part("a")]), mapped)


def _key(store: Path) -> str:
    return json.loads((store / "manifest.json").read_text())["key"]


def test_the_store_is_reused_and_a_changed_graphs_folder_rewrites_it(graphs, monkeypatch):
    folder = open_graphs(graphs)
    load_flat(folder, ["scene00", "scene01"])
    load_flat(folder, ["scene02"])
    stores = _stores(graphs)
    assert len(stores) == 2
    keys = [_key(s) for s in stores]
    monkeypatch.setattr(flatstore, "_write", lambda *a: pytest.fail("rewritten"))
    load_flat(folder, ["scene00", "scene01"])
    monkeypatch.undo()
    monkeypatch.delenv(flatstore.ENV_STORE, raising=False)
    shard = graphs / "shards" / "scene01.pt"  # a shard rewritten behind sgpred's back: rewritten in place
    os.utime(shard, ns=(time.time_ns(), time.time_ns() + 10**9))
    _assert_same(
        load_flat(folder, ["scene00", "scene01"], store=False), load_flat(folder, ["scene00", "scene01"])
    )
    assert _stores(graphs) == stores and [_key(s) for s in stores] != keys
    manifest = json.loads((graphs / "manifest.json").read_text())  # another build: its stores go
    manifest["fingerprint"] = "0123456789abcdef"
    (graphs / "manifest.json").write_text(json.dumps(manifest))
    rebuilt = open_graphs(graphs)
    _assert_same(load_flat(rebuilt, ["scene02"], store=False), load_flat(rebuilt, ["scene02"]))
    assert len(_stores(graphs)) == 1 and _stores(graphs)[0] not in stores


def test_the_same_graphs_elsewhere_give_the_same_store_names(graphs, tmp_path):
    import shutil

    copy = shutil.copytree(graphs, tmp_path / "other" / "graphs")
    for g in (graphs, copy):
        load_flat(open_graphs(g), ["scene01", "scene03"])
    (a,), (b,) = _stores(graphs), _stores(copy)
    assert a.name == b.name and _key(a) != _key(b)
    for name in sorted(p.name for p in a.iterdir()):
        if name != "manifest.json":
            assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize(
    "damage",
    ["truncate", "flip_tail", "delete", "manifest", "lists"],
)
def test_a_damaged_store_is_rebuilt_with_a_note(graphs, damage, caplog):
    folder = open_graphs(graphs)
    want = load_flat(folder, ["scene00", "scene02"], store=False)
    load_flat(folder, ["scene00", "scene02"])
    (store,) = _stores(graphs)
    x = store / "x.npy"
    if damage == "truncate":
        x.write_bytes(x.read_bytes()[:-8])
    elif damage == "flip_tail":
        data = bytearray(x.read_bytes())
        data[-1] ^= 0xFF
        x.write_bytes(bytes(data))
    elif damage == "delete":
        x.unlink()
    elif damage == "manifest":
        (store / "manifest.json").write_text("{not json")
    else:
        (store / "lists.json").write_text("[]")
    with caplog.at_level(logging.WARNING, logger="sgpred"):
        got = load_flat(folder, ["scene00", "scene02"])
    _assert_same(want, got)
    assert any("rebuilding" in r.getMessage() and str(store) in r.getMessage() for r in caplog.records)


def test_off_loads_into_memory_and_a_path_moves_the_store(graphs, tmp_path, monkeypatch):
    folder = open_graphs(graphs)
    monkeypatch.setenv(flatstore.ENV_STORE, "off")
    flat = load_flat(folder, ["scene00"])
    assert not _stores(graphs) and str(graphs.parent / "cache") not in " ".join(_mapped_files())
    assert flat.x.is_contiguous() and flat.num_graphs == 40
    monkeypatch.setenv(flatstore.ENV_STORE, str(tmp_path / "elsewhere"))
    _assert_same(flat, load_flat(folder, ["scene00"]))
    assert not _stores(graphs) and len(list((tmp_path / "elsewhere").iterdir())) >= 1


def test_an_unwritable_cache_falls_back_to_memory(graphs, tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(flatstore.ENV_STORE, str(blocker / "flat"))
    folder = open_graphs(graphs)
    with caplog.at_level(logging.WARNING, logger="sgpred"):
        flat = load_flat(folder, ["scene00"])
    _assert_same(load_flat(folder, ["scene00"], store=False), flat)
    assert any("loading the graphs into memory" in r.getMessage() for r in caplog.records)


def test_a_failed_write_is_one_data_error_and_leaves_nothing(graphs, monkeypatch):
    def full(self, values):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(flatstore._TensorFile, "append", full)
    with pytest.raises(DataError, match="No space left on device.*SGPRED_FLAT_STORE=off"):
        load_flat(open_graphs(graphs), ["scene00"])
    assert not list((graphs.parent / "cache" / "flat").iterdir())


def test_errors_of_the_graphs_are_the_in_ram_path_s(graphs):
    folder = open_graphs(graphs)
    with pytest.raises(DataError, match="no graphs to load"):
        load_flat(folder, [])
    with pytest.raises(DataError, match="no scene 'nope'"):
        load_flat(folder, ["nope"])
    (graphs / "shards" / "scene01.pt").write_bytes(b"garbage")
    with pytest.raises(Exception, match="not a sgpred shard"):
        load_flat(folder, ["scene01"])
    assert not _stores(graphs)


def test_a_second_process_waits_for_the_writer_and_reuses_its_store(graphs, monkeypatch):
    folder = open_graphs(graphs)
    name, _ = flatstore.store_key(folder, ["scene00"])
    path = graphs.parent / "cache" / "flat" / name
    path.parent.mkdir(parents=True)
    holder = subprocess.Popen(  # another writer holding the store's lock (filelock only: starts fast)
        [sys.executable, "-c", "import sys, time; from filelock import FileLock; l = FileLock(sys.argv[1]); "
         "l.acquire(); print('held', flush=True); time.sleep(30)", str(lock_file(path))],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        set_lock_wait(False)
        with pytest.raises(DataError, match="another sgpred"):
            load_flat(folder, ["scene00"])
    finally:
        set_lock_wait(True)
        holder.kill()
        holder.wait()
    # the writer finished meanwhile: the check under the lock finds its store and does not write again
    load_flat(folder, ["scene00"])
    misses = iter([(None, None)])
    real_open = flatstore._open
    monkeypatch.setattr(flatstore, "_open", lambda p, k: next(misses, None) or real_open(p, k))
    monkeypatch.setattr(flatstore, "_write", lambda *a: pytest.fail("written twice"))
    assert load_flat(folder, ["scene00"]).num_graphs == 40


def _run(graphs: Path, runs: Path, monkeypatch, off: bool, **kw) -> tuple[list, dict, object]:
    if off:
        monkeypatch.setenv(flatstore.ENV_STORE, "off")
    else:
        monkeypatch.delenv(flatstore.ENV_STORE, raising=False)
    res = train(build_config(epochs=2, batch_size=16, seed=7, device="cpu", threads=1, **kw), graphs, runs)
    metrics = json.loads((res.run_dir / "metrics.json").read_text())["epochs"]
    rows = [{k: r[k] for k in ("epoch", "train_l1", "val_l1", "lr")} for r in metrics]
    best = torch.load(res.run_dir / "best.pt", weights_only=True)["model"]
    return rows, best, predict_run(res.run_dir, split="test")


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_training_and_predictions_are_bit_identical_to_the_in_ram_path(tmp_path, monkeypatch, model):
    graphs = make_graphs_folder(tmp_path / "g" / "graphs", scenes=5, frames=40, seed=3)
    kw = {"model": model, "seq": 3} if model == "recurrent" else {}
    rows_ram, best_ram, pred_ram = _run(graphs, tmp_path / "ram", monkeypatch, True, **kw)
    assert not _stores(graphs)
    rows_map, best_map, pred_map = _run(graphs, tmp_path / "map", monkeypatch, False, **kw)
    assert len(_stores(graphs)) == 3  # train, val, test
    assert rows_map == rows_ram
    assert best_map.keys() == best_ram.keys() and all(torch.equal(best_map[k], best_ram[k]) for k in best_ram)
    assert pred_map.equals(pred_ram)


def test_a_store_larger_than_the_memory_room_is_read_without_read_ahead(graphs, monkeypatch):
    import mmap

    folder = open_graphs(graphs)
    load_flat(folder, ["scene00"])  # written
    advice = []
    real = flatstore._map_pages
    monkeypatch.setattr(flatstore, "_map_pages", lambda fileno, a: advice.append(a) or real(fileno, a))
    monkeypatch.setattr(flatstore, "memory_room", lambda: 1 << 40)
    load_flat(folder, ["scene00"])
    assert advice and set(advice) == {None}  # fits: the kernel's read-ahead
    advice.clear()
    monkeypatch.setattr(flatstore, "memory_room", lambda: 1024)
    load_flat(folder, ["scene00"])
    assert advice and set(advice) == {mmap.MADV_RANDOM}


def test_the_memory_room_honours_a_cgroup_limit(monkeypatch):
    monkeypatch.setattr(flatstore, "_cgroup_limit", lambda: 300 << 20)
    monkeypatch.setattr(flatstore, "_status_kib", lambda key: 100 << 10)
    assert flatstore.memory_room() == 200 << 20
    monkeypatch.setattr(flatstore, "_cgroup_limit", lambda: None)
    assert flatstore.memory_room() > 0


def test_pages_are_prefetched_only_while_batches_fault_them_in(graphs, monkeypatch):
    from sgpred.training.data import make_samples

    folder = open_graphs(graphs)
    faults = iter(range(1000, 10**6, 1000))  # every look: 1000 more major faults, as under a memory cap
    monkeypatch.setattr(flatstore, "_major_faults", lambda: 0)
    samples = make_samples(load_flat(folder, ["scene00", "scene01"]))
    in_ram = make_samples(load_flat(folder, ["scene00", "scene01"], store=False))
    prefetch = samples.flat.prefetch
    rows = torch.arange(len(samples))
    samples.batch(rows[:8])
    assert prefetch.calls == 0  # no faults: nothing to do
    monkeypatch.setattr(flatstore, "_major_faults", lambda: next(faults))
    for chunk in rows.split(8):
        a, b = samples.batch(chunk), in_ram.batch(chunk)
        assert torch.equal(a.x, b.x) and torch.equal(a.edge_index, b.edge_index)
        assert torch.equal(a.edge_attr, b.edge_attr) and torch.equal(a.y, b.y)
    assert prefetch.calls == len(rows.split(8))


def test_willneed_merges_byte_ranges_into_page_runs():
    import mmap

    calls = []

    class Pages:
        def __len__(self):
            return 10 * mmap.PAGESIZE + 100

        def madvise(self, option, start, length):
            calls.append((option, start // mmap.PAGESIZE, length))

    page = mmap.PAGESIZE
    start = np.array([9 * page + 50, 0, page - 1, 5 * page, 7 * page])
    end = np.array([10 * page + 100, 10, page + 1, 5 * page, 7 * page + 1])  # the fourth is empty
    flatstore._willneed(Pages(), start, end)
    assert calls == [
        (mmap.MADV_WILLNEED, 0, 2 * page),
        (mmap.MADV_WILLNEED, 7, page),
        (mmap.MADV_WILLNEED, 9, page + 100),  # clipped to the mapping
    ]
