"""The relation ablation (``train --relations``): edges of dropped types removed from the graphs the
model sees in training and in prediction, with the flat store on and off; validation; run identity."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from sgpred.errors import OptionError
from sgpred.scene.reader import open_graphs
from sgpred.scene.relation_types import BUILTIN_FEATURES, BUILTIN_NAMES
from sgpred.synth.graphs import make_shard, write_graphs_folder
from sgpred.training.config import build_config, identity
from sgpred.training.data import load_flat, make_samples
from sgpred.training.flat_graphs import FlatGraphs, edges_by_hearer
from sgpred.training.loop import train
from sgpred.training.predict import predict_run
from sgpred.training.relations import keep_relations, parse_relations
from tests.graph_shards import with_int_edges

TYPE_COLUMNS = [BUILTIN_FEATURES.index(t) for t in BUILTIN_NAMES]


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    shards = [with_int_edges(make_shard(f"scene{k:02d}", 40, seed=30 + k, lat_edges=0.8)) for k in range(5)]
    return write_graphs_folder(tmp_path_factory.mktemp("rel") / "graphs", shards)


def _types(flat: FlatGraphs) -> torch.Tensor:
    """(M,) the type index of each edge (0 lon, 1 lat, 2 int)."""
    return flat.edge_attr[:, TYPE_COLUMNS].argmax(dim=1)


def _per_graph(flat: FlatGraphs, mask: torch.Tensor) -> torch.Tensor:
    graph = torch.repeat_interleave(torch.arange(flat.num_graphs), flat.edge_ptr[1:] - flat.edge_ptr[:-1])
    return torch.zeros(flat.num_graphs, dtype=torch.int64).index_add_(0, graph, mask.long())


# ------------------------------------------------------------------------------------------ the option


@pytest.mark.parametrize(
    "value, canonical",
    [
        ("lon,lat,int", None),
        ("int, lat,lon", None),
        (None, None),
        ("int,lon", "lon,int"),
        (["lat"], "lat"),
        ("none", "none"),
        (["int", "lon"], "lon,int"),
    ],
)
def test_values_are_normalised_to_the_edge_types_order(value, canonical):
    assert parse_relations(value) == canonical
    assert build_config(relations=value).relations == canonical


@pytest.mark.parametrize(
    "value, words",
    [
        ("", "empty"),
        ([], "empty"),
        ("lon,,int", "empty type"),
        ("lon,foo", "unknown edge type 'foo'"),
        ("lat,lat", "repeats"),
        ("none,lon", "cannot be combined"),
        (3, "must be edge types"),
    ],
)
def test_bad_values_are_refused_by_key(value, words):
    with pytest.raises(OptionError) as err:
        build_config(relations=value)
    assert err.value.key == "relations" and words in str(err.value)


def test_a_config_file_may_give_a_list_or_a_string(tmp_path):
    toml, js = tmp_path / "a.toml", tmp_path / "b.json"
    toml.write_text('relations = ["int", "lon"]\n')
    js.write_text(json.dumps({"relations": "lat"}))
    assert build_config(toml).relations == "lon,int"
    assert build_config(js).relations == "lat"
    toml.write_text('relations = "lon,lon"\n')
    with pytest.raises(OptionError) as err:
        build_config(toml)
    assert str(err.value.path) == str(toml)  # the file is named


def test_the_default_keeps_the_name_and_identity_of_existing_runs():
    # identities computed with the code before the option existed (git HEAD of issue 17)
    before = {(): "b6dff5e39814d356", (("model", "recurrent"),): "508f3d0938b55be1"}
    for options, ident in before.items():
        for relations in (None, "lon,lat,int", ["int", "lat", "lon"]):
            cfg = build_config(relations=relations, **dict(options))
            assert "relations" not in cfg.to_dict()
            assert identity(cfg.to_dict()) == ident
            assert cfg.default_name() == ("single" if not options else "recurrent5")
    lon = build_config(relations="int,lon")
    assert lon.default_name() == "single-rel-lon-int" and lon.to_dict()["relations"] == "lon,int"
    assert identity(lon.to_dict()) != before[()]
    assert build_config(relations="none", model="recurrent").default_name() == "recurrent5-noedges"
    assert build_config(relations="lat", edge_data=False).default_name() == "single-noedge-rel-lat"


# ------------------------------------------------------------------------------------------ the filter


@pytest.mark.parametrize("relations", ["lon", "lat", "int", "lon,int", "lat,int", "none"])
@pytest.mark.parametrize("store", [False, True])
def test_edges_of_dropped_types_are_removed(graphs, tmp_path, monkeypatch, relations, store):
    monkeypatch.setenv("SGPRED_FLAT_STORE", str(tmp_path / "flat") if store else "off")
    folder = open_graphs(graphs)
    scenes = sorted(folder.index["scene"].unique())
    full = load_flat(folder, scenes)
    assert set(_types(full).tolist()) == {0, 1, 2}  # the fixture has every type
    kept = load_flat(folder, scenes, relations=relations)
    wanted = torch.zeros(len(full.edge_attr), dtype=torch.bool)
    for t in () if relations == "none" else relations.split(","):
        wanted |= _types(full) == BUILTIN_NAMES.index(t)
    assert kept.edge_attr.shape[0] == int(wanted.sum()) < full.edge_attr.shape[0]
    assert torch.equal(kept.edge_ptr[1:] - kept.edge_ptr[:-1], _per_graph(full, wanted))
    assert torch.equal(kept.edge_index, full.edge_index[:, wanted])
    assert torch.equal(kept.edge_attr, full.edge_attr[wanted])
    assert edges_by_hearer(kept.edge_ptr, kept.edge_index) is None  # still sorted by hearer
    assert kept.x is full.x or torch.equal(kept.x, full.x)  # nodes untouched
    if relations == "none":
        assert kept.edge_index.shape == (2, 0) and int(kept.edge_ptr.max()) == 0
    if store:  # the store itself keeps every edge for the next run
        assert load_flat(folder, scenes).edge_attr.shape[0] == full.edge_attr.shape[0]


def test_all_types_leave_the_graphs_as_they_are(graphs):
    folder = open_graphs(graphs)
    flat = load_flat(folder, sorted(folder.index["scene"].unique()), store=False)
    assert keep_relations(flat, None) is flat and keep_relations(flat, "lon,lat,int") is flat


def test_a_model_sees_the_difference(graphs):
    """A Single Step model's output changes exactly at the nodes that lost an edge."""
    from sgpred.models import build_model, model_config

    folder = open_graphs(graphs)
    flat = load_flat(folder, sorted(folder.index["scene"].unique()), store=False)
    dropped = keep_relations(flat, "lon,int")
    torch.manual_seed(0)
    config = model_config("single", flat.x.shape[1], len(BUILTIN_FEATURES), hidden=16, edge_hidden=8)
    model = build_model(config).eval()
    samples = make_samples(flat)
    rows = torch.arange(len(samples))
    with torch.no_grad():
        a = model(samples.batch(rows))
        b = model(make_samples(dropped).batch(rows))
    lat = _types(flat) == BUILTIN_NAMES.index("lat")
    graph_start = torch.repeat_interleave(flat.node_ptr[:-1], flat.edge_ptr[1:] - flat.edge_ptr[:-1])
    losers = torch.zeros(len(flat.x), dtype=torch.bool)
    losers[(flat.edge_index[0] + graph_start)[lat]] = True
    node = samples.batch(rows).node
    changed = ~torch.isclose(a, b, rtol=0, atol=1e-4)  # elsewhere: float rounding (< 1e-6) only
    assert bool(losers.any()) and torch.equal(changed, losers[node])


