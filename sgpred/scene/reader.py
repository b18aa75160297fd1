"""The one reader of a graphs folder (written by ``sgpred build-graphs``): training, baselines, evaluation
and users all open it here, with the same checks.

A graphs folder holds::

    manifest.json      stage "build-graphs": fingerprint, counts, and in ``info`` the format version and
                       the node / edge feature names (the layout every shard has)
    index.parquet      one row per graph: dataset, scene, frame, timestamp_ms, shard, graph, nodes, edges,
                       labelled, split (the official split, or None)
    shards/<scene>.pt  one GraphShard per scene: all its frames' graphs as concatenated tensors

Read one graph, one scene, or all of them::

    from sgpred.scene.reader import open_graphs

    folder = open_graphs("sgpred-work/graphs")   # manifest and index; refuses other stages and formats
    row = folder.index.iloc[0]
    shard = folder.shard(row.scene)               # one scene, checked (layout, offsets, finite values)
    data = shard.graph(int(row.graph))            # one graph, a torch_geometric Data
    shards = folder.shards()                      # scene -> GraphShard, every scene of the index

A split may also name a *block* of a scene's frames, ``"<scene>@<first>:<last>"`` (frames first..last,
inclusive; what ``sgpred train --split-by time`` stores): ``folder.part(entry)`` reads a scene or a block.

``read_scene_shard(dir, scene)`` reads one scene of a build-graphs folder or of a bare folder of shards (what
``sgpred render`` uses); ``load_graphs(dir, scenes=None)`` returns ``(index, scene -> GraphShard)`` in one call. Edges point from
the participant that hears to the one it hears (see sgpred.scene.tensors): a torch_geometric layer must
use ``flow="target_to_source"`` or flip ``edge_index``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from sgpred.errors import DataError, OptionError, SchemaError
from sgpred.scene.tensors import GraphShard, check_layout
from sgpred.workspace import require_stage_output

INDEX_COLUMNS = ("dataset", "scene", "frame")
DEFAULT_LABEL_HORIZON = 10  # frames; the manifest's delta_frames when it does not record one
_BLOCK = re.compile(r"^(?P<scene>.+)@(?P<first>-?\d+):(?P<last>-?\d+)$")


def block_id(scene: str, first: int, last: int) -> str:
    """The split entry for frames ``first``..``last`` (inclusive) of ``scene``."""
    return f"{scene}@{int(first)}:{int(last)}"


def parse_part(entry: str, scenes: Iterable[str] | None = None) -> tuple[str, tuple[int, int] | None]:
    """(scene, (first, last) or None) of a split entry: a scene id, or a block ``scene@first:last``.

    ``scenes``: the known scene ids; an entry that is one of them is a whole scene even if it looks
    like a block."""
    known = None if scenes is None else set(scenes)
    if known is not None and entry in known:
        return entry, None
    match = _BLOCK.match(entry)
    if match is None or (known is not None and match["scene"] not in known):
        return entry, None
    return match["scene"], (int(match["first"]), int(match["last"]))


@dataclass(frozen=True)
class GraphsFolder:
    """A graphs folder's manifest facts and index (one row per graph)."""

    root: Path
    fingerprint: str
    format_version: int
    node_features: list[str]
    edge_features: list[str]
    index: pd.DataFrame
    label_horizon: int = DEFAULT_LABEL_HORIZON  # frames between the two speeds of a label
    # the manifest's record of the label columns of --horizons / --lateral (sgpred.scene.targets:
    # horizons, lateral, names, frame_period_ms); empty for graphs built without them
    targets: dict[str, Any] = field(default_factory=dict)

    @property
    def target_names(self) -> list[str]:
        """The label columns every shard holds beside ``y`` (``y_targets``), in order."""
        return list(self.targets.get("names", []))

    @property
    def datasets(self) -> list[str]:
        return sorted(self.index["dataset"].unique().tolist())

    def __repr__(self) -> str:
        """Short: where the folder is and its sizes (the index has a row per graph)."""
        sizes = [f"scenes={self.index['scene'].nunique()}", f"graphs={len(self.index)}"]
        sizes += [f"{c}={int(self.index[c].sum())}" for c in ("nodes", "edges") if c in self.index.columns]
        return f"GraphsFolder({', '.join(sizes)}, path={str(self.root)!r})"

    def layout(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "node_features": list(self.node_features),
            "edge_features": list(self.edge_features),
        }

    @cached_property
    def shard_names(self) -> dict[str, str]:
        """scene -> the shard name its first index row gives (the scene itself without a ``shard``
        column), in index order: made once, so that looking up a scene does not scan the index."""
        first = self.index.drop_duplicates("scene")
        names = first["shard"] if "shard" in first.columns else first["scene"]
        return dict(zip(first["scene"].tolist(), names.astype(str).tolist(), strict=True))

    def shard_path(self, scene: str) -> Path:
        name = self.shard_names.get(scene)
        if name is None:
            known = sorted(self.shard_names)
            hint = ", ".join(known[:5]) + (" ..." if len(known) > 5 else "")
            raise DataError(
                f"no scene {scene!r} in the graphs (known: {hint})", path=self.root / "index.parquet"
            )
        if not name.endswith(".pt"):
            name = f"shards/{name}.pt"
        return self.root / name

    def shard(self, scene: str) -> GraphShard:
        """The shard of ``scene``, refused when missing, of another feature layout, or inconsistent."""
        path = self.shard_path(scene)
        if not path.exists():
            raise DataError(f"shard of scene {scene!r} is missing", path=path)
        shard = GraphShard.load(path)
        if shard.node_features != self.node_features or shard.edge_features != self.edge_features:
            raise SchemaError("shard feature layout differs from the folder manifest", path=path)
        check_shard(shard, path)
        return shard

    def part(self, entry: str) -> GraphShard:
        """The shard of a split entry: a whole scene, or a block ``scene@first:last`` of its frames."""
        scene, frames = parse_part(entry, self.shard_names)
        shard = self.shard(scene)
        return shard if frames is None else frame_block(shard, *frames)

    def shards(self, scenes: Iterable[str] | None = None) -> dict[str, GraphShard]:
        """scene -> GraphShard for ``scenes`` (in this order), or every scene of the index."""
        if scenes is None:
            scenes = self.index["scene"].drop_duplicates().tolist()
        return {str(scene): self.shard(str(scene)) for scene in scenes}


