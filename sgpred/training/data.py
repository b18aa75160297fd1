"""Training data over a graphs folder: precollated tensors, samples, and vectorised batching.

All graphs of the scenes in a split are concatenated once, on load, into one ``FlatGraphs`` (the
shards' own layout, with global offsets). A *sample* is a row of graph ids: one graph (the target frame)
for the single-step model, or the T graphs ending at the target frame for the recurrent model. A batch of
samples is cut out of the flat tensors with a handful of vectorised index operations (no Python object
per graph), so loading costs a small share of a training step even at batch size 1.

Edge direction: ``edge_index`` column (i, j) means i hears j (see sgpred.scene.tensors); the models use
``flow="target_to_source"`` so that node i aggregates messages from x_j.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from sgpred.errors import DataError, SchemaError, UsageError
from sgpred.scene.tensors import GraphShard, check_layout
from sgpred.tracks import AGENT_TYPES

INDEX_COLUMNS = ("dataset", "scene", "frame")


@dataclass(frozen=True)
class GraphsFolder:
    """A graphs folder's manifest facts and index (one row per graph)."""

    root: Path
    fingerprint: str
    format_version: int
    node_features: list[str]
    edge_features: list[str]
    index: pd.DataFrame

    @property
    def datasets(self) -> list[str]:
        return sorted(self.index["dataset"].unique().tolist())

    def layout(self) -> dict:
        return {
            "format_version": self.format_version,
            "node_features": list(self.node_features),
            "edge_features": list(self.edge_features),
        }

    def shard_path(self, scene: str) -> Path:
        rows = self.index[self.index["scene"] == scene]
        if rows.empty:
            raise DataError(f"scene {scene!r} is not in the graph index", path=self.root / "index.parquet")
        name = str(rows["shard"].iloc[0]) if "shard" in rows.columns else scene
        if not name.endswith(".pt"):
            name = f"shards/{name}.pt"
        return self.root / name


def open_graphs(root: str | Path) -> GraphsFolder:
    """Read a graphs folder's manifest and index; refuse other format versions."""
    from sgpred.workspace import Manifest

    root = Path(root)
    manifest = Manifest.load(root)
    if manifest is None:
        raise DataError("no graphs here (no manifest.json); run `sgpred build-graphs` first", path=root)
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
    return GraphsFolder(
        root=root,
        fingerprint=manifest.fingerprint,
        format_version=int(info["format_version"]),
        node_features=list(info["node_features"]),
        edge_features=list(info["edge_features"]),
        index=index,
    )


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


