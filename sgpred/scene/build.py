"""Scene graphs from tracks and lanes: one GraphShard per scene, vectorised over all frames of the scene.

Per scene: read its tracks, get its lane graph (the Lanelet2 map named in ``scenes.parquet``, cached in
the workspace's lanes cache; lanes inferred from the tracks when the scene has no map, cached too),
match participants to lanes, find the relations (:mod:`sgpred.scene.relations`), and write the node
features, edges, labels and bookkeeping tensors of every frame into one shard.

Who is matched to lanes: vehicles (car, truck, bus, motorcycle) and bicycles (they ride on the road).
Where the lane graph has lane types (Argoverse 2), vehicles match vehicle and bus lanes and bicycles bike
lanes where one is near, else vehicle lanes (:mod:`sgpred.scene.matching`).
Pedestrians and INTERACTION's mixed ``pedestrian_bicycle`` are nodes without lane edges: the lane graph
holds vehicle lanes, and a pedestrian crossing them has no lane-based relation. Participants with a NaN
heading are not matched either (counted in ``nan_heading``).

Target roles: tracks with a ``track_category`` (Argoverse 2) give each node its role, focal, scored or
none (``target_role``, what ``train --target focal|scored`` selects); shards of tracks without one have
no ``target_role`` tensor.

Label: a_i(t) = (v_i(t + delta) - v_i(t)) / dt with the future row of the same track at frame
t + ``delta_frames`` and dt from the two timestamps; no such row (or dt <= 0, or a NaN speed) masks the
node (``y_mask`` False, ``y`` 0).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.datasets import frame_period_s
from sgpred.errors import DataError, OptionError, SgpredError, UsageError
from sgpred.lanes import load_map
from sgpred.lanes.graph import LaneGraph, cached_lanes
from sgpred.lanes.inferred import InferParams, infer_lanes
from sgpred.options import validate_options
from sgpred.scene.density import nearest_mask
from sgpred.scene.graph_options import GraphOptions
from sgpred.scene.lane_position import lane_position
from sgpred.scene.matching import LaneMatches, MatchIndex, MatchKind
from sgpred.scene.relation_types import (
    LANE_INDEX,
    RelationType,
    SceneRows,
    edge_count_keys,
    edge_features,
    found_edges,
    plugin_types,
    relation_names,
    relation_types,
    shard_types,
)
from sgpred.scene.relations import Edges, RelationIndex, RelationParams, find_relations
from sgpred.scene.targets import (
    frame_period_ms,
    horizon_frames,
    parse_horizons,
    scene_targets,
    speed_label,
    target_names,
)
from sgpred.scene.tensors import FORMAT_VERSION, TARGET_ROLES, GraphShard
from sgpred.tracks import AGENT_TYPES, VEHICLE_TYPES, read_scene, read_scenes, scene_file
from sgpred.workspace import entries_digest, fingerprint

MATCH_TYPES: frozenset[str] = VEHICLE_TYPES | {"bicycle"}
OUTSIDE_MARGIN = 10.0  # m: a matchable row this far outside the map's lanes' bounding box is "outside"
CHUNK_ROWS = 20_000  # rows per vectorised matching / relation step (bounds memory)
INFERRED_CACHE_VERSION = 1

NODE_FEATURE_GROUPS: dict[str, tuple[str, ...]] = {
    "type": tuple(f"type_{t}" for t in AGENT_TYPES),  # class one-hot over sgpred.tracks.AGENT_TYPES
    "speed": ("speed",),  # m/s
    "heading": ("heading_sin", "heading_cos"),  # of the heading from +x (0, 0 when unknown)
    "velocity": ("vx", "vy"),  # m/s, world frame
    "size": ("length", "width"),  # m, 0 when unknown
    "lanes": ("lane_matches",),  # number of kept lane matches (0: no lane)
    "ego": ("is_ego",),  # 1 for the ego vehicle
    "lane_position": ("lateral_offset", "to_conflict"),  # m; see sgpred.scene.lane_position
}
DEFAULT_FRAME_PERIOD_MS = 100.0  # an unregistered dataset's scene with no two frames of a track (no labels)
COLUMNS = ["track_id", "frame", "timestamp_ms", "agent_type", "x", "y", "heading", "vx", "vy", "speed",
           "length", "width", "is_ego", "track_category"]  # fmt: skip
# track_category -> target_role (sgpred.scene.tensors.TARGET_ROLES); other categories are 0 (none)
ROLE_OF_CATEGORY: dict[str, int] = {
    "scored": TARGET_ROLES.index("scored"),
    "focal": TARGET_ROLES.index("focal"),
}


def node_feature_names(groups: tuple[str, ...] | list[str]) -> list[str]:
    """Column names of the node features for the named groups (see NODE_FEATURE_GROUPS)."""
    unknown = [g for g in groups if g not in NODE_FEATURE_GROUPS]
    if unknown:
        raise UsageError(f"unknown node feature {unknown[0]!r}; known: {', '.join(NODE_FEATURE_GROUPS)}")
    if len(set(groups)) != len(groups):
        raise ValueError(f"node feature groups repeat: {list(groups)}")
    return [name for g in groups for name in NODE_FEATURE_GROUPS[g]]


def node_feature_groups(value: str | Sequence[str]) -> tuple[str, ...]:
    """Node feature groups from a comma-separated string ("type,speed") or a sequence of names, checked:
    at least one, none twice, each a key of NODE_FEATURE_GROUPS. Errors name the key ``node_features``."""
    if isinstance(value, str):
        groups, shown = tuple(g.strip() for g in value.split(",") if g.strip()), value
    elif isinstance(value, Sequence) and all(isinstance(g, str) for g in value):
        groups = tuple(value)
        shown = ",".join(groups)
    else:
        raise OptionError("node_features", f"must be group names, not {type(value).__name__} {value!r}")
    if not groups:
        raise OptionError("node_features", "needs at least one group")
    if len(set(groups)) != len(groups):
        raise OptionError("node_features", f"repeats a group: {shown}")
    unknown = [g for g in groups if g not in NODE_FEATURE_GROUPS]
    if unknown:
        raise OptionError(
            "node_features", f"has an unknown group {unknown[0]!r}; known: {', '.join(NODE_FEATURE_GROUPS)}"
        )
    return groups


@dataclass(frozen=True)
class BuildParams(GraphOptions):
    """Options of graph building (``GraphOptions``, declared there), checked when made, and the label
    horizon in frames per dataset once the stage knows them; they go into the graphs manifest
    (``to_dict``). ``node_features`` may be given as a comma-separated string too; it is kept as a tuple
    of group names.
    """

    # (dataset, frames) of the label horizon per dataset of the track folder: set by ``for_datasets``
    dataset_frames: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        """The one check of every option; numbers become float, text tuples (so the manifest is the same)."""
        validate_options(self)
        normalised = {
            "max_distance": float(self.max_distance),
            "node_features": node_feature_groups(self.node_features),
            "horizons": parse_horizons(self.horizons),
            "label_horizon": float(self.label_horizon),
            "dataset_frames": tuple((str(d), int(k)) for d, k in self.dataset_frames),
        }
        for key, value in normalised.items():
            object.__setattr__(self, key, value)

    @property
    def target_horizons(self) -> tuple[float, ...]:
        """The horizons of the label columns: ``horizons``, or the paper's 1 s for ``lateral`` alone."""
        return self.horizons or ((1.0,) if self.lateral else ())

    @property
    def relation_params(self) -> RelationParams:
        return RelationParams(max_distance=self.max_distance, lat_change_only=self.lat_change_only)

    def label_frames(self, dataset: str, measure: Callable[[], float | None] | None = None) -> int:
        """Frames of the label horizon at ``dataset``: ``delta_frames`` if given, else ``label_horizon``
        at the dataset's frame period (as ``for_datasets`` found it, else the registry's, else the ms
        ``measure()`` returns, e.g. from the timestamps; 100 ms when none is known). An OptionError
        (key ``label_horizon``) when it is not a whole number of frames."""
        if self.delta_frames is not None:
            return self.delta_frames
        found = dict(self.dataset_frames).get(dataset)
        if found is not None:
            return found
        period = frame_period_s(dataset)
        ms = period * 1000.0 if period is not None else (measure and measure()) or DEFAULT_FRAME_PERIOD_MS
        return horizon_frames([self.label_horizon], ms, key="label_horizon")[0]

    def for_datasets(
        self, datasets: Sequence[str], measure: Callable[[str], float | None] | None = None
    ) -> BuildParams:
        """These parameters with the label horizon in frames of each of ``datasets``; ``measure(dataset)``
        gives the period (ms) of a dataset that is not registered."""
        frames = tuple(
            (d, self.label_frames(d, None if measure is None else partial(measure, d)))
            for d in sorted(set(datasets))
        )
        return replace(self, dataset_frames=frames)

    def to_dict(self) -> dict[str, Any]:
        """The manifest's parameters; ``k_nearest`` only when set, so that graphs built before the option
        existed (all relations) are not rebuilt. The label horizon is recorded as ``delta_frames``, the
        frames it is at the folder's datasets (one number when they agree, else per dataset; graphs of
        10 Hz data record 10 as before), or as ``label_horizon`` seconds before ``for_datasets``."""
        d = asdict(self)
        del d["dataset_frames"]
        frames = dict(self.dataset_frames)
        if self.delta_frames is not None or frames:
            del d["label_horizon"]
            values = set(frames.values())
            if self.delta_frames is None:
                d["delta_frames"] = values.pop() if len(values) == 1 else frames
        if self.k_nearest is None:
            del d["k_nearest"]
        if not self.horizons:  # likewise the label columns (sgpred.scene.targets): only when asked for
            del d["horizons"]
        else:
            d["horizons"] = list(self.horizons)
        if not self.lateral:
            del d["lateral"]
        d["node_features"] = list(self.node_features)
        rel = self.relation_params  # code defaults too, so that changing them rebuilds
        d["fork_tolerance"], d["slack"] = rel.fork_tolerance, rel.slack
        d["match_types"] = sorted(MATCH_TYPES)
        if plugin_types():  # the relation types, when a plug-in adds one (so that adding it rebuilds)
            d["relations"] = list(relation_names())
        return d