def open_graphs(root: str | Path) -> GraphsFolder:
    """Read a graphs folder's manifest and index; refuse other stages and other format versions."""
    root = Path(root)
    manifest = require_stage_output(root, "build-graphs", "sgpred build-graphs")
    info = manifest.info or {}
    check_layout(info, source=root / "manifest.json")
    for key in ("node_features", "edge_features"):
        if not isinstance(info.get(key), list):
            raise SchemaError(f"manifest info lacks {key}", path=root / "manifest.json", key=key)
    index_path = root / "index.parquet"
    if not index_path.exists():
        raise DataError(
            "graphs folder has no index.parquet; rebuild with `sgpred build-graphs --force`", path=root
        )
    index = pd.read_parquet(index_path)
    missing = [c for c in INDEX_COLUMNS if c not in index.columns]
    if missing:
        raise SchemaError(f"graph index lacks columns {missing}", path=index_path)
    horizon = (manifest.params or {}).get("delta_frames", DEFAULT_LABEL_HORIZON)
    if isinstance(horizon, dict) and horizon:  # datasets of several frame periods: the longest, for gaps
        horizon = max(horizon.values())
    return GraphsFolder(
        root=root,
        fingerprint=manifest.fingerprint,
        format_version=int(info["format_version"]),
        node_features=list(info["node_features"]),
        edge_features=list(info["edge_features"]),
        index=index,
        label_horizon=horizon if isinstance(horizon, int) and horizon > 0 else DEFAULT_LABEL_HORIZON,
        targets=dict(info["targets"]) if isinstance(info.get("targets"), dict) else {},
    )


def load_graphs(
    graphs_dir: str | Path, scenes: Iterable[str] | None = None
) -> tuple[pd.DataFrame, dict[str, GraphShard]]:
    """(index, scene -> GraphShard) of a graphs folder, optionally only the named scenes."""
    folder = open_graphs(graphs_dir)
    index = folder.index
    if scenes is not None:
        index = index[index["scene"].isin(list(scenes))].reset_index(drop=True)
    return index, folder.shards(index["scene"].drop_duplicates().tolist())


def read_scene_shard(graphs_dir: str | Path, scene: str) -> GraphShard:
    """One scene's shard, checked: through the folder's manifest and index when it has them (a
    build-graphs output), else ``shards/<scene>.pt`` of a bare folder of shards (e.g. made by hand)."""
    graphs_dir = Path(graphs_dir)
    if (graphs_dir / "manifest.json").exists():
        return open_graphs(graphs_dir).shard(scene)
    path = graphs_dir / "shards" / f"{scene}.pt"
    if not path.exists():
        raise DataError(f"no graph shard for scene {scene!r}; run `sgpred build-graphs` first", path=path)
    shard = GraphShard.load(path)
    check_shard(shard, path)
    return shard


