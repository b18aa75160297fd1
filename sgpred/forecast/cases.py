"""Forecasting cases, as the INTERPRET single-agent track defines them, cut from a graphs folder.

A case is one target at one frame t: its ``observed`` positions up to t (10 frames, 1 s, for INTERACTION;
50 for Argoverse 2) and its ``horizon`` future positions after t (30, 3 s; 60 for Argoverse 2), 10 Hz.
Targets are vehicles (car, truck, bus, motorcycle) present in every one of those frames (fully observed);
Argoverse 2's are its focal tracks (``targets="scored"``: the scored ones too), at the scenario's
prescribed frame (the 50th: one case per focal track and scenario). Elsewhere a case is cut wherever its
last observed frame is a multiple of ``stride`` (default 10 frames: 1 s, so two cases of one target
overlap by 3 s of their 4), then every ``every``-th case is kept (for quick runs).

Everything is in the target frame: the origin is the target's position at t, x points along its heading
at t, y to its left. The lane context is the course of the road ahead (:mod:`sgpred.forecast.lanes_ahead`):
``lanes`` (C, L, P, 2) points every ``lane_spacing_m`` metres (1 m per second of horizon: 3 m for
INTERACTION, 6 m for Argoverse 2) along up to L = 6 lane hypotheses, ranked by probability.

Folder (``sgpred cases``, :mod:`sgpred.forecast.stage`)::

    manifest.json       stage "cases": parameters, the graphs' fingerprint, counts
    index.parquet       one row per case: case_id, dataset, scene, location, frame, track_id, split, role,
                        row (the case's position in its scene's shard)
    shards/<scene>.pt   the scene's cases (CaseShard.to_dict), torch.load(weights_only=True)

Read it with ``open_cases(folder)`` (``.scenes``, ``.index``, ``.shard(scene)``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, SchemaError
from sgpred.forecast.case_options import CaseOptions
from sgpred.forecast.lanes_ahead import lane_hypotheses
from sgpred.options import check_int, validate_options
from sgpred.scene.matching import MatchIndex
from sgpred.scene.tensors import load_tensor_dict, save_tensor_dict
from sgpred.training.splits import check_fractions, parse_fractions
from sgpred.workspace import require_stage_output

if TYPE_CHECKING:
    import torch

    from sgpred.lanes.graph import LaneGraph
    from sgpred.scene.tensors import GraphShard

CASES_FORMAT = 1
PERIOD_MS = 100  # INTERPRET and Argoverse 2 are 10 Hz; a scene at another rate has no cases
DEFAULT_WINDOW = (10, 30)  # observed, predicted frames (INTERPRET)
WINDOWS: dict[str, tuple[int, int]] = {"argoverse2": (50, 60)}
FIXED_FRAME = frozenset({"argoverse2"})  # one case per target at the scenario's last observed frame
INDEX_COLUMNS = ("case_id", "dataset", "scene", "location", "frame", "track_id", "split", "role", "row")


def dataset_window(dataset: str) -> tuple[int, int]:
    """(observed, horizon) frames of a dataset's cases."""
    return WINDOWS.get(dataset, DEFAULT_WINDOW)


def lane_spacing(horizon: int) -> float:
    """Metres between two lane points: 1 m per second of horizon (3 m for 3 s, 6 m for 6 s)."""
    return horizon * PERIOD_MS / 1000.0


@dataclass(frozen=True)
class CaseParams(CaseOptions):
    """Options of the cases stage (``CaseOptions``, declared there) and the shape of a case's lane
    context, checked when made (they go into the manifest, ``to_dict``)."""

    max_lanes: int = 6  # L lane hypotheses per case
    lane_points: int = 20  # P points per hypothesis

    def __post_init__(self) -> None:
        """The one check of every option; ``fractions`` become three floats (so the manifest is the same)."""
        if isinstance(self.fractions, str):  # the API's text, as --fractions
            object.__setattr__(self, "fractions", parse_fractions(self.fractions))
        validate_options(self)
        checked = {
            "fractions": check_fractions(list(self.fractions)),
            "max_lanes": check_int("max_lanes", self.max_lanes, minimum=1),
            "lane_points": check_int("lane_points", self.lane_points, minimum=2),
        }
        for key, value in checked.items():
            object.__setattr__(self, key, value)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["fractions"] = list(self.fractions)
        d["format"] = CASES_FORMAT
        return d


