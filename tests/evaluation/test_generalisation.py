"""eval on another workspace's graphs (sgpred.evaluation.other_data): all its scenes or its test split,
baselines refit on the run's own training data, the report's trained-on / tested-on labels, the layout
check, the prediction cache, and leave-one-location-out through the API."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from sgpred import api
from sgpred.errors import DataError, OptionError

SHIFT = 1.0  # B's labels are A's law plus this: a baseline fit on B is far from one fit on A


def _graphs(
    root: Path, place: str, scenes: int, *, shift: float = 0.0, splits=None, info=None, seed=0
) -> Path:
    """A graphs folder of ``scenes`` synthetic scenes ``<place>_00k`` (INTERACTION-like ids)."""
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    shards = []
    for k in range(scenes):
        shard = make_shard(f"{place}_{k:03d}", 30, seed=seed + k, dataset="interaction")
        shard.y = shard.y + shift
        shards.append(shard)
    return write_graphs_folder(root, shards, splits=splits, info=info)


def _train(graphs: Path, runs: Path, name: str) -> Path:
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    return train(TrainConfig(epochs=1, threads=1, name=name), graphs, runs).run_dir


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    """Workspace A (runs ``single`` on DR_A and ``single-c`` on DR_C graphs) and B's graphs (DR_B,
    labels shifted, an official validation list of DR_B_003 and DR_B_004)."""
    root = tmp_path_factory.mktemp("gen")
    _graphs(root / "A" / "graphs", "DR_A", 6)
    _graphs(root / "C" / "graphs", "DR_C", 6, seed=50)
    official = {f"DR_B_{k:03d}": "val" if k >= 3 else "train" for k in range(5)}
    _graphs(root / "B" / "graphs", "DR_B", 5, shift=SHIFT, splits=official, seed=100)
    _graphs(root / "S" / "graphs", "DR_S", 8, seed=200)  # no official list: a seeded test split
    _train(root / "A" / "graphs", root / "A" / "runs", "single")
    _train(root / "C" / "graphs", root / "A" / "runs", "single-c")
    return root


def _scored(result, run: str = "single") -> set[str]:
    ev = result.info["evaluation"]
    return set(next(r for r in ev.results if r.run == run).preds["scene"].astype(str))


def _eval(ws: Path, runs=("single",), **kw):
    kw.setdefault("cache", False)
    kw.setdefault("bootstrap", 0)
    return api.evaluate(list(runs), workspace=ws / "A", **kw)


def test_all_scenes_by_default_or_the_test_split(ws: Path):
    b = ws / "B" / "graphs"
    every = _eval(ws, graphs=b)
    assert _scored(every) == {f"DR_B_{k:03d}" for k in range(5)}
    assert every.info["evaluation"].split == "all" and every.info["text"].startswith("Table 1 (all split)")
    assert _scored(_eval(ws, graphs=b, split="all")) == _scored(every)
    test = _eval(ws, graphs=b, split="test")  # B's official validation list: its test split
    assert _scored(test) == {"DR_B_003", "DR_B_004"}
    assert test.info["evaluation"].split == "test"
    with pytest.raises(OptionError) as err:
        _eval(ws, graphs=b, split="val")
    assert err.value.key == "split"


def test_a_seeded_test_split_is_the_runs_rule_on_other_graphs(ws: Path):
    from sgpred.scene.reader import open_graphs
    from sgpred.training.predict import load_run_config
    from sgpred.training.splits import make_split

    s = ws / "S" / "graphs"
    train = load_run_config(ws / "A" / "runs" / "single")["train"]
    expected = make_split(open_graphs(s).index, train["seed"], train["fractions"])["test"]
    assert _scored(_eval(ws, graphs=s, split="test")) == set(expected)
    assert set(expected) < _scored(_eval(ws, graphs=s))


def test_own_graphs_keep_the_runs_split(ws: Path):
    from sgpred.training.predict import load_run_split

    own = _eval(ws, graphs=ws / "A" / "graphs")
    assert _scored(own) == set(load_run_split(ws / "A" / "runs" / "single")["test"])
    assert own.info["evaluation"].split == "test"
    assert "trained on" not in own.info["table"] and all("trained_on" not in r for r in own.info["rows"])
    assert _eval(ws).info["table"] == own.info["table"]
    with pytest.raises(OptionError) as err:
        _eval(ws, split="all")
    assert err.value.key == "split"


def _target_labels(graphs: Path, scenes) -> pd.Series:
    from sgpred.evaluation.baselines import target_nodes

    return target_nodes(graphs, list(scenes), target="all", every=1)["label"]


def test_baselines_are_fit_on_the_runs_own_training_data(ws: Path):
    from sgpred.training.predict import load_run_split

    result = _eval(ws, graphs=ws / "B" / "graphs")
    ev = result.info["evaluation"]
    base = {r.baseline: r for r in ev.results if r.kind == "baseline"}
    a_train = _target_labels(ws / "A" / "graphs", load_run_split(ws / "A" / "runs" / "single")["train"])
    b_scored = _target_labels(ws / "B" / "graphs", [f"DR_B_{k:03d}" for k in range(5)])
    assert base["mean-train"].constant["interaction"] == pytest.approx(a_train.mean(), abs=1e-9)
    assert abs(base["mean-train"].constant["interaction"] - b_scored.mean()) > SHIFT / 2  # not B's
    assert base["mean"].constant["interaction"] == pytest.approx(b_scored.mean(), abs=1e-9)
    assert base["zero"].constant == {"interaction": 0.0}
    model = next(r for r in ev.results if r.kind == "model")
    assert model.refs["mean-train"] == base["mean-train"].constant  # its improvement's reference
    assert len(base["zero"].preds) == len(model.preds) == len(b_scored)
    assert any("scored on other data" in note for note in result.warnings)


def test_the_report_names_the_data_that_trained_and_tested_each_row(ws: Path):
    result = _eval(ws, ("single", "single-c"), graphs=ws / "B" / "graphs", report="markdown")
    rows = {r["model"]: r for r in result.info["rows"]}
    tested = "B/graphs (all): 5 scenes (DR_B ×5)"
    a, c = rows["Single Step [single]"], rows["Single Step [single-c]"]
    assert a["trained_on"].startswith("A/graphs (train): ") and "DR_A ×" in a["trained_on"]
    assert c["trained_on"].startswith("C/graphs (train): ") and "DR_C ×" in c["trained_on"]
    assert a["tested_on"] == c["tested_on"] == tested
    assert {r["tested_on"] for r in rows.values()} == {tested}
    assert any(r["trained_on"] == "nothing (a constant 0)" for r in rows.values())
    assert "| trained on | tested on |" in result.info["text"]
    assert "DR_C ×" in result.info["table"] and "DR_A ×" in result.info["table"]
    csv = _eval(ws, graphs=ws / "B" / "graphs", report="csv").info["text"]
    assert csv.splitlines()[0].endswith(",trained_on,tested_on")


def test_another_layout_is_refused_in_one_line(ws: Path, sgpred_cli):
    from sgpred.scene.relation_types import BUILTIN_FEATURES
    from sgpred.scene.tensors import FORMAT_VERSION
    from sgpred.synth.graphs import NODE_FEATURES

    info = {
        "format_version": FORMAT_VERSION,
        "node_features": [*NODE_FEATURES[:-1], "speed_kmh"],
        "edge_features": list(BUILTIN_FEATURES),
    }
    other = _graphs(ws / "D" / "graphs", "DR_D", 2, info=info)
    code, _, err = sgpred_cli("-w", ws / "A", "eval", "single", "--graphs", other, "--no-cache")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "node_features" in lines[0] and "Traceback" not in err


def test_graphs_sharing_some_of_the_runs_scenes_are_refused(ws: Path):
    from sgpred.synth.graphs import make_shard, write_graphs_folder
    from sgpred.training.predict import load_run_split

    mine = load_run_split(ws / "A" / "runs" / "single")["train"][0]
    shards = [make_shard(s, 30, dataset="interaction") for s in (mine, "DR_E_000")]
    mixed = write_graphs_folder(ws / "E" / "graphs", shards)
    with pytest.raises(DataError, match="neither its own graphs nor other data"):
        _eval(ws, graphs=mixed)


def test_the_cache_keeps_each_graphs_predictions_apart(ws: Path, tmp_path: Path):
    from sgpred.evaluation.cache import prediction_key

    run = ws / "A" / "runs" / "single"
    assert prediction_key(run, ws / "A" / "graphs", "test", "cpu") != prediction_key(
        run, ws / "B" / "graphs", "test", "cpu"
    )
    kw = {"cache": True, "device": "cpu"}
    own = _eval(ws, **kw)
    other = _eval(ws, graphs=ws / "B" / "graphs", split="test", **kw)
    own_again = _eval(ws, **kw)  # B's entry did not replace A's
    other_again = _eval(ws, graphs=ws / "B" / "graphs", split="test", **kw)
    assert own_again.counts["cached"] == 1 and other_again.counts["cached"] == 1
    assert own_again.info["rows"] == own.info["rows"] and other_again.info["rows"] == other.info["rows"]
    assert _scored(own) != _scored(other)


def test_leave_one_location_out_through_the_api(tmp_path: Path):
    """The example's loop on three generated locations: train on two, score on the third."""
    from sgpred.synth.graphs import make_shard, write_graphs_folder

    places = {"FT": 0, "MA": 40, "EP0": 80}
    labels = {}
    for held in places:
        pair = [p for p in places if p != held]
        train_ws, held_ws = tmp_path / f"without-{held}", tmp_path / f"loc-{held}"
        shards = [
            make_shard(f"DR_{p}_{k:03d}", 30, seed=places[p] + k, dataset="interaction")
            for p in pair
            for k in range(3)
        ]
        write_graphs_folder(train_ws / "graphs", shards)
        _graphs(held_ws / "graphs", f"DR_{held}", 2, seed=places[held])
        _train(train_ws / "graphs", train_ws / "runs", "single-seed0")
        result = api.evaluate(
            ["single-seed0"], workspace=train_ws, graphs=held_ws / "graphs", report="json", bootstrap=0
        )
        model = next(r for r in result.info["rows"] if r["model"] == "Single Step")
        assert model["tested_on"] == f"loc-{held}/graphs (all): 2 scenes (DR_{held} ×2)"
        assert all(f"DR_{p}" in model["trained_on"] for p in pair) and f"DR_{held}" not in model["trained_on"]
        labels[held] = model["trained_on"]
    assert len(set(labels.values())) == 3


