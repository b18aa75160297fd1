"""sgpred render: files are produced, non-empty, in the asked format; bad frames and suffixes are refused."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from sgpred.errors import DataError, UsageError
from sgpred.lanes.lanelet2_map import assemble
from sgpred.render import load_scene_view, parse_frames, render_frame, render_frames
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import GraphShard
from sgpred.tracks import AGENT_TYPES


def make_shard(scene: str = "toy_000", n_frames: int = 3) -> GraphShard:
    """Three cars per frame on two parallel lanes, moving +x at 10 m/s; edges lon, lat, lat, int."""
    pos, edges, attrs, node_ptr, edge_ptr = [], [], [], [0], [0]
    for f in range(n_frames):
        dx = f * 1.0
        pos += [[dx, 0.0], [15 + dx, 0.0], [8 + dx, 3.5]]
        edges += [[0, 1], [0, 2], [2, 0], [2, 1]]
        attrs += [[1, 0, 0, 1.0, 15.0], [0, 1, 0, 0.8, 8.0], [0, 1, 0, 0.8, -8.0], [0, 0, 1, 0.5, 12.3]]
        node_ptr.append(node_ptr[-1] + 3)
        edge_ptr.append(edge_ptr[-1] + 4)
    n = node_ptr[-1]
    car = AGENT_TYPES.index("car")
    return GraphShard(
        dataset="toy",
        scene=scene,
        node_features=["car", "speed"],
        edge_features=list(BUILTIN_FEATURES),
        track_ids=["1", "2", "7"],
        frame=torch.arange(10, 10 + n_frames),
        timestamp_ms=torch.arange(10, 10 + n_frames) * 100,
        node_ptr=torch.tensor(node_ptr),
        edge_ptr=torch.tensor(edge_ptr),
        x=torch.zeros(n, 2),
        edge_index=torch.tensor(edges, dtype=torch.int64).T.contiguous(),
        edge_attr=torch.tensor(attrs, dtype=torch.float32),
        y=torch.zeros(n),
        y_mask=torch.ones(n, dtype=torch.bool),
        track=torch.tensor([0, 1, 2] * n_frames),
        agent_type=torch.full((n,), car),
        is_ego=torch.tensor([True, False, False] * n_frames),
        pos=torch.tensor(pos, dtype=torch.float32),
        heading=torch.zeros(n),
        speed=torch.full((n,), 10.0),
    )


def toy_lanes():
    lines = [np.array([[-20.0, 0.0], [60.0, 0.0]]), np.array([[-20.0, 3.5], [60.0, 3.5]])]
    bounds = []
    for ln in lines:
        bounds += [ln + [0, 1.75], ln - [0, 1.75]]
    return assemble(
        lane_ids=np.arange(2), lines=lines, succ=[[], []], left=np.array([1, -1]), right=np.array([-1, 0]),
        left_change=np.array([True, False]), right_change=np.array([False, True]), conflicting=set(),
        bounds=bounds,
    )  # fmt: skip


@pytest.fixture
def graphs_dir(tmp_path) -> Path:
    d = tmp_path / "graphs"
    (d / "shards").mkdir(parents=True)
    (d / "lanes").mkdir()
    make_shard().save(d / "shards" / "toy_000.pt")
    toy_lanes().save(d / "lanes" / "toy_000.npz")
    return d


def drawn_texts(svg: Path) -> set[str]:
    """The texts drawn in an SVG written by matplotlib, which puts each one in a comment before its
    glyphs; coordinates and metadata (e.g. a time stamp) are left out."""
    return {t.strip() for t in re.findall(r"<!-- (.*?) -->", svg.read_text())}


def test_png_and_svg(graphs_dir, tmp_path):
    view = load_scene_view(graphs_dir, "toy_000")
    assert view.lanes is not None and view.lanes.num_lanes == 2
    png = render_frame(view, 11, tmp_path / "f.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    svg = render_frame(view, 11, tmp_path / "f.svg")
    assert "<svg" in svg.read_text()
    assert {"15.0", "12.3 (0.50)"} <= drawn_texts(svg)  # edge labels: distance, probability
    again = render_frame(view, 11, tmp_path / "again.svg")
    assert again.read_bytes() == svg.read_bytes()  # no time stamp, no random element ids


def test_gif_and_png_folder(graphs_dir, tmp_path):
    view = load_scene_view(graphs_dir, "toy_000")
    gif, n = render_frames(view, 10, 12, tmp_path / "a.gif")
    assert n == 3 and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 3
    folder, n = render_frames(view, 11, 99, tmp_path / "pngs")
    assert n == 2 and sorted(p.name for p in folder.iterdir()) == ["toy_000_000011.png", "toy_000_000012.png"]


def test_bad_requests(graphs_dir, tmp_path):
    view = load_scene_view(graphs_dir, "toy_000")
    with pytest.raises(DataError, match="frames 10..12"):
        render_frame(view, 99, tmp_path / "x.png")
    with pytest.raises(UsageError):
        render_frame(view, 10, tmp_path / "x.jpg")
    with pytest.raises(UsageError):
        parse_frames("5-9")
    with pytest.raises(DataError, match="build-graphs"):
        load_scene_view(graphs_dir, "nope")
    assert not list(tmp_path.glob("x.*"))


def test_cli(graphs_dir, tmp_path):
    from typer.testing import CliRunner

    from sgpred.cli import app

    runner = CliRunner()
    out = tmp_path / "cli.png"
    res = runner.invoke(
        app,
        [
            "-w",
            str(tmp_path / "ws"),
            "render",
            "toy_000",
            "12",
            "--graphs",
            str(graphs_dir),
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 0
    res = runner.invoke(
        app,
        [
            "-w",
            str(tmp_path / "ws"),
            "render",
            "toy_000",
            "0",
            "--graphs",
            str(graphs_dir),
            "--frames",
            "10:11",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "ws" / "renders" / "toy_000_10-11.gif").stat().st_size > 0


def test_api_render(graphs_dir, tmp_path):
    from sgpred import api
    from sgpred.errors import OptionError

    ws = tmp_path / "ws"
    one = api.render("toy_000", 11, workspace=ws, graphs=graphs_dir)
    assert one.status == "done" and one.output == ws / "renders" / "toy_000_11.png"
    assert one.output.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and one.counts == {"frames": 1}
    assert one.info["lanes"].endswith("toy_000.npz")
    svg = api.render("toy_000", 12, workspace=ws, graphs=graphs_dir, out=tmp_path / "f.svg")
    assert "<svg" in svg.output.read_text()
    seen = []
    gif = api.render(
        "toy_000",
        workspace=ws,
        graphs=graphs_dir,
        frames=(10, 12),
        progress=lambda task, done, total, status="": seen.append((task, done, total)),
    )
    assert gif.output == ws / "renders" / "toy_000_10-12.gif" and gif.counts == {"frames": 3}
    assert seen[-1] == ("render", 3, 3)
    for kwargs, key in [
        ({"fps": 0}, "fps"),
        ({"out": tmp_path / "x.jpg"}, "out"),
        ({"frames": "3:1"}, "frames"),
    ]:
        with pytest.raises(OptionError) as err:
            api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, **kwargs)
        assert err.value.key == key
    with pytest.raises(OptionError):
        api.render("toy_000", workspace=ws, graphs=graphs_dir)  # neither a frame nor a range


@pytest.mark.realdata
def test_real_map_frame(interaction_root, tmp_path):
    """A frame of a real recording over its map, with lon edges between vehicles on one lane."""
    import pandas as pd

    from sgpred.lanes.lanelet2_map import load_lanelet2_map
    from sgpred.scene.matching import match_frame

    lanes = load_lanelet2_map(interaction_root / "maps" / "DR_USA_Roundabout_FT.osm")
    df = pd.read_csv(
        interaction_root / "recorded_trackfiles" / "DR_USA_Roundabout_FT" / "vehicle_tracks_000.csv"
    )
    fr = df[df.frame_id == 300].reset_index(drop=True)
    m = match_frame(lanes, fr[["x", "y"]].to_numpy(), fr["psi_rad"].to_numpy())
    best = m.best(len(fr))
    edges, attrs = [], []
    for lane in set(best[best >= 0].tolist()):  # same-lane followers hear their leader
        on = np.flatnonzero(best == lane)
        s = np.array([m.s[(m.agent == i) & (m.lane == lane)][0] for i in on])
        order = on[np.argsort(s)]
        for a, b in zip(order[:-1], order[1:], strict=True):
            edges.append([a, b])
            sa, sb = (m.s[(m.agent == k) & (m.lane == lane)][0] for k in (a, b))
            attrs.append([1, 0, 0, 1.0, sb - sa])
    n = len(fr)
    shard = make_shard()
    shard.scene, shard.track_ids = "ft_300", [str(t) for t in fr.track_id]
    shard.frame, shard.timestamp_ms = torch.tensor([300]), torch.tensor([30000])
    shard.node_ptr, shard.edge_ptr = torch.tensor([0, n]), torch.tensor([0, len(edges)])
    shard.x, shard.y, shard.y_mask = torch.zeros(n, 2), torch.zeros(n), torch.ones(n, dtype=torch.bool)
    shard.edge_index = torch.tensor(edges, dtype=torch.int64).reshape(-1, 2).T.contiguous()
    shard.edge_attr = torch.tensor(attrs, dtype=torch.float32).reshape(-1, 5)
    shard.track, shard.agent_type = torch.arange(n), torch.full((n,), AGENT_TYPES.index("car"))
    shard.is_ego, shard.speed = torch.zeros(n, dtype=torch.bool), torch.zeros(n)
    shard.pos = torch.tensor(fr[["x", "y"]].to_numpy(), dtype=torch.float32)
    shard.heading = torch.tensor(fr["psi_rad"].to_numpy(), dtype=torch.float32)
    d = tmp_path / "graphs"
    shard.save(d / "shards" / "ft_300.pt")
    view = load_scene_view(d, "ft_300", lanes=lanes)
    out = render_frame(view, 300, Path(os.environ.get("SGPRED_RENDER_OUT", tmp_path)) / "ft.png")
    assert out.stat().st_size > 20_000


def test_missing_frame_names_the_graphs_folder(graphs_dir, tmp_path):
    from sgpred import api

    for kwargs in ({"frame": 99}, {"frames": "50:60"}):
        with pytest.raises(DataError) as err:
            api.render("toy_000", workspace=tmp_path / "ws", graphs=graphs_dir, **kwargs)
        assert err.value.path == str(graphs_dir) and "frames 10..12" in str(err.value)
        assert str(err.value).startswith(f"{graphs_dir} [frame") and "\n" not in str(err.value)


def dense_shard(n: int = 14) -> GraphShard:
    """One frame: n cars in a tight cluster, every ordered pair related by lon and by int."""
    shard = make_shard(n_frames=1)
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 25, size=(n, 2))
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    edges = [p for p in pairs for _ in range(2)]
    attrs = [[1, 0, 0, 0.6, 10.0 + k] if k % 2 == 0 else [0, 0, 1, 0.4, 20.0 + k] for k in range(len(edges))]
    shard.track_ids = [str(k) for k in range(n)]
    shard.node_ptr, shard.edge_ptr = torch.tensor([0, n]), torch.tensor([0, len(edges)])
    shard.x, shard.y, shard.y_mask = torch.zeros(n, 2), torch.zeros(n), torch.ones(n, dtype=torch.bool)
    shard.edge_index = torch.tensor(edges).T.contiguous()
    shard.edge_attr = torch.tensor(attrs, dtype=torch.float32)
    shard.track, shard.agent_type = torch.arange(n), torch.full((n,), AGENT_TYPES.index("car"))
    shard.is_ego, shard.speed = torch.zeros(n, dtype=torch.bool), torch.zeros(n)
    shard.pos, shard.heading = torch.tensor(pos, dtype=torch.float32), torch.zeros(n)
    return shard


def _drawn_texts(options=None):
    """Draw the dense frame; (visible edge-label boxes in pixels, all texts, artists)."""
    from sgpred.render import DrawOptions, SceneView, _extent, _figure, draw_background, draw_graph

    view = SceneView(shard=dense_shard())
    fig, ax = _figure()
    extent = _extent(view, [0])
    draw_background(ax, view, extent)
    fig.tight_layout()
    artists = draw_graph(ax, view, 0, extent, options or DrawOptions())
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [a for a in artists if hasattr(a, "get_text") and a.get_visible()]
    boxes = [t.get_bbox_patch().get_window_extent(renderer) for t in texts if t.get_bbox_patch() is not None]
    return boxes, texts, fig


def test_dense_frame_labels_do_not_overlap():
    import matplotlib.pyplot as plt

    boxes, texts, fig = _drawn_texts()
    plt.close(fig)
    assert len(boxes) > 20  # track ids and many edge labels, each on a box
    for a in range(len(boxes)):
        for b in range(a):
            assert not boxes[a].overlaps(boxes[b]), (texts[a].get_text(), texts[b].get_text())
    note = [t.get_text() for t in texts if "left out" in t.get_text()]
    # one label per pair and type: every ordered pair is related both ways, by lon and by int
    assert note and note[0].endswith(f"of {14 * 13} edge labels left out where they would overlap")


def test_edges_and_no_labels(graphs_dir, tmp_path):
    from sgpred import api
    from sgpred.errors import OptionError
    from sgpred.render import DrawOptions

    ws = tmp_path / "ws"
    lon = api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, edges="lon", out=tmp_path / "lon.svg")
    text = drawn_texts(lon.output)
    assert "15.0" in text and "12.3 (0.50)" not in text and "8.0 (0.80)" not in text
    both = api.render(
        "toy_000", 11, workspace=ws, graphs=graphs_dir, edges=["int", "lat"], out=tmp_path / "li.svg"
    )
    text = drawn_texts(both.output)
    assert "12.3 (0.50)" in text and "8.0 (0.80)" in text and "15.0" not in text
    bare = api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, labels=False, out=tmp_path / "bare.svg")
    text = drawn_texts(bare.output)
    assert not any("12.3" in t or "15.0" in t for t in text) and "ego 1" in text  # track ids stay
    for edges in ("lon,foo", "", ("lon", 3), 7):
        with pytest.raises(OptionError) as err:
            api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, edges=edges)
        assert err.value.key == "edges"
    with pytest.raises(OptionError) as err:
        api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, labels="no")
    assert err.value.key == "labels"
    _, texts, fig = _drawn_texts(DrawOptions(edges=("lat",)))
    assert [t.get_text() for t in texts] == [str(k) for k in range(14)]  # the toy has no lat edge
    assert not list(tmp_path.glob("*.png"))


def test_gif_labels_have_boxes_and_progress(graphs_dir, tmp_path, monkeypatch):
    import sgpred.render as render

    boxed = []
    gif_frame = render._gif_frame

    def spy(fig):
        edge_texts = [t for t in fig.axes[0].texts if t.get_text()[:1].isdigit() and "(" in t.get_text()]
        boxed.append(bool(edge_texts) and all(t.get_bbox_patch() is not None for t in edge_texts))
        return gif_frame(fig)

    monkeypatch.setattr(render, "_gif_frame", spy)
    seen = []
    view = load_scene_view(graphs_dir, "toy_000")
    render.render_frames(view, 10, 12, tmp_path / "a.gif", progress=lambda *event: seen.append(event))
    assert boxed == [True, True, True]
    assert [e[1] for e in seen[:4]] == [0, 1, 2, 3] and seen[-1] == ("render", 3, 3, "writing a.gif")


def test_odd_output_paths(graphs_dir, tmp_path):
    from sgpred import api

    (tmp_path / "afile").write_text("")
    (tmp_path / "adir.png").mkdir()
    for out, frames in ((tmp_path / "afile" / "x.png", None), (tmp_path / "adir.png", None),
                        (tmp_path / "afile", "10:11"), (tmp_path / "afile" / "a.gif", "10:11")):  # fmt: skip
        with pytest.raises(DataError) as err:
            api.render("toy_000", 11, workspace=tmp_path / "ws", graphs=graphs_dir, out=out, frames=frames)
        assert err.value.path == str(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.png", "afile", "graphs"]


def _arrows(artists):
    from matplotlib.patches import FancyArrowPatch

    return [a for a in artists if isinstance(a, FancyArrowPatch)]


def _draw(view, g, options=None):
    """Draw graph g of ``view`` as render_frame does; (figure, axes, artists)."""
    from sgpred.render import DrawOptions, _extent, _figure, draw_background, draw_graph

    options = options or DrawOptions()
    fig, ax = _figure(options.dpi)
    extent = _extent(view, [g], options)
    draw_background(ax, view, extent, options.edges)
    fig.tight_layout()
    return fig, ax, draw_graph(ax, view, g, extent, options)


def test_reciprocal_edges_are_drawn_once(graphs_dir):
    """The toy's lat pair 0<->2 is one arrow with two heads, its label once; the dense frame (every
    ordered pair by lon and int) has one arrow per pair and type, int ones without heads."""
    import matplotlib.pyplot as plt

    from sgpred.render import EdgeTable, SceneView

    view = load_scene_view(graphs_dir, "toy_000")
    fig, ax, artists = _draw(view, 1)
    arrows = _arrows(artists)
    styles = sorted(type(a.get_arrowstyle()).__name__ for a in arrows)
    assert styles == ["CurveFilledAB", "CurveFilledB", "CurveFilledB"]  # lat both ways, lon, int
    assert sum(t.get_text() == "8.0 (0.80)" for t in ax.texts) == 1
    assert "4 edges" in ax.get_title() and "lat 2" in ax.get_title()  # counts stay directed
    plt.close(fig)
    dense = SceneView(shard=dense_shard())
    table = EdgeTable.of(dense.shard, 0)
    assert len(table) == 14 * 13 and table.both.all() and table.directed == 14 * 13 * 2
    fig, _, artists = _draw(dense, 0)
    arrows = _arrows(artists)
    assert len(arrows) == 14 * 13
    assert {type(a.get_arrowstyle()).__name__ for a in arrows if a.get_zorder() < 5} == {"Curve"}  # int
    plt.close(fig)


def test_dense_frame_int_drawn_under_lon_and_lat():
    """Int, which outnumbers lon and lat in a dense frame, is thinner, lighter and under them, and
    its labels are placed only after every lon / lat label."""
    import matplotlib.pyplot as plt

    from sgpred.render import EdgeTable, SceneView
    from sgpred.scene.relation_types import BUILTIN_NAMES, colour

    view = SceneView(shard=dense_shard())
    fig, _, artists = _draw(view, 0)
    arrows = _arrows(artists)
    red = [a for a in arrows if a.get_edgecolor()[:3] == _rgb(colour("int"))]
    blue = [a for a in arrows if a.get_edgecolor()[:3] == _rgb(colour("lon"))]
    assert len(red) == len(blue) == 14 * 13 // 2  # a row per unordered pair
    assert max(a.get_linewidth() for a in red) < min(a.get_linewidth() for a in blue)
    assert max(a.get_zorder() for a in red) < min(a.get_zorder() for a in blue)
    assert max(a.get_alpha() for a in red) < min(a.get_alpha() for a in blue)
    plt.close(fig)
    table = EdgeTable.of(view.shard, 0)
    kinds = [BUILTIN_NAMES[int(k)] for k in table.kind[table.order()]]
    assert kinds == ["lon"] * 91 + ["int"] * 91


def _rgb(hex_colour: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(hex_colour)


def test_focal_and_labelled_nodes_are_marked(tmp_path):
    """The focal track is outlined in magenta and captioned "focal"; a node without a label is pale
    and dashed; the legend names both."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from sgpred.render import ROLE_OUTLINE, UNLABELLED_ALPHA, SceneView
    from sgpred.scene.tensors import TARGET_ROLES

    shard = make_shard(n_frames=1)
    shard.target_role = torch.tensor([0, TARGET_ROLES.index("focal"), 0], dtype=torch.int8)
    shard.y_mask = torch.tensor([True, True, False])
    fig, ax, artists = _draw(SceneView(shard=shard), 0)
    boxes = [a for a in artists if isinstance(a, Polygon)]
    assert boxes[1].get_edgecolor()[:3] == _rgb(ROLE_OUTLINE["focal"][0])
    assert boxes[0].get_edgecolor()[:3] == (0, 0, 0)  # the ego
    assert boxes[2].get_facecolor()[3] == pytest.approx(UNLABELLED_ALPHA) and boxes[0].get_facecolor()[3] == 1
    assert boxes[2].get_linestyle() != "solid" and boxes[1].get_linestyle() == "solid"
    captions = [t.get_text() for t in ax.texts]
    assert "focal 2" in captions and "ego 1" in captions and "7" in captions
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["lon", "lat", "int", "focal", "no label"]
    plt.close(fig)


