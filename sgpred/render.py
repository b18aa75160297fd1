"""Bird's-eye view of a scene graph: lanes, participants as oriented boxes, edges as coloured arrows.

What is drawn for one frame (graph) of a GraphShard:

- lane bounds (light grey) and centerlines (grey, with a small arrow head at each lane's end);
- each participant as an oriented box (length x width from the track table where known, else a
  default per class) coloured by class, its front edge drawn thick, with its track id (long ids such
  as PandaSet's uuids cut to 6 characters); the ego is outlined in black;
- each edge e_ij as an arrow from i (the participant that hears) to j, coloured by type (lon blue,
  lat green, int red), labelled with its distance in m (and its probability when below 1). A pair
  related both ways by one type (int always is) is drawn once, with heads at both ends (int: none);
  int edges are drawn thinner and lighter, under lon and lat, so that a dense frame stays readable,
  and their labels are placed last;
- the prediction targets: the nodes that carry a label solid, the others pale with a dashed outline;
  Argoverse 2's focal track outlined in magenta (``focal`` before its id), its scored tracks in orange.

A view may be zoomed around one track (``around``, ``radius``), and drawn at any ``dpi``.

Lanes come from, in this order: an explicit lane graph or map file, ``GRAPHS/lanes/<scene>.npz``
(written by build-graphs when it caches per-scene lanes), the scene's Lanelet2 map (``map_path`` in the
track folder's ``scenes.parquet``, loaded through the workspace lanes cache), or lanes inferred from the
scene's tracks. ``render_scene`` is the render stage (``sgpred.api.render``). Library code: nothing
here prints; errors are DataError / OptionError (by option key).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sgpred.errors import DataError, OptionError
from sgpred.forecast.render_modes import draw_forecast, forecast_run
from sgpred.io import atomic_path, check_writable
from sgpred.lanes import load_map
from sgpred.lanes.graph import LaneGraph
from sgpred.lanes.inferred import infer_lanes
from sgpred.options import check_bool, check_float, check_int
from sgpred.render_options import DEFAULT_DPI, DEFAULT_RADIUS, DPI_RANGE, GIF_FPS
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.scene.reader import read_scene_shard
from sgpred.scene.relation_types import (
    BUILTIN_NAMES,
    colour,
    is_symmetric,
    relation_names,
    shard_types,
    style,
)
from sgpred.scene.tensors import TARGET_ROLES, GraphShard
from sgpred.tracks import AGENT_TYPES, read_scene, read_scenes

if TYPE_CHECKING:
    from sgpred.workspace import Workspace

# each relation type's colour and line (width, opacity scale, zorder): sgpred.scene.relation_types
# outline (colour, width) of the prediction targets by TARGET_ROLES name; the ego keeps black
ROLE_OUTLINE = {"focal": ("#e6007e", 2.2), "scored": ("#ff7f0e", 1.4)}
UNLABELLED_ALPHA = 0.45  # fill opacity of a node without a label (not a prediction target)
CLASS_COLOURS = {
    "car": "#9ecae1",
    "truck": "#6baed6",
    "bus": "#4292c6",
    "motorcycle": "#c6dbef",
    "bicycle": "#fdae6b",
    "pedestrian": "#fd8d3c",
    "pedestrian_bicycle": "#fd8d3c",
    "other": "#d9d9d9",
}
DEFAULT_SIZE = {  # (length, width) in m where the track table does not say
    "car": (4.5, 1.8),
    "truck": (8.0, 2.5),
    "bus": (12.0, 2.55),
    "motorcycle": (2.1, 0.8),
    "bicycle": (1.8, 0.6),
    "pedestrian": (0.6, 0.6),
    "pedestrian_bicycle": (0.8, 0.8),
    "other": (1.0, 1.0),
}
MARGIN = 12.0  # m around the participants
LABEL_BOX = {"boxstyle": "round,pad=0.1", "facecolor": "white", "edgecolor": "none", "alpha": 0.75}
LABEL_PLACES = (0.5, 0.38, 0.62, 0.27, 0.73, 0.18, 0.82)  # where on its arc an edge label may go (apex first)


@dataclass
class SceneView:
    """Everything needed to draw the frames of one scene."""

    shard: GraphShard
    lanes: LaneGraph | None = None
    lanes_source: str = "none"
    sizes: dict[str, tuple[float, float]] = field(default_factory=dict)  # track id -> (length, width)
    source: Path | None = None  # the graphs folder the shard came from (named in errors)

    def graph_of_frame(self, frame: int) -> int:
        """The graph of ``frame``; a DataError naming the graphs folder and the frames that exist."""
        hits = np.flatnonzero(self.shard.frame.numpy() == frame)
        if len(hits) == 0:
            raise DataError(
                self._missing(f"no graph for frame {frame}"), path=self.source, key=f"frame {frame}"
            )
        return int(hits[0])

    def graphs_in(self, first: int, last: int) -> list[int]:
        """The graphs of frames first..last (inclusive); a DataError as :meth:`graph_of_frame`'s."""
        frames = self.shard.frame.numpy()
        graphs = [int(g) for g in np.flatnonzero((frames >= first) & (frames <= last))]
        if not graphs:
            raise DataError(
                self._missing(f"no graph in frames {first}..{last}"),
                path=self.source,
                key=f"frames {first}:{last}",
            )
        return graphs

    def _missing(self, what: str) -> str:
        frames = self.shard.frame.numpy()
        if not len(frames):
            return f"scene {self.shard.scene!r} has no graphs"
        return (
            f"scene {self.shard.scene!r} has {what} (graphs exist for frames "
            f"{int(frames.min())}..{int(frames.max())}, {len(frames)} in all)"
        )