@dataclass
class FlatGraphs:
    """Many scenes' graphs concatenated. G graphs, N nodes, M edges; shapes as in GraphShard.

    ``track`` is made global (unique across scenes) so a (sample, track) pair names one participant;
    each graph's edges are sorted by their first node (see _edges_by_hearer);
    ``graph_scene`` (G,) indexes ``scenes``; ``node_track_name`` recovers the original track id string.
    """

    scenes: list[str]
    datasets: list[str]
    track_names: list[str]  # global track index -> track id string
    frame: torch.Tensor  # (G,)
    graph_scene: torch.Tensor  # (G,)
    node_ptr: torch.Tensor  # (G+1,)
    edge_ptr: torch.Tensor  # (G+1,)
    x: torch.Tensor
    edge_index: torch.Tensor  # (2, M) local to each graph
    edge_attr: torch.Tensor
    y: torch.Tensor
    y_mask: torch.Tensor
    track: torch.Tensor  # (N,) global
    agent_type: torch.Tensor
    is_ego: torch.Tensor

    @property
    def num_graphs(self) -> int:
        return len(self.frame)

    @property
    def num_tracks(self) -> int:
        return len(self.track_names)

    @classmethod
    def concat(cls, shards: list[GraphShard]) -> FlatGraphs:
        if not shards:
            raise DataError("no graphs to load")
        n_off, e_off, t_off = 0, 0, 0
        node_ptr, edge_ptr, tracks, names = (
            [torch.zeros(1, dtype=torch.int64)],
            [torch.zeros(1, dtype=torch.int64)],
            [],
            [],
        )
        for s in shards:
            node_ptr.append(s.node_ptr[1:] + n_off)
            edge_ptr.append(s.edge_ptr[1:] + e_off)
            tracks.append(s.track + t_off)
            names.extend(s.track_ids)
            n_off += int(s.node_ptr[-1])
            e_off += int(s.edge_ptr[-1])
            t_off += len(s.track_ids)
        cat = torch.cat
        edge_ptr = cat(edge_ptr)
        edge_index = cat([s.edge_index for s in shards], dim=1).long()
        edge_attr = cat([s.edge_attr for s in shards]).float()
        order = _edges_by_hearer(edge_ptr, edge_index)
        if order is not None:
            edge_index, edge_attr = edge_index[:, order], edge_attr[order]
        return cls(
            scenes=[s.scene for s in shards],
            datasets=[s.dataset for s in shards],
            track_names=names,
            frame=cat([s.frame for s in shards]),
            graph_scene=cat(
                [torch.full((s.num_graphs,), k, dtype=torch.int64) for k, s in enumerate(shards)]
            ),
            node_ptr=cat(node_ptr),
            edge_ptr=edge_ptr,
            x=cat([s.x for s in shards]).float(),
            edge_index=edge_index,
            edge_attr=edge_attr,
            y=cat([s.y for s in shards]).float(),
            y_mask=cat([s.y_mask for s in shards]).bool(),
            track=cat(tracks).long(),
            agent_type=cat([s.agent_type for s in shards]).long(),
            is_ego=cat([s.is_ego for s in shards]).bool(),
        )

    def to(self, device: torch.device | str) -> FlatGraphs:
        for name, value in vars(self).items():
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(device))
        return self


