"""On-disk format of scene graphs: one ``.pt`` shard per scene, concatenated tensors plus offsets.

A graphs folder (written by ``build-graphs``)::

    graphs/
      manifest.json        stage manifest; info holds format_version, node_features, edge_features
      index.parquet        one row per graph: dataset, scene, frame, timestamp_ms, shard, graph, nodes,
                           edges, labelled, split
      shards/<scene>.pt    a dict of tensors and plain lists (GraphShard.to_dict), torch.load(weights_only=True)

Conventions
- ``edge_index`` is (2, M) COO with node indices *local to the graph*; column (i, j) is the edge e_ij
  whose tail i is the participant that *hears* j: the follower's edge points to its leader, and a
  model aggregates, at node i, messages computed from x_j and e_ij. torch_geometric's default flow is
  source_to_target (messages from edge_index[0] into edge_index[1]), so a model must use
  ``flow="target_to_source"`` (or flip the index). ``GraphShard.graph`` keeps the stored (i, j) order.
- ``y`` is a_i(t) = (v_i(t + delta) - v_i(t)) / delta (m/s^2, delta = 1 s); ``y_mask`` is False where
  the participant has no speed delta later (the label is then 0 and must not be used).
- ``track`` indexes ``track_ids`` (scene-local), so nodes of one participant align across frames.
- ``targets``, ``y_targets``, ``y_targets_mask``, ``future``, ``future_mask`` (optional): label columns
  at other horizons and in the participant's frame (``build-graphs --horizons / --lateral``,
  sgpred.scene.targets); shards built without those options have none of them.
- ``target_role`` (optional, int8): TARGET_ROLES' index of each node's role in a benchmark, 0 none,
  1 scored, 2 focal (Argoverse 2's track categories). Only shards of tracks with a ``track_category``
  have it, so the other datasets' shards are what they were; a reader treats a missing one as zeros.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import SchemaError
from sgpred.io import atomic_path, save_torch
from sgpred.scene.relation_types import shard_types

if TYPE_CHECKING:  # torch is imported where tensors are made or read: build-graphs' parent needs none
    import torch

FORMAT_VERSION = 1
# the edge features (relation type columns, prob, dist, ...) come from sgpred.scene.relation_types
TARGET_ROLES: tuple[str, ...] = ("none", "scored", "focal")  # target_role codes
# left out of a shard while None: target roles, and the label columns of --horizons / --lateral
LABEL_FIELDS: tuple[str, ...] = ("targets", "y_targets", "y_targets_mask", "future", "future_mask")
OPTIONAL_FIELDS: frozenset[str] = frozenset({"target_role", *LABEL_FIELDS})


@dataclass
class GraphShard:
    """All graphs (frames) of one scene. G graphs, N nodes and M edges in all.

    - ``frame``, ``timestamp_ms``: (G,) int64
    - ``node_ptr``, ``edge_ptr``: (G+1,) int64 offsets into the node and edge tensors
    - ``x``: (N, F) float32 node features named by ``node_features``
    - ``edge_index``: (2, M) int64, local to each graph (see module docstring for direction)
    - ``edge_attr``: (M, E) float32 named by ``edge_features``
    - ``y``: (N,) float32 label (m/s^2); ``y_mask``: (N,) bool
    - ``track``: (N,) int64 into ``track_ids``; ``agent_type``: (N,) int64 into sgpred.tracks.AGENT_TYPES
    - ``is_ego``: (N,) bool; ``pos``: (N, 2) float32 (m); ``heading``: (N,) float32; ``speed``: (N,) float32
    - ``target_role``: (N,) int8 into TARGET_ROLES, or None (no roles: every node 0)
    - ``targets``: K label column names, ``y_targets`` (N, K) float32, ``y_targets_mask`` (N, K) bool;
      ``future`` (N, S, 2) float32 and ``future_mask`` (N, S) bool: all None unless built with
      ``--horizons`` / ``--lateral`` (sgpred.scene.targets says what they hold)
    """

    dataset: str
    scene: str
    node_features: list[str]
    edge_features: list[str]
    track_ids: list[str]
    frame: torch.Tensor
    timestamp_ms: torch.Tensor
    node_ptr: torch.Tensor
    edge_ptr: torch.Tensor
    x: torch.Tensor
    edge_index: torch.Tensor
    edge_attr: torch.Tensor
    y: torch.Tensor
    y_mask: torch.Tensor
    track: torch.Tensor
    agent_type: torch.Tensor
    is_ego: torch.Tensor
    pos: torch.Tensor
    heading: torch.Tensor
    speed: torch.Tensor
    target_role: torch.Tensor | None = None
    targets: list[str] | None = None
    y_targets: torch.Tensor | None = None
    y_targets_mask: torch.Tensor | None = None
    future: torch.Tensor | None = None
    future_mask: torch.Tensor | None = None

    @property
    def num_graphs(self) -> int:
        return len(self.frame)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format_version": FORMAT_VERSION}
        out.update(
            {
                f.name: getattr(self, f.name)
                for f in fields(self)
                if not (f.name in OPTIONAL_FIELDS and getattr(self, f.name) is None)
            }
        )
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str | Path = "<shard>") -> GraphShard:
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise SchemaError(
                f"graph shard format {version} (this sgpred reads {FORMAT_VERSION})", path=source
            )
        missing = [f.name for f in fields(cls) if f.name not in data and f.name not in OPTIONAL_FIELDS]
        if missing:
            raise SchemaError(f"graph shard lacks {missing}", path=source)
        return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})

    def save(self, path: str | Path) -> None:
        """Write atomically (temporary name, then rename)."""
        save_torch(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> GraphShard:
        """Read a shard with torch's safe loader; anything else is one SchemaError naming the file."""
        import torch

        try:
            data = torch.load(path, weights_only=True, map_location="cpu")
        except Exception as exc:  # corrupt, foreign, or holding code: never torch's multi-line advice
            raise SchemaError(
                f"not a sgpred shard ({torch_load_problem(exc)}); {REBUILD}", path=path
            ) from exc
        if not isinstance(data, dict):
            raise SchemaError(f"not a sgpred shard (expected a dict of tensors); {REBUILD}", path=path)
        shard = cls.from_dict(data, source=path)
        vars(shard)["_source"] = Path(path)  # for the repr only: not a field, so never saved
        return shard

    def node_slice(self, g: int) -> slice:
        return slice(int(self.node_ptr[g]), int(self.node_ptr[g + 1]))

    def edge_slice(self, g: int) -> slice:
        return slice(int(self.edge_ptr[g]), int(self.edge_ptr[g + 1]))

    def graph(self, g: int):
        """Graph g as a torch_geometric ``Data``: the model's ``x``, ``edge_index``, ``edge_attr``,
        ``y`` and ``y_mask``; per node ``track`` (index into ``track_ids``), ``track_id`` (the ids
        themselves, a list of str), ``agent_type`` (AGENT_TYPES code), ``is_ego``, ``pos`` (m),
        ``speed`` (m/s), ``heading`` (rad), ``target_role``; per edge ``edge_type`` (int64 index of
        the shard's relation types, ``relation_types.shard_types``: 0 lon, 1 lat, 2 int); per graph ``dataset``, ``scene`` (str) and ``frame`` (int).

        The per-node tensors are what ``torch_geometric.utils.to_networkx(data, node_attrs=[...])``
        reads, so the graph goes to networkx with its speeds and headings; ``sgpred.export`` makes
        the richer MultiDiGraph (one typed edge per relation)."""
        ns, es = self.node_slice(g), self.edge_slice(g)
        nodes = {name: getattr(self, name)[ns] for name in GRAPH_NODE_FIELDS}
        return graph_data(
            nodes | {"target_role": self.roles()[ns]},
            self.edge_index[:, es],
            self.edge_attr[es],
            edge_features=self.edge_features,
            track_ids=self.track_ids,
            place=(self.dataset, self.scene, int(self.frame[g])),
        )

    def edge_types(self, edges: slice | None = None) -> torch.Tensor:
        """(M,) int64 relation type of each edge (of ``edges``), an index of the shard's types: the type
        column of ``edge_attr`` that is set (one per edge; build-graphs writes one edge per relation)."""
        return edge_type_codes(self.edge_attr if edges is None else self.edge_attr[edges], self.edge_features)

    def __repr__(self) -> str:
        """Short: the scene and its sizes, not every tensor."""
        source = vars(self).get("_source")
        where = "" if source is None else f", path={str(source)!r}"
        return (
            f"GraphShard(dataset={self.dataset!r}, scene={self.scene!r}, graphs={self.num_graphs}, "
            f"nodes={int(self.node_ptr[-1])}, edges={int(self.edge_ptr[-1])}{where})"
        )

    def roles(self) -> torch.Tensor:
        """(N,) int8 target roles (TARGET_ROLES); zeros when the shard has none."""
        import torch

        if self.target_role is not None:
            return self.target_role
        return torch.zeros(len(self.y), dtype=torch.int8)


