"""``eval --report ablation``: per model family one table, the reference and a row per ablated variant
(relations, edge data, the graphs' build parameters), labelled by what differs, with seeds and intervals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sgpred.scene.build import BuildParams
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import FORMAT_VERSION
from sgpred.synth.graphs import NODE_FEATURES, make_shard, write_graphs_folder
from sgpred.training.config import build_config
from sgpred.training.loop import train
from tests.graph_shards import with_int_edges

SPLITS = {**{f"scene{k:02d}": "train" for k in range(6)}, "scene06": "val", "scene07": "val"}
SPLITS |= {f"scene{k:02d}": "test" for k in (8, 9, 10)}


def _graphs(root: Path, **params) -> Path:
    """Eleven scenes with an official split, their manifest as build-graphs writes it with these build
    parameters (its stage parameters too, so that the fingerprint differs as a real build's would)."""
    shards = [with_int_edges(make_shard(f"scene{k:02d}", 30, seed=50 + k, lat_edges=0.8)) for k in range(11)]
    build = BuildParams(**params).to_dict()
    info = {"format_version": FORMAT_VERSION, "node_features": list(NODE_FEATURES)}
    info |= {"edge_features": list(BUILTIN_FEATURES), "params": build}
    write_graphs_folder(root, shards, splits=SPLITS, info=info)
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["params"], manifest["fingerprint"] = build, f"{manifest['fingerprint']}-{len(params)}"
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


RUNS = [  # (graphs, options)
    ("default", {"seed": 0}),
    ("default", {"seed": 1}),
    ("default", {"relations": "lat,int"}),
    ("default", {"relations": "lon"}),
    ("default", {"relations": "none"}),
    ("default", {"edge_data": False}),
    ("k1", {}),
    ("default", {"model": "recurrent", "seq": 3}),
    ("default", {"model": "recurrent", "seq": 3, "relations": "none"}),
]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("ablation")
    graphs = {"default": _graphs(ws / "graphs"), "k1": _graphs(ws / "graphs-k1", k_nearest=1)}
    for which, options in RUNS:
        cfg = build_config(epochs=2, batch_size=16, device="cpu", threads=1, **{"seed": 0, **options})
        name = cfg.default_name() + ("-k1" if which == "k1" else "") + f"-seed{cfg.seed}"
        train(build_config(base=cfg, name=name), graphs[which], ws / "runs")
    return ws


@pytest.fixture(scope="module")
def report(workspace) -> dict:
    from sgpred import api

    result = api.evaluate(workspace=workspace, report="ablation-json", bootstrap=200, device="cpu")
    assert result.info["report_path"] == workspace / "reports" / "ablation.json"
    return json.loads((workspace / "reports" / "ablation.json").read_text())


def test_one_table_per_model_with_labelled_variants(report):
    tables = {f["model"]: f for f in report["families"]}
    assert set(tables) == {"Single Step", "Recurrent3"}
    single = [v["variant"] for v in tables["Single Step"]["variants"]]
    assert single == ["all relations (reference)", "no lon", "lon only", "no edges", "no edge data", "k = 1"]
    recurrent = [v["variant"] for v in tables["Recurrent3"]["variants"]]
    assert recurrent == ["all relations (reference)", "no edges"]


def test_the_reference_averages_its_seeds_and_the_differences_are_to_it(report):
    variants = {v["variant"]: v for v in report["families"][0]["variants"]}
    ref = variants["all relations (reference)"]
    assert ref["reference"] and ref["seeds"] == [0, 1] and len(ref["runs"]) == 2 and ref["l1_std"] is not None
    assert ref["l1_diff"] == 0
    for label, v in variants.items():
        assert v["l1_diff"] == pytest.approx(v["l1"] - ref["l1"])
        lo, hi = v["l1_ci"]
        assert lo < hi and v["ci_resamples"] == 200  # three test scenes: a real interval
        if label != ref["variant"]:
            assert not v["reference"] and len(v["l1_diff_ci"]) == 2
    assert variants["no edges"]["relations"] == "none" and variants["no edge data"]["edge_data"] is False
    assert variants["k = 1"]["k_nearest"] == 1 and variants["k = 1"]["runs"] == ["single-bs16-k1-seed0"]
    assert variants["no edges"]["l1"] != ref["l1"]


def test_baselines_appear_once(report):
    names = [b["variant"] for b in report["baselines"]]
    assert sorted(names) == ["Mean", "Mean (train)", "Zero"]
    assert all(b["l1_ci"] is not None for b in report["baselines"])


def test_text_markdown_and_csv_forms(workspace, report, sgpred_cli):
    from sgpred import api

    code, out, err = sgpred_cli("-w", workspace, "eval", "--report", "ablation", "--bootstrap", "200")
    assert code == 0, err
    assert "Single Step, synth" in out and "Recurrent3, synth" in out and "Baselines, synth" in out
    lines = {line.split("  ")[0]: line for line in out.splitlines()}
    assert "no edge data" in lines and "k = 1" in lines and "lon only" in lines
    assert "ΔL1 CI" in out and not (workspace / "reports" / "ablation.txt").exists()
    md = api.evaluate(workspace=workspace, report="ablation-markdown", bootstrap=200, device="cpu")
    text = (workspace / "reports" / "ablation.md").read_text()
    assert "| no lon |" in text and "*Single Step, synth*" in text and md.info["table"].startswith("Ablation")
    api.evaluate(workspace=workspace, report="ablation-csv", bootstrap=200, device="cpu")
    rows = (workspace / "reports" / "ablation.csv").read_text().splitlines()
    assert rows[0].startswith("family,dataset,tested_on,variant,reference,runs")
    assert len(rows) == 1 + 6 + 2 + 3  # variants of both families and the three baselines


def test_without_intervals_the_columns_stay_empty(workspace):
    from sgpred import api

    result = api.evaluate(workspace=workspace, report="ablation-json", out="-", bootstrap=0, device="cpu")
    body = json.loads(result.info["text"])
    assert all(
        v["l1_ci"] is None and v["l1_diff_ci"] is None for f in body["families"] for v in f["variants"]
    )


@pytest.mark.parametrize(
    "changes, label",
    [
        ({}, ""),
        ({"relations": "lon,lat"}, "no int"),
        ({"relations": "int"}, "int only"),
        ({"relations": "none"}, "no edges"),
        ({"relations": "lon", "edge_data": False}, "lon only, no edge data"),
        ({"k_nearest": 1}, "k = 1"),
        ({"max_distance": 25.0}, "max distance 25 m"),
        ({"node_features": ["type", "speed", "heading"]}, "+heading"),
        ({"node_features": ["type", "speed", "lane_position", "size"]}, "+lane_position, +size"),
        ({"node_features": ["type"]}, "-speed"),
        ({"lat_change_only": True}, "lat change only"),
    ],
)
def test_variant_labels(changes, label):
    from sgpred.evaluation.ablation import factors_of, variant_label

    train = {k: v for k, v in changes.items() if k in ("relations", "edge_data")}
    params = {k: v for k, v in changes.items() if k not in train}
    assert variant_label(factors_of({"train": train}, params)) == label