# ------------------------------------------------------------------------------------------ the shard


@dataclass(frozen=True)
class CaseShard:
    """The C cases of one scene (contract of docs/forecasting.md, "Cases"). Shapes:

    - ``frame``, ``timestamp_ms`` (C,) int64: the last observed frame and its time; ``graph`` (C,) int64
      that frame's graph in the scene's GraphShard; ``node`` (C,) int64 the target's node there (global in
      the shard); ``track`` (C,) int64 into ``track_ids``; ``role`` (C,) int8 (TARGET_ROLES, 0 none)
    - ``origin`` (C, 3) float32: world x, y, yaw of the target at the last observed step
    - ``history`` (C, H, 2), ``history_mask`` (C, H): observed positions, target frame (the last is 0, 0)
    - ``future`` (C, T, 2), ``future_mask`` (C, T): the ground-truth future, target frame
    - ``speed`` (C,) float32: the ground-truth speed at the last observed step (m/s)
    - ``lanes`` (C, L, P, 2) float32, ``lane_prob`` (C, L), ``lane_mask`` (C, L) bool: the lane hypotheses
      ahead, most probable first (absent ones are zeros, mask False)
    - ``case_id`` (C,) int64: the index's case ids (filled by the reader; -1 in a bare shard)
    """

    scene: str
    dataset: str
    track_ids: list[str]
    observed: int
    horizon: int
    period_s: float
    lane_spacing_m: float
    frame: torch.Tensor
    timestamp_ms: torch.Tensor
    graph: torch.Tensor
    node: torch.Tensor
    track: torch.Tensor
    role: torch.Tensor
    origin: torch.Tensor
    history: torch.Tensor
    history_mask: torch.Tensor
    future: torch.Tensor
    future_mask: torch.Tensor
    speed: torch.Tensor
    lanes: torch.Tensor
    lane_prob: torch.Tensor
    lane_mask: torch.Tensor
    case_id: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.frame)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "case_id"}
        out["format"] = CASES_FORMAT
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str | Path = "<cases>") -> CaseShard:
        if data.get("format") != CASES_FORMAT:
            raise SchemaError(f"cases shard format {data.get('format')} (this sgpred reads {CASES_FORMAT})",
                              path=source)  # fmt: skip
        missing = [f.name for f in fields(cls) if f.name not in data and f.name != "case_id"]
        if missing:
            raise SchemaError(f"cases shard lacks {missing}", path=source)
        shard = cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data})
        check_case_shard(shard, source)
        return shard

    def save(self, path: str | Path) -> None:
        save_tensor_dict(self.to_dict(), path)

    @classmethod
    def load(cls, path: str | Path) -> CaseShard:
        data = load_tensor_dict(
            path, what="sgpred cases shard", rebuild="rebuild with `sgpred cases --force`"
        )
        return cls.from_dict(data, source=path)


def check_case_shard(shard: CaseShard, path: str | Path) -> None:
    """Refuse a shard whose tensors do not have the shapes of its C cases, H, T, L and P."""
    c, h, t = len(shard.frame), shard.observed, shard.horizon
    want = {"timestamp_ms": (c,), "graph": (c,), "node": (c,), "track": (c,), "role": (c,),
            "origin": (c, 3), "history": (c, h, 2), "history_mask": (c, h), "future": (c, t, 2),
            "future_mask": (c, t), "speed": (c,)}  # fmt: skip
    for name, shape in want.items():
        if tuple(getattr(shard, name).shape) != shape:
            raise SchemaError(f"cases shard {name} is not {shape}", path=path, key=name)
    lanes = tuple(shard.lanes.shape)
    if len(lanes) != 4 or lanes[0] != c or lanes[3] != 2:
        raise SchemaError("cases shard lanes is not (C, L, P, 2)", path=path, key="lanes")
    for name in ("lane_prob", "lane_mask"):
        if tuple(getattr(shard, name).shape) != lanes[:2]:
            raise SchemaError(f"cases shard {name} is not (C, L)", path=path, key=name)


