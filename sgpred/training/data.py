"""Training data over a graphs folder: precollated tensors, samples, and vectorised batching.

All graphs of the scenes in a split are concatenated once, on load, into one ``FlatGraphs`` (the
shards' own layout, with global offsets); by default its tensors are memory-mapped from the split's flat
store on disk, written on first use (sgpred.training.flatstore), so that a split need not fit in RAM.
A *sample* is a row of graph ids: one graph (the target frame) for the single-step model, or the T graphs
ending at the target frame for the recurrent model. A batch of samples is cut out of the flat tensors
with a handful of vectorised index operations (no Python object per graph; on mapped tensors they read
only the pages of the batch's graphs), so loading costs a small share of a training step even at batch
size 1.

Edge direction: ``edge_index`` column (i, j) means i hears j (see sgpred.scene.tensors); the models use
``flow="target_to_source"`` so that node i aggregates messages from x_j.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sgpred.errors import DataError, OptionError
from sgpred.options import check_choice
from sgpred.scene.reader import GraphsFolder
from sgpred.scene.targets import parse_target
from sgpred.scene.tensors import TARGET_ROLES
from sgpred.training.config import TARGETS, TrainConfig
from sgpred.training.flat_graphs import FlatGraphs
from sgpred.training.flatstore import open_store, store_root
from sgpred.training.relations import keep_relations
from sgpred.training.slots import recurrent_slots

# The nodes each target trains and scores on, among the labelled ones (target_role: TARGET_ROLES codes):
# all; the ego; Argoverse 2's focal track; its scored tracks (the focal track is scored too).
ROLE_TARGETS: dict[str, int] = {"focal": TARGET_ROLES.index("focal"), "scored": TARGET_ROLES.index("scored")}


def select_labels(flat: FlatGraphs, columns: list[str], primary: str | None = None) -> FlatGraphs:
    """A view of ``flat`` that trains on label columns of the graphs (``targets``) instead of ``y``.

    One column: ``y`` / ``y_mask`` become that column (everything downstream, target nodes, loss and
    predictions, follows). Several: ``y`` / ``y_mask`` become the ``primary`` one (default the first),
    which selects the target nodes and is the run's Table 1 label, and ``y_multi`` / ``y_multi_mask``
    hold all of them, (N, K), for the multi-output loss. ``flat`` itself is left as it is (shared)."""
    from dataclasses import replace

    have = flat.targets or []
    missing = [c for c in columns if c not in have]
    if missing or flat.y_targets is None or flat.y_targets_mask is None:
        hint = ", ".join(have) if have else "none (build-graphs --horizons / --lateral makes them)"
        raise OptionError(
            "horizon",
            f"asks for {missing[0] if missing else columns[0]}, a label column the graphs lack; they have {hint}",
        )
    idx = [have.index(c) for c in columns]
    first = have.index(primary) if primary is not None else idx[0]
    view = replace(
        flat,
        y=flat.y_targets[:, first].contiguous(),
        y_mask=flat.y_targets_mask[:, first].contiguous(),
    )
    if len(columns) > 1:
        index = torch.tensor(idx, dtype=torch.int64)
        view.y_multi = flat.y_targets.index_select(1, index)
        view.y_multi_mask = flat.y_targets_mask.index_select(1, index)
    return view


def run_label_columns(horizon: str | None, lateral: bool, names: list[str]) -> tuple[list[str], str] | None:
    """(the label columns a run trains on, its primary column) for ``train --horizon`` / ``--lateral``
    over graphs with label columns ``names`` (sgpred.scene.targets); None for the paper's ``y``.

    ``horizon`` "2": a@2s (with ``lateral``: a_lon@2s, a_lat@2s); "all": every horizon of the graphs;
    ``lateral`` alone: the 1-s components. The primary column (Table 1's pred / label, the target
    nodes) is the only or the longitudinal one, of 1 s under "all" where the graphs have it."""
    if horizon is None and not lateral:
        return None
    if not names:
        build = "--lateral" if horizon is None else "--horizons ..." + (" --lateral" if lateral else "")
        raise OptionError(
            "lateral" if horizon is None else "horizon",
            f"needs graphs with label columns; build them with `sgpred build-graphs {build}`",
        )
    components = ("a_lon", "a_lat") if lateral else ("a",)
    horizons = sorted({h for c, h in map(parse_target, names) if c == components[0]})
    if horizon == "all":
        chosen = [f"{h:g}s" for h in horizons]
    else:
        chosen = [f"{float(horizon or 1):g}s"]
    columns = [f"{c}@{h}" for h in chosen for c in components]
    missing = [c for c in columns if c not in names]
    if missing or not columns:
        key = "horizon" if horizon is not None else "lateral"
        raise OptionError(key, f"asks for {missing[0] if missing else components[0]}, a label column the "
                          f"graphs lack; they have {', '.join(names)}")  # fmt: skip
    primary = f"{components[0]}@1s" if horizon == "all" and f"{components[0]}@1s" in columns else columns[0]
    return columns, primary


def apply_run_labels(flat: FlatGraphs, cfg: TrainConfig) -> FlatGraphs:
    """``flat`` with the label columns a run's train options (``horizon``, ``lateral``) choose, or
    ``flat`` itself for the paper's ``y`` (see run_label_columns, select_labels)."""
    chosen = run_label_columns(cfg.horizon, cfg.lateral, flat.targets or [])
    return flat if chosen is None else select_labels(flat, *chosen)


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
    # The LSTM's packed layout over the slots present in the last step (sgpred.training.slots): a
    # slot's updates are its present positions in step order (absent: state kept = step skipped; first
    # presence: zero state); the k-th updates of all slots are rows off_k : off_k + pack_sizes[k] of
    # ``pack_take`` (rows of the convolution output).
    pack_take: torch.Tensor | None = None  # (n_live,)
    pack_sizes: list[int] | None = None  # (K,) participants with more than k updates, K <= T
    last_rank: torch.Tensor | None = None  # (n_last,) rank of each predicted node's participant
    # multi-output runs (select_labels): (n_last, K) label columns and which entries are labelled
    y_multi: torch.Tensor | None = None
    y_multi_mask: torch.Tensor | None = None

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
    if flat.prefetch is not None:
        flat.prefetch(ns, ns + nc, es, es + ec)
    node, _ = _ranges(ns, nc)
    edge, _ = _ranges(es, ec)
    # local -> batch node numbering: add each edge's graph start within the batch
    e_off = torch.repeat_interleave(torch.cumsum(nc, 0) - nc, ec, output_size=len(edge))
    ei = flat.edge_index.index_select(1, edge) + e_off
    return node, ei, edge, nc


