"""Scene graphs for other tools: a networkx ``MultiDiGraph`` per frame, written as GraphML or JSON.

One typed edge per relation: a pair (i, j) related by ``lat`` and ``int`` gives two edges i -> j, with
keys ``"lat"`` and ``"int"`` (torch_geometric's ``to_networkx`` would merge them into one edge). The
direction is sgpred's: e_ij goes from i, the participant that hears, to j (the follower points to its
leader; see ``sgpred.scene.tensors``).

- nodes, keyed by track id (a range of frames: ``"<frame>/<track id>"``): ``track_id``, ``frame``,
  ``agent_type`` (a name of ``sgpred.tracks.AGENT_TYPES``), ``is_ego``, ``pos_x``, ``pos_y`` (m),
  ``heading`` (rad), ``speed`` (m/s), ``label`` (m/s², 0 where ``labelled`` is false) and one
  ``feat_<column>`` per node feature column (the model's x);
- edges, keyed by relation type: ``type`` (lon / lat / int), ``distance`` (m, signed for lat),
  ``probability``;
- the graph: ``dataset``, ``scene``, ``first_frame``, ``last_frame``, ``graphs``, ``edge_direction``.

Every attribute is a plain str / int / float / bool, so that ``networkx.write_graphml`` takes it; a
value that is not finite is left out of its node. JSON is networkx's node-link format (``"nodes"``,
``"edges"``), read back with ``networkx.node_link_graph(data, edges="edges")``. ``export_scene`` is the
export stage (``sgpred.api.export``). Library code: nothing here prints.
"""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import OptionError
from sgpred.io import atomic_path, check_writable
from sgpred.options import check_int
from sgpred.render_options import EXPORT_FORMATS
from sgpred.results import StageResult
from sgpred.scene.relation_types import relation_names, shard_types
from sgpred.scene.tensors import GraphShard
from sgpred.tracks import AGENT_TYPES

if TYPE_CHECKING:
    import networkx as nx

    from sgpred.workspace import Workspace

FORMATS = {name: f".{name}" for name in EXPORT_FORMATS}  # the suffix of each
EDGE_DIRECTION = "e_ij goes from i to j: i hears j (the follower points to its leader)"


def graph_to_networkx(shard: GraphShard, g: int, *, prefix: str = "") -> nx.MultiDiGraph:
    """Graph g of ``shard`` as a MultiDiGraph with one edge per relation (see the module docstring);
    node keys are ``prefix + track id``."""
    import networkx as nx

    graph = nx.MultiDiGraph(
        dataset=shard.dataset,
        scene=shard.scene,
        first_frame=int(shard.frame[g]),
        last_frame=int(shard.frame[g]),
        graphs=1,
        edge_direction=EDGE_DIRECTION,
    )
    add_graph(graph, shard, g, prefix)
    return graph


def frames_to_networkx(shard: GraphShard, graphs: list[int]) -> nx.MultiDiGraph:
    """Several graphs of ``shard`` as one MultiDiGraph, their disjoint union: node keys
    ``"<frame>/<track id>"``, each node's ``frame`` says which graph it belongs to."""
    import networkx as nx

    frames = [int(shard.frame[g]) for g in graphs]
    union = nx.MultiDiGraph(
        dataset=shard.dataset,
        scene=shard.scene,
        first_frame=min(frames),
        last_frame=max(frames),
        graphs=len(graphs),
        edge_direction=EDGE_DIRECTION,
    )
    for g, frame in zip(graphs, frames, strict=True):
        add_graph(union, shard, g, f"{frame}/")
    return union


def add_graph(graph: nx.MultiDiGraph, shard: GraphShard, g: int, prefix: str) -> None:
    """Add graph g's nodes and typed edges to ``graph``."""
    ns, es = shard.node_slice(g), shard.edge_slice(g)
    frame = int(shard.frame[g])
    keys = [prefix + shard.track_ids[t] for t in shard.track[ns].tolist()]
    columns = {
        "agent_type": [
            AGENT_TYPES[t] if 0 <= t < len(AGENT_TYPES) else "other" for t in shard.agent_type[ns].tolist()
        ],
        "is_ego": [bool(v) for v in shard.is_ego[ns].tolist()],
        "pos_x": shard.pos[ns, 0].tolist(),
        "pos_y": shard.pos[ns, 1].tolist(),
        "heading": shard.heading[ns].tolist(),
        "speed": shard.speed[ns].tolist(),
        "label": shard.y[ns].tolist(),
        "labelled": [bool(v) for v in shard.y_mask[ns].tolist()],
    }
    features = shard.x[ns].tolist()
    for n, key in enumerate(keys):
        attrs: dict[str, Any] = {"track_id": key[len(prefix) :], "frame": frame}
        attrs.update({name: values[n] for name, values in columns.items()})
        attrs.update({f"feat_{c}": v for c, v in zip(shard.node_features, features[n], strict=True)})
        graph.add_node(key, **{a: v for a, v in attrs.items() if not _not_finite(v)})
    names = list(shard.edge_features)
    types = shard_types(names)
    type_columns = [names.index(t) for t in types]
    prob, dist = names.index("prob"), names.index("dist")
    for (i, j), row in zip(shard.edge_index[:, es].T.tolist(), shard.edge_attr[es].tolist(), strict=True):
        onehot = [row[c] for c in type_columns]
        kind = types[onehot.index(max(onehot))]
        attrs = {"type": kind, "distance": row[dist], "probability": row[prob]}
        graph.add_edge(keys[i], keys[j], key=kind, **{a: v for a, v in attrs.items() if not _not_finite(v)})