def _edges_by_hearer(edge_ptr: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor | None:
    """The order that sorts each graph's edges by their first node i (stable), or None if they are.

    build-graphs writes them so; sorted edges let the convolution sum each node's messages in one
    pass (sgpred.models.edge_outer), and batches keep the order because they concatenate graphs."""
    if edge_index.shape[1] < 2:
        return None
    graph = torch.repeat_interleave(torch.arange(len(edge_ptr) - 1), edge_ptr[1:] - edge_ptr[:-1])
    key = graph * (int(edge_index[0].max()) + 1) + edge_index[0]
    if bool((key[1:] >= key[:-1]).all()):
        return None
    return torch.argsort(key, stable=True)


def _pick(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values[index] along the first dimension; index_select is cheaper than indexing on the CPU."""
    return values.index_select(0, index)


def _ranges(starts: torch.Tensor, counts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Concatenated ``arange(s, s + c)`` for each pair, and each element's position in the output batch.

    Returns (index into the flat tensor, offset of its graph inside the batch); both (sum(counts),).
    """
    total = int(counts.sum())
    batch_start = torch.cumsum(counts, 0) - counts
    rep_start = torch.repeat_interleave(starts - batch_start, counts, output_size=total)
    idx = torch.arange(total, device=starts.device) + rep_start
    return idx, torch.repeat_interleave(batch_start, counts, output_size=total)


@dataclass
class Batch:
    """A batch of B samples of T graphs each.

    The graphs are the disjoint union of the batch's *distinct* frames (u of them, u <= T x B): samples
    of one scene with nearby target frames share most of their history, and the graph convolution of a
    frame depends only on that frame's graph, so it is computed once per distinct frame. ``take`` then
    maps the convolution's output rows to the sequence positions: (sample, step, node), ordered
    step-major, so the nodes of step t (the B graphs at position t of their sequences) are
    ``step_ptr[t]:step_ptr[t + 1]`` of ``take``/``node``/``slot``. ``take`` is None when the graph rows
    already are the sequence positions (one graph per sample). The prediction is for the last step.
    """

    x: torch.Tensor  # (u_n, F) nodes of the distinct graphs
    edge_index: torch.Tensor  # (2, m), indices into the distinct graphs' nodes (i hears j)
    edge_attr: torch.Tensor  # (m, E)
    node: torch.Tensor  # (n,) per sequence position: index into the flat node tensors
    slot: torch.Tensor  # (n,) participant (sample, track), shared by its nodes across steps
    step_ptr: list[int]  # (T+1,) offsets of the steps in the sequence positions
    num_slots: int
    y: torch.Tensor  # (n_last,)
    target: torch.Tensor  # (n_last,) bool: labelled target nodes (the loss and the metrics use these)
    num_graphs: int  # B
    take: torch.Tensor | None = None  # (n,) row of ``x`` (and of the convolution output) per position
    # The LSTM's packed layout (recurrent batches only), over the participants present in the last
    # step (only their states reach a prediction): a participant's updates are its present positions
    # in step order (absent: state kept = step skipped; first presence: zero state). Ranking
    # participants by their number of updates, longest first, makes the k-th updates of all of them a
    # prefix of ``pack_sizes[k]`` rows: rows off_k : off_k + pack_sizes[k] of ``pack_take`` (rows of the
    # convolution output), no per-step gather or scatter of states.
    pack_take: torch.Tensor | None = None  # (n_live,)
    pack_sizes: list[int] | None = None  # (K,) participants with more than k updates, K <= T
    last_rank: torch.Tensor | None = None  # (n_last,) rank of each predicted node's participant

    @property
    def last_nodes(self) -> torch.Tensor:
        """Flat node ids of the predicted (last-step) nodes."""
        return self.node[self.step_ptr[-2] :]


def gather(
    flat: FlatGraphs, gids: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The disjoint union of graphs ``gids`` (K,): (node ids (n,), edge_index (2, m), edge ids (m,),
    nodes per graph (K,))."""
    ns = _pick(flat.node_ptr, gids)
    nc = _pick(flat.node_ptr, gids + 1) - ns
    es = _pick(flat.edge_ptr, gids)
    ec = _pick(flat.edge_ptr, gids + 1) - es
    node, _ = _ranges(ns, nc)
    edge, _ = _ranges(es, ec)
    # local -> batch node numbering: add each edge's graph start within the batch
    e_off = torch.repeat_interleave(torch.cumsum(nc, 0) - nc, ec, output_size=len(edge))
    ei = flat.edge_index.index_select(1, edge) + e_off
    return node, ei, edge, nc


# Below this many positions a batch numbers its participants and their updates by sorting (fewer
# operations), from it on with tables. Recurrent15 batches on the real INTERACTION graphs, ms per batch
# sorting / tables: batch size 1 (about 90 positions) 0.87 / 0.97, 16 (2,100) 1.28 / 1.31, 32 (3,900)
# 1.70 / 1.66, 128 (19,000) 2.60 / 2.10. Both give identical batches.
SORT_BELOW = 3072
# _participants' table per sample spans the track ids present together; beyond this many entries per
# position (tracks of very different ids in one sample) sorting is cheaper.
DENSE_TRACK_SPAN = 8


def _participants(
    sample: torch.Tensor, track: torch.Tensor, num_samples: int, num_tracks: int
) -> tuple[torch.Tensor, int]:
    """Number the distinct (sample, track) pairs of positions (n,) in (sample, track) order -> (id of
    each position (n,), number of pairs).

    Large batches avoid ``torch.unique``'s sort (about 1 ms at a default recurrent batch) with a table
    per sample over its range of track ids, which is short: tracks present in one window have nearby
    ids."""
    n = len(sample)
    if n >= SORT_BELOW:
        lo = torch.full((num_samples,), num_tracks, dtype=track.dtype, device=track.device)
        lo.scatter_reduce_(0, sample, track, "amin")
        hi = torch.full_like(lo, -1).scatter_reduce_(0, sample, track, "amax")
        span = (hi - lo + 1).clamp_min_(0)  # (B,) 0 for a sample without positions
        total = int(span.sum())
        if total <= DENSE_TRACK_SPAN * n:
            cell = _pick(torch.cumsum(span, 0) - span - lo, sample) + track  # (n,) table entry
            present = torch.zeros(total, dtype=torch.int64, device=track.device).index_fill_(0, cell, 1)
            ids = torch.cumsum(present, 0) - 1
            return _pick(ids, cell), int(ids[-1]) + 1
    uniq, ids = torch.unique(sample * num_tracks + track, return_inverse=True)
    return ids, len(uniq)


def _pack(
    slot: torch.Tensor, num_slots: int, step: torch.Tensor | None = None, num_steps: int = 0
) -> tuple[torch.Tensor, list[int], torch.Tensor]:
    """Packed order of positions ``slot`` (n,) (step-major, so a slot's positions are in step order).

    ``step`` (n,), each position's step of ``num_steps``, lets the update index come from a (S, T)
    table instead of a sort (see SORT_BELOW); None sorts.
    Returns (position of each packed row (n,), rows per update index (K,), rank of each slot (S,))."""
    n = len(slot)
    if step is None:
        length = torch.bincount(slot, minlength=num_slots)  # (S,) updates per slot
        by_slot = torch.argsort(slot, stable=True)  # positions grouped by slot, in step order
        first = torch.cumsum(length, 0) - length
        grouped = slot.index_select(0, by_slot)
        k = torch.empty_like(slot).index_copy_(  # (n,) update index
            0, by_slot, torch.arange(n, device=slot.device) - first.index_select(0, grouped)
        )
    else:
        cell = slot * num_steps + step
        seen = torch.zeros(num_slots * num_steps, dtype=torch.int64, device=slot.device)
        updates = seen.index_fill_(0, cell, 1).view(num_slots, num_steps).cumsum(1)  # (S, T)
        k = _pick(updates.view(-1), cell) - 1  # (n,) the slot's presences up to this step, minus one
        length = updates[:, -1]  # (S,) updates per slot
    ranked = torch.argsort(-length, stable=True)  # slots, most updates first
    rank = torch.empty_like(ranked).index_copy_(0, ranked, torch.arange(num_slots, device=slot.device))
    sizes = torch.bincount(length, minlength=int(length.max()) + 1 if n else 1)
    sizes = (sizes.sum() - torch.cumsum(sizes, 0))[:-1]  # (K,) slots with more than k updates
    off = torch.cumsum(sizes, 0) - sizes
    row = off.index_select(0, k) + rank.index_select(0, slot)
    src = torch.empty_like(slot).index_copy_(0, row, torch.arange(n, device=slot.device))
    return src, sizes.tolist(), rank


@dataclass
class Samples:
    """The samples of one split: ``seq`` (S, T) graph ids into ``flat``, oldest first, target last."""

    flat: FlatGraphs
    seq: torch.Tensor
    target_mask: torch.Tensor  # (N,) bool over flat nodes: labelled and of the trained kind (all / ego)

    def __len__(self) -> int:
        return self.seq.shape[0]

    @property
    def seq_len(self) -> int:
        return self.seq.shape[1]

    def to(self, device) -> Samples:
        self.flat.to(device)
        self.seq = self.seq.to(device)
        self.target_mask = self.target_mask.to(device)
        return self

    def batch(self, rows: torch.Tensor) -> Batch:
        """The batch of samples ``rows`` (B,), participant slots aligned across the T steps.

        Each distinct graph of the batch is cut out once (see Batch); a sample's T positions then
        index into it."""
        flat, seq = self.flat, _pick(self.seq, rows)
        b, t = seq.shape
        if t == 1:
            node, ei, edge, _ = gather(flat, seq.reshape(-1))
            return Batch(
                x=_pick(flat.x, node),
                edge_index=ei,
                edge_attr=_pick(flat.edge_attr, edge),
                node=node,
                slot=torch.arange(len(node), device=node.device),
                step_ptr=[0, len(node)],
                num_slots=len(node),
                y=_pick(flat.y, node),
                target=_pick(self.target_mask, node),
                num_graphs=b,
                pack_take=torch.arange(len(node), device=node.device),
                pack_sizes=[len(node)],
                last_rank=torch.arange(len(node), device=node.device),
            )
        gids = seq.t().reshape(-1)  # (T*B,) step-major
        uniq, inv = torch.unique(gids, return_inverse=True)  # (u,), (T*B,)
        unode, ei, edge, nc = gather(flat, uniq)  # nc (u,): nodes per distinct graph
        pos_count = _pick(nc, inv)  # (T*B,) nodes per sequence position
        take, _ = _ranges(_pick(torch.cumsum(nc, 0) - nc, inv), pos_count)  # (n,) rows of the union
        node = _pick(unode, take)
        sample = torch.repeat_interleave(  # (n,) the sample of each position
            torch.arange(len(gids), device=gids.device) % b, pos_count, output_size=len(take)
        )
        per_step = pos_count.reshape(t, b).sum(1)  # (T,)
        step_ptr = [0] + torch.cumsum(per_step, 0).tolist()
        slot, num_slots = _participants(sample, _pick(flat.track, node), b, flat.num_tracks)
        last, last_slot = node[step_ptr[-2] :], slot[step_ptr[-2] :]
        # Only participants present in the last step enter the LSTM: the others' states never reach
        # a prediction (they shaped their neighbours through the convolution, which sees every node).
        live = torch.zeros(num_slots, dtype=torch.bool, device=slot.device).index_fill_(0, last_slot, True)
        live_pos = torch.nonzero(_pick(live, slot)).squeeze(1)  # (n_live,) positions, still step-major
        live_id = torch.cumsum(live, 0) - 1  # slot -> its number among the live slots
        step = None
        if len(live_pos) >= SORT_BELOW:  # each position's step: update indices from a table
            step = torch.repeat_interleave(
                torch.arange(t, device=slot.device), per_step, output_size=len(slot)
            )
            step = _pick(step, live_pos)
        pack_rel, pack_sizes, rank = _pack(_pick(live_id, _pick(slot, live_pos)), int(live.sum()), step, t)
        return Batch(
            x=_pick(flat.x, unode),
            edge_index=ei,
            edge_attr=_pick(flat.edge_attr, edge),
            node=node,
            slot=slot,
            step_ptr=step_ptr,
            num_slots=num_slots,
            y=_pick(flat.y, last),
            target=_pick(self.target_mask, last),
            num_graphs=b,
            take=take,
            pack_take=_pick(take, _pick(live_pos, pack_rel)),
            pack_sizes=pack_sizes,
            last_rank=_pick(rank, _pick(live_id, last_slot)),
        )

    def labelled_nodes(self) -> int:
        last = self.seq[:, -1]
        counts = torch.zeros(self.flat.num_graphs, dtype=torch.int64, device=last.device)
        ids = torch.repeat_interleave(
            torch.arange(self.flat.num_graphs, device=last.device),
            self.flat.node_ptr[1:] - self.flat.node_ptr[:-1],
        )
        counts.index_add_(0, ids, self.target_mask.long())
        return int(counts[last].sum())


def resolve_target(target: str, datasets: list[str]) -> str:
    """``auto`` -> ``ego`` for PandaSet graphs, ``all`` otherwise."""
    if target not in ("auto", "all", "ego"):
        raise UsageError(f"--target must be all, ego or auto, not {target!r}")
    if target != "auto":
        return target
    return "ego" if datasets and all(d.lower().startswith("pandaset") for d in datasets) else "all"


def check_shard(shard: GraphShard, path: str | Path) -> None:
    """Refuse a shard whose offsets, edge indices or shapes are inconsistent (vectorised)."""
    n, m = int(shard.node_ptr[-1]), int(shard.edge_ptr[-1])
    if len(shard.node_ptr) != shard.num_graphs + 1 or len(shard.edge_ptr) != shard.num_graphs + 1:
        raise SchemaError("shard offsets do not match its number of graphs", path=path)
    if shard.x.shape[0] != n or shard.y.shape[0] != n or shard.track.shape[0] != n:
        raise SchemaError(f"shard node tensors do not have node_ptr[-1] = {n} rows", path=path)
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


def load_flat(folder: GraphsFolder, scenes: list[str]) -> FlatGraphs:
    """Load the shards of ``scenes`` (in this order) and concatenate them."""
    shards = []
    for scene in scenes:
        path = folder.shard_path(scene)
        if not path.exists():
            raise DataError(f"shard of scene {scene!r} is missing", path=path)
        shard = GraphShard.load(path)
        if shard.node_features != folder.node_features or shard.edge_features != folder.edge_features:
            raise SchemaError("shard feature layout differs from the folder manifest", path=path)
        check_shard(shard, path)
        shards.append(shard)
    return FlatGraphs.concat(shards)


def make_samples(
    flat: FlatGraphs, *, seq: int = 1, stride: int = 1, every: int = 1, target: str = "all", split: str = "?"
) -> Samples:
    """Samples whose target frame has at least one labelled target node.

    ``every``: keep target frames with (frame - first frame of the scene) % every == 0.
    ``seq``/``stride``: the T = seq graphs at frames f - (T-1-k) * stride, k = 0..T-1; a target frame is
    kept only when all of them exist (the first (T-1) * stride frames of a recording have no full history).
    """
    if seq < 1 or stride < 1 or every < 1:
        raise UsageError("--seq, --stride and --every must be at least 1")
    mask = flat.y_mask.clone()
    if target == "ego":
        mask &= flat.is_ego
    counts = flat.node_ptr[1:] - flat.node_ptr[:-1]
    gid_of_node = torch.repeat_interleave(torch.arange(flat.num_graphs), counts)
    labelled = torch.zeros(flat.num_graphs, dtype=torch.int64).index_add_(0, gid_of_node, mask.long())

    scene = flat.graph_scene.numpy()
    frame = flat.frame.numpy()
    # (scene, frame) -> graph id via a sorted key
    span = int(frame.max() - frame.min()) + 1 + (seq - 1) * stride + 1
    base = int(frame.min()) - (seq - 1) * stride - 1
    key = scene.astype(np.int64) * span + (frame - base)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first = np.full(len(flat.scenes), np.iinfo(np.int64).max)
    np.minimum.at(first, scene, frame)
    keep = ((frame - first[scene]) % every == 0) & (labelled.numpy() > 0)
    targets = np.nonzero(keep)[0]
    cols = []
    ok = np.ones(len(targets), dtype=bool)
    for k in range(seq):
        lag = (seq - 1 - k) * stride
        want = key[targets] - lag
        pos = np.searchsorted(sorted_key, want)
        pos = np.minimum(pos, len(sorted_key) - 1)
        found = sorted_key[pos] == want
        ok &= found
        cols.append(order[pos])
    rows = np.stack(cols, axis=1)[ok] if len(targets) else np.zeros((0, seq), dtype=np.int64)
    if len(rows) == 0:
        longest = int(np.bincount(scene).max()) if len(scene) else 0
        if seq > 1 and labelled.sum() > 0:
            raise UsageError(
                f"--seq {seq} with --stride {stride} needs {(seq - 1) * stride + 1} consecutive frames; the "
                f"{split} split has no target frame with that much history (longest scene: {longest} graphs)"
            )
        raise DataError(f"the {split} split has no labelled target nodes (target={target})")
    return Samples(flat=flat, seq=torch.from_numpy(rows).long(), target_mask=mask)


def agent_type_names(codes: np.ndarray) -> np.ndarray:
    names = np.array(AGENT_TYPES + ("unknown",), dtype=object)
    return names[np.clip(codes, 0, len(AGENT_TYPES))]


def select_scenes(folder: GraphsFolder, scenes: list[str], *, source: str | Path = "<split>") -> list[str]:
    """``scenes`` in order, after checking that the folder's index has them all."""
    have = set(folder.index["scene"].unique())
    missing = [s for s in scenes if s not in have]
    if missing:
        raise DataError(
            f"{len(missing)} scene(s) of the split are not in the graphs at {folder.root} (e.g. {missing[0]!r})",
            path=source,
        )
    return list(scenes)