@dataclass(frozen=True)
class SceneJob:
    """One unit of work for the executor (picklable)."""

    tracks: str
    dataset: str
    scene: str
    location: str
    map_path: str | None
    split: str | None
    shard: str  # output file
    lanes_cache: str | None
    params: BuildParams
    relations: tuple[str, ...] = ()  # the relation types the parent process knows (a worker must too)


@dataclass
class SceneResult:
    index: pd.DataFrame | None = None
    counts: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # lines worth a warning
    error: tuple[str, str | None, str | None] | None = None  # (message, path, key) of a DataError
    option_error: bool = False  # the error is an OptionError (e.g. a horizon of no whole frames)


# ----------------------------------------------------------------------------------------- lane graphs

_LANES: dict[tuple, LaneGraph] = {}
_INDEXES: dict[tuple, tuple[RelationIndex, Any]] = {}


def _map_lanes(path: Path, cache_dir: Path | None) -> LaneGraph:
    st = path.stat()
    key = ("map", str(path), st.st_size, st.st_mtime_ns)
    if key not in _LANES:
        lanes = load_map(path, cache_dir=cache_dir)
        if lanes.num_lanes == 0:
            raise DataError("map has no vehicle lanes", path=path)
        _LANES[key] = lanes
    return _LANES[key]