def _not_finite(value: Any) -> bool:
    return isinstance(value, float) and not math.isfinite(value)


def graph_text(graph: nx.MultiDiGraph, fmt: str) -> str:
    """``graph`` as GraphML (networkx's writer) or node-link JSON text."""
    import networkx as nx

    if fmt == "graphml":
        buffer = io.BytesIO()
        nx.write_graphml(graph, buffer)
        return buffer.getvalue().decode("utf-8")
    try:
        data = nx.node_link_data(graph, edges="edges")
    except TypeError:  # networkx before 3.4 names the keyword "link"
        data = nx.node_link_data(graph, link="edges")
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def export_format(fmt: str | None, out: str | Path | None) -> str:
    """The format asked for, else the one ``out``'s suffix names (.graphml / .xml, .json), else graphml."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise OptionError("format", f"must be one of {', '.join(FORMATS)}, not {fmt!r}")
        return fmt
    suffix = Path(out).suffix.lower() if out is not None and str(out) != "-" else ""
    if suffix in ("", ".graphml", ".xml"):
        return "graphml"
    if suffix == ".json":
        return "json"
    raise OptionError("format", f"is needed: {out} ends in neither .graphml nor .json")


def export_scene(
    ws: Workspace,
    scene: str,
    frame: int | None = None,
    *,
    frames: str | tuple[int, int] | None = None,
    graphs: str | Path | None = None,
    format: str | None = None,
    out: str | Path | None = None,
) -> StageResult:
    """The export stage: graph ``frame`` of ``scene`` (or the graphs of ``frames``, "A:B" or (A, B),
    inclusive, as one disjoint union) of the graphs folder ``graphs`` (default WORKSPACE/graphs), as
    GraphML or node-link JSON (``format``, default from ``out``'s suffix, else graphml), written
    atomically to ``out`` (default WORKSPACE/exports/<scene>_<frame>.<ext>); ``out="-"``: nothing is
    written: ``info["stdout"]`` is True and the caller prints ``info["text"]``.
    ``counts``: graphs, nodes, edges (and per type)."""
    from sgpred.render import SceneView, parse_frames  # lazy: keeps torch out of this module's import
    from sgpred.scene.reader import read_scene_shard  # lazy: keeps torch out of this module's import

    t0 = time.perf_counter()
    fmt = export_format(format, out)
    if frames is None and frame is None:
        raise OptionError("frame", "is needed when no frames range is given")
    span = parse_frames(frames) if frames is not None else None
    name = f"{scene}_{check_int('frame', frame)}" if span is None else f"{scene}_{span[0]}-{span[1]}"
    target = Path(out) if out is not None else ws.root / "exports" / f"{name}{FORMATS[fmt]}"
    to_stdout = str(target) == "-"
    if not to_stdout:
        check_writable(target, folder=False)
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    view = SceneView(shard=read_scene_shard(graphs_dir, scene), source=graphs_dir)
    if span is None:
        assert frame is not None  # refused above
        picked = [view.graph_of_frame(frame)]
        graph = graph_to_networkx(view.shard, picked[0])
    else:
        picked = view.graphs_in(*span)
        graph = frames_to_networkx(view.shard, picked)
    text = graph_text(graph, fmt)
    if not to_stdout:
        with atomic_path(target) as tmp:
            tmp.write_text(text, encoding="utf-8")
    kinds = [k for _, _, k in graph.edges(keys=True)]
    counts = {"graphs": len(picked), "nodes": graph.number_of_nodes(), "edges": graph.number_of_edges()}
    counts.update({f"edges_{t}": kinds.count(t) for t in relation_names()})
    info = {"format": fmt, "stdout": to_stdout, **({"text": text} if to_stdout else {})}
    return StageResult("export", "done", target, counts, (), time.perf_counter() - t0, info)