@dataclass
class Samples:
    """The samples of one split: ``seq`` (S, T) graph ids into ``flat``, oldest first, target last."""

    flat: FlatGraphs
    seq: torch.Tensor
    target_mask: torch.Tensor  # (N,) bool over flat nodes: labelled and of the trained kind (target_mask)

    def __len__(self) -> int:
        return self.seq.shape[0]

    @property
    def seq_len(self) -> int:
        return self.seq.shape[1]

    def latest(self, steps: int) -> Samples:
        """The same samples cut to their latest ``steps`` graphs (the target frame last); ``self`` when
        that is all of them."""
        if steps >= self.seq_len:
            return self
        return Samples(flat=self.flat, seq=self.seq[:, -steps:], target_mask=self.target_mask)

    def to(self, device) -> Samples:
        self.flat.to(device)
        self.seq = self.seq.to(device)
        self.target_mask = self.target_mask.to(device)
        return self

    def target_labels(self) -> torch.Tensor:
        """The labels of the nodes the samples are scored on (each sample's last frame's target nodes,
        as ``evaluate`` counts them): what the constant baselines on loss.png are fitted and scored on."""
        flat, last = self.flat, self.seq[:, -1]
        starts = _pick(flat.node_ptr, last)
        node, _ = _ranges(starts, _pick(flat.node_ptr, last + 1) - starts)
        return _pick(flat.y, node[_pick(self.target_mask, node)])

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
                **_multi_labels(flat, node),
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
        slots = recurrent_slots(sample, _pick(flat.track, node), b, flat.num_tracks, per_step, step_ptr[-2])
        last = node[step_ptr[-2] :]
        return Batch(
            x=_pick(flat.x, unode),
            edge_index=ei,
            edge_attr=_pick(flat.edge_attr, edge),
            node=node,
            slot=slots.slot,
            step_ptr=step_ptr,
            num_slots=slots.num_slots,
            y=_pick(flat.y, last),
            target=_pick(self.target_mask, last),
            num_graphs=b,
            take=take,
            pack_take=_pick(take, slots.packed),
            pack_sizes=slots.pack_sizes,
            last_rank=slots.last_rank,
            **_multi_labels(flat, last),
        )