def inferred_lanes(df: pd.DataFrame, source_file: Path, cache_dir: Path | None, scene: str) -> LaneGraph:
    """Lanes inferred from a scene's tracks, cached as .npz under ``cache_dir/inferred`` (keyed by the
    scene file's content and the inference parameters)."""
    params = InferParams()
    digest = hashlib.sha256(source_file.read_bytes())
    digest.update(repr((params, INFERRED_CACHE_VERSION)).encode())
    entry = (
        None if cache_dir is None else Path(cache_dir) / "inferred" / f"{scene}-{digest.hexdigest()[:16]}.npz"
    )
    return cached_lanes(entry, lambda: (infer_lanes(df, params, source=f"inferred:{scene}"), None))[0]


def map_hint(dataset: str) -> str:
    """How a scene of ``dataset`` gets its map (its adapter says; a dataset sgpred does not know: a
    general hint)."""
    from sgpred.datasets import DATASETS, get_adapter  # lazy: read when called (tests replace it)

    return get_adapter(dataset).map_hint if dataset in DATASETS else "convert it with its map"


def scene_lanes(job: SceneJob, df: pd.DataFrame, counts: dict, notes: list[str]) -> LaneGraph:
    """The lane graph of a scene: its map, or inferred lanes when it has none (see module docstring)."""
    cache = Path(job.lanes_cache) if job.lanes_cache else None
    problem: DataError | None = None
    if job.map_path:
        path = Path(job.map_path)
        if not path.is_file():
            problem = DataError(f"map of scene {job.scene} not found", path=path)
        else:
            try:
                return _map_lanes(path, cache)
            except SgpredError as exc:  # keeps the lane (key) the map's error names
                problem = DataError(
                    f"map of scene {job.scene} unusable: {exc.message}", path=exc.path or path, key=exc.key
                )
    elif job.location:
        problem = DataError(
            f"scene {job.scene} has no map for location {job.location!r} "
            f"({map_hint(job.dataset)}, or build with --allow-missing-maps to infer lanes)",
            path=scene_file(job.tracks, job.dataset, job.scene),
        )
    if problem is not None:
        if not job.params.allow_missing_maps:
            raise problem
        counts["maps_missing"] = 1
        notes.append(f"{problem}; lanes inferred from the tracks instead")
    return inferred_lanes(df, scene_file(job.tracks, job.dataset, job.scene), cache, job.scene)


def indexes(lanes: LaneGraph, params: RelationParams) -> tuple[RelationIndex, Any]:
    """(RelationIndex, MatchIndex) of a lane graph, built once per process and graph."""
    key = (
        lanes.source,
        lanes.num_lanes,
        len(lanes.points),
        float(lanes.points.sum()) if len(lanes.points) else 0.0,
        params,
    )
    if key not in _INDEXES:
        _INDEXES[key] = (RelationIndex(lanes, params), MatchIndex(lanes) if lanes.num_lanes else None)
    return _INDEXES[key]


# ------------------------------------------------------------------------------------------ one scene


