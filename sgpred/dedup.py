"""Remove duplicate boxes from any track table: per frame, overlapping boxes conflict; keep a maximum
independent set of the conflict graph.

Why maximum: every box that overlaps no other survives, and among boxes that do overlap, as many as
possible survive (a pair of duplicates loses exactly one; a chain A-B-C keeps A and C). Greedy rules and
``nx.maximal_independent_set`` can keep fewer, and the latter is random.

Method, per scene (all frames at once, vectorised):

1. Each row with a length and width is an oriented rectangle (``box_polygons``). Candidate pairs come
   from one ``shapely.STRtree`` over all frames (each frame shifted far along x, so frames never meet);
   IoU of the candidates via ``shapely.intersection``/``shapely.area`` on arrays. IoU >= ``iou`` is a
   conflict; rows without a size never conflict.
2. Conflicts are the edges of a graph whose nodes are the rows; its connected components (scipy's
   csgraph, vectorised) each lie within one frame. A component of two boxes keeps the better-ranked one.
3. Per larger component, the exact maximum independent set: ``nx.max_weight_clique`` on the complement
   of the component's networkx graph, with integer weights ``2**k + 2**(k-1-r)`` (k nodes, r the node's
   rank): any larger set outweighs any smaller one, and among equally large sets the best-ranked members
   win lexicographically (a pair is the case k = 2: the better rank stays). A track's
   rank is the same in every frame: longer-living track first (more rows in the scene), then the
   360-degree lidar's cuboid (``sensor_id == 0``), then the smaller ``track_id``; so the same physical
   object keeps the same id from frame to frame. The ego is never removed (its neighbours are).
   Components larger than ``exact_max_nodes`` fall back to a greedy rule (repeatedly keep the node with
   the fewest remaining conflicts, best rank on ties, drop its neighbours) and are counted.
4. Id switches: each removed box is represented by its kept neighbour of highest IoU (a kept box by
   itself). When a track present in consecutive frames changes representative, the object switched id;
   each distinct (frame, old id, new id) counts once.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import shapely

from sgpred.dedup_options import DedupOptions  # the options, declared apart (sgpred --help reads them)
from sgpred.errors import DataError
from sgpred.io import write_json
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.tracks import (
    METADATA_KEY,
    SCHEMA_VERSION,
    TRACK_COLUMNS,
    read_scene_rows,
    read_scenes,
    scene_file,
    write_scene,
    write_scenes_table,
)
from sgpred.workspace import (
    Stage,
    StageRun,
    Workspace,
    fingerprint,
    places_fingerprint,
    record_path,
    track_stage_folders,
)

# --- geometry --------------------------------------------------------------------------------------


def box_corners(x, y, heading, length, width) -> np.ndarray:
    """Corners (n, 4, 2) of oriented rectangles given centre, heading (rad), length and width (n,)."""
    x, y, h = (np.asarray(a, dtype=np.float64) for a in (x, y, heading))
    hl, hw = 0.5 * np.asarray(length, dtype=np.float64), 0.5 * np.asarray(width, dtype=np.float64)
    c, s = np.cos(h), np.sin(h)
    lon = np.stack([hl * c, hl * s], axis=-1)  # (n, 2) half-length along the heading
    lat = np.stack([-hw * s, hw * c], axis=-1)  # (n, 2) half-width to the left
    centre = np.stack([x, y], axis=-1)
    return np.stack([centre + lon + lat, centre - lon + lat, centre - lon - lat, centre + lon - lat], axis=1)


def conflict_pairs(
    corners: np.ndarray, frame: np.ndarray, iou_min: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (i < j) of boxes in the same frame with IoU >= ``iou_min``: arrays i, j, iou (m,).

    ``corners`` (n, 4, 2) as from ``box_corners``; ``frame`` (n,) any integer label of the frame.
    """
    n = len(corners)
    if n < 2:
        empty = np.empty(0, dtype=np.int64)
        return empty, empty, np.empty(0)
    # One tree for all frames: shift frame k by k * stride along x, so boxes of different frames are apart.
    # IoU is translation-invariant, so the shifted polygons serve for the areas too.
    _, rank = np.unique(frame, return_inverse=True)
    span = float(np.ptp(corners[..., 0])) + 10.0
    shifted = corners.copy()
    shifted[..., 0] += (rank * span)[:, None]
    polys = shapely.polygons(shifted)
    tree = shapely.STRtree(polys)
    i, j = tree.query(polys, predicate="intersects")
    keep = i < j
    i, j = i[keep], j[keep]
    inter = shapely.area(shapely.intersection(polys[i], polys[j]))
    area = shapely.area(polys)
    iou = inter / np.maximum(area[i] + area[j] - inter, 1e-12)
    hit = iou >= iou_min
    return i[hit].astype(np.int64), j[hit].astype(np.int64), iou[hit]