def load_scene_view(
    graphs_dir: str | Path,
    scene: str,
    *,
    tracks_dir: str | Path | None = None,
    lanes: LaneGraph | None = None,
    map_path: str | Path | None = None,
    cache_dir: Path | None = None,
) -> SceneView:
    """The shard of ``scene`` and its lanes and box sizes (see the module docstring for the lane order)."""
    graphs_dir = Path(graphs_dir)
    shard = read_scene_shard(graphs_dir, scene)
    view = SceneView(shard=shard, source=graphs_dir)
    tracks = None
    scene_row = None
    if tracks_dir is not None and (Path(tracks_dir) / "scenes.parquet").exists():
        scenes = read_scenes(tracks_dir)
        rows = scenes[(scenes["scene"] == scene) & (scenes["dataset"] == shard.dataset)]
        if len(rows):
            scene_row = rows.iloc[0]
            tracks = read_scene(tracks_dir, shard.dataset, scene)
            sizes = tracks.groupby("track_id")[["length", "width"]].first().dropna()
            view.sizes = {str(t): (float(r.length), float(r.width)) for t, r in sizes.iterrows()}
    if lanes is not None:
        view.lanes, view.lanes_source = lanes, "given"
    elif map_path is not None:
        view.lanes, view.lanes_source = load_map(map_path, cache_dir), str(map_path)
    elif (graphs_dir / "lanes" / f"{scene}.npz").exists():
        path = graphs_dir / "lanes" / f"{scene}.npz"
        view.lanes, view.lanes_source = LaneGraph.load(path), str(path)
    elif scene_row is not None and isinstance(scene_row.get("map_path"), str) and scene_row["map_path"]:
        view.lanes = load_map(scene_row["map_path"], cache_dir)
        view.lanes_source = scene_row["map_path"]
    elif tracks is not None:
        view.lanes, view.lanes_source = infer_lanes(tracks, source=f"inferred:{scene}"), "inferred"
    return view


def parse_frames(spec: str | tuple[int, int]) -> tuple[int, int]:
    """``A:B`` (or a pair (A, B)) -> (A, B), inclusive."""
    if isinstance(spec, str):
        try:
            a, b = (int(x) for x in spec.split(":"))
        except ValueError as exc:
            raise OptionError("frames", f"wants A:B (two frame numbers), got {spec!r}") from exc
    else:
        try:
            a, b = (check_int("frames", x) for x in spec)
        except (TypeError, ValueError) as exc:
            raise OptionError("frames", f"wants (A, B) (two frame numbers), got {spec!r}") from exc
    if b < a:
        raise OptionError("frames", f"{spec}: the end comes before the start")
    return a, b


def parse_edge_types(spec: str | Sequence[str] | None) -> tuple[str, ...]:
    """The relation types to draw: ``"lon,int"`` or ("lon", "int") -> in registry order; None -> all.
    An unknown or missing type is an OptionError (key ``edges``)."""
    types = relation_names()
    if spec is None:
        return types
    if isinstance(spec, str):
        names = [t.strip() for t in spec.split(",") if t.strip()]
    elif isinstance(spec, Sequence) and all(isinstance(t, str) for t in spec):
        names = [t.strip() for t in spec]
    else:
        raise OptionError("edges", f"wants relation types such as 'lon,int', got {spec!r}")
    unknown = [t for t in names if t not in types]
    if unknown:
        raise OptionError("edges", f"unknown relation type {unknown[0]!r} (types: {', '.join(types)})")
    if not names:
        raise OptionError("edges", f"names no relation type (types: {', '.join(types)})")
    return tuple(t for t in types if t in names)


@dataclass(frozen=True)
class DrawOptions:
    """What a drawing shows: the relation types ``edges`` (in registry order), with ``labels`` each
    edge's distance label (placed where it overlaps nothing, else left out), and with ``around`` a
    square view of ``radius`` m around that track (else every participant); ``dpi`` of a PNG."""

    edges: tuple[str, ...] = field(default_factory=relation_names)
    labels: bool = True
    around: str | None = None
    radius: float = DEFAULT_RADIUS
    dpi: int = DEFAULT_DPI

    @classmethod
    def of(
        cls,
        edges: str | Sequence[str] | None = None,
        labels: bool = True,
        *,
        around: str | int | None = None,
        radius: float | None = None,
        dpi: int = DEFAULT_DPI,
    ) -> DrawOptions:
        if radius is not None and around is None:
            raise OptionError("radius", "needs --around TRACK (the track to zoom around)")
        dpi = check_int("dpi", dpi, minimum=DPI_RANGE[0], maximum=DPI_RANGE[1])
        return cls(
            parse_edge_types(edges),
            check_bool("labels", labels),
            None if around is None else str(around),
            DEFAULT_RADIUS if radius is None else check_float("radius", radius, positive=True),
            dpi,
        )