def prepare_rows(df: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Rows sorted by (frame, track), with ``tix`` (index into the returned sorted track ids)."""
    track_ids = sorted(df["track_id"].astype(str).unique().tolist())
    df = df.assign(
        tix=pd.Categorical(df["track_id"].astype(str), categories=track_ids).codes.astype(np.int64)
    )
    df = df.sort_values(["frame", "tix"], kind="stable").reset_index(drop=True)
    return df, track_ids


def labels(df: pd.DataFrame, delta_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(y, mask) per row: (v(t + delta) - v(t)) / dt of the same track, dt from the timestamps (the
    paper's label; the extra horizons of ``--horizons`` use the same ``speed_label``)."""
    return speed_label(df, delta_frames)


def node_features(
    df: pd.DataFrame, names: list[str], lane_count: np.ndarray, extra: dict[str, np.ndarray] | None = None
) -> np.ndarray:
    """(N, F) float32 for the expanded feature names; NaN (unknown size, heading) becomes 0. ``extra``:
    columns computed elsewhere, by name (the lane-position group)."""
    cols = []
    atype = df["agent_type"].to_numpy()
    heading = df["heading"].to_numpy(np.float64)
    for name in names:
        if name.startswith("type_"):
            col = (atype == name[5:]).astype(np.float64)
        elif name == "heading_sin":
            col = np.sin(heading)
        elif name == "heading_cos":
            col = np.cos(heading)
        elif name == "lane_matches":
            col = lane_count.astype(np.float64)
        elif name == "is_ego":
            col = df["is_ego"].to_numpy(bool).astype(np.float64)
        elif extra is not None and name in extra:
            col = extra[name]
        else:
            col = pd.to_numeric(df[name], errors="coerce").to_numpy(np.float64)
        cols.append(col)
    x = np.stack(cols, axis=1) if cols else np.zeros((len(df), 0))
    return np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def target_roles(df: pd.DataFrame) -> np.ndarray | None:
    """(N,) int8 target role of each row from ``track_category`` (ROLE_OF_CATEGORY), or None when the
    rows have no category (the other datasets: their shards then have no ``target_role``)."""
    if "track_category" not in df.columns or not df["track_category"].notna().any():
        return None
    return df["track_category"].map(ROLE_OF_CATEGORY).fillna(0).to_numpy(np.int8)


def match_rows(
    match_index, xy: np.ndarray, heading: np.ndarray, kind: np.ndarray | None = None
) -> LaneMatches:
    """Lane matches of many rows at once (in chunks); ``agent`` indexes the given rows; ``kind`` (N,)
    MatchKind of each row or None (see :mod:`sgpred.scene.matching`)."""
    parts = []
    for start in range(0, len(xy), CHUNK_ROWS):
        chunk = slice(start, start + CHUNK_ROWS)
        m = match_index.match(xy[chunk], heading[chunk], kind=None if kind is None else kind[chunk])
        parts.append((m.agent + start, m.lane, m.s, m.offset, m.prob))
    if not parts:
        z = np.zeros(0)
        return LaneMatches(z.astype(np.int64), z.astype(np.int64), z, z, z)
    cat = [np.concatenate([p[k] for p in parts]) for k in range(5)]
    return LaneMatches(cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2], cat[3], cat[4])


@dataclass(frozen=True)
class FrameLayout:
    """Where each frame's nodes lie in a scene's rows, sorted by (frame, track) (see ``prepare_rows``).

    ``frames`` (G,) the frame numbers; ``node_start`` (G,) each frame's first row; ``per_frame`` (G,) its
    number of rows; ``fidx`` (N,) the frame index of each row; ``node_ptr`` (G + 1,) the CSR pointer.
    """

    frames: np.ndarray
    node_start: np.ndarray
    per_frame: np.ndarray
    fidx: np.ndarray
    node_ptr: np.ndarray


def frame_layout(df: pd.DataFrame) -> FrameLayout:
    """The frame layout of rows sorted by (frame, track)."""
    frame = df["frame"].to_numpy(np.int64)
    frames, node_start, per_frame = np.unique(frame, return_index=True, return_counts=True)
    fidx = np.repeat(np.arange(len(frames)), per_frame)
    node_ptr = np.append(node_start, len(df)).astype(np.int64)
    return FrameLayout(frames, node_start, per_frame, fidx, node_ptr)


def match_kinds(atype: np.ndarray) -> np.ndarray:
    """(N,) MatchKind of matchable rows: BICYCLE for bicycles, VEHICLE for the others."""
    return np.where(atype == "bicycle", MatchKind.BICYCLE, MatchKind.VEHICLE).astype(np.int8)


def match_scene_rows(
    xy: np.ndarray, heading: np.ndarray, atype: np.ndarray, lanes: LaneGraph, match_index, counts: dict
) -> tuple[LaneMatches, np.ndarray]:
    """Lane matches of the rows that can be matched (MATCH_TYPES with a position and a heading), whose
    ``agent`` indexes all rows, and the number of matches (N,) of each row. Adds ``vehicles``, ``nan_heading``, ``outside_map``, ``matched`` and
    ``unmatched`` to ``counts``."""
    n = len(xy)
    matchable = np.isin(atype, list(MATCH_TYPES))
    valid_xy = np.isfinite(xy).all(axis=1)
    nan_heading = matchable & ~np.isfinite(heading)  # vehicles that cannot be matched for it
    cand = np.flatnonzero(matchable & valid_xy & ~nan_heading)
    counts["vehicles"] = int(matchable.sum())
    counts["nan_heading"] = int(nan_heading.sum())
    if lanes.num_lanes and len(cand):
        lo, hi = lanes.points.min(axis=0) - OUTSIDE_MARGIN, lanes.points.max(axis=0) + OUTSIDE_MARGIN
        pts = xy[matchable & valid_xy]
        counts["outside_map"] = int((~((pts >= lo) & (pts <= hi)).all(axis=1)).sum())
        m = match_rows(
            match_index, xy[cand], heading[cand], match_kinds(atype[cand]) if lanes.has_types else None
        )
        m = LaneMatches(cand[m.agent], m.lane, m.s, m.offset, m.prob)
    else:
        counts["outside_map"] = int((matchable & valid_xy).sum()) if not lanes.num_lanes else 0
        z = np.zeros(0)
        m = LaneMatches(z.astype(np.int64), z.astype(np.int64), z, z, z)
    lane_count = np.bincount(m.agent, minlength=n)
    counts["matched"] = int((lane_count[matchable] > 0).sum())
    counts["unmatched"] = counts["vehicles"] - counts["matched"]
    return m, lane_count


