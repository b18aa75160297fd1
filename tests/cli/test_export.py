"""`sgpred export`: GraphML to a file or to standard output, a range without a dummy FRAME, one-line errors."""

from __future__ import annotations

import networkx as nx
import pytest

from sgpred.synth.graphs import write_graphs_folder
from tests.graph_shards import shard_from_frames


@pytest.fixture
def graphs_dir(tmp_path):
    frame = {
        "tracks": [0, 1],
        "x": [[1.0], [2.0]],
        "edges": [(0, 1), (0, 1)],
        "edge_attr": [[0, 1, 0, 1.0, 3.0], [0, 0, 1, 0.5, 9.0]],
    }
    shard = shard_from_frames([{**frame, "frame": 1}, {**frame, "frame": 2}], scene="toy")
    return write_graphs_folder(tmp_path / "graphs", [shard])


def test_export_file_stdout_and_range(sgpred_cli, graphs_dir, tmp_path):
    out = tmp_path / "g.graphml"
    code, stdout, err = sgpred_cli(
        "-w", tmp_path / "ws", "export", "toy", "1", "-g", graphs_dir, "--out", out
    )
    assert code == 0, err
    assert str(out.name) in stdout and "2 edges" in stdout
    assert sorted(k for _, _, k in nx.read_graphml(out).edges(keys=True)) == ["int", "lat"]
    code, stdout, err = sgpred_cli("export", "toy", "2", "-g", graphs_dir, "--out", "-")
    assert code == 0, err
    assert stdout.startswith("<?xml") and stdout.rstrip().endswith("</graphml>")
    code, stdout, err = sgpred_cli(
        "-w", tmp_path / "ws", "export", "toy", "--frames", "1:2", "-g", graphs_dir, "--format", "json"
    )
    assert code == 0, err
    assert (tmp_path / "ws" / "exports" / "toy_1-2.json").exists()


def test_export_errors(sgpred_cli, graphs_dir, tmp_path):
    code, _, err = sgpred_cli("export", "toy", "-g", graphs_dir)
    assert code == 2 and err.strip() == "error: export needs a FRAME or --frames A:B"
    code, _, err = sgpred_cli("export", "toy", "5", "-g", graphs_dir, "--out", tmp_path / "g.graphml")
    assert code == 1 and len(err.strip().splitlines()) == 1 and str(graphs_dir) in err
    code, _, err = sgpred_cli("export", "toy", "1", "-g", graphs_dir, "--format", "gexf")
    assert code == 2 and err.strip().startswith("error: --format must be one of graphml, json")
    assert not list(tmp_path.glob("g.*"))