def test_around_radius_and_dpi(graphs_dir, tmp_path):
    """--around zooms to a square of --radius m around the track; --dpi sets the PNG's pixels; an
    unknown track, a radius without a track and an odd dpi are refused by option."""
    from PIL import Image

    from sgpred import api
    from sgpred.errors import OptionError
    from sgpred.render import DrawOptions, _extent

    view = load_scene_view(graphs_dir, "toy_000")
    x0, x1, y0, y1 = _extent(view, [1], DrawOptions.of(around="7", radius=10))
    assert (x0, x1, y0, y1) == pytest.approx((9 - 10, 9 + 10, 3.5 - 10, 3.5 + 10))  # car 7 at (9, 3.5)
    assert _extent(view, [0, 1, 2], DrawOptions.of(around=7))[:2] == pytest.approx((9 - 30, 9 + 30))
    ws = tmp_path / "ws"
    small = api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, dpi=40, out=tmp_path / "s.png")
    big = api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, dpi=80, around="1", radius=5,
                     out=tmp_path / "b.png")  # fmt: skip
    with Image.open(small.output) as a, Image.open(big.output) as b:
        assert a.size == (300, 300) and b.size == (600, 600)
    for kwargs, key in [
        ({"around": "99"}, "around"),
        ({"radius": 5.0}, "radius"),
        ({"around": "1", "radius": -1.0}, "radius"),
        ({"dpi": 5}, "dpi"),
    ]:
        with pytest.raises(OptionError, match="tracks: 1, 2, 7" if key == "around" else None) as err:
            api.render("toy_000", 11, workspace=ws, graphs=graphs_dir, **kwargs)
        assert err.value.key == key