SceneEdges = dict[str, np.ndarray]
"""A scene's relations as columns of equal length: ``src``, ``dst`` (rows), ``etype`` (code into the
relation types), ``prob``, ``dist``, ``side`` and the plug-in types' attributes; sorted by (src, dst, etype)."""


def scene_relations(rel_index: RelationIndex, m: LaneMatches, layout: FrameLayout, n: int) -> SceneEdges:
    """The lane index's relations (lon, lat, int) of every frame, many frames per call (chunks of about
    CHUNK_ROWS rows that end at frame boundaries), sorted by frame."""
    num_frames, node_ptr = len(layout.frames), layout.node_ptr
    found: list[Edges] = []
    order = np.argsort(m.agent, kind="stable")
    m_agent, m_lane, m_s, m_off, m_prob = (a[order] for a in (m.agent, m.lane, m.s, m.offset, m.prob))
    bounds = list(range(0, num_frames, max(1, int(num_frames * CHUNK_ROWS / max(n, 1)))))
    for k, f0 in enumerate(bounds):
        f1 = bounds[k + 1] if k + 1 < len(bounds) else num_frames
        r0, r1 = node_ptr[f0], node_ptr[f1]
        a0, a1 = np.searchsorted(m_agent, [r0, r1])
        if a1 <= a0:
            continue
        chunk = LaneMatches(m_agent[a0:a1], m_lane[a0:a1], m_s[a0:a1], m_off[a0:a1], m_prob[a0:a1])
        found.append(find_relations(rel_index, chunk, group=layout.fidx))

    def cat(key: str, dtype: type) -> np.ndarray:
        return np.concatenate([getattr(e, key) for e in found]).astype(dtype) if found else np.zeros(0, dtype)

    return {
        "src": cat("src", np.int64),
        "dst": cat("dst", np.int64),
        "etype": cat("etype", np.int64),
        "prob": cat("prob", np.float64),
        "dist": cat("dist", np.float64),
        "side": cat("side", np.int8),
    }


def with_plugin_relations(edges: SceneEdges, rows: SceneRows, types: Sequence[RelationType]) -> SceneEdges:
    """``edges`` and the edges of every type of ``types`` with its own finder, merged into (src, dst,
    etype) order; each type's attributes are a column (0 on the other edges). Without such types
    ``edges`` as it is."""
    extra = [(code, t) for code, t in enumerate(types) if t.finder != LANE_INDEX]
    if not extra:
        return edges
    names = [a for _, t in extra for a in t.attributes]
    parts = [{**edges, **{a: np.zeros(len(edges["src"])) for a in names}}]
    for code, relation in extra:
        found = found_edges(relation, rows)
        m = len(found["src"])
        part = {"etype": np.full(m, code, np.int64), **{a: np.zeros(m) for a in names}}
        parts.append(part | found)
    merged: dict[str, np.ndarray] = {
        key: np.concatenate([p[key] for p in parts]).astype(edges_dtype(key)) for key in parts[0]
    }
    order = np.lexsort((merged["etype"], merged["dst"], merged["src"]))
    return {key: column[order] for key, column in merged.items()}


def edges_dtype(key: str) -> type:
    """The dtype of a SceneEdges column."""
    return {"src": np.int64, "dst": np.int64, "etype": np.int64, "side": np.int8}.get(key, np.float64)