# --- maximum independent set -----------------------------------------------------------------------


def max_independent_set(
    nodes: list[int],
    edges: list[tuple[int, int]],
    rank: dict[int, int],
    exact_max_nodes: int = DedupOptions.exact_max_nodes,
) -> tuple[set[int], bool]:
    """A maximum independent set of the graph (nodes, edges), ties broken by ``rank`` (lower is better).

    Returns the set and whether it is exact (False: the component was above ``exact_max_nodes`` and
    the greedy fallback was used).
    """
    k = len(nodes)
    if k == 0:
        return set(), True
    if k == 2 and len(edges) == 1:  # the common case: one pair of duplicates
        return {min(nodes, key=lambda v: rank[v])}, True
    order = sorted(nodes, key=lambda v: rank[v])
    if k > exact_max_nodes:
        return _greedy(order, edges), False
    g = nx.Graph()
    g.add_nodes_from(order)
    g.add_edges_from(edges)
    comp = nx.complement(g)
    for r, v in enumerate(order):
        comp.nodes[v]["w"] = (1 << k) + (1 << (k - 1 - r))  # cardinality first, then rank, exactly
    clique, _ = nx.max_weight_clique(comp, weight="w")
    return set(clique), True


def _greedy(order: list[int], edges: list[tuple[int, int]]) -> set[int]:
    """Min-degree greedy (ties: best rank): a maximal, usually near-maximum, independent set."""
    adj: dict[int, set[int]] = {v: set() for v in order}
    for a, b in edges:
        adj[a].add(b)
        adj[b].add(a)
    pos = {v: r for r, v in enumerate(order)}
    alive, chosen = set(order), set()
    while alive:
        v = min(alive, key=lambda u: (len(adj[u] & alive), pos[u]))
        chosen.add(v)
        alive -= adj[v] | {v}
    return chosen


# --- one scene -------------------------------------------------------------------------------------


@dataclass
class SceneStats:
    """Counts of one scene (picklable)."""

    dataset: str
    scene: str
    objects_in: int = 0
    without_box: int = 0
    conflicts: int = 0
    components: int = 0
    largest_component: int = 0
    fallback_components: int = 0
    removed: int = 0
    kept: int = 0
    tracks_kept: int = 0
    id_switches: int = 0
    frames: int = 0
    frames_with_conflicts: int = 0
    removed_by_sensor: dict = field(default_factory=dict)
    sibling: dict = field(default_factory=dict)
    per_frame: dict = field(default_factory=dict)  # column name -> list, one entry per frame


def track_ranks(track: np.ndarray, sensor_id: np.ndarray | None, is_ego: np.ndarray) -> np.ndarray:
    """Rank (n,) of each row's track, the same in every frame: ego, longer life, sensor 0, smaller id.

    ``track`` (n,) holds integer track codes whose order is the track id order (``pd.factorize(sort=True)``).
    """
    tracks, inv, life = np.unique(track, return_inverse=True, return_counts=True)
    sensor0 = np.zeros(len(tracks), dtype=bool)
    ego = np.zeros(len(tracks), dtype=bool)
    if sensor_id is not None:
        np.logical_or.at(sensor0, inv, sensor_id == 0)
    np.logical_or.at(ego, inv, is_ego)
    # np.lexsort: last key is primary. tracks is already sorted by id, so index order breaks final ties.
    order = np.lexsort((np.arange(len(tracks)), ~sensor0, -life, ~ego))
    track_rank = np.empty(len(tracks), dtype=np.int64)
    track_rank[order] = np.arange(len(tracks))
    return track_rank[inv]