# ------------------------------------------------------------------------------------ cutting cases


@dataclass(frozen=True)
class Windows:
    """Where the cases of one scene lie in its GraphShard: ``nodes`` (C, H + T) node indices of each
    case's frames in time order (the last observed one at column H - 1)."""

    nodes: np.ndarray
    counts: dict[str, int]


def vehicle_codes() -> np.ndarray:
    from sgpred.tracks import AGENT_TYPES, VEHICLE_TYPES  # lazy: keeps pyarrow out of this module's import

    return np.array([i for i, t in enumerate(AGENT_TYPES) if t in VEHICLE_TYPES])


def target_nodes(shard: GraphShard, targets: str) -> np.ndarray:
    """(N,) bool: the nodes that may be a case's target (see the module docstring)."""
    role = shard.roles().numpy()
    if targets == "auto":
        targets = "focal" if shard.dataset in FIXED_FRAME else "vehicles"
    if targets == "focal":
        return role == 2
    if targets == "scored":
        return role >= 1
    return np.isin(shard.agent_type.numpy(), vehicle_codes())


def case_windows(shard: GraphShard, params: CaseParams, observed: int, horizon: int) -> Windows:
    """The windows of ``observed + horizon`` consecutive frames of the targets (a track row in every
    frame), selected by stride (or the fixed frame), ordered by (last observed frame, track)."""
    span = observed + horizon
    node_ptr = shard.node_ptr.numpy()
    fidx: np.ndarray = np.repeat(np.arange(shard.num_graphs), np.diff(node_ptr))
    frame = shard.frame.numpy()[fidx]
    track = shard.track.numpy()
    order = np.lexsort((frame, track))
    tr, fr = track[order], frame[order]
    start = np.arange(max(len(order) - span + 1, 0))
    whole = (tr[start + span - 1] == tr[start]) & (fr[start + span - 1] - fr[start] == span - 1)
    is_target = target_nodes(shard, params.targets)
    last = order[start + observed - 1]
    ok = whole & is_target[last]
    target_tracks = np.unique(track[is_target])
    long_enough = np.unique(tr[start[ok]])
    if shard.dataset in FIXED_FRAME:
        ok &= fr[start + observed - 1] == frame.min() + observed - 1 if len(frame) else ok
    else:
        ok &= fr[start + observed - 1] % params.stride == 0
    first = start[ok]
    first = first[np.lexsort((tr[first], fr[first + observed - 1]))][:: params.every]
    nodes = order[first[:, None] + np.arange(span)[None, :]] if len(first) else np.zeros((0, span), np.int64)
    counts = {
        "target_tracks": len(target_tracks),
        "short_tracks": int(len(target_tracks) - len(long_enough)),
        "cases": len(nodes),
    }
    return Windows(nodes.astype(np.int64), counts)