def check_out(out: str | Path, several: bool) -> Path:
    """``out`` if it suits what is drawn: one frame as .png / .svg, several as a .gif or a folder."""
    out = Path(out)
    suffix = out.suffix.lower()
    if not several and suffix not in {".png", ".svg"}:
        raise OptionError("out", f"{out}: a single frame is written as .png or .svg")
    if several and suffix and suffix != ".gif":
        raise OptionError("out", f"{out}: several frames go to a .gif file or to a folder (no suffix)")
    return out


def _extent(
    view: SceneView, graphs: list[int], options: DrawOptions | None = None
) -> tuple[float, float, float, float]:
    """The square view (x0, x1, y0, y1) of ``graphs``: every participant with a margin, or with
    ``options.around`` the square of ``options.radius`` m around that track (its mean position)."""
    options = options or DrawOptions()
    if options.around is not None:
        mid = track_centre(view, graphs, options.around)
        r = options.radius
        return mid[0] - r, mid[0] + r, mid[1] - r, mid[1] + r
    pos = np.concatenate([view.shard.pos[view.shard.node_slice(g)].numpy() for g in graphs])
    pos = pos[np.isfinite(pos).all(axis=1)]
    if len(pos) == 0:
        pts = view.lanes.points if view.lanes is not None and len(view.lanes.points) else np.zeros((1, 2))
        pos = pts
    lo, hi = pos.min(axis=0) - MARGIN, pos.max(axis=0) + MARGIN
    span = max(hi - lo)  # square, so that the picture is not distorted and boxes stay readable
    mid = (lo + hi) / 2
    return mid[0] - span / 2, mid[0] + span / 2, mid[1] - span / 2, mid[1] + span / 2


def track_centre(view: SceneView, graphs: list[int], track: str) -> np.ndarray:
    """The mean position of ``track`` over ``graphs``; an OptionError (key ``around``) naming the
    scene's tracks when it is not in them."""
    shard = view.shard
    code = shard.track_ids.index(track) if track in shard.track_ids else -1
    pos = [shard.pos[shard.node_slice(g)][shard.track[shard.node_slice(g)] == code].numpy() for g in graphs]
    found = np.concatenate(pos) if pos else np.zeros((0, 2))
    found = found[np.isfinite(found).all(axis=1)]
    if code < 0 or not len(found):
        present = sorted(
            {shard.track_ids[int(t)] for g in graphs for t in shard.track[shard.node_slice(g)].numpy()},
            key=lambda t: (len(t), t),
        )
        hint = ", ".join(present[:8]) + (" ..." if len(present) > 8 else "")
        where = f"frame {int(shard.frame[graphs[0]])}" if len(graphs) == 1 else "these frames"
        raise OptionError("around", f"track {track!r} is not in {where} of {shard.scene} (tracks: {hint})")
    return found.mean(axis=0)


def draw_background(
    ax, view: SceneView, extent: tuple[float, float, float, float], edge_types: Sequence[str] | None = None
) -> None:
    """What stays the same across frames: view limits, lanes, axis labels, legend (of ``edge_types``)."""
    from matplotlib.lines import Line2D

    x0, x1, y0, y1 = extent
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_facecolor("white")
    ax.set_title(" ", fontsize=9)  # room for the frame's title, so that the layout does not move
    if view.lanes is not None:
        _draw_lanes(ax, view.lanes, extent)
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    legend = [
        Line2D([0], [0], color=colour(t), linewidth=style(t)[0] + 0.7, label=t)
        for t in (relation_names() if edge_types is None else edge_types)
    ]
    legend += _target_legend(view)
    ax.legend(handles=legend, loc="upper right", fontsize=7, framealpha=0.8, title="edge e_ij: i hears j",
              title_fontsize=7)  # fmt: skip


def _target_legend(view: SceneView) -> list:
    """Legend entries for the marks of the prediction targets this scene has: the focal and scored
    tracks' outlines, and the pale dashed box of a node without a label."""
    from matplotlib.patches import Patch

    entries = []
    roles = set(node_role(view, slice(None)))
    for role, (edge, width) in ROLE_OUTLINE.items():
        if role in roles:
            entries.append(Patch(facecolor="white", edgecolor=edge, linewidth=width, label=role))
    if not bool(view.shard.y_mask.all()):
        entries.append(Patch(facecolor=(0.6, 0.6, 0.6, UNLABELLED_ALPHA), edgecolor="#555555",
                             linestyle=(0, (2, 1.5)), linewidth=0.6, label="no label"))  # fmt: skip
    return entries


def draw_graph(
    ax,
    view: SceneView,
    g: int,
    extent: tuple[float, float, float, float],
    options: DrawOptions | None = None,
) -> list:
    """Draw graph g's participants and edges (over :func:`draw_background`, after the figure's layout
    is final: labels are placed in display pixels); returns the artists added, so that an animation
    can remove them before the next frame."""
    options = options or DrawOptions()
    x0, x1, _, _ = extent
    shard = view.shard
    pos = shard.pos[shard.node_slice(g)].numpy().astype(np.float64)
    font = max(5.0, min(8.0, 600.0 / (x1 - x0)))
    placer = _LabelPlacer(ax)
    artists = _draw_participants(ax, view, g, pos, font, placer)
    edges = EdgeTable.of(shard, g, options.edges)
    artists += _draw_edges(ax, edges, pos)
    if options.labels and len(edges):
        artists += _draw_edge_labels(ax, edges, pos, font, placer)
    ax.set_title(_title(shard, g, len(pos), edges, options.edges), fontsize=9)
    return artists