# ------------------------------------------------------------------------------- training and prediction


def _cfg(**kw):
    return build_config(**{"epochs": 2, "batch_size": 16, "seed": 5, "device": "cpu", "threads": 1, **kw})


def _val_l1(run_dir: Path) -> list[float]:
    return [row["val_l1"] for row in json.loads((run_dir / "metrics.json").read_text())["epochs"]]


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_training_and_prediction_use_the_runs_relations(graphs, tmp_path, monkeypatch, model):
    monkeypatch.setenv("SGPRED_FLAT_STORE", "off")
    extra = {"seq": 3} if model == "recurrent" else {}
    full = train(_cfg(model=model, **extra), graphs, tmp_path / "runs")
    lon = train(_cfg(model=model, relations="lon", **extra), graphs, tmp_path / "runs")
    none = train(_cfg(model=model, relations="none", **extra), graphs, tmp_path / "runs")
    stem = "single" if model == "single" else "recurrent3"
    assert (full.run_dir.name, lon.run_dir.name) == (f"{stem}-bs16", f"{stem}-rel-lon-bs16")
    assert none.run_dir.name == f"{stem}-noedges-bs16"
    config = json.loads((lon.run_dir / "config.json").read_text())
    assert (
        config["train"]["relations"] == "lon"
        and "relations" not in json.loads((full.run_dir / "config.json").read_text())["train"]
    )
    # the same seed and data: only the removed edges can make the training differ
    assert _val_l1(lon.run_dir) != _val_l1(full.run_dir) != _val_l1(none.run_dir)
    # eval scores what was trained: the lon run predicted with every edge (its relations taken out of
    # its config) predicts otherwise
    scored = predict_run(lon.run_dir)
    all_edges = tmp_path / "all-edges"
    shutil.copytree(lon.run_dir, all_edges)
    config["train"].pop("relations")
    (all_edges / "config.json").write_text(json.dumps(config))
    assert not scored["pred"].equals(predict_run(all_edges)["pred"])


