from pathlib import Path

import numpy as np
import pytest

from sgpred.errors import DataError
from sgpred.evaluation.baselines import (
    Selection,
    constants,
    default_selections,
    predict_baseline,
    run_baselines,
    split_digest,
    target_nodes,
)
from sgpred.training.predict import load_run_split

SPLIT = {"train": ["s0", "s1", "s2", "s3"], "val": ["s4"], "test": ["s5"]}  # of make_graphs' six scenes


@pytest.fixture(scope="module")
def labels(default_label):
    """``labels(scenes, frames=4, every=1, nodes=(0, 1, 2))``: the labels the kit writes, by hand."""

    def _labels(scenes, frames=4, every=1, nodes=(0, 1, 2)):
        """Every labelled node of the kept frames."""
        out = []
        for s in scenes:
            for f in range(0, frames, every):
                for k in nodes:
                    if not (f == frames - 1 and k == 2):  # the kit masks node 2 of the last frame
                        out.append(default_label(int(s[1:]), f, k))
        return np.array(out)

    return _labels


@pytest.fixture(scope="module")
def graphs(tmp_path_factory, make_graphs) -> Path:
    return make_graphs(tmp_path_factory.mktemp("eval") / "graphs")


def test_target_nodes_follow_the_training_selection(graphs: Path, labels):
    nodes = target_nodes(graphs, ["s5"], target="all", every=1)
    assert len(nodes) == 11  # 4 frames x 3 nodes, one unlabelled
    assert sorted(nodes["label"]) == pytest.approx(sorted(labels(["s5"])))
    assert set(nodes["agent_type"]) == {"car", "pedestrian"}
    thinned = target_nodes(graphs, ["s5"], target="all", every=2)
    assert sorted(thinned["frame"].unique()) == [1, 3]
    ego = target_nodes(graphs, ["s5"], target="ego", every=1)
    assert ego["is_ego"].all() and len(ego) == 4


def test_constants_are_the_train_and_test_means(graphs: Path, labels):
    train = target_nodes(graphs, SPLIT["train"], target="all", every=1)
    test = target_nodes(graphs, SPLIT["test"], target="all", every=1)
    c = constants(train, test)
    assert c["zero"] == {"interaction": 0.0}
    assert c["mean"]["interaction"] == pytest.approx(labels(SPLIT["test"]).mean())
    assert c["mean-train"]["interaction"] == pytest.approx(labels(SPLIT["train"]).mean())
    assert c["mean"]["interaction"] != pytest.approx(c["mean-train"]["interaction"])


def test_run_baselines_writes_folders_predicts_and_skips(graphs: Path, labels, tmp_path: Path):
    runs = tmp_path / "runs"
    sel = Selection("interaction", SPLIT, "all", 2, "seed 0")
    first = run_baselines(graphs, runs, sel, seed=0)
    assert [o.skipped for o in first] == [False] * 3
    assert sorted(p.name for p in runs.iterdir()) == [
        "baseline-mean-interaction",
        "baseline-mean-train-interaction",
        "baseline-zero-interaction",
    ]
    assert load_run_split(runs / "baseline-zero-interaction") == SPLIT
    preds = predict_baseline(runs / "baseline-mean-train-interaction")
    assert list(preds.columns) == [
        "dataset",
        "scene",
        "frame",
        "track_id",
        "agent_type",
        "is_ego",
        "pred",
        "label",
    ]
    train_mean = labels(SPLIT["train"], every=2).mean()
    assert preds["pred"].to_numpy() == pytest.approx(np.full(len(preds), train_mean))
    assert sorted(preds["label"]) == pytest.approx(sorted(labels(["s5"], every=2)))
    zero = predict_baseline(runs / "baseline-zero-interaction")
    assert (zero["pred"] == 0).all()
    assert [o.skipped for o in run_baselines(graphs, runs, sel, seed=0)] == [True] * 3
    other = Selection("interaction", SPLIT, "ego", 2, "seed 0")
    assert [o.skipped for o in run_baselines(graphs, runs, other, seed=0)] == [False] * 3


def test_empty_or_unknown_split_is_a_data_error(graphs: Path):
    with pytest.raises(DataError, match="no scenes"):
        target_nodes(graphs, [], target="all", every=1)
    with pytest.raises(DataError, match="not in these graphs"):
        target_nodes(graphs, ["nope"], target="all", every=1)


def test_split_digest_ignores_order():
    assert split_digest({"a": ["x", "y"]}) == split_digest({"a": ["y", "x"]})
    assert split_digest({"a": ["x"]}) != split_digest({"a": ["y"]})
    # pinned: the digest baseline folders already record (another value would refit them all)
    assert split_digest({"train": ["s2", "s1"], "val": ["s3"], "test": []}) == "e5b782f824bcd0cf"


def test_default_selection_is_the_training_split(graphs: Path):
    from sgpred.scene.reader import open_graphs
    from sgpred.training.splits import make_split

    (sel,) = default_selections(graphs, seed=3, fractions=(0.5, 0.25, 0.25))
    assert sel.dataset == "interaction" and sel.target == "all" and sel.every == 1
    assert sel.split == make_split(open_graphs(graphs).index, 3, [0.5, 0.25, 0.25])
    assert sel.identity() != Selection("interaction", sel.split, "ego", 1, "x").identity()