class _LabelPlacer:
    """Greedy label placement in display pixels: a label goes to the first of its candidate places where
    it overlaps nothing taken before (participants, track ids, other labels), else it is left out."""

    def __init__(self, ax):
        self.ax = ax
        self.renderer = ax.figure.canvas.get_renderer()
        self.taken: list[np.ndarray] = []  # (x0, y0, x1, y1) in pixels
        self.left_out = 0
        frame = ax.get_window_extent(self.renderer)  # a label must lie inside the axes (a zoomed view)
        self.frame = np.array([frame.x0, frame.y0, frame.x1, frame.y1])

    def take_points(self, points: np.ndarray) -> None:
        """Mark the pixel bounding box of data ``points`` (a participant's box corners) as taken."""
        px = self.ax.transData.transform(points)
        self.taken.append(np.concatenate([px.min(axis=0), px.max(axis=0)]))

    def _pad(self, text) -> float:
        """The white box's pad around ``text`` in pixels (LABEL_BOX: 0.1 of the font size), plus 1.5 px."""
        return 0.1 * text.get_fontsize() * self.ax.figure.dpi / 72 + 1.5

    def take_text(self, text) -> None:
        """Mark ``text`` (with its box) as taken."""
        b, pad = text.get_window_extent(self.renderer), self._pad(text)
        self.taken.append(np.array([b.x0 - pad, b.y0 - pad, b.x1 + pad, b.y1 + pad]))

    def place(self, text, candidates: np.ndarray) -> bool:
        """Move ``text`` (centred) to the first free place of ``candidates`` (data coordinates, in order
        of preference) and take it; False, and the text hidden, when every place overlaps."""
        b, pad = text.get_window_extent(self.renderer), self._pad(text)
        half = np.array([b.width / 2 + pad, b.height / 2 + pad])
        centres = self.ax.transData.transform(candidates)
        taken = np.array(self.taken).reshape(-1, 4)
        for k, c in enumerate(centres):
            box = np.concatenate([c - half, c + half])
            if (box[:2] < self.frame[:2]).any() or (box[2:] > self.frame[2:]).any():
                continue
            hit = (
                (taken[:, 0] < box[2])
                & (taken[:, 2] > box[0])
                & (taken[:, 1] < box[3])
                & (taken[:, 3] > box[1])
            )
            if not hit.any():
                text.set_position(candidates[k])
                self.taken.append(box)
                return True
        text.set_visible(False)
        self.left_out += 1
        return False


def node_role(view: SceneView, ns: slice) -> list[str]:
    """The TARGET_ROLES name of each node of the slice ``ns`` (all "none" for a shard without roles)."""
    return [
        TARGET_ROLES[int(r)] if 0 <= int(r) < len(TARGET_ROLES) else "none" for r in view.shard.roles()[ns]
    ]


def node_size(view: SceneView, track_id: str, kind: str) -> tuple[float, float]:
    """(length, width) of a participant's box: the track table's, else the class default."""
    return view.sizes.get(track_id, DEFAULT_SIZE.get(kind, (1.0, 1.0)))


def node_kind(code: int) -> str:
    """The AGENT_TYPES name of a class code ("other" when out of range)."""
    return AGENT_TYPES[code] if 0 <= code < len(AGENT_TYPES) else "other"


def _outline(ego: bool, role: str, labelled: bool) -> tuple[str, float, str | tuple[int, tuple[int, float]]]:
    """(colour, width, line style) of a box: focal / scored targets in their colour, the ego black,
    a node without a label dashed."""
    if role in ROLE_OUTLINE:
        colour, width = ROLE_OUTLINE[role]
        return colour, width, "solid"
    if ego:
        return "black", 1.4, "solid"
    return "#555555", 0.6, "solid" if labelled else (0, (2, 1.5))