# --- a --lateral run on other data -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lateral(tmp_path_factory) -> Path:
    """Workspace A (graphs built with --lateral, and a ``train --lateral`` run on them) and B: the same
    synthetic recordings under another location name (so none of A's scenes), built with --lateral
    (B/graphs) and without (B/graphs-plain)."""
    import shutil

    root = tmp_path_factory.mktemp("lateral")
    raw_a, raw_b = root / "raw-a", root / "raw-b"
    api.synth("interaction", raw_a, duration=8.0, vehicles=5, pedestrians=0, recordings=3)
    shutil.copytree(raw_a, raw_b)
    (raw_b / "recorded_trackfiles" / "SYN_Merge_Crossing").rename(raw_b / "recorded_trackfiles" / "SYN_Other")
    (raw_b / "maps" / "SYN_Merge_Crossing.osm").rename(raw_b / "maps" / "SYN_Other.osm")
    for ws, raw in ((root / "A", raw_a), (root / "B", raw_b)):
        api.convert("interaction", raw, workspace=ws)
        api.build_graphs(workspace=ws, lateral=True)
    api.build_graphs(workspace=root / "B", out=root / "B" / "graphs-plain")
    api.train(workspace=root / "A", lateral=True, epochs=1, threads=1, batch_size=16)
    return root


