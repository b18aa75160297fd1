"""The relation ablation: train and predict on graphs that keep only some relation types.

``--relations lon,int`` (``TrainConfig.relations``) names the edge types a run sees, any non-empty subset
of the registered relation types (sgpred.scene.relation_types) in any order, or ``none`` for graphs without edges. The value is kept in one canonical
form: None for all types (the default, so that runs made before the option keep their config and
identity), ``"none"``, or the kept types comma-separated in registry order (``"lon,int"``).

Edges of the other types are removed, not zeroed: ``keep_relations`` drops their ``edge_index`` columns
and ``edge_attr`` rows and recounts ``edge_ptr``, after the split's flat graphs are loaded (or mapped
from the flat store, which itself stays unfiltered and shared). A node whose edges are all dropped
aggregates nothing (m_i = 0), as a node without relations does. ``--no-edge-data`` is the other
ablation: every edge stays, its attributes are zeros.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import OptionError
from sgpred.scene.relation_types import edge_features, relation_names

if TYPE_CHECKING:
    from sgpred.training.flat_graphs import FlatGraphs

NO_EDGES = "none"
KEY = "relations"
FILTER_CHUNK = 1 << 20  # edges whose types are read at a time (no copy of a mapped edge_attr)


def parse_relations(value: Any, *, path: str | Path | None = None) -> str | None:
    """The canonical form of a relations value: a comma string (``"lat, lon"``), ``"none"``, a list of
    type names, or None (all). Raises OptionError ``relations`` for an unknown, repeated or missing type."""
    if value is None:
        return None
    if isinstance(value, str):
        names = [part.strip() for part in value.split(",")]
        shown = value
    elif isinstance(value, Sequence) and all(isinstance(v, str) for v in value):
        names = [str(v).strip() for v in value]
        shown = ",".join(names)
    else:
        raise OptionError(
            KEY, f"must be edge types such as lon,int, not {type(value).__name__} {value!r}", path=path
        )
    if names == [NO_EDGES]:
        return NO_EDGES
    types = relation_names()
    known = ", ".join(types)
    if not names or names == [""]:
        raise OptionError(KEY, f"is empty; give edge types of {known}, or {NO_EDGES} for no edges", path=path)
    if any(not name for name in names):
        raise OptionError(KEY, f"names an empty type in {shown!r}", path=path)
    if NO_EDGES in names:
        raise OptionError(KEY, f"{NO_EDGES} (no edges) cannot be combined with types: {shown}", path=path)
    unknown = [name for name in names if name not in types]
    if unknown:
        raise OptionError(KEY, f"unknown edge type {unknown[0]!r}; known: {known} (or {NO_EDGES})", path=path)
    if len(set(names)) != len(names):
        raise OptionError(KEY, f"repeats a type: {shown}", path=path)
    if len(names) == len(types):
        return None
    return ",".join(t for t in types if t in names)


def kept_types(relations: str | None) -> tuple[str, ...]:
    """The edge types a canonical relations value keeps (all for None, none for ``"none"``)."""
    if relations is None:
        return relation_names()
    if relations == NO_EDGES:
        return ()
    return tuple(relations.split(","))


def name_suffix(relations: str | None) -> str:
    """What the default run name appends: ``""`` (all), ``-noedges``, ``-rel-lon-int``."""
    if relations is None:
        return ""
    if relations == NO_EDGES:
        return "-noedges"
    return "-rel-" + relations.replace(",", "-")


def keep_relations(flat: FlatGraphs, relations: str | Sequence[str] | None) -> FlatGraphs:
    """``flat`` with only the edges of the kept types (a new FlatGraphs sharing the node tensors; ``flat``
    itself is returned for all types).

    The types are read in slices of the (possibly memory-mapped) edge attributes, and only the kept
    edges are copied; each graph's edges keep their order, so they stay sorted by hearer. The flat
    store's page prefetch then covers the node tensors only (the kept edges are in memory)."""
    import torch

    kept = kept_types(parse_relations(relations))
    if len(kept) == len(relation_names()):
        return flat
    features = edge_features()
    columns = torch.tensor([features.index(t) for t in kept], dtype=torch.int64)
    total = flat.edge_attr.shape[0]
    keep = torch.zeros(total, dtype=torch.bool)
    if len(columns):
        for start in range(0, total, FILTER_CHUNK):
            part = flat.edge_attr[start : start + FILTER_CHUNK].index_select(1, columns)
            keep[start : start + FILTER_CHUNK] = (part != 0).any(dim=1)
    edges = keep.nonzero().squeeze(1)
    prefetch = flat.prefetch
    return replace(
        flat,
        edge_index=flat.edge_index.index_select(1, edges),
        edge_attr=flat.edge_attr.index_select(0, edges),
        edge_ptr=torch.searchsorted(edges, flat.edge_ptr),  # kept edges before each graph's start
        prefetch=None if prefetch is None else _nodes_only(prefetch),
    )


def _nodes_only(prefetch: Any) -> Any:
    """A prefetch that reads ahead the node pages only: empty edge ranges are skipped."""

    def nodes(node_start: Any, node_end: Any, edge_start: Any, edge_end: Any) -> None:
        prefetch(node_start, node_end, edge_start, edge_start)

    return nodes
