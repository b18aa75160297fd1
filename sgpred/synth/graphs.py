"""Synthetic graph shards for tests and benchmarks of the models and the training loop.

Vehicles drive along one straight lane. Each follower has a ``lon`` edge to its leader (edge (i, j): i
hears j) carrying the gap; a few ``lat`` edges to random others carry noise. The label is a
car-following law of the *edge* data, so a model must read the edge attributes to predict it:

    a_i = 2 tanh((gap_ij - 20 m) / 10 m) - 0.1 (v_i - 10 m/s)     (a vehicle with a leader)
    a_i = -0.1 (v_i - 10 m/s)                                      (the front vehicle)

The speed is integrated with that acceleration, so tracks persist across frames with consistent ids
(the recurrent model aligns them); vehicles enter at the start of the road and leave at its end, and a
track's last ``delta`` frames carry no label (``y_mask`` False), as in real graphs.

``write_graphs_folder`` writes shards in the layout ``build-graphs`` produces (manifest.json with the
format info, index.parquet, shards/<scene>.pt), so tests run without the graph builder.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import FORMAT_VERSION, GraphShard
from sgpred.tracks import AGENT_TYPES
from sgpred.workspace import Stage

NODE_FEATURES: tuple[str, ...] = tuple(f"type_{t}" for t in AGENT_TYPES) + ("speed",)
ROAD_LENGTH = 200.0  # m
DELTA = 10  # frames between the two speeds of a label


def car_following(gap: np.ndarray, speed: np.ndarray, has_leader: np.ndarray) -> np.ndarray:
    """The synthetic law (m/s^2) for arrays of gap (m), speed (m/s) and a leader flag."""
    follow = 2.0 * np.tanh((gap - 20.0) / 10.0)
    return np.where(has_leader, follow, 0.0) - 0.1 * (speed - 10.0)


_FrameRecord = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[list[float]]]
"""One simulated frame: track ids, positions, speeds, accelerations, edge_index (2, m), edge attributes."""


def make_shard(
    scene: str,
    frames: int = 60,
    *,
    seed: int = 0,
    dataset: str = "synth",
    spawn_every: int = 8,
    lat_edges: float = 0.3,
    ego: bool = False,
) -> GraphShard:
    """One scene of ``frames`` frames at 10 Hz. ``ego``: the first vehicle is the measurement vehicle."""
    rng = np.random.default_rng(seed)
    records, n_tracks = _simulate_road(rng, frames, spawn_every, lat_edges)
    return _assemble_shard(records, n_tracks, scene=scene, dataset=dataset, ego=ego)


def _simulate_road(
    rng: np.random.Generator, frames: int, spawn_every: int, lat_edges: float
) -> tuple[list[_FrameRecord], int]:
    """Drive the lane for ``frames`` frames; the per-frame records and the number of tracks spawned."""
    dt = 0.1
    pos: list[float] = []
    vel: list[float] = []
    tid: list[int] = []
    next_id = 0
    records: list[_FrameRecord] = []
    for f in range(frames):
        if f % spawn_every == 0 and (not pos or min(pos) > 8.0):
            pos.append(0.0)
            vel.append(float(rng.uniform(6.0, 14.0)))
            tid.append(next_id)
            next_id += 1
        p, v, ids = np.array(pos), np.array(vel), np.array(tid)
        order = np.argsort(p)  # back to front
        leader = np.full(len(p), -1)
        leader[order[:-1]] = order[1:]
        gap = np.where(leader >= 0, p[leader] - p, 0.0)
        acc = car_following(gap, v, leader >= 0)
        edge_index, attrs = _frame_edges(rng, leader, gap, lat_edges)
        records.append((ids, p, v, acc, edge_index, attrs))
        # integrate and drop vehicles past the end of the road
        v = np.maximum(v + acc * dt, 0.0)
        p = p + v * dt
        keep = p < ROAD_LENGTH
        pos, vel, tid = list(p[keep]), list(v[keep]), list(ids[keep])
    return records, next_id


def _frame_edges(
    rng: np.random.Generator, leader: np.ndarray, gap: np.ndarray, lat_edges: float
) -> tuple[np.ndarray, list[list[float]]]:
    """A ``lon`` edge from each follower to its leader (with the gap), and random noisy ``lat`` edges."""
    n = len(leader)
    src = np.nonzero(leader >= 0)[0]
    e_i: list[Any] = list(src)
    e_j: list[Any] = list(leader[src])
    attrs = [[1.0, 0.0, 0.0, 1.0, float(gap[k])] for k in src]
    for k in range(n):
        if n > 2 and rng.random() < lat_edges:
            j = int(rng.integers(n))
            if j != k:
                e_i.append(k)
                e_j.append(j)
                attrs.append([0.0, 1.0, 0.0, float(rng.uniform(0.2, 1.0)), float(rng.normal(0, 10))])
    return np.array([e_i, e_j], dtype=np.int64).reshape(2, -1), attrs


def _assemble_shard(
    records: list[_FrameRecord], n_tracks: int, *, scene: str, dataset: str, ego: bool
) -> GraphShard:
    """The records as a GraphShard; a node is labelled when its track is still there ``DELTA`` frames later."""
    last_frame: dict[int, int] = {}
    for f, rec in enumerate(records):
        for i in rec[0]:
            last_frame[int(i)] = f
    xs, eis, eas, ys, masks, tracks, frames_out, nptr, eptr, egos, ps, vs = ([] for _ in range(12))
    nptr.append(0)
    eptr.append(0)
    car = AGENT_TYPES.index("car")
    for f, (ids, p, v, acc, ei, attrs) in enumerate(records):
        n = len(ids)
        x = np.zeros((n, len(NODE_FEATURES)), dtype=np.float32)
        x[:, car] = 1.0
        x[:, -1] = v
        xs.append(x)
        eis.append(ei)
        eas.append(np.array(attrs, dtype=np.float32).reshape(-1, len(BUILTIN_FEATURES)))
        mask = np.array([last_frame[int(i)] >= f + DELTA for i in ids], dtype=bool)
        ys.append(np.where(mask, acc, 0.0).astype(np.float32))
        masks.append(mask)
        tracks.append(ids)
        egos.append(ids == 0 if ego else np.zeros(n, dtype=bool))
        ps.append(np.stack([p, np.zeros(n)], axis=1))
        vs.append(v)
        frames_out.append(f + 1)
        nptr.append(nptr[-1] + n)
        eptr.append(eptr[-1] + ei.shape[1])
    n_all = nptr[-1]
    speed = np.concatenate(vs).astype(np.float32)
    return GraphShard(
        dataset=dataset,
        scene=scene,
        node_features=list(NODE_FEATURES),
        edge_features=list(BUILTIN_FEATURES),
        track_ids=[str(i) for i in range(n_tracks)],
        frame=torch.tensor(frames_out, dtype=torch.int64),
        timestamp_ms=torch.tensor(frames_out, dtype=torch.int64) * 100,
        node_ptr=torch.tensor(nptr, dtype=torch.int64),
        edge_ptr=torch.tensor(eptr, dtype=torch.int64),
        x=torch.from_numpy(np.concatenate(xs)),
        edge_index=torch.from_numpy(np.concatenate(eis, axis=1)),
        edge_attr=torch.from_numpy(np.concatenate(eas)),
        y=torch.from_numpy(np.concatenate(ys)),
        y_mask=torch.from_numpy(np.concatenate(masks)),
        track=torch.from_numpy(np.concatenate(tracks).astype(np.int64)),
        agent_type=torch.full((n_all,), car, dtype=torch.int64),
        is_ego=torch.from_numpy(np.concatenate(egos)),
        pos=torch.from_numpy(np.concatenate(ps).astype(np.float32)),
        heading=torch.zeros(n_all, dtype=torch.float32),
        speed=torch.from_numpy(speed),
    )


def write_graphs_folder(
    root: str | Path,
    shards: Sequence[GraphShard],
    *,
    splits: dict[str, str] | None = None,
    info: dict | None = None,
    locations: Mapping[str, str] | None = None,
) -> Path:
    """Write ``shards`` as a graphs folder (the build-graphs layout). ``splits``: scene -> official split;
    ``locations``: scene -> location (the index's column, as build-graphs writes it; none: no column)."""
    import pandas as pd

    root = Path(root)
    rows = []
    for s in shards:
        n = (s.node_ptr[1:] - s.node_ptr[:-1]).tolist()
        m = (s.edge_ptr[1:] - s.edge_ptr[:-1]).tolist()
        lab = [int(s.y_mask[s.node_slice(g)].sum()) for g in range(s.num_graphs)]
        for g in range(s.num_graphs):
            rows.append(
                {
                    "dataset": s.dataset,
                    "scene": s.scene,
                    "frame": int(s.frame[g]),
                    "timestamp_ms": int(s.timestamp_ms[g]),
                    "shard": f"shards/{s.scene}.pt",
                    "graph": g,
                    "nodes": n[g],
                    "edges": m[g],
                    "labelled": lab[g],
                    "split": (splits or {}).get(s.scene),
                }
                | ({} if locations is None else {"location": locations.get(s.scene, "")})
            )
    stage = Stage(root, "build-graphs", {"synthetic": True}, inputs={"shards": str(len(shards))})
    with stage.writing() as run:
        (run.path / "shards").mkdir()
        for s in shards:
            s.save(run.path / "shards" / f"{s.scene}.pt")
        pd.DataFrame(rows).to_parquet(run.path / "index.parquet", index=False)
        run.counts = {"scenes": len(shards), "graphs": len(rows)}
        run.info = info or {
            "format_version": FORMAT_VERSION,
            "node_features": list(shards[0].node_features),
            "edge_features": list(shards[0].edge_features),
        }
    json.dumps(run.info)  # plain JSON only
    return root


def make_graphs_folder(
    root: str | Path,
    scenes: int = 6,
    frames: int = 60,
    *,
    seed: int = 0,
    dataset: str = "synth",
    info: dict | None = None,
    locations: Mapping[str, str] | None = None,
    **kw,
) -> Path:
    """A graphs folder of ``scenes`` synthetic scenes (``scene00`` ...); ``info`` overrides the manifest's;
    ``locations``: scene -> the index's location (none: no location column)."""
    shards = [
        make_shard(f"scene{k:02d}", frames, seed=seed * 1000 + k, dataset=dataset, **kw)
        for k in range(scenes)
    ]
    return write_graphs_folder(root, shards, info=info, locations=locations)