def check_shard(shard: GraphShard, path: str | Path) -> None:
    """Refuse a shard whose offsets, edge indices or shapes are inconsistent (vectorised)."""
    n, m = int(shard.node_ptr[-1]), int(shard.edge_ptr[-1])
    if len(shard.node_ptr) != shard.num_graphs + 1 or len(shard.edge_ptr) != shard.num_graphs + 1:
        raise SchemaError("shard offsets do not match its number of graphs", path=path)
    if shard.x.shape[0] != n or shard.y.shape[0] != n or shard.track.shape[0] != n:
        raise SchemaError(f"shard node tensors do not have node_ptr[-1] = {n} rows", path=path)
    if shard.target_role is not None and shard.target_role.shape != (n,):
        raise SchemaError(f"shard target_role does not have node_ptr[-1] = {n} rows", path=path)
    check_label_columns(shard, n, path)
    if shard.edge_index.shape != (2, m) or shard.edge_attr.shape[0] != m:
        raise SchemaError(f"shard edge tensors do not have edge_ptr[-1] = {m} columns", path=path)
    if m:
        counts = shard.node_ptr[1:] - shard.node_ptr[:-1]
        per_edge = torch.repeat_interleave(counts, shard.edge_ptr[1:] - shard.edge_ptr[:-1])
        bad = (shard.edge_index < 0).any(dim=0) | (shard.edge_index >= per_edge).any(dim=0)
        if bool(bad.any()):
            k = int(torch.nonzero(bad)[0])
            raise SchemaError(f"edge {k} points outside its graph", path=path, key=f"edge {k}")
    if not torch.isfinite(shard.x).all() or not torch.isfinite(shard.edge_attr).all():
        raise SchemaError("shard has NaN or infinite node or edge attributes", path=path)
    if not torch.isfinite(shard.y[shard.y_mask]).all():
        raise SchemaError("shard has NaN or infinite labels", path=path)


def check_label_columns(shard: GraphShard, n: int, path: str | Path) -> None:
    """Refuse optional label columns (sgpred.scene.targets) of the wrong shape or with NaN labels."""
    if shard.y_targets is not None:
        k = len(shard.targets or [])
        mask = shard.y_targets_mask
        if shard.y_targets.shape != (n, k) or mask is None or mask.shape != (n, k):
            raise SchemaError(
                f"shard y_targets / y_targets_mask are not ({n}, {k}) for its targets", path=path
            )
        if not torch.isfinite(shard.y_targets[mask]).all():
            raise SchemaError("shard has NaN or infinite y_targets", path=path)
    if shard.future is not None:
        fm = shard.future_mask
        if (
            shard.future.dim() != 3
            or shard.future.shape[0] != n
            or fm is None
            or fm.shape != shard.future.shape[:2]
        ):
            raise SchemaError(f"shard future / future_mask do not have node_ptr[-1] = {n} rows", path=path)


def check_same_layout(folder: GraphsFolder, layout: dict, *, what: str = "the run") -> None:
    """Refuse graphs whose format or feature layout differs from the one a model was trained on."""
    have = folder.layout()
    for key in ("format_version", "node_features", "edge_features"):
        if have[key] != layout.get(key):
            raise SchemaError(
                f"{key} {have[key]} differ from {what}'s {layout.get(key)}; "
                "use the graphs it was trained on or retrain",
                path=folder.root,
                key=key,
            )


def select_dataset(folder: GraphsFolder, dataset: str | None) -> GraphsFolder:
    """Keep one dataset's graphs: the named one, or the only one present."""
    have = folder.datasets
    if dataset is None:
        if len(have) > 1:
            raise OptionError("dataset", f"is needed: the graphs hold several datasets ({', '.join(have)})")
        return folder
    if dataset not in have:
        raise OptionError("dataset", f"{dataset!r} is not in the graphs (they hold {', '.join(have)})")
    return replace(folder, index=folder.index[folder.index["dataset"] == dataset].reset_index(drop=True))


def frame_block(shard: GraphShard, first: int, last: int) -> GraphShard:
    """The graphs of ``shard`` whose frame lies in ``first``..``last`` (inclusive), offsets rebuilt."""
    keep = (shard.frame >= first) & (shard.frame <= last)
    nodes = shard.node_ptr[1:] - shard.node_ptr[:-1]
    edges = shard.edge_ptr[1:] - shard.edge_ptr[:-1]
    node_keep = torch.repeat_interleave(keep, nodes)
    edge_keep = torch.repeat_interleave(keep, edges)
    zero = torch.zeros(1, dtype=torch.int64)
    per_node = {
        name: getattr(shard, name)[node_keep]
        for name in ("x", "y", "y_mask", "track", "agent_type", "is_ego", "pos", "heading", "speed")
    }
    for name in ("target_role", "y_targets", "y_targets_mask", "future", "future_mask"):
        if getattr(shard, name) is not None:
            per_node[name] = getattr(shard, name)[node_keep]
    return replace(
        shard,
        frame=shard.frame[keep],
        timestamp_ms=shard.timestamp_ms[keep],
        node_ptr=torch.cat([zero, torch.cumsum(nodes[keep], 0)]),
        edge_ptr=torch.cat([zero, torch.cumsum(edges[keep], 0)]),
        edge_index=shard.edge_index[:, edge_keep],
        edge_attr=shard.edge_attr[edge_keep],
        **per_node,
    )


def select_scenes(folder: GraphsFolder, scenes: list[str], *, source: str | Path = "<split>") -> list[str]:
    """``scenes`` (scene ids or blocks ``scene@first:last``) in order, after checking that the folder's
    index has them all."""
    have = set(folder.index["scene"].unique())
    missing = [s for s in scenes if parse_part(s, have)[0] not in have]
    if missing:
        raise DataError(
            f"{len(missing)} scene(s) of the split are not in the graphs at {folder.root} (e.g. {missing[0]!r})",
            path=source,
        )
    return list(scenes)