def test_cli_around_and_dpi(graphs_dir, tmp_path, sgpred_cli):
    out = tmp_path / "z.png"
    code, _, err = sgpred_cli("-w", tmp_path / "ws", "render", "toy_000", "10", "--graphs", graphs_dir,
                              "--around", "2", "--radius", "8", "--dpi", "50", "--out", out)  # fmt: skip
    assert code == 0, err
    from PIL import Image

    with Image.open(out) as im:
        assert im.size == (375, 375)
    code, _, err = sgpred_cli("-w", tmp_path / "ws", "render", "toy_000", "10", "--graphs", graphs_dir,
                              "--around", "nope")  # fmt: skip
    assert code == 2 and "--around track 'nope' is not in frame 10" in err and "Traceback" not in err


def test_a_zoomed_view_counts_only_the_labels_in_view():
    """Around one car of the dense frame, edges whose arcs lie out of view are neither labelled nor
    counted as left out, and every label drawn lies inside the axes."""
    import matplotlib.pyplot as plt

    from sgpred.render import DrawOptions, SceneView

    fig, ax, artists = _draw(SceneView(shard=dense_shard()), 0, DrawOptions.of(around="0", radius=4))
    fig.canvas.draw()
    notes = [t.get_text() for t in ax.texts if "left out" in t.get_text()]
    considered = int(notes[0].split(" of ")[1].split()[0]) if notes else 0
    assert 0 < considered < 14 * 13
    from matplotlib.text import Annotation

    frame = ax.get_window_extent()
    for text in ax.texts:  # the edge labels (track ids, annotations, are not drawn out of view)
        if isinstance(text, Annotation) or "left out" in text.get_text():
            continue
        if text.get_visible():
            box = text.get_bbox_patch().get_window_extent()
            assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
    plt.close(fig)
