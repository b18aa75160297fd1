"""`sgpred build-graphs --k-nearest K` on a generated recording: fewer edges, at most K per node and type
(lat: per side), K in the manifest (changing it rebuilds) and in the summary; the default stays all."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def dense_tracks(tmp_path_factory):
    """A generated recording dense enough that nodes have two leaders and several conflicts."""
    from sgpred import api

    root = tmp_path_factory.mktemp("density")
    api.synth("interaction", root / "raw", workspace=root, duration=20.0, vehicles=24, pedestrians=1)
    return api.convert("interaction", root / "raw", workspace=root).output


def per_node_type(shard: dict) -> np.ndarray:
    """(M,) the number of edges each edge's (graph, tail, type) has."""
    graph = np.repeat(np.arange(len(shard["edge_ptr"]) - 1), np.diff(shard["edge_ptr"].numpy()))
    etype = shard["edge_attr"][:, :3].argmax(1).numpy()
    key = (graph * 10_000 + shard["edge_index"][0].numpy()) * 3 + etype
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return counts[inverse], etype


def test_k_nearest_thins_the_graphs_and_rebuilds_when_changed(sgpred_cli, dense_tracks, tmp_path):
    tracks = dense_tracks
    ws = ("-w", tmp_path / "ws")
    code, out_all, _ = sgpred_cli(*ws, "build-graphs", "--tracks", tracks, "--out", tmp_path / "all")
    assert code == 0 and "k nearest" not in out_all
    code, out, err = sgpred_cli(
        *ws, "build-graphs", "--tracks", tracks, "--out", tmp_path / "k1", "--k-nearest", "1"
    )
    assert code == 0, err
    assert "k nearest (max distance)" in out and "1 (50 m)" in out and "relations found / kept" in out
    manifest = json.loads((tmp_path / "k1" / "manifest.json").read_text())
    full = json.loads((tmp_path / "all" / "manifest.json").read_text())
    assert manifest["params"]["k_nearest"] == 1 and "k_nearest" not in full["params"]
    assert manifest["counts"]["edges"] < full["counts"]["edges"] == manifest["counts"]["edges_found"]
    for shard_path in (tmp_path / "k1" / "shards").glob("*.pt"):
        counts, etype = per_node_type(torch.load(shard_path, weights_only=True))
        assert (counts[etype != 1] <= 1).all() and (counts[etype == 1] <= 2).all()
    code, out, _ = sgpred_cli(*ws, "--json", "build-graphs", "--tracks", tracks, "--out", tmp_path / "k1", "--k-nearest", "2")  # fmt: skip
    result = json.loads(out)
    assert code == 0 and result["status"] == "done" and result["info"]["k_nearest"] == 2
    assert manifest["counts"]["edges"] < result["counts"]["edges"] <= full["counts"]["edges"]


def test_k_nearest_must_be_at_least_1(sgpred_cli, synth_tracks, tmp_path):
    code, _, err = sgpred_cli("-w", tmp_path / "ws", "build-graphs", "--tracks", synth_tracks / "tracks",
                              "--out", tmp_path / "g", "--k-nearest", "0")  # fmt: skip
    assert code == 2 and "--k-nearest" in err and not (tmp_path / "g").exists()