GRAPH_NODE_FIELDS = ("x", "y", "y_mask", "track", "agent_type", "is_ego", "pos", "speed", "heading")


def graph_data(
    nodes: dict[str, torch.Tensor],
    edge_index: torch.Tensor,
    edge_attr: torch.Tensor,
    *,
    edge_features: list[str],
    track_ids: list[str],
    place: tuple[str, str, int],
    **extra: Any,
) -> Any:
    """One graph as a torch_geometric ``Data`` (see ``GraphShard.graph``): the per-node tensors
    ``nodes`` (``track`` indexing ``track_ids``), the edges, and ``place`` = (dataset, scene, frame);
    adds ``track_id`` and ``edge_type``. ``extra``: further attributes (the training data's ``target``)."""
    from torch_geometric.data import Data

    dataset, scene, frame = place
    return Data(
        edge_index=edge_index,
        edge_attr=edge_attr,
        **nodes,
        track_id=[track_ids[t] for t in nodes["track"].tolist()],
        edge_type=edge_type_codes(edge_attr, edge_features),
        dataset=dataset,
        scene=scene,
        frame=frame,
        **extra,
    )


def edge_type_codes(edge_attr: torch.Tensor, edge_features: list[str]) -> torch.Tensor:
    """(M,) int64 relation type of each row of ``edge_attr`` (columns ``edge_features``), an index of
    its relation types (``shard_types``): the type column that is set (one edge per relation)."""
    return edge_attr[:, [edge_features.index(t) for t in shard_types(edge_features)]].argmax(dim=1)