def _draw_participants(
    ax, view: SceneView, g: int, pos: np.ndarray, font: float, placer: _LabelPlacer
) -> list:
    """Each node of graph g as an oriented box coloured by class (pale and dashed without a label; the
    ego, the focal and scored tracks outlined), its front edge drawn thick where the heading is known,
    and its track id above it (boxes and ids are kept free of edge labels)."""
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Polygon

    shard = view.shard
    ns = shard.node_slice(g)
    heading = shard.heading[ns].numpy().astype(np.float64)
    types = shard.agent_type[ns].numpy()
    ids = [shard.track_ids[int(t)] for t in shard.track[ns].numpy()]
    ego = shard.is_ego[ns].numpy()
    labelled = shard.y_mask[ns].numpy()
    roles = node_role(view, ns)
    artists: list = []
    for i in range(len(pos)):
        kind = node_kind(int(types[i]))
        length, width = node_size(view, ids[i], kind)
        h = heading[i] if np.isfinite(heading[i]) else 0.0
        corners = _box(pos[i], h, length, width)
        colour, line, style = _outline(bool(ego[i]), roles[i], bool(labelled[i]))
        fill = to_rgba(CLASS_COLOURS.get(kind, "#d9d9d9"), 1.0 if labelled[i] else UNLABELLED_ALPHA)
        box = ax.add_artist(  # add_artist: no data-limit update (the view is fixed), much faster
            Polygon(
                corners,
                closed=True,
                facecolor=fill,
                edgecolor=colour,
                linewidth=line,
                linestyle=style,
                zorder=3,
            )  # fmt: skip
        )
        artists.append(box)
        placer.take_points(corners)
        if np.isfinite(heading[i]):  # the front edge, drawn thick, shows the heading
            artists += ax.plot(
                *corners[:2].T, color="#222222", linewidth=2.2, solid_capstyle="butt", zorder=4
            )
        label = ax.annotate(
            node_caption(ids[i], bool(ego[i]), roles[i]),
            pos[i],
            xytext=(0, 7),
            textcoords="offset points",
            ha="center",
            fontsize=font,
            color=ROLE_OUTLINE[roles[i]][0] if roles[i] in ROLE_OUTLINE else "black",
            zorder=8,
            bbox=LABEL_BOX,
        )
        placer.take_text(label)
        artists.append(label)
    return artists


def node_caption(track_id: str, ego: bool, role: str) -> str:
    """A participant's caption: its (short) track id, after "ego" or "focal" where it is one."""
    prefix = "ego " if ego else "focal " if role == "focal" else ""
    return prefix + short_id(track_id)