def to_target_frame(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Points (C, ..., 2) in world coordinates -> each case's target frame (origin (C, 3): x, y, yaw)."""
    c, s = np.cos(origin[:, 2]), np.sin(origin[:, 2])
    shape = (len(origin),) + (1,) * (points.ndim - 2)
    dx = points[..., 0] - origin[:, 0].reshape(shape)
    dy = points[..., 1] - origin[:, 1].reshape(shape)
    c, s = c.reshape(shape), s.reshape(shape)
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def to_world(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The inverse of ``to_target_frame``: target-frame points (C, ..., 2) -> world coordinates."""
    c, s = np.cos(origin[:, 2]), np.sin(origin[:, 2])
    shape = (len(origin),) + (1,) * (points.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    x, y = points[..., 0], points[..., 1]
    return np.stack(
        [c * x - s * y + origin[:, 0].reshape(shape), s * x + c * y + origin[:, 1].reshape(shape)], axis=-1
    )


_MATCH_INDEXES: dict[int, Any] = {}


def match_index(lanes: LaneGraph):
    """The MatchIndex of a lane graph (build-graphs' matching), built once per process and graph."""
    key = id(lanes)
    if key not in _MATCH_INDEXES:
        _MATCH_INDEXES.clear()  # one graph at a time: scenes of one map come one after another
        _MATCH_INDEXES[key] = (lanes, MatchIndex(lanes))
    return _MATCH_INDEXES[key][1]


def case_lanes(
    shard: GraphShard, nodes: np.ndarray, origin: np.ndarray, lanes: LaneGraph | None, params: CaseParams,
    spacing: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:  # fmt: skip
    """(lanes (C, L, P, 2) target frame, lane_prob (C, L), lane_mask (C, L), cases with no lane) of the
    targets at their last observed node ``nodes`` (C,)."""
    from sgpred.scene.build import match_kinds, match_rows  # lazy: keeps pyarrow out of this module's import
    from sgpred.tracks import AGENT_TYPES  # lazy: keeps pyarrow out of this module's import

    c, big_l, p = len(nodes), params.max_lanes, params.lane_points
    pts = np.zeros((c, big_l, p, 2))
    prob = np.zeros((c, big_l))
    mask: np.ndarray = np.zeros((c, big_l), dtype=bool)
    if lanes is None or lanes.num_lanes == 0 or c == 0:
        return pts.astype(np.float32), prob.astype(np.float32), mask, c
    xy: np.ndarray = origin[:, :2].astype(np.float64)
    kinds = None
    if lanes.has_types:
        kinds = match_kinds(np.array(AGENT_TYPES)[shard.agent_type.numpy()[nodes]])
    m = match_rows(match_index(lanes), xy, origin[:, 2].astype(np.float64), kinds)
    bounds = np.asarray(np.searchsorted(m.agent, np.arange(c + 1)), dtype=np.int64)
    for i in range(c):
        sl = slice(bounds[i], bounds[i + 1])
        world, pr = lane_hypotheses(
            lanes, m.lane[sl], m.s[sl], m.prob[sl], max_routes=big_l, spacing=spacing, points=p
        )
        k = len(pr)
        pts[i, :k], prob[i, :k], mask[i, :k] = world, pr, True
    local = to_target_frame(pts.reshape(c, big_l * p, 2), origin).reshape(c, big_l, p, 2)
    local[~mask] = 0.0
    return local.astype(np.float32), prob.astype(np.float32), mask, int((~mask.any(axis=1)).sum())


def scene_cases(
    shard: GraphShard, lanes: LaneGraph | None, params: CaseParams
) -> tuple[CaseShard | None, dict[str, int], list[str]]:
    """The cases of one scene's GraphShard (None when it has none), its counts and notes. Pure."""
    import torch

    observed, horizon = dataset_window(shard.dataset)
    counts = {"cases": 0, "target_tracks": 0, "short_tracks": 0, "cases_without_lanes": 0}
    frames, ts = shard.frame.numpy(), shard.timestamp_ms.numpy()
    if len(frames) > 1:
        period = float(np.median(np.diff(ts) / np.maximum(np.diff(frames), 1)))
        if abs(period - PERIOD_MS) > 1.0:
            return None, counts, [f"scene {shard.scene}: {period:g} ms per frame, cases need {PERIOD_MS} ms"]
    win = case_windows(shard, params, observed, horizon)
    counts.update(win.counts)
    if not len(win.nodes):
        return None, counts, []
    nodes = win.nodes
    last = nodes[:, observed - 1]
    pos = shard.pos.numpy().astype(np.float64)
    origin = np.concatenate([pos[last], shard.heading.numpy().astype(np.float64)[last, None]], axis=1)
    local = to_target_frame(pos[nodes], origin)
    spacing = lane_spacing(horizon)
    lane_pts, lane_prob, lane_mask, no_lane = case_lanes(shard, last, origin, lanes, params, spacing)
    counts["cases_without_lanes"] = no_lane
    node_ptr = shard.node_ptr.numpy()
    graph = np.searchsorted(node_ptr, last, side="right") - 1
    c = len(last)
    t = torch.from_numpy
    cases = CaseShard(
        scene=shard.scene,
        dataset=shard.dataset,
        track_ids=list(shard.track_ids),
        observed=observed,
        horizon=horizon,
        period_s=PERIOD_MS / 1000.0,
        lane_spacing_m=spacing,
        frame=t(frames[graph].astype(np.int64)),
        timestamp_ms=t(ts[graph].astype(np.int64)),
        graph=t(graph.astype(np.int64)),
        node=t(last.astype(np.int64)),
        track=t(shard.track.numpy()[last].astype(np.int64)),
        role=t(shard.roles().numpy()[last].astype(np.int8)),
        origin=t(origin.astype(np.float32)),
        history=t(local[:, :observed].astype(np.float32)),
        history_mask=torch.ones((c, observed), dtype=torch.bool),
        future=t(local[:, observed:].astype(np.float32)),
        future_mask=torch.ones((c, horizon), dtype=torch.bool),
        speed=t(shard.speed.numpy()[last].astype(np.float32)),
        lanes=t(lane_pts),
        lane_prob=t(lane_prob),
        lane_mask=t(lane_mask),
    )
    return cases, counts, []


def index_rows(cases: CaseShard, location: str, split: str) -> pd.DataFrame:
    """The index rows of one scene's cases (case_id filled in by the stage, in index order)."""
    c = len(cases)
    return pd.DataFrame(
        {
            "case_id": np.full(c, -1, dtype=np.int64),
            "dataset": [cases.dataset] * c,
            "scene": [cases.scene] * c,
            "location": [location] * c,
            "frame": cases.frame.numpy(),
            "track_id": [cases.track_ids[k] for k in cases.track.tolist()],
            "split": [split] * c,
            "role": cases.role.numpy(),
            "row": np.arange(c, dtype=np.int64),
        }
    )


# ---------------------------------------------------------------------------------------- the reader


@dataclass(frozen=True)
class CasesFolder:
    """A cases folder's manifest facts and index (one row per case)."""

    root: Path
    fingerprint: str
    params: dict[str, Any]
    index: pd.DataFrame

    @cached_property
    def scenes(self) -> list[str]:
        """The scenes that have cases, in index order."""
        return self.index["scene"].drop_duplicates().astype(str).tolist()

    def split_scenes(self, split: str) -> list[str]:
        """The scenes of one split (train, val or test) that have cases there."""
        rows = self.index[self.index["split"] == split]
        return rows["scene"].drop_duplicates().astype(str).tolist()

    def shard(self, scene: str) -> CaseShard:
        """The cases of ``scene``, checked, with their case ids from the index."""
        import torch

        if scene not in self.scenes:
            raise DataError(f"no cases of scene {scene!r} here", path=self.root / "index.parquet")
        path = self.root / "shards" / f"{scene}.pt"
        if not path.exists():
            raise DataError(f"cases of scene {scene!r} are missing", path=path)
        shard = CaseShard.load(path)
        rows = self.index[self.index["scene"] == scene]
        if len(rows) != len(shard) or not (rows["row"].to_numpy() == np.arange(len(shard))).all():
            raise SchemaError(f"index rows of scene {scene!r} do not match its shard", path=path)
        ids = torch.from_numpy(rows["case_id"].to_numpy(np.int64).copy())
        return CaseShard(**{**{f.name: getattr(shard, f.name) for f in fields(shard)}, "case_id": ids})


def open_cases(root: str | Path) -> CasesFolder:
    """Read a cases folder's manifest and index; refuse other stages and formats."""
    root = Path(root)
    manifest = require_stage_output(root, "cases", "sgpred cases")
    params = manifest.params or {}
    if params.get("format") != CASES_FORMAT:
        raise SchemaError(f"cases format {params.get('format')} (this sgpred reads {CASES_FORMAT}); "
                          "rebuild with `sgpred cases --force`", path=root / "manifest.json")  # fmt: skip
    path = root / "index.parquet"
    if not path.exists():
        raise DataError("cases folder has no index.parquet; rebuild with `sgpred cases --force`", path=root)
    index = pd.read_parquet(path)
    missing = [c for c in INDEX_COLUMNS if c not in index.columns]
    if missing:
        raise SchemaError(f"cases index lacks columns {missing}", path=path)
    return CasesFolder(root=root, fingerprint=manifest.fingerprint, params=params, index=index)
