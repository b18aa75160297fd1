"""`sgpred render`: a range without a dummy FRAME, --edges and --no-labels, one-line errors naming the path."""

from __future__ import annotations

import pytest

from sgpred.synth.graphs import write_graphs_folder
from tests.graph_shards import shard_from_frames


@pytest.fixture
def graphs_dir(tmp_path):
    frame = {"tracks": [0, 1], "x": [[1.0], [2.0]], "edges": [(0, 1)], "edge_attr": [[1, 0, 0, 1.0, 3.0]]}
    shard = shard_from_frames([{**frame, "frame": 1}, {**frame, "frame": 2}], scene="toy")
    shard.pos[1::2, 0] = 3.0
    return write_graphs_folder(tmp_path / "graphs", [shard])


def test_frames_without_frame_and_options(sgpred_cli, graphs_dir, tmp_path):
    ws = tmp_path / "ws"
    code, stdout, err = sgpred_cli(
        "-w", ws, "render", "toy", "--frames", "1:2", "-g", graphs_dir, "--no-labels"
    )
    assert code == 0, err
    assert "2 frames" in stdout and (ws / "renders" / "toy_1-2.gif").stat().st_size > 0
    code, _, err = sgpred_cli("-w", ws, "render", "toy", "2", "-g", graphs_dir, "--edges", "lon,int")
    assert code == 0, err
    assert (ws / "renders" / "toy_2.png").stat().st_size > 0


def test_one_line_errors(sgpred_cli, graphs_dir, tmp_path):
    (tmp_path / "afile").write_text("")
    cases = [
        (["toy"], 2, "error: render needs a FRAME or --frames A:B"),
        (["toy", "1", "--edges", "lon,fast"], 2, "error: --edges unknown relation type 'fast'"),
        (["toy", "9"], 1, f"error: {graphs_dir} [frame 9]: scene 'toy' has no graph for frame 9"),
        (["toy", "1", "--out", tmp_path / "afile" / "x.png"], 1, f"error: {tmp_path / 'afile' / 'x.png'}: "),
    ]
    for args, want_code, start in cases:
        code, _, err = sgpred_cli("-w", tmp_path / "ws", "render", *args, "-g", graphs_dir)
        assert code == want_code and err.startswith(start) and len(err.strip().splitlines()) == 1, (args, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "graphs"]