@dataclass(frozen=True)
class EdgeTable:
    """Graph g's edges as drawn: (i, j) pairs, type index (into ``types``, the shard's relation types),
    probability and distance.

    A pair related both ways by one type is one row (i < j), ``both`` set, with e_ji's distance and
    probability in ``dist_back`` / ``prob_back`` (NaN where there is no e_ji)."""

    index: np.ndarray  # (2, E) local node indices, i hears j
    kind: np.ndarray  # (E,) index into types
    prob: np.ndarray
    dist: np.ndarray
    both: np.ndarray  # (E,) bool: e_ji of the same type exists too (and is this row)
    prob_back: np.ndarray
    dist_back: np.ndarray
    types: tuple[str, ...] = BUILTIN_NAMES  # the relation types ``kind`` indexes

    @classmethod
    def of(cls, shard: GraphShard, g: int, types: Sequence[str] | None = None) -> EdgeTable:
        """Graph g's edges of the relation ``types`` (default all), reciprocal pairs merged."""
        es = shard.edge_slice(g)
        index = shard.edge_index[:, es].numpy()
        attr = shard.edge_attr[es].numpy().astype(np.float64)
        names = list(shard.edge_features)
        columns = shard_types(names)
        onehot = attr[:, [names.index(t) for t in columns]] if len(attr) else np.zeros((0, len(columns)))
        kind = np.argmax(onehot, axis=1)
        prob = attr[:, names.index("prob")] if "prob" in names else np.ones(len(attr))
        dist = attr[:, names.index("dist")] if "dist" in names else np.full(len(attr), np.nan)
        wanted = columns if types is None else types
        keep = np.isin(kind, [columns.index(t) for t in wanted if t in columns])
        return cls.merged(index[:, keep], kind[keep], prob[keep], dist[keep], columns)

    @classmethod
    def merged(
        cls,
        index: np.ndarray,
        kind: np.ndarray,
        prob: np.ndarray,
        dist: np.ndarray,
        types: tuple[str, ...] = BUILTIN_NAMES,
    ) -> EdgeTable:
        """The table of these directed edges with each reciprocal pair of one type as one row."""
        triples = [(int(a), int(b), int(k)) for a, b, k in zip(*index, kind, strict=True)]
        row = {t: n for n, t in enumerate(triples)}
        back = np.array([row.get((b, a, k), -1) for a, b, k in triples], dtype=np.int64)
        back[back == np.arange(len(back))] = -1  # a loop e_ii is no pair
        both = back >= 0
        first = ~both | (index[0] < index[1])  # of a pair, the row with i < j stays
        pick = np.where(both, back, 0)
        nan = np.full(len(prob), np.nan)
        return cls(
            index[:, first],
            kind[first],
            prob[first],
            dist[first],
            both[first],
            np.where(both, prob[pick] if len(prob) else nan, nan)[first],
            np.where(both, dist[pick] if len(dist) else nan, nan)[first],
            tuple(types),
        )

    def __len__(self) -> int:
        return len(self.prob)

    def type_counts(self, types: Sequence[str] | None = None) -> dict[str, int]:
        """Directed edges per type of ``types`` (default all; a reciprocal pair counts twice; empty when
        none)."""
        if not len(self):
            return {}
        code = {t: k for k, t in enumerate(self.types)}
        return {
            t: int(((self.kind == code.get(t, -1)) * (1 + self.both)).sum())
            for t in (relation_names() if types is None else types)
        }

    def symmetric(self) -> np.ndarray:
        """(E,) bool: the edge's type is symmetric (int: drawn straight, labelled last)."""
        flags = np.array([is_symmetric(t) for t in self.types], dtype=bool)
        return flags[self.kind] if len(self.kind) else np.zeros(0, dtype=bool)

    def type_name(self, k: int) -> str:
        return self.types[int(self.kind[k])]

    @property
    def directed(self) -> int:
        """The directed edges these rows stand for."""
        return int(len(self) + self.both.sum())

    def arcs(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start, end, rad) per edge: the ends beside the box centres, and matplotlib's arc3 bend: int
        straight, lon / lat slightly bent, more for each further row of the same pair (none coincide)."""
        i, j = self.index
        gap = pos[j] - pos[i]
        norm = np.linalg.norm(gap, axis=1, keepdims=True)
        unit = np.divide(gap, norm, out=np.zeros_like(gap), where=norm > 0)
        cut = np.minimum(2.0, 0.3 * norm)  # cheaper than shrinkA/B
        rad = np.where(self.symmetric(), 0.0, 0.08)
        seen: dict[tuple[int, int], int] = {}
        for k, (a, b) in enumerate(self.index.T):
            pair = (min(int(a), int(b)), max(int(a), int(b)))
            n = seen.get(pair, 0)
            seen[pair] = n + 1
            rad[k] += 0.14 * n * (1 if int(a) < int(b) else -1)  # the same side as seen from the pair
        return pos[i] + unit * cut, pos[j] - unit * cut, rad

    def order(self) -> np.ndarray:
        """The rows in order of label priority: lon and lat before int (the symmetric types), then the
        most probable and the shortest first."""
        return np.lexsort((np.abs(self.dist), -self.prob, self.symmetric()))


def _arrow_style(edges: EdgeTable, k: int) -> str:
    """A reciprocal int pair has no heads (int is symmetric), another reciprocal pair heads at both ends."""
    if not edges.both[k]:
        return "-|>"
    return "-" if is_symmetric(edges.type_name(k)) else "<|-|>"


def _draw_edges(ax, edges: EdgeTable, pos: np.ndarray) -> list:
    """Each edge e_ij as an arrow from i to j coloured by type, more opaque the more probable (int
    thinner and lighter, under lon and lat: each type's style in sgpred.scene.relation_types)."""
    from matplotlib.patches import FancyArrowPatch

    artists: list = []
    start, end, rad = edges.arcs(pos)
    for k in range(len(edges)):
        kind = edges.type_name(k)
        width, opacity, zorder = style(kind)
        prob = float(np.nanmax([edges.prob[k], edges.prob_back[k]]))
        arrow = FancyArrowPatch(
            (float(start[k, 0]), float(start[k, 1])),
            (float(end[k, 0]), float(end[k, 1])),
            connectionstyle=f"arc3,rad={rad[k]}",
            arrowstyle=_arrow_style(edges, k),
            mutation_scale=6 if is_symmetric(kind) else 9,
            color=colour(kind),
            linewidth=width,
            alpha=opacity * (0.35 + 0.65 * float(np.clip(prob, 0, 1))),
            shrinkA=0,
            shrinkB=0,
            zorder=zorder,
        )
        artists.append(ax.add_artist(arrow))
    return artists


def _draw_edge_labels(ax, edges: EdgeTable, pos: np.ndarray, font: float, placer: _LabelPlacer) -> list:
    """Each edge's distance label on its arc, with a white box: lon and lat before int, then the most
    probable and shortest edges first, each at the first place along its arc (apex first) that
    overlaps nothing drawn before; labels with no free place are left out, and a note in the corner
    says how many (of the edges whose arc is in view)."""
    start, end, rad = edges.arcs(pos)
    d = end - start
    control = 0.5 * (start + end) + rad[:, None] * np.stack([d[:, 1], -d[:, 0]], axis=1)  # arc3's
    t = np.array(LABEL_PLACES)[:, None]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    artists: list = []
    considered = 0
    for k in edges.order():
        along = (1 - t) ** 2 * start[k] + 2 * t * (1 - t) * control[k] + t**2 * end[k]  # Bezier points
        if not ((along[:, 0] > x0) & (along[:, 0] < x1) & (along[:, 1] > y0) & (along[:, 1] < y1)).any():
            continue  # out of a zoomed view: neither drawn nor counted as left out
        considered += 1
        kind = edges.type_name(k)
        text = ax.text(
            *along[0],
            edge_label(edges.dist[k], edges.prob[k], edges.dist_back[k], edges.prob_back[k]),
            color=colour(kind),
            fontsize=font - (1.5 if is_symmetric(kind) else 1),
            ha="center",
            va="center",
            zorder=7,
            bbox=LABEL_BOX,
            clip_on=True,  # a zoomed view: no label outside the axes
        )
        placer.place(text, along)
        artists.append(text)
    if placer.left_out:
        note = f"{placer.left_out} of {considered} edge labels left out where they would overlap"
        artists.append(
            ax.text(0.01, 0.01, note, transform=ax.transAxes, fontsize=6, color="#555555", zorder=9)
        )
    return artists


def edge_label(dist: float, prob: float, dist_back: float = np.nan, prob_back: float = np.nan) -> str:
    """An edge's label: its distance in m ("?" when unknown), and its probability when below 1; a
    reciprocal pair whose two directions differ shows both ("8.0/7.4")."""

    def pair(a: float, b: float, fmt: str, same: float) -> str:
        one = format(a, fmt) if np.isfinite(a) else "?"
        if np.isfinite(b) and not (np.isfinite(a) and abs(abs(a) - abs(b)) < same):
            return f"{one}/{format(b, fmt)}"
        return one

    text = pair(dist, dist_back, ".1f", 0.05)
    if prob < 0.995 or (np.isfinite(prob_back) and prob_back < 0.995):
        text += f" ({pair(prob, prob_back, '.2f', 0.005)})"
    return text


def _title(shard: GraphShard, g: int, nodes: int, edges: EdgeTable, types: Sequence[str]) -> str:
    """Scene, frame, node and edge counts (and edges per type drawn) of graph g."""
    shown = "" if tuple(types) == relation_names() else " " + "/".join(types)
    title = f"{shard.scene}  frame {int(shard.frame[g])}  ·  {nodes} nodes, {edges.directed}{shown} edges"
    counts = edges.type_counts(types)
    if counts and len(types) > 1:
        title += "  (" + ", ".join(f"{t} {c}" for t, c in counts.items()) + ")"
    return title


def lane_lines(lanes: LaneGraph, extent, pad: float = 20.0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(lane bounds, centerlines) as point arrays, those that reach into ``extent`` (+ ``pad`` m):
    what a picture of the view draws of the map (render's PNGs and the viewer's page alike)."""
    x0, x1, y0, y1 = extent

    def visible(pts: np.ndarray) -> bool:
        return bool(
            len(pts)
            and (pts[:, 0] >= x0 - pad).any()
            and (pts[:, 0] <= x1 + pad).any()
            and (pts[:, 1] >= y0 - pad).any()
            and (pts[:, 1] <= y1 + pad).any()
        )

    bounds = []
    for k in range(len(lanes.bound_ptr) - 1):
        pts = lanes.bound_points[lanes.bound_ptr[k] : lanes.bound_ptr[k + 1]]
        if len(pts) >= 2 and visible(pts):
            bounds.append(pts)
    centers = [c for c in (lanes.centerline(k) for k in range(lanes.num_lanes)) if len(c) >= 2 and visible(c)]
    return bounds, centers


def _draw_lanes(ax, lanes: LaneGraph, extent) -> None:
    from matplotlib.collections import LineCollection

    bounds, centers = lane_lines(lanes, extent)
    if bounds:
        ax.add_collection(LineCollection(bounds, colors="#bbbbbb", linewidths=0.8, zorder=1))
    heads, tails = [], []
    for c in centers:
        step = c[-1] - c[-2]
        if np.linalg.norm(step) > 0:  # an arrow head at the lane's end shows its direction
            heads.append(c[-1])
            tails.append(step / np.linalg.norm(step))
    if centers:
        ax.add_collection(
            LineCollection(centers, colors="#999999", linewidths=0.6, linestyles="--", zorder=2)
        )
    if heads:
        head_xy, tail_xy = np.array(heads), np.array(tails) * 1.5
        ax.quiver(*(head_xy - tail_xy).T, *tail_xy.T, angles="xy", scale_units="xy", scale=1.0, color="#999999",
                  width=0.0025, headwidth=5, headlength=6, zorder=2)  # fmt: skip


def short_id(track_id: str) -> str:
    """Track ids as drawn: PandaSet's uuids cut to their first 6 characters."""
    return track_id if len(track_id) <= 8 else track_id[:6] + "…"


def _box(center: np.ndarray, heading: float, length: float, width: float) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    local = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]]) * [length, width]
    return center + local @ np.array([[c, s], [-s, c]])