def _multi_labels(flat: FlatGraphs, nodes: torch.Tensor) -> dict[str, torch.Tensor]:
    """Batch's ``y_multi`` / ``y_multi_mask`` of the predicted nodes (multi-output runs only)."""
    if flat.y_multi is None or flat.y_multi_mask is None:
        return {}
    return {"y_multi": _pick(flat.y_multi, nodes), "y_multi_mask": _pick(flat.y_multi_mask, nodes)}


def resolve_target(target: str, datasets: list[str]) -> str:
    """``auto`` -> ``ego`` for PandaSet graphs, ``all`` otherwise (Argoverse 2 too: the paper's protocol;
    ``focal`` is the AV2 benchmark's choice)."""
    check_choice("target", target, TARGETS)
    if target != "auto":
        return target
    return "ego" if datasets and all(d.lower().startswith("pandaset") for d in datasets) else "all"


def target_mask(flat: FlatGraphs, target: str) -> torch.Tensor:
    """(N,) bool: the labelled nodes of ``target`` (all / ego / focal / scored, resolved)."""
    mask = flat.y_mask.clone()
    if target == "ego":
        mask &= flat.is_ego
    elif target in ROLE_TARGETS:
        if not bool((flat.target_role > 0).any()):
            raise DataError(
                f"target {target} needs graphs with target roles (Argoverse 2 tracks' track_category); "
                f"these have none (datasets {', '.join(sorted(set(flat.datasets)))})"
            )
        mask &= flat.target_role >= ROLE_TARGETS[target]
    return mask


def load_flat(
    folder: GraphsFolder,
    scenes: list[str],
    *,
    store: bool | None = None,
    relations: str | list[str] | None = None,
) -> FlatGraphs:
    """Load the shards of ``scenes`` (in this order; scene ids or blocks ``scene@first:last`` of a time
    split, see sgpred.scene.reader) and concatenate them. A block is its own entry of ``scenes``, so
    sample windows and ``every`` never reach across its ends.

    ``store``: map the tensors from the split's flat store on disk (written on first use, see
    sgpred.training.flatstore) instead of holding them in RAM; the same tensors either way. None (the
    default): the store unless ``SGPRED_FLAT_STORE=off``; False: in RAM. ``relations``: keep only the
    edges of these types (a run's canonical ``relations``, see sgpred.training.relations; None: all),
    removed after loading, so that the store holds every edge for any run."""
    if store is not False:
        root = store_root(folder, force=bool(store))
        if root is not None:
            return keep_relations(open_store(folder, list(scenes), root), relations)
    return keep_relations(FlatGraphs.concat([folder.part(scene) for scene in scenes]), relations)


def make_samples(
    flat: FlatGraphs, *, seq: int = 1, stride: int = 1, every: int = 1, target: str = "all", split: str = "?"
) -> Samples:
    """Samples whose target frame has at least one labelled target node.

    ``every``: keep target frames with (frame - first frame of the scene) % every == 0.
    ``seq``/``stride``: the T = seq graphs at frames f - (T-1-k) * stride, k = 0..T-1; a target frame is
    kept only when all of them exist (the first (T-1) * stride frames of a recording have no full history).
    """
    for key, value in (("seq", seq), ("stride", stride), ("every", every)):
        if value < 1:  # the config checked their types; callers may pass numpy integers
            raise OptionError(key, f"must be at least 1, got {value}")
    mask = target_mask(flat, target)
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
    ok: np.ndarray = np.ones(len(targets), dtype=bool)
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
            raise OptionError(
                "seq",
                f"{seq} with stride {stride} needs {(seq - 1) * stride + 1} consecutive frames; the "
                f"{split} split has no target frame with that much history (longest scene: {longest} graphs)",
            )
        raise DataError(f"the {split} split has no labelled target nodes (target={target})")
    return Samples(flat=flat, seq=torch.from_numpy(rows).long(), target_mask=mask)
