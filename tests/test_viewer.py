"""sgpred view: the page's data (from the graphs reader, reciprocal pairs once, a run's predictions),
its refusals, and the page itself in a real headless Chromium: screenshots checked against the data
(a node's pixel has its class colour, an int edge's colour comes and goes with its toggle, another
frame moves a participant, the URL hash highlights a track and shows its details)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from sgpred.errors import DataError, OptionError
from sgpred.scene.relation_types import BUILTIN_NAMES, EDGE_VALUES, RelationType
from sgpred.scene.tensors import GraphShard
from sgpred.tracks import AGENT_TYPES

BAR_PX = 44  # the page's top bar (sgpred/viewer/page.py: #bar, 44 px)
WINDOW = (600, 600 + BAR_PX)  # a square map below the bar


def viewer_shard(extra_type: str | None = None) -> GraphShard:
    """Three frames of three cars: A (track "1") at (0, 0), B ("2") moving +2 m a frame from (20, 0),
    C ("7") at (10, 8). Edges: A->B lon, A<->C int both ways (one pair), B->C lat; with ``extra_type``
    (a relation type after the built-in ones) B<->C of that type both ways instead of the lat edge."""
    types = [*BUILTIN_NAMES, *([] if extra_type is None else [extra_type])]
    # (i, j, type, prob, dist) of each frame; the extra type relates B and C both ways
    frame_edges = [(0, 1, "lon", 1.0, 20.0), (0, 2, "int", 1.0, 12.8), (2, 0, "int", 0.9, 11.5)]
    frame_edges += [(1, 2, "lat", 1.0, -3.5)] if extra_type is None else [
        (1, 2, extra_type, 1.0, 8.2), (2, 1, extra_type, 1.0, 8.2)
    ]  # fmt: skip
    pos, edges, attrs, node_ptr, edge_ptr = [], [], [], [0], [0]
    for f in range(3):
        pos += [[0.0, 0.0], [20.0 + 2 * f, 0.0], [10.0, 8.0]]
        edges += [[i, j] for i, j, *_ in frame_edges]
        attrs += [[float(t == name) for name in types] + [p, d] for _, _, t, p, d in frame_edges]
        node_ptr.append(node_ptr[-1] + 3)
        edge_ptr.append(edge_ptr[-1] + len(frame_edges))
    n = node_ptr[-1]
    return GraphShard(
        dataset="toy",
        scene="toy_000",
        node_features=["car", "speed"],
        edge_features=[*types, *EDGE_VALUES],
        track_ids=["1", "2", "7"],
        frame=torch.arange(10, 13),
        timestamp_ms=torch.arange(10, 13) * 100,
        node_ptr=torch.tensor(node_ptr),
        edge_ptr=torch.tensor(edge_ptr),
        x=torch.tensor([[1.0, 10.0]] * n),
        edge_index=torch.tensor(edges, dtype=torch.int64).T.contiguous(),
        edge_attr=torch.tensor(attrs, dtype=torch.float32),
        y=torch.tensor([0.25, -0.5, 1.0] * 3),
        y_mask=torch.ones(n, dtype=torch.bool),
        track=torch.tensor([0, 1, 2] * 3),
        agent_type=torch.full((n,), AGENT_TYPES.index("car")),
        is_ego=torch.zeros(n, dtype=torch.bool),
        pos=torch.tensor(pos, dtype=torch.float32),
        heading=torch.zeros(n),
        speed=torch.full((n,), 10.0),
    )


def write_graphs(d: Path, shard: GraphShard) -> Path:
    """A graphs folder of ``shard`` with one straight lane."""
    from sgpred.lanes.lanelet2_map import assemble

    shard.save(d / "shards" / "toy_000.pt")
    line = np.array([[-10.0, -8.0], [40.0, -8.0]])
    lanes = assemble(
        lane_ids=np.arange(1), lines=[line], succ=[[]], left=np.array([-1]), right=np.array([-1]),
        left_change=np.array([False]), right_change=np.array([False]), conflicting=set(),
        bounds=[line + [0, 1.75], line - [0, 1.75]],
    )  # fmt: skip
    (d / "lanes").mkdir()
    lanes.save(d / "lanes" / "toy_000.npz")
    return d


@pytest.fixture
def graphs_dir(tmp_path) -> Path:
    return write_graphs(tmp_path / "graphs", viewer_shard())


def page_data(path: Path) -> dict:
    """The JSON a page holds."""
    text = path.read_text()
    blob = re.search(r'<script type="application/json" id="sgpred-data">(.*?)</script>', text, re.S)
    assert blob is not None
    return json.loads(blob.group(1).replace("<\\/", "</"))


def test_page_data(graphs_dir, tmp_path):
    """One page, self-contained, with the reader's frames, the lanes in view, a reciprocal int pair
    as one row (both directions' values kept), and a run's predictions on the nodes it predicts."""
    import pandas as pd

    from sgpred.render import load_scene_view
    from sgpred.viewer import page_html, scene_data

    view = load_scene_view(graphs_dir, "toy_000")
    preds = pd.DataFrame(
        {"scene": ["toy_000"] * 2, "frame": [11, 12], "track_id": ["2", "7"], "pred": [0.125, 3.0]}
    )
    data = scene_data(view, None, preds, run="toy-run")
    assert [f["frame"] for f in data["frames"]] == [10, 11, 12]
    f11 = data["frames"][1]
    assert f11["nodes"]["x"] == [0.0, 22.0, 10.0] and f11["nodes"]["label"] == [0.25, -0.5, 1.0]
    assert f11["nodes"]["pred"] == [None, 0.125, None] and data["frames"][2]["nodes"]["pred"][2] == 3.0
    edges = f11["edges"]
    assert sorted(edges["type"]) == ["int", "lat", "lon"]  # four directed edges, the int pair once
    k = edges["type"].index("int")
    assert (edges["i"][k], edges["j"][k], edges["both"][k]) == (0, 2, 1)
    assert (edges["dist"][k], edges["dist_back"][k], edges["prob_back"][k]) == (12.8, 11.5, 0.9)
    assert len(data["lanes"]["bounds"]) == 2 and len(data["lanes"]["centers"]) == 1
    assert data["tracks"]["length"] == [4.5] * 3  # the class default, no track table
    html = page_html(data)
    assert "http" not in html.replace('xmlns="http://www.w3.org/2000/svg"', "").replace(
        'SVGNS = "http://www.w3.org/2000/svg"', ""
    )  # nothing fetched
    assert "<script src" not in html and "<link" not in html


@pytest.fixture
def symmetric_type(monkeypatch):
    """A throw-away symmetric relation type ``near`` registered for this test only."""
    from sgpred.scene import relation_types as registry

    monkeypatch.setattr(registry, "RELATION_TYPES", dict(registry.RELATION_TYPES))
    return registry.register(RelationType("near", "#9467bd", "tests.test_viewer:no_edges", symmetric=True))


def no_edges(rows):  # the throw-away type's finder (the test's shard holds its edges already)
    raise AssertionError("not called")


@pytest.mark.parametrize(
    "name, symmetric", [pytest.param("near", True, id="plug-in"), pytest.param("lat", False, id="lat")]
)
def test_each_type_is_drawn_as_the_registry_says(symmetric_type, tmp_path, name, symmetric):
    """The page's drawing of a relation type (colour, line, symmetric or not) comes from the registry:
    a symmetric type registered here gets int's drawing (straight, no heads on a pair), lat keeps its
    own; the page's script names no relation type."""
    from sgpred.render import load_scene_view
    from sgpred.scene.relation_types import get_type
    from sgpred.viewer import scene_data
    from sgpred.viewer.page import PAGE

    view = load_scene_view(write_graphs(tmp_path / "graphs", viewer_shard("near")), "toy_000")
    data = scene_data(view)
    registered = get_type(name)
    assert registered is not None and registered.symmetric is symmetric
    assert data["style"]["edge_types"] == ["lon", "lat", "int", "near"]
    assert data["style"]["edge_colours"][name] == registered.colour
    assert data["style"]["edge_style"][name] == {
        "width": registered.width, "opacity": registered.opacity, "z": registered.zorder, "symmetric": symmetric
    }  # fmt: skip
    edges = data["frames"][0]["edges"]
    k = edges["type"].index("near")
    assert edges["type"].count("near") == 1 and (edges["i"][k], edges["j"][k], edges["both"][k]) == (1, 2, 1)
    assert not any(f'"{t}"' in PAGE for t in data["style"]["edge_types"])


def test_a_type_the_registry_lacks_is_drawn_plain(tmp_path):
    """A shard built with a plug-in this process does not load: its type is offered and drawn as a
    plain grey directed line (not an error in the page)."""
    from sgpred.render import load_scene_view
    from sgpred.scene.relation_types import NEUTRAL_COLOUR
    from sgpred.viewer import scene_data

    view = load_scene_view(write_graphs(tmp_path / "graphs", viewer_shard("unknown")), "toy_000")
    style = scene_data(view)["style"]
    assert style["edge_types"][-1] == "unknown" and style["edge_colours"]["unknown"] == NEUTRAL_COLOUR
    assert style["edge_style"]["unknown"]["symmetric"] is False


@pytest.mark.browser
def test_a_symmetric_plug_in_pair_has_no_heads_in_chromium(symmetric_type, tmp_path):
    """In the browser, the plug-in symmetric type's reciprocal pair is one edge without arrow heads, as
    int's; the directed lon edge keeps its head."""
    from sgpred.render import load_scene_view
    from sgpred.viewer import scene_data, write_page

    chromium_binary()
    view = load_scene_view(write_graphs(tmp_path / "graphs", viewer_shard("near")), "toy_000")
    page = write_page(scene_data(view), tmp_path / "toy.html")
    dom = chromium(tmp_path, page, "frame=10", screenshot=False)
    lines = {t: re.findall(rf'<g class="edge t-{t}".*?</g>', dom, re.S) for t in ("near", "int", "lon")}
    assert all(len(found) == 1 for found in lines.values()), lines
    assert "marker" not in lines["near"][0] and "marker" not in lines["int"][0]
    assert 'marker-end="url(#head-lon)"' in lines["lon"][0]


def test_view_api_outputs_and_refusals(graphs_dir, tmp_path):
    from sgpred import api

    ws = tmp_path / "ws"
    result = api.view("toy_000", workspace=ws, graphs=graphs_dir, frames="11:12")
    assert result.output == ws / "views" / "toy_000.html" and result.counts == {"scenes": 1, "frames": 2}
    assert [f["frame"] for f in page_data(result.output)["frames"]] == [11, 12]
    for kwargs, key in [
        ({"out": tmp_path / "x.png"}, "out"),
        ({"frames": "3:1"}, "frames"),
        ({"run": "nope"}, "run"),
    ]:
        with pytest.raises(OptionError) as err:
            api.view("toy_000", workspace=ws, graphs=graphs_dir, **kwargs)
        assert err.value.key == key
    with pytest.raises(OptionError):
        api.view(["toy_000", "toy_000"], workspace=ws, graphs=graphs_dir, out=tmp_path / "one.html")
    with pytest.raises(DataError, match="frames 10..12"):
        api.view("toy_000", workspace=ws, graphs=graphs_dir, frames="50:60")
    with pytest.raises(DataError):
        api.view("nope", workspace=ws, graphs=graphs_dir, out=tmp_path / "n.html")
    assert not (tmp_path / "n.html").exists() and not list(tmp_path.glob("x.*"))


def test_view_cli(graphs_dir, tmp_path, sgpred_cli):
    out = tmp_path / "pages"
    code, stdout, err = sgpred_cli(
        "-w", tmp_path / "ws", "view", "toy_000", "--graphs", graphs_dir, "--out", out
    )
    assert code == 0, err
    assert (out / "toy_000.html").stat().st_size > 5_000 and "toy_000.html" in stdout
    code, _, err = sgpred_cli(
        "-w", tmp_path / "ws", "view", "toy_000", "--graphs", graphs_dir, "--run", "nope"
    )
    assert code == 2 and "--run 'nope' is no training run" in err and "Traceback" not in err


# --- in a real browser ---


def chromium_binary() -> str:
    """The Chromium of the system packages; skips the test, naming what is missing, without one."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip(
        "Chromium is not installed (no chromium or chromium-browser on PATH): `apt-get install chromium`,"
        " or run `make test` as root, which installs it"
    )


def chromium(tmp_path: Path, page: Path, hash_: str, *, screenshot: bool = True) -> Path | str:
    """Open ``page#hash_`` in headless Chromium: the screenshot's path (WINDOW pixels), or with
    ``screenshot=False`` the DOM after the page's script ran."""
    shot = tmp_path / f"shot_{abs(hash(hash_))}.png"
    what = [f"--screenshot={shot}"] if screenshot else ["--dump-dom"]
    cmd = [chromium_binary(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--force-device-scale-factor=1", f"--user-data-dir={tmp_path / 'chromium-profile'}",
           f"--window-size={WINDOW[0]},{WINDOW[1]}", *what, f"{page.as_uri()}#{hash_}"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    if screenshot:
        assert shot.exists(), done.stderr[-2000:]
        return shot
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def projector(data: dict):
    """(x, y) in m -> the pixel the page draws it at (sgpred.viewer.page's layout)."""
    x0, x1, y0, y1 = data["extent"]
    w, h = WINDOW[0], WINDOW[1] - BAR_PX
    s = min(w / (x1 - x0), h / (y1 - y0))
    ox, oy = (w - s * (x1 - x0)) / 2, (h - s * (y1 - y0)) / 2
    return lambda x, y: (ox + (x - x0) * s, BAR_PX + oy + (y1 - y) * s)


def _hex(colour: str) -> np.ndarray:
    return np.array([int(colour[k : k + 2], 16) for k in (1, 3, 5)], dtype=float)


def pixel_is(image: np.ndarray, at: tuple[float, float], colour: str, tol: float = 8.0) -> bool:
    x, y = (int(round(v)) for v in at)
    return bool(np.abs(image[y, x, :3].astype(float) - _hex(colour)).max() <= tol)


def reddish_near(image: np.ndarray, at: tuple[float, float], radius: int = 4) -> int:
    """Pixels around ``at`` in the hue of the int colour (red well above green and blue)."""
    x, y = (int(round(v)) for v in at)
    patch = image[y - radius : y + radius + 1, x - radius : x + radius + 1, :3].astype(int)
    return int(((patch[..., 0] - patch[..., 1] > 40) & (patch[..., 0] - patch[..., 2] > 40)).sum())


@pytest.mark.browser
def test_page_in_chromium(graphs_dir, tmp_path):
    """Screenshots of the page against its data: car B's centre has the car colour; the int pair
    A<->C shows red at its midpoint, and none with #hide=int; frame 12 moves B by 4 m; node=2
    rings B and shows its label and the run's prediction; the DOM has one int edge for the pair."""
    import pandas as pd
    from PIL import Image

    from sgpred.render import CLASS_COLOURS, load_scene_view
    from sgpred.viewer import scene_data, write_page

    chromium_binary()
    view = load_scene_view(graphs_dir, "toy_000")
    preds = pd.DataFrame({"frame": [10], "track_id": ["2"], "pred": [0.375]})
    data = scene_data(view, None, preds, run="toy-run")
    page = write_page(data, tmp_path / "toy.html")
    px = projector(data)
    car = CLASS_COLOURS["car"]

    shown = np.asarray(Image.open(chromium(tmp_path, page, "frame=10")).convert("RGB"))
    assert shown.shape[:2] == (WINDOW[1], WINDOW[0])
    assert (
        pixel_is(shown, px(20, 0), car) and pixel_is(shown, px(0, 0), car) and pixel_is(shown, px(10, 8), car)
    )
    assert not pixel_is(shown, px(26, 0), car)  # where B will be at frame 13, empty now
    assert reddish_near(shown, px(5, 4)) > 0  # the int pair's midpoint
    assert reddish_near(shown, px(5, -4)) == 0  # nowhere near an edge

    hidden = np.asarray(Image.open(chromium(tmp_path, page, "frame=10&hide=int")).convert("RGB"))
    assert reddish_near(hidden, px(5, 4)) == 0 and pixel_is(hidden, px(20, 0), car)

    later = np.asarray(Image.open(chromium(tmp_path, page, "frame=12&node=2")).convert("RGB"))
    assert pixel_is(later, px(24, 0), car) and not pixel_is(later, px(20 - 2.6, 0), car)
    ring = px(24, 0)[0] + 4.5 * 600 / (data["extent"][1] - data["extent"][0]) / 2 + 6
    assert any(pixel_is(later, (ring + dx, px(24, 0)[1]), "#ffc400", 40) for dx in (-1, 0, 1))

    dom = chromium(tmp_path, page, "frame=10&node=2", screenshot=False)
    assert 'data-ready="1"' in dom and 'data-frame="10"' in dom
    assert dom.count('class="edge t-int"') == 1 and dom.count('class="edge t-lon"') == 1
    assert 'data-both="1"' in dom
    tip = re.search(r'<div id="tip"[^>]*>(.*?)</div>', dom, re.S)
    assert tip is not None and "track 2" in tip.group(1)
    assert "label <b>-0.500</b>" in tip.group(1) and "prediction <b>0.375</b>" in tip.group(1)
    dom = chromium(tmp_path, page, "frame=11&hide=int,lat", screenshot=False)
    assert 'class="edge t-int"' not in dom and 'class="edge t-lat"' not in dom and 'data-frame="11"' in dom


def test_view_with_a_run_shows_its_predictions(tmp_path):
    """--run: the page's nodes carry the run's predictions (as predict_run gives them) where it
    predicts, null elsewhere; the run is found by name under WORKSPACE/runs."""
    import pandas as pd

    from sgpred import api
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import build_config
    from sgpred.training.loop import train
    from sgpred.training.predict import predict_run

    ws = tmp_path / "ws"
    graphs = make_graphs_folder(ws / "graphs", scenes=4, frames=20, seed=3)
    run = train(build_config(epochs=1, batch_size=16, seed=7, device="cpu", name="tiny"), graphs, ws / "runs")
    scene = str(pd.read_parquet(graphs / "index.parquet")["scene"].iloc[0])
    result = api.view(scene, workspace=ws, run="tiny")
    assert result.info["run"] == "tiny"
    data = page_data(result.output)
    want = predict_run(run.run_dir, graphs, split="all", scenes=[scene])
    got = {
        (f["frame"], data["tracks"]["id"][t]): p
        for f in data["frames"]
        for t, p in zip(f["nodes"]["track"], f["nodes"]["pred"], strict=True)
        if p is not None
    }
    assert len(got) == len(want) > 0
    for row in want.itertuples():
        assert got[(int(row.frame), str(row.track_id))] == pytest.approx(row.pred, abs=1e-3)
