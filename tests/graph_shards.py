"""Hand-made graph shards for tests that need exact graphs (not shipped: sgpred.synth.graphs makes the
simulated ones)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import GraphShard


def shard_from_frames(frames: Sequence[dict], *, scene: str = "tiny", dataset: str = "synth") -> GraphShard:
    """A hand-made shard from per-frame dicts, for tests that need exact graphs.

    Each frame: ``tracks`` (n,) ints, ``x`` (n, F), ``edges`` list of (i, j) local pairs (i hears j),
    ``edge_attr`` (m, E); optional ``y`` (n,), ``y_mask`` (n,), ``is_ego`` (n,), ``frame`` (int).
    """
    node_ptr, edge_ptr = [0], [0]
    parts: dict[str, list] = {k: [] for k in ("x", "ei", "ea", "y", "m", "tr", "ego", "frame")}
    n_tracks = 0
    for k, fr in enumerate(frames):
        x = torch.as_tensor(np.asarray(fr["x"], dtype=np.float32))
        n = x.shape[0]
        edges = np.asarray(fr.get("edges", []), dtype=np.int64).reshape(-1, 2)
        ea = torch.as_tensor(np.asarray(fr.get("edge_attr", []), dtype=np.float32).reshape(len(edges), -1))
        if ea.shape[1] == 0:
            ea = torch.zeros(len(edges), len(BUILTIN_FEATURES))
        tracks = torch.as_tensor(np.asarray(fr["tracks"], dtype=np.int64))
        n_tracks = max(n_tracks, int(tracks.max()) + 1 if n else 0)
        parts["x"].append(x)
        parts["ei"].append(torch.from_numpy(edges.T.copy()))
        parts["ea"].append(ea)
        parts["y"].append(torch.as_tensor(np.asarray(fr.get("y", np.zeros(n)), dtype=np.float32)))
        parts["m"].append(torch.as_tensor(np.asarray(fr.get("y_mask", np.ones(n)), dtype=bool)))
        parts["tr"].append(tracks)
        parts["ego"].append(torch.as_tensor(np.asarray(fr.get("is_ego", np.zeros(n)), dtype=bool)))
        parts["frame"].append(int(fr.get("frame", k + 1)))
        node_ptr.append(node_ptr[-1] + n)
        edge_ptr.append(edge_ptr[-1] + len(edges))
    n_all = node_ptr[-1]
    width = parts["x"][0].shape[1]
    return GraphShard(
        dataset=dataset,
        scene=scene,
        node_features=[f"f{i}" for i in range(width)],
        edge_features=list(BUILTIN_FEATURES),
        track_ids=[f"t{i}" for i in range(n_tracks)],
        frame=torch.tensor(parts["frame"], dtype=torch.int64),
        timestamp_ms=torch.tensor(parts["frame"], dtype=torch.int64) * 100,
        node_ptr=torch.tensor(node_ptr, dtype=torch.int64),
        edge_ptr=torch.tensor(edge_ptr, dtype=torch.int64),
        x=torch.cat(parts["x"]),
        edge_index=torch.cat(parts["ei"], dim=1),
        edge_attr=torch.cat(parts["ea"]),
        y=torch.cat(parts["y"]),
        y_mask=torch.cat(parts["m"]),
        track=torch.cat(parts["tr"]),
        agent_type=torch.zeros(n_all, dtype=torch.int64),
        is_ego=torch.cat(parts["ego"]),
        pos=torch.zeros(n_all, 2),
        heading=torch.zeros(n_all),
        speed=torch.zeros(n_all),
    )


def with_int_edges(shard: GraphShard) -> GraphShard:
    """``shard`` with every other ``lat`` edge made an ``int`` edge (the road simulation makes only lon
    and lat edges; relation ablations need all three types)."""
    attr = shard.edge_attr.clone()
    lat = (attr[:, BUILTIN_FEATURES.index("lat")] == 1).nonzero().squeeze(1)[::2]
    attr[lat, BUILTIN_FEATURES.index("lat")] = 0.0
    attr[lat, BUILTIN_FEATURES.index("int")] = 1.0
    shard.edge_attr = attr
    return shard
