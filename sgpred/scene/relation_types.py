"""The one registry of relation (edge) types: what build-graphs finds, stores, counts and what is drawn.

``RELATION_TYPES`` holds one ``RelationType`` per type, in code order (the ``etype`` codes of
:mod:`sgpred.scene.relations` index it: 0 lon, 1 lat, 2 int). Everything that names relation types reads
it: a shard's edge attributes (``edge_features``: one one-hot column per type, then ``prob``, ``dist`` and
the plug-in types' own attributes), the build counts (``edges_<name>``) and build-graphs' summary, the
``--k-nearest`` groups (:mod:`sgpred.scene.density`), the drawings' colours and line styles
(:mod:`sgpred.render`, the viewer), ``train --relations`` (:mod:`sgpred.training.relations`) and the
ablation report's variant names (:mod:`sgpred.evaluation.ablation`).

lon, lat and int are found together by the lane relation index (``RelationIndex``, one table of
candidate entries per lane graph). A new type is one ``register(RelationType(...))`` with a ``finder``
(``"module:function"``, imported when build-graphs runs) that gets a scene's rows (``SceneRows``) and
returns its edges (``TypeEdges``); sgpred's own files need no change. From your own package, make the
call in a module named in ``SGPRED_DATASETS`` (the plug-in modules sgpred imports on its first look at a
registry, in every worker too; docs/architecture.md, "Adding a relation type").
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from sgpred.datasets import load_plugins
from sgpred.errors import DataError, OptionError, UsageError

if TYPE_CHECKING:
    from sgpred.lanes.graph import LaneGraph
    from sgpred.scene.matching import LaneMatches

LANE_INDEX = "lane index"  # the finder of the built-in types: sgpred.scene.relations.RelationIndex
EDGE_VALUES: tuple[str, ...] = ("prob", "dist")  # the attributes every edge carries, after the type columns
NEUTRAL_COLOUR = "#7f7f7f"  # a type a graphs folder has but this process does not know (no plug-in)


@dataclass(frozen=True)
class RelationType:
    """One relation type.

    - ``name``: its edge-attribute column, ``edges_<name>`` count, ``--relations`` / ``--edges`` name
    - ``colour``: its edges in drawings and the viewer; ``width``, ``opacity``, ``zorder``: the line
    - ``symmetric``: the relation holds both ways (int: routes that meet). Drawn straight, a reciprocal
      pair without heads, its labels placed after the other types'; under ``--k-nearest`` ties of its
      distance go to the pair whose reverse edge is shorter
    - ``finder``: ``"module:function"`` ``(SceneRows) -> TypeEdges``, or LANE_INDEX (lon, lat, int)
    - ``attributes``: further edge-attribute columns its finder fills (0 on the other types' edges)
    """

    name: str
    colour: str
    finder: str
    width: float = 1.3
    opacity: float = 1.0
    zorder: float = 5.0
    symmetric: bool = False
    attributes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name in EDGE_VALUES:
            raise OptionError("name", f"of a relation type must be a lower-case word, not {self.name!r}")
        if self.finder != LANE_INDEX and ":" not in self.finder:
            raise OptionError(
                "finder", f"of relation {self.name} must be 'module:function', not {self.finder!r}"
            )
        clash = [a for a in self.attributes if a in EDGE_VALUES or not a.isidentifier()]
        if clash:
            raise OptionError("attributes", f"of relation {self.name}: {clash[0]!r} is taken or not a word")

    @property
    def style(self) -> tuple[float, float, float]:
        """(line width, opacity scale, zorder) of its drawn edges."""
        return (self.width, self.opacity, self.zorder)

    def load_finder(self) -> Callable[[SceneRows], TypeEdges]:
        """The finder function (its module imported now)."""
        module, _, attribute = self.finder.partition(":")
        finder: Callable[[SceneRows], TypeEdges] = getattr(importlib.import_module(module), attribute)
        return finder


@dataclass(frozen=True)
class SceneRows:
    """What a finder sees of one scene: its N track rows (sorted by frame, then track), frame by frame.

    ``frame`` (N,) int64 frame index (0..F-1: only rows of one frame relate), ``xy`` (N, 2) m,
    ``heading`` (N,) rad (NaN unknown), ``speed`` (N,) m/s, ``agent_type`` (N,) str (sgpred.tracks),
    ``matches`` the rows' lane matches (``agent`` indexes the rows), ``lanes`` the scene's lane graph,
    ``max_distance`` the build's relation search bound (m)."""

    frame: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    agent_type: np.ndarray
    matches: LaneMatches
    lanes: LaneGraph
    max_distance: float


@dataclass(frozen=True)
class TypeEdges:
    """A finder's edges: row indices ``src`` (i, hears) and ``dst`` (j) of one frame, ``dist`` (m);
    ``prob`` (default 1), ``side`` (a ``--k-nearest`` group within the type: -1, 0 or +1; default 0) and
    one array per name of the type's ``attributes``."""

    src: np.ndarray
    dst: np.ndarray
    dist: np.ndarray
    prob: np.ndarray | None = None
    side: np.ndarray | None = None
    attributes: Mapping[str, np.ndarray] = field(default_factory=dict)


RELATION_TYPES: dict[str, RelationType] = {}


def register(relation: RelationType, *, replace: bool = False) -> RelationType:
    """Add a relation type (after the ones registered before: its code is the next one). A name taken
    is a UsageError unless ``replace``; only plug-in types (a finder function) may be added."""
    taken = RELATION_TYPES.get(relation.name)
    if taken is not None and not replace and taken != relation:
        raise UsageError(f"relation type {relation.name!r} is already registered")
    if relation.finder == LANE_INDEX and len(RELATION_TYPES) >= len(BUILTIN_NAMES):
        raise UsageError(f"relation type {relation.name!r} needs a finder ('module:function')")
    RELATION_TYPES[relation.name] = relation
    return relation


BUILTIN_NAMES: tuple[str, ...] = ("lon", "lat", "int")  # the lane index's codes LON, LAT, INT, in order
register(RelationType("lon", "#1f77b4", LANE_INDEX, zorder=5.2))
register(RelationType("lat", "#2ca02c", LANE_INDEX, zorder=5.1))
# int thin and light under lon / lat (which it outnumbers)
register(RelationType("int", "#d62728", LANE_INDEX, width=0.7, opacity=0.55, zorder=4.5, symmetric=True))


def relation_types() -> tuple[RelationType, ...]:
    """The registered types (plug-ins included), in code order."""
    load_plugins()  # the one plug-in mechanism (SGPRED_DATASETS), shared with the datasets
    return tuple(RELATION_TYPES.values())


def relation_names() -> tuple[str, ...]:
    """The registered type names, in code order."""
    return tuple(t.name for t in relation_types())


def get_type(name: str) -> RelationType | None:
    """The registered type ``name``; None for one this process does not know."""
    return {t.name: t for t in relation_types()}.get(name)


def plugin_types() -> tuple[RelationType, ...]:
    """The types with their own finder (not lon, lat, int)."""
    return tuple(t for t in relation_types() if t.finder != LANE_INDEX)


def edge_features(types: Sequence[RelationType] | None = None) -> tuple[str, ...]:
    """The edge-attribute columns of shards built with ``types`` (default: every registered type): one
    one-hot column per type, ``prob``, ``dist``, then the types' own attributes."""
    types = relation_types() if types is None else tuple(types)
    return (*(t.name for t in types), *EDGE_VALUES, *(a for t in types for a in t.attributes))


BUILTIN_FEATURES: tuple[str, ...] = (*BUILTIN_NAMES, *EDGE_VALUES)  # the columns without plug-ins


def shard_types(edge_features: Sequence[str]) -> tuple[str, ...]:
    """The relation types of a shard or graphs folder, from its ``edge_features``: the type columns come
    first, before ``prob`` (so a folder built with a plug-in type reads without the plug-in)."""
    names = list(edge_features)
    return tuple(names[: names.index(EDGE_VALUES[0])]) if EDGE_VALUES[0] in names else tuple(names)


def colour(name: str) -> str:
    """How edges of type ``name`` are drawn; grey for a type this process does not know."""
    found = get_type(name)
    return NEUTRAL_COLOUR if found is None else found.colour


def style(name: str) -> tuple[float, float, float]:
    """(line width, opacity scale, zorder) of type ``name``'s edges (a plain line for an unknown one)."""
    found = get_type(name)
    return (1.0, 1.0, 5.0) if found is None else found.style


def is_symmetric(name: str) -> bool:
    found = get_type(name)
    return found is not None and found.symmetric


def edge_count_keys() -> tuple[str, ...]:
    """The build counts of edges per type: ``edges_lon``, ``edges_lat``, ..."""
    return tuple(f"edges_{name}" for name in relation_names())


def found_edges(relation: RelationType, rows: SceneRows) -> dict[str, np.ndarray]:
    """A plug-in type's edges in a scene, checked and sorted by (src, dst): the columns ``src``, ``dst``,
    ``prob``, ``dist``, ``side`` and the type's attributes. A DataError names the type when the finder
    relates rows of two frames, a row to itself, or returns columns of different lengths."""
    found = relation.load_finder()(rows)
    src, dst = np.asarray(found.src, np.int64), np.asarray(found.dst, np.int64)
    m = len(src)
    columns: dict[str, Any] = {
        "prob": np.ones(m) if found.prob is None else found.prob,
        "dist": found.dist,
        "side": np.zeros(m, np.int8) if found.side is None else found.side,
        **{a: found.attributes.get(a) for a in relation.attributes},
    }
    if len(dst) != m or any(v is None or len(v) != m for v in columns.values()):
        raise DataError(f"relation type {relation.name}: the finder's columns differ in length or miss one")
    n = len(rows.frame)
    if m and (src.min() < 0 or dst.min() < 0 or max(src.max(), dst.max()) >= n):
        raise DataError(f"relation type {relation.name}: an edge names a row outside the scene")
    if m and ((rows.frame[src] != rows.frame[dst]).any() or (src == dst).any()):
        raise DataError(f"relation type {relation.name}: an edge joins two frames or a row to itself")
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    if m > 1 and ((src[1:] == src[:-1]) & (dst[1:] == dst[:-1])).any():
        raise DataError(f"relation type {relation.name}: the finder returns a pair twice (one edge per pair)")
    out = {"src": src, "dst": dst}
    out.update({k: np.asarray(v)[order] for k, v in columns.items()})
    return out
