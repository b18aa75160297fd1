"""The interactive viewer: one self-contained HTML page per scene (``sgpred view``, ``sgpred.api.view``).

The page holds its data, script and style inline (no server, no network): the map as render.py draws
it (lane bounds and centerlines), and per frame the participants (oriented boxes by class, the focal,
scored and unlabelled ones marked as in the PNGs) and their relations (a pair related both ways by one
type drawn once, as in the PNGs). A time slider and a play button step through the frames; hovering
a node shows its features, label and (with a run) its prediction; hovering an edge its type, distance
and probability (both directions of a reciprocal pair); a checkbox per relation type hides it.

Its initial state comes from the URL's hash, which the page keeps up to date, so that a link shows
what its sender saw: ``#frame=120&hide=int,lat&node=17`` (frame number, hidden types, a highlighted
track, whose details are then shown beside it; a click on a participant sets it).

Everything drawn comes from the graphs reader (``sgpred.render.load_scene_view``: the shard, its
lanes and box sizes) through render.py's helpers (colours, box sizes, the merged edge table, the lane
lines in view); ``page.py`` holds the page's template. Library code: nothing here prints; errors are
DataError / OptionError.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sgpred.errors import DataError, OptionError
from sgpred.io import atomic_path, check_writable
from sgpred.render import (
    CLASS_COLOURS,
    ROLE_OUTLINE,
    UNLABELLED_ALPHA,
    EdgeTable,
    SceneView,
    _extent,
    lane_lines,
    load_scene_view,
    node_kind,
    node_role,
    node_size,
    parse_frames,
    short_id,
)
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.scene.relation_types import colour, is_symmetric, relation_names, shard_types, style
from sgpred.training.predict import predict_run
from sgpred.viewer.page import PAGE

if TYPE_CHECKING:
    import pandas as pd

    from sgpred.workspace import Workspace

DECIMALS = 2  # positions, speeds and distances in the page: cm are plenty


def _rounded(values: np.ndarray, decimals: int = DECIMALS) -> list:
    """A float array as a JSON list, rounded, NaN as null."""
    arr = np.round(np.asarray(values, dtype=np.float64), decimals)
    return [None if not np.isfinite(v) else float(v) for v in arr]


def _polylines(lines: list[np.ndarray]) -> list[list[float]]:
    """Point arrays as flat [x0, y0, x1, y1, ...] lists (the page's lane format)."""
    return [_rounded(line.reshape(-1)) for line in lines]


def _frame_data(view: SceneView, g: int, preds: dict[tuple[int, str], float]) -> dict[str, Any]:
    """Graph g's nodes and (merged) edges, column by column."""
    shard = view.shard
    ns = shard.node_slice(g)
    frame = int(shard.frame[g])
    track = shard.track[ns].numpy()
    labelled = shard.y_mask[ns].numpy()
    label = np.where(labelled, shard.y[ns].numpy().astype(np.float64), np.nan)
    pred = np.array([preds.get((frame, shard.track_ids[int(t)]), np.nan) for t in track])
    edges = EdgeTable.of(shard, g)
    return {
        "frame": frame,
        "t_ms": int(shard.timestamp_ms[g]),
        "nodes": {
            "track": track.tolist(),
            "x": _rounded(shard.pos[ns, 0].numpy()),
            "y": _rounded(shard.pos[ns, 1].numpy()),
            "heading": _rounded(shard.heading[ns].numpy(), 3),
            "speed": _rounded(shard.speed[ns].numpy()),
            "kind": [node_kind(int(k)) for k in shard.agent_type[ns].numpy()],
            "ego": shard.is_ego[ns].numpy().astype(int).tolist(),
            "role": node_role(view, ns),
            "label": _rounded(label, 3),
            "pred": _rounded(pred, 3),
            "features": [_rounded(row, 3) for row in shard.x[ns].numpy()],
        },
        "edges": {
            "i": edges.index[0].tolist(),
            "j": edges.index[1].tolist(),
            "type": [edges.type_name(k) for k in range(len(edges))],
            "dist": _rounded(edges.dist),
            "prob": _rounded(edges.prob, 3),
            "both": edges.both.astype(int).tolist(),
            "dist_back": _rounded(edges.dist_back),
            "prob_back": _rounded(edges.prob_back, 3),
        },
    }


def scene_data(
    view: SceneView,
    graphs: Sequence[int] | None = None,
    predictions: pd.DataFrame | None = None,
    *,
    run: str | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """What the page of ``view``'s scene shows: the map in view, each graph of ``graphs`` (default all)
    and the drawing's constants; ``predictions`` (columns frame, track_id, pred: a run's) add each
    node's prediction. One fixed square view of the whole scene, as render's GIFs have."""
    shard = view.shard
    graphs = list(range(shard.num_graphs)) if graphs is None else list(graphs)
    if not graphs:
        raise DataError(f"scene {shard.scene!r} has no graphs", path=view.source)
    extent = _extent(view, graphs)
    bounds, centers = lane_lines(view.lanes, extent) if view.lanes is not None else ([], [])
    preds: dict[tuple[int, str], float] = {}
    if predictions is not None:
        rows = predictions[predictions["scene"] == shard.scene] if "scene" in predictions else predictions
        preds = dict(
            zip(
                zip(rows["frame"].astype(int), rows["track_id"].astype(str), strict=True),
                rows["pred"].astype(float),
                strict=True,
            )
        )
    kinds = {
        int(t): node_kind(int(k)) for t, k in zip(shard.track.numpy(), shard.agent_type.numpy(), strict=True)
    }
    sizes = [node_size(view, tid, kinds.get(k, "other")) for k, tid in enumerate(shard.track_ids)]
    return {
        "scene": shard.scene,
        "dataset": shard.dataset,
        "run": run,
        "lanes_source": view.lanes_source,
        "extent": [float(v) for v in extent],
        "lanes": {"bounds": _polylines(bounds), "centers": _polylines(centers)},
        "tracks": {
            "id": list(shard.track_ids),
            "short": [short_id(t) for t in shard.track_ids],
            "length": _rounded(np.array([s[0] for s in sizes])),
            "width": _rounded(np.array([s[1] for s in sizes])),
        },
        "node_features": list(shard.node_features),
        "style": {
            **edge_styles(view_types(shard.edge_features)),
            "class_colours": CLASS_COLOURS,
            "role_outline": {r: {"colour": c, "width": w} for r, (c, w) in ROLE_OUTLINE.items()},
            "unlabelled_alpha": UNLABELLED_ALPHA,
        },
        "frames": [_frame_data(view, g, preds) for g in tracked(graphs, progress, "view", len(graphs))],
    }


def view_types(edge_features: Sequence[str]) -> tuple[str, ...]:
    """The relation types a page offers: the registered ones, then any other its shard holds (built
    with a plug-in this process does not load)."""
    registered = relation_names()
    return (*registered, *(t for t in shard_types(edge_features) if t not in registered))


def edge_styles(types: Sequence[str]) -> dict[str, Any]:
    """How the page draws each relation type, all from the registry (sgpred.scene.relation_types; a type
    it does not know: a plain grey line): its toggle's name, colour, line, and whether it is symmetric
    (drawn straight, a reciprocal pair without arrow heads, as render.py does). The page's script names
    no relation type."""
    return {
        "edge_types": list(types),
        "edge_colours": {t: colour(t) for t in types},
        "edge_style": {
            t: dict(zip(("width", "opacity", "z"), style(t), strict=True), symmetric=is_symmetric(t))
            for t in types
        },
    }


def page_html(data: dict[str, Any]) -> str:
    """The self-contained page of ``scene_data``'s ``data``."""
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False)
    blob = blob.replace("</", "<\\/")  # no "</script>" inside the data
    title = f"sgpred view · {data['scene']}"
    return PAGE.replace("__TITLE__", _escape(title)).replace("__DATA__", blob)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def write_page(data: dict[str, Any], out: Path) -> Path:
    """Write the page atomically (no half-written file on an error or Ctrl-C)."""
    with atomic_path(out) as tmp:
        tmp.write_text(page_html(data), encoding="utf-8")
    return out


def _targets(ws: Workspace, scenes: Sequence[str], out: str | Path | None) -> list[Path]:
    """The page of each scene: ``out`` itself for one scene and a .html ``out``, else
    ``out/<scene>.html`` (default WORKSPACE/views/)."""
    folder = ws.root / "views" if out is None else Path(out)
    if out is not None and folder.suffix.lower() == ".html":
        if len(scenes) != 1:
            raise OptionError("out", f"{folder}: several scenes go to a folder (no .html suffix)")
        return [folder]
    if folder.suffix:
        raise OptionError("out", f"{folder}: a page is an .html file, several go to a folder")
    return [folder / f"{scene}.html" for scene in scenes]


def _run_predictions(ws: Workspace, run: str, graphs_dir: Path, scenes: Sequence[str]) -> pd.DataFrame:
    """The predictions of the run ``run`` (a name under WORKSPACE/runs, or a run folder) on ``scenes``
    of ``graphs_dir``: every labelled target node the run predicts there."""
    run_dir = Path(run) if Path(run).is_dir() and (Path(run) / "config.json").exists() else ws.runs / run
    if not (run_dir / "config.json").exists():
        known = sorted(p.name for p in ws.runs.glob("*") if (p / "config.json").exists())
        hint = f" (runs: {', '.join(known[:6])}{' ...' if len(known) > 6 else ''})" if known else ""
        raise OptionError("run", f"{run!r} is no training run of {ws.runs}{hint}")
    return predict_run(run_dir, graphs_dir, split="all", scenes=list(scenes))


def view_scenes(
    ws: Workspace,
    scenes: Sequence[str],
    *,
    graphs: str | Path | None = None,
    tracks: str | Path | None = None,
    map_file: str | Path | None = None,
    run: str | None = None,
    frames: str | tuple[int, int] | None = None,
    out: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """The view stage: one page per scene of ``scenes`` (see the module docstring) into ``out`` (a
    .html file for one scene, else a folder; default WORKSPACE/views/<scene>.html). ``graphs``,
    ``tracks``, ``map_file`` as render's; ``run``: a training run whose predictions the pages show;
    ``frames``: only frames A..B (``"A:B"`` or (A, B), inclusive).

    ``counts``: scenes, frames; ``info``: lanes (scene -> where its lanes came from), run."""
    t0 = time.perf_counter()
    if isinstance(scenes, str):
        scenes = [scenes]
    scenes = list(scenes)
    if not scenes:
        raise OptionError("scenes", "names no scene")
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    tracks_dir = Path(tracks) if tracks is not None else ws.latest_tracks()
    span = parse_frames(frames) if frames is not None else None
    targets = _targets(ws, scenes, out)
    for target in targets:
        check_writable(target, folder=False)  # refuse before the slow loading
    predictions = _run_predictions(ws, run, graphs_dir, scenes) if run is not None else None
    lanes: dict[str, str] = {}
    total = 0
    for scene, target in zip(scenes, targets, strict=True):
        view = load_scene_view(graphs_dir, scene, tracks_dir=tracks_dir, map_path=map_file,
                               cache_dir=ws.lanes_cache)  # fmt: skip
        picked = view.graphs_in(*span) if span is not None else None
        data = scene_data(view, picked, predictions, run=run, progress=progress)
        write_page(data, target)
        lanes[scene] = view.lanes_source
        total += len(data["frames"])
    output = targets[0] if len(targets) == 1 else targets[0].parent
    return StageResult(
        "view",
        "done",
        output,
        {"scenes": len(scenes), "frames": total},
        (),
        time.perf_counter() - t0,
        {"lanes": lanes, "run": run, "pages": [str(t) for t in targets]},
    )