def edge_arrays(
    edges: SceneEdges, layout: FrameLayout, features: Sequence[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge_ptr, edge_index, edge_attr) of a shard: the per-frame CSR pointer, the (2, M) endpoints as
    indices within their frame, and the (M, ``features``) attributes (type one-hot, prob, dist, the
    plug-in types' attributes)."""
    src, dst, etype = edges["src"], edges["dst"], edges["etype"]
    efr = layout.fidx[src]
    edge_ptr = np.searchsorted(efr, np.arange(len(layout.frames) + 1)).astype(np.int64)
    local = np.stack([src - layout.node_ptr[efr], dst - layout.node_ptr[efr]])
    attr = np.zeros((len(src), len(features)), dtype=np.float32)
    types = shard_types(features)
    for t, name in enumerate(types):
        attr[:, features.index(name)] = etype == t
    for name in features[len(types) :]:
        attr[:, features.index(name)] = edges[name]
    return edge_ptr, local, attr


def scene_edges(
    rel_index: RelationIndex,
    m: LaneMatches,
    layout: FrameLayout,
    params: BuildParams,
    counts: dict,
    rows: SceneRows,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge_ptr, edge_index, edge_attr) of a scene's relations (every registered type), thinned to the
    k nearest per node and type when ``params.k_nearest`` is set (:mod:`sgpred.scene.density`;
    ``edges_found`` counts them before). Adds ``edges`` and ``edges_<type>`` to ``counts``."""
    types = relation_types()
    edges = with_plugin_relations(scene_relations(rel_index, m, layout, len(layout.fidx)), rows, types)
    if params.k_nearest is not None:
        counts["edges_found"] = len(edges["src"])
        keep = nearest_mask(
            edges["src"],
            edges["dst"],
            edges["etype"],
            edges["side"],
            edges["dist"],
            edges["prob"],
            params.k_nearest,
        )
        edges = {key: column[keep] for key, column in edges.items()}
    counts["edges"] = len(edges["src"])
    for t, relation in enumerate(types):
        counts[f"edges_{relation.name}"] = int((edges["etype"] == t).sum())
    return edge_arrays(edges, layout, edge_features(types))


def build_scene_graphs(
    df: pd.DataFrame, lanes: LaneGraph, params: BuildParams, *, dataset: str, scene: str
) -> tuple[GraphShard, dict[str, Any]]:
    """The GraphShard of one scene's track rows, and its counts. Pure: no file access.

    Steps: sort the rows and lay out the frames, match to lanes, find the relations, make the edge
    arrays, the labels and the node features.
    """
    df, track_ids = prepare_rows(df)
    n = len(df)
    rel_index, match_index = indexes(lanes, params.relation_params)
    layout = frame_layout(df)
    counts: dict[str, Any] = {
        "rows": n,
        "graphs": len(layout.frames),
        "single_participant_frames": int((layout.per_frame == 1).sum()),
    }
    xy = df[["x", "y"]].to_numpy(np.float64)
    heading = df["heading"].to_numpy(np.float64)
    m, lane_count = match_scene_rows(xy, heading, df["agent_type"].to_numpy(), lanes, match_index, counts)

    rows = SceneRows(layout.fidx, xy, heading, df["speed"].to_numpy(np.float64),
                     df["agent_type"].to_numpy(), m, lanes, params.max_distance)  # fmt: skip
    edge_ptr, local, attr = scene_edges(rel_index, m, layout, params, counts, rows)

    y, mask = labels(df, params.label_frames(dataset, lambda: frame_period_ms(df)))
    counts["labelled"] = int(mask.sum())
    names = node_feature_names(params.node_features)
    extra = None
    if "lane_position" in params.node_features:
        extra = lane_position(rel_index, m, n, params.max_distance)
    x = node_features(df, names, lane_count, extra)
    ts = df["timestamp_ms"].to_numpy(np.int64)
    roles = target_roles(df)
    extra_labels = label_columns(df, params, counts, dataset)

    shard = GraphShard(
        dataset=dataset,
        scene=scene,
        node_features=names,
        edge_features=list(edge_features()),
        track_ids=track_ids,
        frame=_tensor(layout.frames.astype(np.int64)),
        timestamp_ms=_tensor(ts[layout.node_start] if n else np.zeros(0, np.int64)),
        node_ptr=_tensor(layout.node_ptr),
        edge_ptr=_tensor(edge_ptr),
        x=_tensor(x),
        edge_index=_tensor(local.astype(np.int64)),
        edge_attr=_tensor(attr),
        y=_tensor(y.astype(np.float32)),
        y_mask=_tensor(mask),
        track=_tensor(df["tix"].to_numpy(np.int64)),
        agent_type=_tensor(
            pd.Categorical(df["agent_type"], categories=list(AGENT_TYPES)).codes.astype(np.int64)
        ),
        is_ego=_tensor(df["is_ego"].to_numpy(bool)),
        pos=_tensor(np.nan_to_num(xy).astype(np.float32)),
        heading=_tensor(np.nan_to_num(heading).astype(np.float32)),
        speed=_tensor(np.nan_to_num(df["speed"].to_numpy(np.float64)).astype(np.float32)),
        target_role=None if roles is None else _tensor(roles),
        **extra_labels,
    )
    return shard, counts


def label_columns(
    df: pd.DataFrame, params: BuildParams, counts: dict[str, Any], dataset: str
) -> dict[str, Any]:
    """The shard's optional label fields (sgpred.scene.targets) when ``horizons`` or ``lateral`` ask
    for them, else none, in frames of the dataset's registered frame period (else the measured one);
    adds ``frame_period_ms`` and ``labelled_<column>`` to ``counts``."""
    if not params.target_horizons:
        return {}

    period = frame_period_s(dataset)
    t = scene_targets(df, params.target_horizons, params.lateral, None if period is None else period * 1000.0)
    counts["frame_period_ms"] = t.period_ms
    for name, column in zip(t.names, t.mask.T, strict=True):
        counts[f"labelled_{name}"] = int(column.sum())
    out: dict[str, Any] = {
        "targets": list(t.names),
        "y_targets": _tensor(t.values),
        "y_targets_mask": _tensor(t.mask),
    }
    if t.future is not None and t.future_mask is not None:
        out["future"], out["future_mask"] = _tensor(t.future), _tensor(t.future_mask)
    return out


def _tensor(a: np.ndarray):
    """A torch tensor owning a copy of ``a`` (pandas may hand out read-only views)."""
    import torch

    return torch.from_numpy(np.array(a, copy=True))


def index_rows(shard: GraphShard, split: str | None, shard_rel: str, location: str = "") -> pd.DataFrame:
    """The index.parquet rows of one shard (``location``: the track table's, "" when none; eval --by
    location reads it, sgpred.evaluation.locations)."""
    nodes = np.diff(shard.node_ptr.numpy())
    edges = np.diff(shard.edge_ptr.numpy())
    labelled = (
        np.add.reduceat(shard.y_mask.numpy().astype(np.int64), shard.node_ptr.numpy()[:-1])
        if len(nodes)
        else np.zeros(0, np.int64)
    )
    g = shard.num_graphs
    return pd.DataFrame(
        {
            "dataset": [shard.dataset] * g,
            "scene": [shard.scene] * g,
            "frame": shard.frame.numpy(),
            "timestamp_ms": shard.timestamp_ms.numpy(),
            "shard": [shard_rel] * g,
            "graph": np.arange(g, dtype=np.int64),
            "nodes": nodes.astype(np.int64),
            "edges": edges.astype(np.int64),
            "labelled": labelled.astype(np.int64),
            "split": pd.Series([split] * g, dtype="string"),
            "location": pd.Series([location] * g, dtype="string"),
        }
    )


def build_scene(job: SceneJob) -> SceneResult:
    """Executor unit: read, build and write one scene's shard. Data errors come back in ``error`` (an
    exception from a worker process would lose its file and key)."""
    result = SceneResult()
    try:
        check_relation_types(job.relations)
        df = read_scene(job.tracks, job.dataset, job.scene, columns=COLUMNS)
        notes: list[str] = []
        counts: dict[str, Any] = {"maps_missing": 0}
        lanes = scene_lanes(job, df, counts, notes)
        shard, scene_counts = build_scene_graphs(df, lanes, job.params, dataset=job.dataset, scene=job.scene)
        counts.update(scene_counts)
        counts["location"] = job.location
        shard.save(job.shard)
        if lanes.source.startswith("inferred"):
            # the lanes these graphs were built on, for `sgpred render` (maps are found via scenes.parquet)
            lanes_dir = Path(job.shard).parent.parent / "lanes"
            lanes_dir.mkdir(parents=True, exist_ok=True)
            lanes.save(lanes_dir / f"{job.scene}.npz")
        rel = Path(job.shard).parent.name + "/" + Path(job.shard).name
        result.index = index_rows(shard, job.split, rel, job.location)
        result.counts = counts
        result.notes = notes
    except SgpredError as exc:
        result.error = (exc.message, exc.path, None if exc.key is None else str(exc.key))
        result.option_error = isinstance(exc, OptionError)
    return result


def check_relation_types(expected: Sequence[str]) -> None:
    """A worker process must know the relation types its parent does (a plug-in registered by code, not
    through SGPRED_DATASETS, is missing in a process pool's workers): else one UsageError."""
    if expected and tuple(expected) != relation_names():
        missing = ", ".join(t for t in expected if t not in relation_names()) or "their order"
        raise UsageError(
            f"this worker lacks relation type(s) {missing}; name the module that registers them in "
            "SGPRED_DATASETS (or run with -j 1)"
        )


# ------------------------------------------------------------------------------------- whole folders

COUNT_KEYS = ("vehicles", "matched", "unmatched", "nan_heading", "outside_map", "single_participant_frames",
              "maps_missing", "labelled")  # fmt: skip


def sum_keys() -> tuple[str, ...]:
    """The counts a build sums over its scenes: rows, graphs, edges, edges per relation type, COUNT_KEYS."""
    return ("rows", "graphs", "edges", *edge_count_keys(), *COUNT_KEYS)


def resolve_label_horizon(params: BuildParams, tracks: Path) -> BuildParams:
    """``params`` with the label horizon in frames of each dataset of the track folder (``for_datasets``):
    by its registered frame period; a dataset that is not registered by the period measured from the
    timestamps of its first scene. Scenes of datasets with different periods each get their own."""
    scenes = read_scenes(tracks)
    first = dict(zip(scenes["dataset"][::-1], scenes["scene"][::-1], strict=True))

    def measure(dataset: str) -> float | None:
        df = read_scene(tracks, dataset, first[dataset], columns=["track_id", "frame", "timestamp_ms"])
        return frame_period_ms(df.assign(tix=pd.factorize(df["track_id"])[0]))

    return params.for_datasets(list(first), measure)


def scene_jobs(
    tracks: Path, shards_dir: Path, lanes_cache: Path | None, params: BuildParams
) -> list[SceneJob]:
    """One job per scene of a track folder (scenes.parquet order)."""
    scenes = read_scenes(tracks)
    dup = scenes["scene"][scenes["scene"].duplicated()]
    if len(dup):
        raise DataError(f"scene id {dup.iloc[0]!r} appears in two datasets; shards are named by scene",
                        path=Path(tracks) / "scenes.parquet")  # fmt: skip
    jobs = []
    for r in scenes.itertuples():
        map_path = r.map_path if isinstance(r.map_path, str) and r.map_path else None
        split = r.split if isinstance(r.split, str) and r.split else None
        jobs.append(
            SceneJob(
                tracks=str(tracks),
                dataset=r.dataset,
                scene=r.scene,
                location=r.location or "",
                map_path=map_path,
                split=split,
                shard=str(Path(shards_dir) / f"{r.scene}.pt"),
                lanes_cache=None if lanes_cache is None else str(lanes_cache),
                params=params,
                relations=relation_names(),
            )
        )
    return jobs


def map_fingerprints(jobs: list[SceneJob]) -> str:
    """A fingerprint of the maps the jobs read (missing ones count as missing), for stage skipping: by
    file name and content (``sgpred.workspace.fingerprint``), not by folder, so a workspace holding its
    maps keeps it when moved or copied."""
    # lazy: read when called (tests replace it)
    from sgpred.lanes.argoverse2_map import CODE_VERSION, is_argoverse2_map

    def stamp(path: str) -> str:
        own = fingerprint(path) if Path(path).exists() else "missing"
        # a new vector-map builder rebuilds (Lanelet2 fingerprints unchanged): its version on a line after
        return f"{own}\nargoverse2-lanes-v{CODE_VERSION}" if is_argoverse2_map(path) else own

    return entries_digest((Path(p).name, stamp(p)) for p in sorted({j.map_path for j in jobs if j.map_path}))


def totals(results: list[SceneResult]) -> dict[str, Any]:
    """Summed counts, plus vehicles / matched per location."""
    out: dict[str, Any] = {"scenes": len(results)}
    for k in sum_keys():
        out[k] = int(sum(r.counts.get(k, 0) for r in results))
    if any("edges_found" in r.counts for r in results):  # --k-nearest: the relations before thinning
        out["edges_found"] = int(sum(r.counts.get("edges_found", 0) for r in results))
    out["nodes"] = out["rows"]
    extra = sorted({k for r in results for k in r.counts if k.startswith("labelled_")})
    for k in extra:  # the label columns of --horizons / --lateral (sgpred.scene.targets)
        out[k] = int(sum(r.counts.get(k, 0) for r in results))
    by_loc: dict[str, dict[str, int]] = {}
    for r in results:
        loc = r.counts.get("location") or "(no map)"
        d = by_loc.setdefault(loc, {"vehicles": 0, "matched": 0})
        d["vehicles"] += r.counts.get("vehicles", 0)
        d["matched"] += r.counts.get("matched", 0)
    out["by_location"] = by_loc
    return out


def write_index(results: list[SceneResult], out_dir: Path) -> pd.DataFrame:
    """index.parquet of a graphs folder from the scene results (scene order)."""
    frames = [r.index for r in results if r.index is not None]
    index = pd.concat(frames, ignore_index=True) if frames else index_rows_empty()
    index.to_parquet(Path(out_dir) / "index.parquet", index=False)
    return index


def index_rows_empty() -> pd.DataFrame:
    cols = {"dataset": "string", "scene": "string", "frame": "int64", "timestamp_ms": "int64",
            "shard": "string", "graph": "int64", "nodes": "int64", "edges": "int64",
            "labelled": "int64", "split": "string", "location": "string"}  # fmt: skip
    return pd.DataFrame({c: pd.Series(dtype=t) for c, t in cols.items()})


def manifest_info(params: BuildParams, results: Sequence[SceneResult] = ()) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "node_features": node_feature_names(params.node_features),
        "node_feature_groups": list(params.node_features),
        "edge_features": list(edge_features()),
        "edge_direction": "edge_index column (i, j): i hears j (follower -> leader); "
        "torch_geometric needs flow='target_to_source'",
        "params": params.to_dict(),
        "match_types": sorted(MATCH_TYPES),
        **({"targets": targets_info(params, results)} if params.target_horizons else {}),
    }


def targets_info(params: BuildParams, results: Sequence[SceneResult] = ()) -> dict[str, Any]:
    """The manifest's record of the label columns: horizons (s), lateral, the column names and the
    frame periods (ms) of the scenes (one value when they agree, as in every dataset sgpred reads)."""
    periods = sorted({p for r in results if (p := r.counts.get("frame_period_ms")) is not None})
    return {
        "horizons": list(params.target_horizons),
        "lateral": params.lateral,
        "names": target_names(params.target_horizons, params.lateral),
        "frame_period_ms": periods[0] if len(periods) == 1 else periods,
        "future": params.lateral,
    }