class _RowIndex:
    """Find the row of (track code, frame) pairs; -1 where absent. Vectorised with a sorted key."""

    def __init__(self, track: np.ndarray, frame: np.ndarray):
        self.lo = int(frame.min()) - 1 if len(frame) else 0
        self.span = int(frame.max()) - self.lo + 2 if len(frame) else 1
        key = track.astype(np.int64) * self.span + (frame - self.lo)
        self.order = np.argsort(key, kind="stable")
        self.key = key[self.order]

    def find(self, track: np.ndarray, frame: np.ndarray) -> np.ndarray:
        q = track.astype(np.int64) * self.span + (frame - self.lo)
        ok = (track >= 0) & (frame - self.lo >= 0) & (frame - self.lo < self.span)
        if len(self.key) == 0:
            return np.full(len(q), -1)
        pos = np.minimum(np.searchsorted(self.key, q), len(self.key) - 1)
        return np.where(ok & (self.key[pos] == q), self.order[pos], -1)


def solve_conflicts(
    n: int,
    pi: np.ndarray,
    pj: np.ndarray,
    rank: np.ndarray,
    is_ego: np.ndarray,
    frame: np.ndarray,
    opts: DedupOptions,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Keep mask (n,) from conflict edges (pi, pj): per component a maximum independent set.

    Returns keep, the frame of each conflict component, the component sizes, and how many components
    used the greedy fallback. Components come from ``scipy.sparse.csgraph`` (vectorised); pairs, by far
    the commonest component, are solved with arrays; only components of 3+ nodes become networkx graphs.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = np.ones(n, dtype=bool)
    if len(pi) == 0:
        return keep, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 0
    nodes = np.unique(np.concatenate([pi, pj]))
    local = np.searchsorted(nodes, [pi, pj])
    m = len(nodes)
    graph = coo_matrix((np.ones(len(pi)), (local[0], local[1])), shape=(m, m))
    n_comp, label = connected_components(graph, directed=False)
    sizes = np.bincount(label, minlength=n_comp)
    comp_frame = np.zeros(n_comp, dtype=np.int64)
    comp_frame[label] = frame[nodes]

    # The ego is never removed: its neighbours go, and the rest of its component is solved without them.
    ego = is_ego.astype(bool)
    touches_ego = ego[pi] | ego[pj]
    keep[pi[touches_ego & ego[pj]]] = False
    keep[pj[touches_ego & ego[pi]]] = False
    keep[ego] = True
    live = ~touches_ego & keep[pi] & keep[pj]
    pi, pj = pi[live], pj[live]
    if len(pi) == 0:
        return keep, comp_frame, sizes, 0
    nodes = np.unique(np.concatenate([pi, pj]))
    local = np.searchsorted(nodes, [pi, pj])
    m = len(nodes)
    n_sub, sub_label = connected_components(
        coo_matrix((np.ones(len(pi)), (local[0], local[1])), shape=(m, m)), directed=False
    )
    sub_sizes = np.bincount(sub_label, minlength=n_sub)
    edge_comp = sub_label[local[0]]
    pair = sub_sizes[edge_comp] == 2
    a, b = pi[pair], pj[pair]
    worse = np.where(rank[a] > rank[b], a, b)
    keep[worse] = False
    fallback = 0
    big = np.flatnonzero(sub_sizes > 2)
    if len(big):
        order = np.argsort(edge_comp, kind="stable")
        bounds = np.searchsorted(edge_comp[order], np.arange(n_sub + 1))
        for c in big:
            e = order[bounds[c] : bounds[c + 1]]
            members = nodes[sub_label == c].tolist()
            chosen, exact = max_independent_set(
                members,
                list(zip(pi[e].tolist(), pj[e].tolist(), strict=True)),
                {v: int(rank[v]) for v in members},
                opts.exact_max_nodes,
            )
            fallback += int(not exact)
            keep[[v for v in members if v not in chosen]] = False
    return keep, comp_frame, sizes, fallback


def dedup_arrays(cols: dict[str, np.ndarray], opts: DedupOptions) -> tuple[np.ndarray, SceneStats]:
    """Keep mask (n,) for one scene's rows and its counts. ``cols`` holds numpy arrays of the scene's
    track_id, frame, x, y, heading, length, width, is_ego and optionally sensor_id, sibling_id."""
    n = len(cols["frame"])
    stats = SceneStats(dataset="", scene="", objects_in=n)
    frame = cols["frame"].astype(np.int64)
    length = np.asarray(cols["length"], dtype=np.float64)
    width = np.asarray(cols["width"], dtype=np.float64)
    has_box = np.isfinite(length) & np.isfinite(width) & (length > 0) & (width > 0)
    has_box &= np.isfinite(cols["x"]) & np.isfinite(cols["y"]) & np.isfinite(cols["heading"])
    stats.without_box = int((~has_box).sum())
    idx = np.flatnonzero(has_box)
    corners = box_corners(cols["x"][idx], cols["y"][idx], cols["heading"][idx], length[idx], width[idx])
    bi, bj, biou = conflict_pairs(corners, frame[idx], opts.iou)
    pi, pj = idx[bi], idx[bj]
    stats.conflicts = len(pi)

    track, uniques = pd.factorize(pd.Series(cols["track_id"], dtype=object), sort=True)
    track = track.astype(np.int64)
    index = _RowIndex(track, frame)
    rank = track_ranks(track, cols.get("sensor_id"), cols["is_ego"])
    keep, comp_frame, sizes, fallback = solve_conflicts(n, pi, pj, rank, cols["is_ego"], frame, opts)
    stats.components = len(comp_frame)
    stats.largest_component = int(sizes.max()) if len(sizes) else 0
    stats.fallback_components = fallback
    stats.removed = int((~keep).sum())
    stats.kept = n - stats.removed
    stats.tracks_kept = len(np.unique(track[keep]))
    stats.id_switches = _id_switches(track, frame, keep, pi, pj, biou, index)
    if cols.get("sensor_id") is not None:
        s = cols["sensor_id"][~keep]
        stats.removed_by_sensor = {
            str(k): int(v) for k, v in sorted(Counter(s[np.isfinite(s)].astype(int)).items())
        }
    if cols.get("sibling_id") is not None:
        stats.sibling = sibling_agreement(cols["sibling_id"], track, frame, index, uniques, keep, pi, pj)

    frames, finv = np.unique(frame, return_inverse=True)
    nf = len(frames)
    stats.frames = nf
    conflicts_f = np.bincount(finv[pi], minlength=nf) if len(pi) else np.zeros(nf, dtype=np.int64)
    comps_f = np.bincount(np.searchsorted(frames, comp_frame), minlength=nf)
    stats.frames_with_conflicts = int((conflicts_f > 0).sum())
    stats.per_frame = {
        "frame": frames.tolist(),
        "objects": np.bincount(finv, minlength=nf).tolist(),
        "conflicts": conflicts_f.tolist(),
        "components": comps_f.tolist(),
        "removed": np.bincount(finv[~keep], minlength=nf).tolist(),
    }
    return keep, stats


def _id_switches(track: np.ndarray, frame: np.ndarray, keep, pi, pj, iou, index: _RowIndex) -> int:
    """Distinct (frame, old representative, new representative) changes between consecutive frames."""
    n = len(frame)
    rep = np.arange(n)
    if len(pi):
        # Removed row -> its kept neighbour with the highest IoU.
        a = np.concatenate([pi, pj])
        b = np.concatenate([pj, pi])
        w = np.concatenate([iou, iou])
        ok = ~keep[a] & keep[b]
        a, b, w = a[ok], b[ok], w[ok]
        order = np.lexsort((-w, a))
        a, b = a[order], b[order]
        first = np.ones(len(a), dtype=bool)
        first[1:] = a[1:] != a[:-1]
        rep[a[first]] = b[first]
    rep_track = track[rep]
    nxt = index.find(track, frame + 1)
    has = nxt >= 0
    old, new = rep_track[has], rep_track[nxt[has]]
    changed = old != new
    triples = np.stack([frame[has][changed], old[changed], new[changed]], axis=1)
    return int(len(np.unique(triples, axis=0))) if len(triples) else 0


def sibling_agreement(
    sibling: np.ndarray, track: np.ndarray, frame: np.ndarray, index: _RowIndex, uniques, keep, pi, pj
) -> dict:
    """For rows naming a sibling in the same frame: how many such pairs conflict and end one-kept."""
    sib = pd.Series(sibling, dtype=object)
    has = (sib.notna() & ~sib.isin(["", "-"])).to_numpy()
    if not has.any():
        return {}
    rows_a = np.flatnonzero(has)
    sib_code = pd.Index(uniques).get_indexer(sib[has].astype(str))
    rows_b = index.find(sib_code, frame[rows_a])
    found = rows_b >= 0
    a, b = rows_a[found], rows_b[found]
    first = a < b  # each pair once
    a, b = a[first], b[first]
    n = len(frame)
    conflict = np.minimum(pi, pj).astype(np.int64) * n + np.maximum(pi, pj)
    over = np.isin(a.astype(np.int64) * n + b, conflict)
    one_kept = keep[a] != keep[b]
    return {
        "pairs": len(a),
        "pairs_missing_sibling": int(has.sum() - 2 * len(a)),
        "pairs_conflicting": int(over.sum()),
        "pairs_conflicting_one_kept": int((over & one_kept).sum()),
        "pairs_not_conflicting": int((~over).sum()),
    }


# --- files -----------------------------------------------------------------------------------------


NEEDED = ("track_id", "frame", "x", "y", "heading", "length", "width", "is_ego", "sensor_id", "sibling_id")


def read_scene_table(path, dataset: str, scene: str) -> pa.Table:
    """One scene file as a pyarrow table in TRACK_COLUMNS order (types kept exactly as written)."""
    try:
        body = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise DataError(f"unreadable scene file: {exc}", path=path) from exc
    version = (body.schema.metadata or {}).get(METADATA_KEY)
    if version is None or int(version) != SCHEMA_VERSION:
        raise DataError(
            f"track table schema version {version} (this sgpred reads {SCHEMA_VERSION})", path=path
        )
    missing = [c for c in NEEDED if c not in body.column_names and c not in ("sensor_id", "sibling_id")]
    if missing:
        raise DataError(f"scene file lacks column(s) {missing}", path=path)
    n = body.num_rows
    body = body.append_column("dataset", pa.array([dataset] * n, pa.string()))
    body = body.append_column("scene", pa.array([scene] * n, pa.string()))
    return body.select([c for c in TRACK_COLUMNS if c in body.column_names])


def table_columns(table: pa.Table) -> dict[str, np.ndarray]:
    """The arrays ``dedup_arrays`` needs (nulls as NaN / None)."""
    cols: dict[str, np.ndarray] = {}
    for c in ("x", "y", "heading", "length", "width"):
        cols[c] = table[c].to_numpy(zero_copy_only=False).astype(np.float64)
    cols["frame"] = table["frame"].to_numpy().astype(np.int64)
    cols["track_id"] = np.asarray(table["track_id"].to_pylist(), dtype=object)
    cols["is_ego"] = table["is_ego"].to_numpy(zero_copy_only=False).astype(bool)
    if "sensor_id" in table.column_names and table["sensor_id"].null_count < table.num_rows:
        cols["sensor_id"] = table["sensor_id"].cast(pa.float64()).to_numpy(zero_copy_only=False)
    if "sibling_id" in table.column_names and table["sibling_id"].null_count < table.num_rows:
        cols["sibling_id"] = np.asarray(table["sibling_id"].to_pylist(), dtype=object)
    return cols


@dataclass(frozen=True)
class Job:
    """One scene of a track folder to deduplicate into ``out``."""

    src: str  # the scene's parquet file
    dataset: str
    scene: str
    out: str
    opts: DedupOptions


def dedup_job(job: Job) -> SceneStats:
    """Deduplicate one scene file and write the kept rows (top-level: runs in worker processes)."""
    table = read_scene_table(job.src, job.dataset, job.scene)
    keep, stats = dedup_arrays(table_columns(table), job.opts)
    stats.dataset, stats.scene = job.dataset, job.scene
    write_scene(table.filter(pa.array(keep)), job.out)
    return stats


TOTAL_KEYS = ("objects_in", "without_box", "conflicts", "components", "fallback_components", "removed", "kept",
              "id_switches", "frames", "frames_with_conflicts")  # fmt: skip


def report(results: list[SceneStats], opts: DedupOptions) -> dict:
    """The report.json body: totals, per-frame distribution, per-scene counts."""
    totals = {k: sum(getattr(r, k) for r in results) for k in TOTAL_KEYS}
    totals["scenes"] = len(results)
    totals["largest_component"] = max((r.largest_component for r in results), default=0)
    by_sensor: Counter = Counter()
    sibling: Counter = Counter()
    for r in results:
        by_sensor.update(r.removed_by_sensor)
        sibling.update(r.sibling)
    per_frame = {}
    for key in ("objects", "conflicts", "removed"):
        v = np.concatenate([np.asarray(r.per_frame[key]) for r in results]) if results else np.zeros(0)
        per_frame[key] = {
            "mean": float(v.mean()) if v.size else 0.0,
            "max": int(v.max()) if v.size else 0,
        }
    return {
        "params": asdict(opts),
        "totals": totals,
        "removed_by_sensor_id": dict(by_sensor),
        "sibling_pairs": dict(sibling),
        "per_frame": per_frame,
        "scenes": {
            f"{r.dataset}/{r.scene}": {k: getattr(r, k) for k in (*TOTAL_KEYS, "largest_component")}
            for r in results
        },
    }


def frame_table(results: list[SceneStats]) -> pa.Table:
    """Per-frame statistics of every scene (frame_stats.parquet)."""
    parts = [pd.DataFrame({"dataset": r.dataset, "scene": r.scene, **r.per_frame}) for r in results]
    cols = ["dataset", "scene", "frame", "objects", "conflicts", "components", "removed"]
    df = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({c: [] for c in cols})
    return pa.Table.from_pandas(df[cols], preserve_index=False)


# --- the stage -------------------------------------------------------------------------------------

STAGE = "dedup"


def dedup_folders(ws: Workspace, input: str | Path | None, out: str | Path | None) -> tuple[Path, Path]:
    """(input, output) track folders: the given ones or WORKSPACE/tracks and WORKSPACE/tracks-dedup."""
    in_dir = Path(input) if input is not None else ws.tracks
    out_dir = Path(out) if out is not None else ws.tracks_dedup
    return track_stage_folders(in_dir, out_dir, needs=in_dir, flag="--input", what="input")


def dedup_folder(
    in_dir: Path,
    out_dir: Path,
    scenes: pd.DataFrame,
    opts: DedupOptions,
    workers: int,
    progress: ProgressCallback | None,
    home: Path | None = None,
) -> dict:
    """Deduplicate every scene of ``in_dir`` into ``out_dir`` (scene files, scenes.parquet with the kept
    rows and tracks, report.json, frame_stats.parquet); returns the report. ``home``: the folder's final
    place, when ``out_dir`` is a temporary one (scenes.parquet's paths are relative to it)."""
    from sgpred.executor import make_executor  # lazy: read when called (tests replace it)

    jobs = [
        Job(str(scene_file(in_dir, r.dataset, r.scene)), r.dataset, r.scene, str(out_dir), opts)
        for r in scenes.itertuples()
    ]
    results = list(tracked(make_executor(workers).map(dedup_job, jobs), progress, STAGE, len(jobs)))
    by_scene = {(r.dataset, r.scene): r for r in results}
    rows = []
    for r in read_scene_rows(in_dir):
        res = by_scene[(r["dataset"], r["scene"])]
        rows.append({**r, "rows": res.kept, "tracks": res.tracks_kept})
    write_scenes_table(rows, out_dir, home=home)
    rep = report(results, opts)
    write_json(out_dir / "report.json", rep)
    pq.write_table(frame_table(results), out_dir / "frame_stats.parquet")
    return rep


def run_dedup(
    ws: Workspace,
    opts: DedupOptions,
    *,
    input: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Deduplicate a track folder (or skip it when up to date, unless ``force``).

    ``counts`` holds the report's totals (also the manifest's counts; on a skip, the manifest's);
    ``info["sibling_pairs"]`` the report's sibling agreement (empty without sibling ids).
    """
    in_dir, out_dir = dedup_folders(ws, input, out)
    scenes = read_scenes(in_dir)
    inputs = {"tracks": fingerprint(in_dir), "tracks_places": places_fingerprint(in_dir)}
    stage = Stage(out_dir, STAGE, asdict(opts), inputs=inputs, places=("tracks_places",))

    def write(run: StageRun) -> None:
        rep = dedup_folder(in_dir, run.path, scenes, opts, workers, progress, home=out_dir)
        run.counts.update(rep["totals"])
        run.info["input"] = record_path(in_dir, out_dir)
        run.result_info["sibling_pairs"] = rep["sibling_pairs"]

    return stage.run(write, force=force, info={"input": str(in_dir.resolve())})