def _figure(dpi: int = DEFAULT_DPI):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 7.5), dpi=dpi)
    return fig, ax


def render_frame(
    view: SceneView,
    frame: int,
    out: str | Path,
    options: DrawOptions | None = None,
    overlay: Callable[[object], object] | None = None,
) -> Path:
    """Write one frame as PNG or SVG (by the file's suffix); ``overlay(ax)`` draws more on top (the
    forecasts of ``--forecast``, sgpred.forecast.render_modes)."""
    options = options or DrawOptions()
    out = check_out(out, several=False)
    g = view.graph_of_frame(frame)
    import matplotlib.pyplot as plt

    fig, ax = _figure(options.dpi)
    try:
        extent = _extent(view, [g], options)
        draw_background(ax, view, extent, options.edges)
        fig.tight_layout()  # before the graph: its labels are placed in the final pixels
        draw_graph(ax, view, g, extent, options)
        if overlay is not None:
            overlay(ax)
        with atomic_path(out) as tmp:
            save_figure(fig, tmp, out.suffix.lower()[1:])
    finally:
        plt.close(fig)
    return out


def save_figure(fig, path: Path, fmt: str) -> None:
    """Save ``fig`` so that the same drawing gives the same bytes: no creation date in the metadata
    and fixed SVG element ids (matplotlib salts them with a random uuid by default)."""
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": "sgpred"}):
        fig.savefig(path, format=fmt, metadata={"Date": None} if fmt == "svg" else None)


def _gif_frame(fig):
    """The figure as drawn now, as a 128-colour image for a GIF."""
    from PIL import Image

    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return Image.fromarray(rgba[..., :3].copy()).quantize(colors=128, method=Image.Quantize.FASTOCTREE)