REBUILD = "rebuild with `sgpred build-graphs --force`"


def torch_load_problem(exc: BaseException) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in a few words (torch's own text is many
    lines that advise ``weights_only=False``, which would run whatever code the file holds)."""
    import pickle

    if isinstance(exc, pickle.UnpicklingError):
        return "not a torch file of tensors and plain values: it may hold code or classes"
    if isinstance(exc, OSError):
        return f"cannot be read: {exc.strerror or type(exc).__name__}"
    return "a damaged or truncated torch file"


def check_layout(info: dict[str, Any], *, source: str | Path) -> None:
    """Refuse a graphs folder from another format version."""
    if info.get("format_version") != FORMAT_VERSION:
        raise SchemaError(
            f"graphs format {info.get('format_version')} (this sgpred reads {FORMAT_VERSION}); "
            "rebuild with `sgpred build-graphs --force`",
            path=source,
        )


def save_tensor_dict(data: dict[str, Any], path: str | Path) -> None:
    """``torch.save`` a dict of tensors and plain values atomically (temporary name, then rename)."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(data, tmp)


def load_tensor_dict(path: str | Path, *, what: str, rebuild: str) -> dict[str, Any]:
    """A dict saved by ``save_tensor_dict``, read with torch's safe loader (as ``GraphShard.load``
    reads a shard); anything else (corrupt, foreign, holding code) is one SchemaError naming the file,
    ``what`` it should be and how to ``rebuild``."""
    import torch

    try:
        data = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # never torch's multi-line advice
        raise SchemaError(f"not a {what} ({torch_load_problem(exc)}); {rebuild}", path=path) from exc
    if not isinstance(data, dict):
        raise SchemaError(f"not a {what} (expected a dict of tensors); {rebuild}", path=path)
    return data
