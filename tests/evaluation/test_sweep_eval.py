"""eval scores the runs of a sweep in one pass: the seeds that share a split (and the sample options) are
predicted on one set of samples, each batch cut once for every model, and every run's table is the one
``predict_run`` gives it alone, bit for bit; each run keeps its own cache entry."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from sgpred import api
from sgpred.evaluation.evaluate import evaluate
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training import data
from sgpred.training.predict import PREDICTION_COLUMNS, predict_run

SWEEP = [f"rec-seed{s}" for s in range(3)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3-seed Recurrent5 sweep on one split (``--split-by time`` takes no seed) and a Single Step."""
    ws = tmp_path_factory.mktemp("sweep-eval")
    graphs = make_graphs_folder(ws / "graphs", scenes=2, frames=200, seed=5)
    common = dict(workspace=ws, graphs=graphs, epochs=1, batch_size=16, threads=1, device="cpu")
    api.train(seeds=[0, 1, 2], model="recurrent", seq=5, split_by="time", workers=1, name="rec", **common)
    api.train(seed=0, split_by="time", name="single", **common)
    return ws / "runs"


@pytest.fixture
def batches(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The batches cut from samples (one entry each): what the predictions of eval make, 64 graphs each
    (not eval's 512) so that a run's test split takes several."""
    from sgpred.training import predict

    for fn in (predict.predict_run, predict.predict_runs):
        monkeypatch.setitem(fn.__kwdefaults__, "batch_size", 64)
    cut: list[int] = []
    batch = data.Samples.batch

    def counted(self, rows):
        cut.append(len(rows))
        return batch(self, rows)

    monkeypatch.setattr(data.Samples, "batch", counted)
    return cut


def _alone(runs: Path, name: str, batches: list[int]) -> tuple[pd.DataFrame, int]:
    """predict_run of one run, and the batches it cut."""
    before = len(batches)
    return predict_run(runs / name)[list(PREDICTION_COLUMNS)], len(batches) - before


def test_a_sweep_is_scored_in_one_pass_and_each_run_as_it_is_alone(runs, batches) -> None:
    ev = evaluate(runs)
    in_eval = len(batches)
    models = {r.run: r for r in ev.models}
    assert sorted(models) == sorted([*SWEEP, "single"])
    alone = {name: _alone(runs, name, batches) for name in models}
    assert alone[SWEEP[0]][1] > 1  # several batches per run
    assert in_eval == alone[SWEEP[0]][1] + alone["single"][1]  # the seeds' batches once, not three times
    for name, result in models.items():
        got = result.preds[list(PREDICTION_COLUMNS)].reset_index(drop=True)
        pd.testing.assert_frame_equal(got, alone[name][0])  # bit for bit
    assert len({float(models[name].preds["pred"].sum()) for name in SWEEP}) == 3  # each its own model


def test_each_run_of_a_pass_keeps_its_own_cache_entry(runs, tmp_path, batches) -> None:
    first = evaluate(runs, cache_dir=tmp_path / "cache")
    cut = len(batches)
    assert cut > 0 and not any(r.cached for r in first.models)
    again = evaluate(runs, cache_dir=tmp_path / "cache")
    assert len(batches) == cut and all(r.cached for r in again.models)  # nothing predicted again
    for before, after in zip(first.models, again.models, strict=True):
        assert before.run == after.run
        pd.testing.assert_frame_equal(before.preds.reset_index(drop=True), after.preds.reset_index(drop=True))
    (tmp_path / "cache").rename(tmp_path / "kept")
    for name in (SWEEP[0], SWEEP[2]):  # two of the sweep's entries back: the third is predicted alone
        for entry in (tmp_path / "kept").glob(f"{name}-*"):
            (tmp_path / "cache").mkdir(exist_ok=True)
            entry.rename(tmp_path / "cache" / entry.name)
    partly = evaluate(runs, cache_dir=tmp_path / "cache")
    assert [r.cached for r in partly.models] == [True, False, True, False]  # rec-seed0..2, single
    for before, after in zip(first.models, partly.models, strict=True):
        pd.testing.assert_frame_equal(before.preds.reset_index(drop=True), after.preds.reset_index(drop=True))
