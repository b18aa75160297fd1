"""The evaluation tests' fixtures: tiny hand-made graphs folders (``make_graphs``) and the label every node
of them gets (``default_label``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest
import torch

from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import FORMAT_VERSION, GraphShard
from sgpred.tracks import AGENT_TYPES
from sgpred.workspace import Stage

NODE_FEATURES = [
    "car",
    "truck",
    "bus",
    "motorcycle",
    "bicycle",
    "pedestrian",
    "pedestrian_bicycle",
    "other",
    "speed",
]
TYPES = ["car", "car", "pedestrian"]  # the three participants of every frame


def _default_label(scene: int, frame: int, node: int) -> float:
    return float(scene) + 0.5 * node - 0.25 * frame


def _make_graphs(
    root: Path,
    n_scenes: int = 6,
    frames: int = 4,
    dataset: str = "interaction",
    label: Callable[[int, int, int], float] = _default_label,
    node_features: list[str] | None = None,
    format_version: int = FORMAT_VERSION,
) -> Path:
    """A graphs folder: ``n_scenes`` scenes s0.. of ``frames`` frames, three nodes each (car, car, ped).

    Node 2 of the last frame of every scene has no label (y_mask False). One edge per graph, 0 -> 1.
    """
    feats = list(node_features or NODE_FEATURES)
    stage = Stage(root, "build-graphs", {"kit": n_scenes}, {})
    rows = []
    with stage.writing() as run:
        (run.path / "shards").mkdir()
        for s in range(n_scenes):
            scene = f"s{s}"
            n = 3 * frames
            y = torch.tensor([label(s, f, k) for f in range(frames) for k in range(3)], dtype=torch.float32)
            y_mask = torch.ones(n, dtype=torch.bool)
            y_mask[n - 1] = False
            shard = GraphShard(
                dataset=dataset,
                scene=scene,
                node_features=feats,
                edge_features=list(BUILTIN_FEATURES),
                track_ids=["1", "2", "P3"],
                frame=torch.arange(1, frames + 1, dtype=torch.int64),
                timestamp_ms=torch.arange(1, frames + 1, dtype=torch.int64) * 100,
                node_ptr=torch.arange(0, n + 1, 3, dtype=torch.int64),
                edge_ptr=torch.arange(0, frames + 1, dtype=torch.int64),
                x=torch.ones(n, len(feats)),
                edge_index=torch.tensor([[0] * frames, [1] * frames], dtype=torch.int64),
                edge_attr=torch.tensor([[1.0, 0.0, 0.0, 1.0, 5.0]] * frames),
                y=y,
                y_mask=y_mask,
                track=torch.tensor([0, 1, 2] * frames, dtype=torch.int64),
                agent_type=torch.tensor([AGENT_TYPES.index(t) for t in TYPES] * frames, dtype=torch.int64),
                is_ego=torch.tensor([True, False, False] * frames),
                pos=torch.zeros(n, 2),
                heading=torch.zeros(n),
                speed=torch.ones(n),
            )
            shard.save(run.path / "shards" / f"{scene}.pt")
            for f in range(frames):
                rows.append(
                    {
                        "dataset": dataset,
                        "scene": scene,
                        "frame": f + 1,
                        "timestamp_ms": (f + 1) * 100,
                        "shard": f"shards/{scene}.pt",
                        "graph": f,
                        "nodes": 3,
                        "edges": 1,
                        "labelled": 3 if f < frames - 1 else 2,
                        "split": None,
                    }
                )
        pd.DataFrame(rows).to_parquet(run.path / "index.parquet")
        run.info.update(
            {
                "format_version": format_version,
                "node_features": feats,
                "edge_features": list(BUILTIN_FEATURES),
            }
        )
        run.counts["graphs"] = len(rows)
    return root


@pytest.fixture(scope="session")
def make_graphs() -> Callable[..., Path]:
    """``make_graphs(root, n_scenes=6, frames=4, ...)`` writes a hand-made graphs folder at ``root``."""
    return _make_graphs


@pytest.fixture(scope="session")
def default_label() -> Callable[[int, int, int], float]:
    """``default_label(scene, frame, node)``: the label ``make_graphs`` gives a node by default."""
    return _default_label
