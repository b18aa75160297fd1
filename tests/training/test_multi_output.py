"""train --horizon / --lateral: the run trains on the graphs' label columns (one, or several outputs), its
name and identity, the errors, and the predictions' per-target columns."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import torch

from sgpred.errors import OptionError
from sgpred.scene.relation_types import BUILTIN_FEATURES
from sgpred.scene.tensors import FORMAT_VERSION, GraphShard
from sgpred.tracks import AGENT_TYPES
from sgpred.training.config import TrainConfig, identity
from sgpred.workspace import Stage

TARGETS = ["a@1s", "a@2s", "a_lon@1s", "a_lat@1s", "a_lon@2s", "a_lat@2s"]
VALUES = [0.0, 3.0, 0.0, -2.0, 3.0, 1.0]  # every node's label per column; y is 0


def make_graphs(root: Path, n_scenes: int = 8, frames: int = 6) -> Path:
    """A graphs folder whose y is 0 and whose label columns are the constants VALUES (a@2s: 3), with the
    last node of every scene unlabelled at 2 s."""
    stage = Stage(root, "build-graphs", {"kit": "targets"}, {})
    rows = []
    with stage.writing() as run:
        (run.path / "shards").mkdir()
        for s in range(n_scenes):
            n = 3 * frames
            mask = torch.ones(n, len(TARGETS), dtype=torch.bool)
            mask[n - 1, [1, 4, 5]] = False
            shard = GraphShard(
                dataset="interaction", scene=f"s{s}", node_features=["speed"], edge_features=list(BUILTIN_FEATURES),
                track_ids=["1", "2", "3"], frame=torch.arange(frames), timestamp_ms=torch.arange(frames) * 100,
                node_ptr=torch.arange(0, n + 1, 3), edge_ptr=torch.arange(frames + 1),
                x=torch.rand(n, 1, generator=torch.Generator().manual_seed(s)),
                edge_index=torch.tensor([[0] * frames, [1] * frames]),
                edge_attr=torch.tensor([[1.0, 0.0, 0.0, 1.0, 5.0]] * frames), y=torch.zeros(n),
                y_mask=torch.ones(n, dtype=torch.bool), track=torch.tensor([0, 1, 2] * frames),
                agent_type=torch.full((n,), AGENT_TYPES.index("car")), is_ego=torch.zeros(n, dtype=torch.bool),
                pos=torch.zeros(n, 2), heading=torch.zeros(n), speed=torch.ones(n), targets=list(TARGETS),
                y_targets=torch.tensor([VALUES] * n), y_targets_mask=mask,
            )  # fmt: skip
            shard.save(run.path / "shards" / f"s{s}.pt")
            rows += [{"dataset": "interaction", "scene": f"s{s}", "frame": f, "shard": f"shards/s{s}.pt",
                      "graph": f, "nodes": 3, "edges": 1, "labelled": 3, "split": None} for f in range(frames)]  # fmt: skip
        pd.DataFrame(rows).to_parquet(run.path / "index.parquet", index=False)
        run.info.update(
            format_version=FORMAT_VERSION, node_features=["speed"], edge_features=list(BUILTIN_FEATURES),
            targets={"horizons": [1.0, 2.0], "lateral": True, "names": TARGETS, "frame_period_ms": 100.0},
        )  # fmt: skip
    return root


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs(tmp_path_factory.mktemp("targets") / "graphs")


def train(graphs: Path, runs: Path, **options):
    from sgpred import api

    opts = dict(epochs=40, lr=0.1, patience=100, threads=1) | options
    return api.train(graphs=graphs, runs=runs, **opts)


def test_horizon_2_trains_on_that_column(graphs, tmp_path):
    from sgpred.training.predict import load_run_config, predict_run

    result = train(graphs, tmp_path, horizon="2")
    run = tmp_path / "single-h2s"
    assert result.output == run
    cfg = load_run_config(run)
    assert cfg["labels"] == {"columns": ["a@2s"], "primary": "a@2s"} and "outputs" not in cfg["model_config"]
    preds = predict_run(run)
    assert (preds["label"] == 3.0).all()  # a@2s, not y (0); its unlabelled nodes are left out
    assert abs(preds["pred"].mean() - 3.0) < 0.5  # learned the 2-s column (ignoring --horizon: about 0)
    assert list(preds.columns[-2:]) == ["pred:a@2s", "label:a@2s"]


def test_horizon_all_is_multi_output(graphs, tmp_path):
    from sgpred.models import model_from_checkpoint
    from sgpred.training.loop import load_checkpoint
    from sgpred.training.predict import predict_run

    train(graphs, tmp_path, horizon="all")
    ck = load_checkpoint(tmp_path / "single-hall" / "best.pt")  # weights_only-loadable
    assert ck["model_config"]["outputs"] == 2
    model = model_from_checkpoint(ck)
    assert model.phi[-1].out_features == 2
    preds = predict_run(tmp_path / "single-hall")
    assert (preds["pred"] == preds["pred:a@1s"]).all() and (preds["label"] == 0.0).all()  # primary: 1 s
    assert abs(preds["pred:a@1s"].mean()) < 0.5 and abs(preds["pred:a@2s"].mean() - 3.0) < 0.5
    assert preds["label:a@2s"].isna().sum() == 1  # the node unlabelled at 2 s (test split: one scene)


def test_lateral_with_all_horizons_predicts_every_component(graphs, tmp_path):
    from sgpred.training.predict import predict_run

    train(graphs, tmp_path, horizon="all", lateral=True)
    preds = predict_run(tmp_path / "single-hall-lateral")
    for name, value in zip(TARGETS[2:], VALUES[2:], strict=True):
        assert abs(preds[f"pred:{name}"].mean() - value) < 0.5, name
    assert (preds["label"] == 0.0).all()  # primary a_lon@1s


def test_multi_output_loss_averages_over_the_labelled_entries():
    from types import SimpleNamespace

    from sgpred.training.loop import masked_l1

    pred = torch.tensor([[1.0, 1.0], [1.0, 1.0], [5.0, 5.0]])
    batch = SimpleNamespace(
        y=torch.zeros(3), target=torch.tensor([True, True, False]), y_multi=torch.tensor([[0.0, 3.0]] * 3),
        y_multi_mask=torch.tensor([[True, True], [True, False], [True, True]]),
    )  # fmt: skip
    loss, n = masked_l1(pred, batch)
    assert n == 3 and float(loss) == pytest.approx((1 + 2 + 1) / 3)


def test_defaults_keep_name_and_identity():
    base = TrainConfig().resolved()
    assert base.horizon is None and base.lateral is False
    assert "horizon" not in base.to_dict() and "lateral" not in base.to_dict()
    assert identity(base.to_dict()) == identity({k: v for k, v in base.to_dict().items()})
    assert base.default_name() == "single"
    assert TrainConfig(horizon=2).resolved().default_name() == "single-h2s"
    assert TrainConfig(horizon="0.5s").resolved().horizon == "0.5"
    assert TrainConfig(horizon="all", lateral=True).resolved().default_name() == "single-hall-lateral"
    assert identity(TrainConfig(horizon=2).resolved().to_dict()) != identity(base.to_dict())
    with pytest.raises(OptionError) as exc:
        TrainConfig(horizon="soon").resolved()
    assert exc.value.key == "horizon"


def test_graphs_without_the_column_are_refused(graphs, tmp_path):
    with pytest.raises(OptionError) as exc:
        train(graphs, tmp_path, horizon="3", epochs=1)
    assert exc.value.key == "horizon" and "a@3s" in exc.value.message
