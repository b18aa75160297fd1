"""A split of a graphs folder as a map-style ``torch.utils.data.Dataset``, for users' own training loops.

    from torch.utils.data import DataLoader
    from sgpred.training.dataset import SplitDataset

    train = SplitDataset("sgpred-work/graphs", "train")                      # single frames
    loader = DataLoader(train, batch_size=32, shuffle=True, collate_fn=train.collate)
    for batch in loader:                      # a torch_geometric Batch of 32 graphs
        loss = (model(batch) - batch.y)[batch.target].abs().mean()

    seqs = SplitDataset("sgpred-work/graphs", "train", model="recurrent", seq=5)
    for steps in DataLoader(seqs, batch_size=8, collate_fn=seqs.collate):
        ...                                   # a list of 5 Batches, oldest first; the target frame last

It lives in ``sgpred.training`` rather than ``sgpred.datasets`` because it *is* the training data:
``sgpred.datasets`` holds the dataset adapters that convert raw recordings into track tables, while a
sample here is what ``sgpred train`` trains on. The split, the target nodes, the frame thinning
(``every``), the history windows (``seq`` / ``stride``), the relations kept and the label columns
(``horizon`` / ``lateral``) come from the same code as train's (``loop.prepare``, ``loop.samples_for``,
``training.data.make_samples``), from the same options (``TrainConfig`` fields), or from a trained run
(``SplitDataset.of_run``), so a user's model sees exactly the nodes sgpred's models see.

An item is one sample: for the single-step model (``seq`` 1) the graph of its target frame, a
torch_geometric ``Data`` with the attributes of ``GraphShard.graph`` (x, edge_index, edge_attr, y,
y_mask, track, track_id, agent_type, is_ego, pos, speed, heading, target_role, edge_type, dataset,
scene, frame) and ``target``: the labelled target nodes a loss and the metrics use. For the recurrent
model (``seq`` T > 1) a list of the T graphs ending at the target frame, oldest first; ``track`` is
unique across scenes, so ``(batch, track)`` names one participant at every step of a collated batch.
``collate`` batches items of either kind with torch_geometric's ``Batch``. Edges point from the
participant that hears to the one it hears (sgpred.scene.tensors): a PyG layer uses
``flow="target_to_source"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from sgpred.errors import DataError, OptionError
from sgpred.scene.reader import GraphsFolder, check_same_layout, open_graphs
from sgpred.scene.tensors import GRAPH_NODE_FIELDS, graph_data
from sgpred.training.config import TrainConfig, build_config, train_config_of
from sgpred.training.data import Samples
from sgpred.training.loop import prepare, samples_for
from sgpred.training.predict import load_run_config, load_run_split

SPLITS = ("train", "val", "test")
EXTRA_FIELDS = ("pos", "speed", "heading")  # read from the shards: the flat tensors do not hold them
FLAT_NODE_FIELDS = tuple(f for f in GRAPH_NODE_FIELDS if f not in EXTRA_FIELDS) + ("target_role",)


class SplitDataset(Dataset):
    """The samples of one split (train / val / test) of a graphs folder; see the module docstring.

    ``options`` are ``sgpred train``'s (TrainConfig fields: model, seq, stride, every, target, seed,
    fractions, split_by, dataset, relations, horizon, lateral), checked as train checks them; the
    split is the one train makes with them. ``config``: a TrainConfig to start from."""

    def __init__(
        self, graphs: str | Path, split: str = "train", *, config: TrainConfig | None = None, **options: Any
    ) -> None:
        cfg = build_config(None, base=config, graphs=graphs, **options)
        folder, splits, resolved, _ = prepare(cfg, Path(graphs))
        self._load(folder, _part(splits, split), cfg, resolved["target_resolved"], split)

    @classmethod
    def of_run(
        cls, run_dir: str | Path, split: str = "test", *, graphs: str | Path | None = None
    ) -> SplitDataset:
        """The samples a trained run was trained, validated or tested on (its split.json and config),
        on its graphs or ``graphs`` (the same scenes)."""
        config = load_run_config(run_dir)
        folder = open_graphs(graphs if graphs is not None else config["graphs"]["path"])
        check_same_layout(folder, config["graphs"], what=f"run {Path(run_dir).name}")
        self = cls.__new__(cls)
        scenes = _part(load_run_split(run_dir), split)
        train = train_config_of(config, Path(run_dir) / "config.json")
        self._load(folder, scenes, train, config["target_resolved"], split)
        return self

    def _load(
        self, folder: GraphsFolder, scenes: list[str], train: TrainConfig, target: str, split: str
    ) -> None:
        self.split, self.scenes, self.target = split, list(scenes), target
        self.samples: Samples = samples_for(folder, self.scenes, train, target, split)
        self._extra = _node_extras(folder, self.scenes)  # pos, speed, heading: not in the flat tensors
        self._edge_features = list(folder.edge_features)

    @property
    def seq_len(self) -> int:
        """T, the graphs per sample: 1 for the single-step model, ``seq`` for the recurrent one."""
        return self.samples.seq_len

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Any:
        """Sample ``index``: a ``Data`` (T = 1) or a list of T ``Data``, oldest first."""
        gids = self.samples.seq[index].tolist()
        graphs = [self.graph(g) for g in gids]
        return graphs[0] if self.seq_len == 1 else graphs

    def graph(self, gid: int) -> Any:
        """Graph ``gid`` of the split's flat tensors as a torch_geometric ``Data``."""
        flat = self.samples.flat
        ns = slice(int(flat.node_ptr[gid]), int(flat.node_ptr[gid + 1]))
        es = slice(int(flat.edge_ptr[gid]), int(flat.edge_ptr[gid + 1]))
        nodes = {name: getattr(flat, name)[ns] for name in FLAT_NODE_FIELDS}
        nodes |= {name: values[ns] for name, values in self._extra.items()}
        labels = (
            {}
            if flat.y_multi is None or flat.y_multi_mask is None
            else {"y_multi": flat.y_multi[ns], "y_multi_mask": flat.y_multi_mask[ns]}
        )
        scene = int(flat.graph_scene[gid])
        return graph_data(
            nodes,
            flat.edge_index[:, es],
            flat.edge_attr[es],
            edge_features=self._edge_features,
            track_ids=flat.track_names,
            place=(flat.datasets[scene], flat.scenes[scene], int(flat.frame[gid])),
            target=self.samples.target_mask[ns],
            **labels,
        )

    def collate(self, items: list[Any]) -> Any:
        """A batch of items: one torch_geometric ``Batch`` (T = 1), or a list of T, step t holding the
        t-th graph of every sample (its ``batch`` vector: the sample's position in the batch)."""
        from torch_geometric.data import Batch

        if self.seq_len == 1:
            return Batch.from_data_list(items)
        return [Batch.from_data_list([steps[t] for steps in items]) for t in range(self.seq_len)]

    def __repr__(self) -> str:
        return (
            f"SplitDataset(split={self.split!r}, samples={len(self)}, seq={self.seq_len}, "
            f"scenes={len(self.scenes)}, target={self.target!r})"
        )


def _part(splits: dict[str, list[str]], split: str) -> list[str]:
    if split not in SPLITS:
        raise OptionError("split", f"must be one of {', '.join(SPLITS)}, not {split!r}")
    if not splits.get(split):
        raise DataError(f"the {split} split is empty")
    return list(splits[split])


def _node_extras(folder: GraphsFolder, scenes: list[str]) -> dict[str, torch.Tensor]:
    """pos (N, 2), speed and heading (N,) of the split's nodes, in the flat tensors' node order (the
    parts' order, as ``load_flat`` concatenates them)."""
    parts = [folder.part(scene) for scene in scenes]
    return {name: torch.cat([getattr(p, name) for p in parts]).float() for name in EXTRA_FIELDS}