def test_flat_store_on_and_off_train_the_same_run(graphs, tmp_path, monkeypatch):
    monkeypatch.setenv("SGPRED_FLAT_STORE", "off")
    ram = train(_cfg(relations="lat,int"), graphs, tmp_path / "ram")
    monkeypatch.setenv("SGPRED_FLAT_STORE", str(tmp_path / "flat"))
    mapped = train(_cfg(relations="lat,int"), graphs, tmp_path / "mapped")
    assert _val_l1(ram.run_dir) == _val_l1(mapped.run_dir)
    assert predict_run(ram.run_dir)["pred"].equals(predict_run(mapped.run_dir)["pred"])


# ------------------------------------------------------------------------------------------ the CLI


@pytest.mark.parametrize("value, words", [("lon,foo", "unknown"), ("", "empty"), ("lon,lon", "repeats")])
def test_the_cli_refuses_bad_relations_in_one_line(graphs, tmp_path, sgpred_cli, value, words):
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--relations", value)
    assert code == 2, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err
    assert "--relations" in lines[0] and words in lines[0]
    assert not (tmp_path / "runs").exists()


def test_the_cli_trains_an_ablated_run(graphs, tmp_path, sgpred_cli):
    args = ("-w", tmp_path, "train", "--graphs", graphs, "--epochs", "1", "--threads", "1", "-b", "16")
    code, _, err = sgpred_cli(*args, "--relations", "int,lon")
    assert code == 0, err
    config = json.loads((tmp_path / "runs" / "single-rel-lon-int-bs16" / "config.json").read_text())
    assert config["train"]["relations"] == "lon,int"


def test_a_sweep_over_relations_names_each_run_once():
    from sgpred.training.sweep import plan_sweep

    sweep = {"relations": ["lon", "lat,int", "none", "lon,lat,int"], "seed": [0, 1]}
    names = [c.name for c in plan_sweep(sweep, base=None, config_file=None, options={})]
    assert names[::2] == [
        "single-rel-lon-seed0",
        "single-rel-lat-int-seed0",
        "single-noedges-seed0",
        "single-seed0",
    ]