def render_frames(
    view: SceneView,
    first: int,
    last: int,
    out: str | Path,
    fps: float = GIF_FPS,
    progress: ProgressCallback | None = None,
    options: DrawOptions | None = None,
) -> tuple[Path, int]:
    """Frames first..last (those with a graph) as an animated GIF (``out`` ends in .gif) or as PNGs in
    the folder ``out``. One fixed view for all frames. Returns (output, frames written); ``progress``
    hears of each frame drawn (task "render"), then of the GIF being written."""
    options = options or DrawOptions()
    out = Path(out)
    frames = view.shard.frame.numpy()
    graphs = view.graphs_in(first, last)
    extent = _extent(view, graphs, options)
    import matplotlib.pyplot as plt

    gif = out.suffix.lower() == ".gif"
    check_out(out, several=True)
    fig, ax = _figure(options.dpi)
    images = []
    try:
        with atomic_path(out) as tmp:
            if not gif:
                tmp.mkdir(parents=True)
            draw_background(ax, view, extent, options.edges)  # once: lanes do not move
            fig.tight_layout()
            for g in tracked(graphs, progress, "render", len(graphs)):
                artists = draw_graph(ax, view, g, extent, options)
                if gif:
                    images.append(_gif_frame(fig))
                else:
                    fig.savefig(tmp / f"{view.shard.scene}_{int(frames[g]):06d}.png")
                for artist in artists:
                    artist.remove()
            if gif:
                if progress is not None:
                    progress("render", len(graphs), len(graphs), f"writing {out.name}")
                images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                               duration=int(round(1000 / fps)), loop=0)  # fmt: skip
    finally:
        plt.close(fig)
    return out, len(graphs)


def render_scene(
    ws: Workspace,
    scene: str,
    frame: int | None = None,
    *,
    frames: str | tuple[int, int] | None = None,
    graphs: str | Path | None = None,
    tracks: str | Path | None = None,
    map_file: str | Path | None = None,
    out: str | Path | None = None,
    fps: float = GIF_FPS,
    edges: str | Sequence[str] | None = None,
    labels: bool = True,
    around: str | int | None = None,
    radius: float | None = None,
    dpi: int = DEFAULT_DPI,
    progress: ProgressCallback | None = None,
    forecast: str | Path | None = None,
) -> StageResult:
    """The render stage: one frame of ``scene`` as PNG / SVG, or ``frames`` (``"A:B"`` or (A, B),
    inclusive) as a GIF or a PNG folder, into ``out`` (default WORKSPACE/renders/<scene>_<frame>.png or
    <scene>_<A>-<B>.gif). ``graphs`` default WORKSPACE/graphs, ``tracks`` (box sizes, the scene's map)
    the workspace's latest tracks, ``map_file`` a Lanelet2 map that overrides the scene's; ``edges`` the
    relation types to draw ("lon,int", default all), ``labels`` False: no distance labels on the edges;
    ``around`` a track id: a square view of ``radius`` m (default 30) around it; ``dpi`` of a PNG.

    ``forecast``: a forecast run (name or folder) whose predicted modes, with their probabilities, and
    the ground truth of the frame's cases are drawn over it (one frame only; sgpred.forecast.render_modes).

    ``counts["frames"]``: frames drawn; ``info["lanes"]``: where the lanes came from.
    """
    t0 = time.perf_counter()
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    tracks_dir = Path(tracks) if tracks is not None else ws.latest_tracks()
    fps = check_float("fps", fps, positive=True)
    options = DrawOptions.of(edges, labels, around=around, radius=radius, dpi=dpi)
    if frames is None and frame is None:
        raise OptionError("frame", "is needed when no frames range is given")
    span = parse_frames(frames) if frames is not None else None
    if span is None:
        target = Path(out) if out is not None else ws.renders / f"{scene}_{frame}.png"
    else:
        target = Path(out) if out is not None else ws.renders / f"{scene}_{span[0]}-{span[1]}.gif"
    overlay = _forecast_overlay(ws, forecast, graphs_dir, scene, frame, span)
    check_out(target, several=span is not None)  # refuse before the slow loading
    check_writable(target, folder=span is not None and target.suffix.lower() != ".gif")
    view = load_scene_view(
        graphs_dir, scene, tracks_dir=tracks_dir, map_path=map_file, cache_dir=ws.lanes_cache
    )
    if span is None:
        assert frame is not None  # refused above
        path, n = render_frame(view, check_int("frame", frame), target, options, overlay), 1
    else:
        path, n = render_frames(view, *span, target, fps=fps, progress=progress, options=options)
    return StageResult(
        "render", "done", path, {"frames": n}, (), time.perf_counter() - t0, {"lanes": view.lanes_source}
    )


def _forecast_overlay(
    ws: Workspace, forecast: str | Path | None, graphs_dir: Path, scene: str, frame: int | None, span
) -> Callable[[object], object] | None:
    """``render --forecast RUN``'s drawing of the frame's forecasts (None without it); checked first."""
    if forecast is None:
        return None
    if span is not None or frame is None:
        raise OptionError("forecast", "draws the forecasts of one frame: give FRAME, not --frames")

    run = forecast_run(ws.runs, forecast)
    return lambda ax: draw_forecast(ax, run, graphs_dir.parent / "cases", scene, frame)