def test_a_lateral_run_is_scored_on_another_workspace_s_lateral_graphs(lateral: Path):
    result = api.evaluate(
        ["single-bs16-lateral"], workspace=lateral / "A", graphs=lateral / "B" / "graphs", cache=False,
        bootstrap=0,
    )  # fmt: skip
    ev = result.info["evaluation"]
    run = next(r for r in ev.results if r.run == "single-bs16-lateral")
    assert set(run.preds["scene"].astype(str)) == {f"SYN_Other_{k:03d}" for k in range(3)}
    assert run.tested_on.startswith("B/graphs (all)")
    refit = {r.baseline: r for r in ev.results if r.kind == "baseline"}
    assert len(refit["zero"].preds) == len(run.preds)  # the baselines are scored on the run's very nodes
    # on the run's own label column: the recorded longitudinal component, not the paper's speed change
    frame = run.preds.merge(refit["zero"].preds, on=["dataset", "scene", "frame", "track_id"])
    assert (frame["label_x"] == frame["label_y"]).all()


def test_a_lateral_run_on_graphs_without_its_label_columns_names_the_run_and_the_build_option(
    lateral: Path, sgpred_cli
):
    plain = lateral / "B" / "graphs-plain"
    code, _, err = sgpred_cli("-w", lateral / "A", "eval", "single-bs16-lateral", "--graphs", plain)
    assert code == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: {plain}: run single-bs16-lateral predicts the label columns a_lon@1s"), err
    assert "`sgpred build-graphs --horizons 1 --lateral`" in err and "--lateral asks" not in err, err
