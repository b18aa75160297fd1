"""baselines and eval on every engine: the same baseline folders, eval cache entries and report whether
run serially, on a process pool of two or on a local two-worker Ray (skipped without ray); each split
read once per eval; ``workers`` / ``executor`` / ``-j`` reach the executor.

The serial reference runs with ``workers=2`` too: a prediction's last bits may depend on torch's thread
count (as a training's do), and each run is predicted with cores / workers threads on every engine."""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgpred import api
from sgpred.executor import ray_available

DATASETS = ("synth-a", "synth-b")
ENGINES = [
    pytest.param("process", 2, id="process"),
    pytest.param("ray", 2, id="ray", marks=pytest.mark.skipif(not ray_available(), reason="needs ray")),
]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Graphs of two datasets (two selections for baselines) and three one-epoch runs in runs-base/:
    Single Step and Recurrent3 on synth-a (one test split: eval reads it once), Single Step on synth-b."""
    from sgpred.synth.graphs import make_shard, write_graphs_folder
    from sgpred.training.config import TrainConfig
    from sgpred.training.loop import train

    ws = tmp_path_factory.mktemp("engines-ws")
    shards = [
        make_shard(f"{d}-{k}", 24, seed=10 * i + k, dataset=d)
        for i, d in enumerate(DATASETS)
        for k in range(6)
    ]
    write_graphs_folder(ws / "graphs", shards)
    runs = ws / "runs-base"
    for cfg in (
        TrainConfig(dataset="synth-a", epochs=1, threads=1, name="single-a"),
        TrainConfig(dataset="synth-a", model="recurrent", seq=3, epochs=1, threads=1, name="rec-a"),
        TrainConfig(dataset="synth-b", epochs=1, threads=1, name="single-b"),
    ):
        train(cfg, ws / "graphs", runs)
    return ws


@pytest.fixture(scope="module")
def own_ray() -> Iterator[None]:
    """A local Ray started by the engine for this module (not a cluster), shut down after it."""
    if not ray_available():
        yield
        return
    import ray

    if ray.is_initialized():
        ray.shutdown()
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("RAY_ADDRESS", raising=False)
        yield
    if ray.is_initialized():
        ray.shutdown()


def _run_stages(ws: Path, engine: str, workers: int, *, cache: bool = True) -> dict[str, object]:
    """baselines then eval (json) into runs-<engine>/, a copy of the trained runs; what they wrote."""
    runs = ws / f"runs-{engine}{'' if cache else '-nocache'}"
    shutil.copytree(ws / "runs-base", runs)
    run = dict(workspace=ws, runs=runs, workers=workers, executor=engine)
    base = api.baselines(**run)
    assert base.status == "done" and base.counts["folders"] == 6
    out = ws / f"report-{runs.name}.json"
    ev = api.evaluate(workspace=ws, runs_dir=runs, report="json", out=out, cache=cache, workers=workers,
                      executor=engine)  # fmt: skip
    assert ev.counts["models"] == 3 and ev.counts["cached"] == 0
    return {
        "baselines": {
            f"{p.parent.name}/{p.name}": p.read_bytes()
            for p in sorted(runs.glob("baseline-*/*"))
            if p.name != "manifest.json"
        },
        "rows": json.loads(out.read_text())["rows"],
        "cache": _cache_tables(ws / "cache" / "eval", runs),
    }


def _cache_tables(cache_dir: Path, runs: Path) -> dict[str, bytes]:
    """The eval cache's prediction tables of the runs in ``runs``, by run name."""
    from sgpred.evaluation.cache import _stem

    return {
        run.name: (cache_dir / f"{_stem(cache_dir, run, 'test')}.parquet").read_bytes()
        for run in sorted(runs.iterdir())
        if (cache_dir / f"{_stem(cache_dir, run, 'test')}.parquet").exists()
    }


@pytest.fixture(scope="module")
def serial(workspace: Path) -> dict[str, object]:
    return _run_stages(workspace, "serial", 2)


@pytest.mark.parametrize("engine, workers", ENGINES)
def test_outputs_are_byte_identical_to_serial(workspace, serial, own_ray, engine: str, workers: int) -> None:
    got = _run_stages(workspace, engine, workers)
    assert set(serial["cache"]) == {"single-a", "rec-a", "single-b"}
    assert len(serial["baselines"]) == 18  # two datasets x three baselines x config, split, metrics
    assert got["baselines"] == serial["baselines"]
    assert got["cache"] == serial["cache"]
    assert got["rows"] == serial["rows"]


def test_a_parallel_eval_without_the_cache_leaves_no_tables_behind(workspace, serial) -> None:
    got = _run_stages(workspace, "process", 2, cache=False)
    assert got["rows"] == serial["rows"] and got["cache"] == {}
    assert not list((workspace / "cache").glob(".eval-scratch-*"))


def test_a_runs_error_in_a_worker_comes_back_as_itself(workspace, serial, tmp_path) -> None:
    from sgpred.errors import DataError

    runs = workspace / f"runs-{tmp_path.name}"  # beside runs-base: its runs name the graphs relative to it
    shutil.copytree(workspace / "runs-base", runs)
    split = json.loads((runs / "rec-a" / "split.json").read_text())
    split["test"] = ["no-such-scene"]
    (runs / "rec-a" / "split.json").write_text(json.dumps(split))
    with pytest.raises(DataError, match="not in the graphs"):
        api.evaluate(workspace=workspace, runs_dir=runs, cache=False, workers=2, executor="process")


def test_eval_reads_each_split_once(workspace, serial) -> None:
    # serially, the stored baselines of synth-a and its two model runs share one read of its test split
    from sgpred.evaluation import evaluate as ev

    runs = workspace / "runs-serial"
    before = ev._FLATS.reads
    api.evaluate(["single-a", "rec-a"], workspace=workspace, runs_dir=runs, cache=False)
    assert ev._FLATS.reads - before == 2  # synth-a's test split, and synth-b's for its stored baselines


@pytest.mark.parametrize("stage", ["baselines", "eval"])
def test_workers_and_executor_reach_the_executor(workspace, serial, monkeypatch, stage: str) -> None:
    import sgpred.executor as executor

    seen: list[tuple[int, str | None]] = []
    real = executor.make_executor

    def spy(workers: int = 1, engine: str | None = None):
        seen.append((workers, engine or executor._default_engine))
        return real(workers, "serial")  # in-process: quick

    monkeypatch.setattr(executor, "make_executor", spy)
    runs = workspace / "runs-serial"
    if stage == "baselines":
        api.baselines(workspace=workspace, runs=runs, force=True, workers=3, executor="process")
    else:
        api.evaluate(workspace=workspace, runs_dir=runs, cache=False, workers=3, executor="process")
    assert seen and set(seen) == {(3, "process")}


def test_the_cli_passes_j_to_baselines_and_eval(workspace, serial, monkeypatch, sgpred_cli) -> None:
    import sgpred.executor as executor

    seen: list[int] = []
    real = executor.make_executor
    monkeypatch.setattr(executor, "make_executor", lambda w=1, e=None: seen.append(w) or real(w, "serial"))
    runs = workspace / "runs-serial"
    for argv in (["baselines", "--force"], ["eval", "--no-cache"]):
        code, _, err = sgpred_cli("-w", workspace, "-j", "2", *argv, "--runs", runs)
        assert code == 0, err
    assert len(seen) >= 2 and set(seen) == {2}  # both stages


def test_string_columns_equal_pandas_own_conversion() -> None:
    from sgpred.training.predict import string_column

    names = ["a", "b", "P7", "ü"]
    codes = np.array([3, 0, 0, 2, 1], dtype=np.int64)
    want = pd.DataFrame({"s": np.asarray(names, dtype=object)[codes]})
    got = pd.DataFrame({"s": string_column(names, codes)})
    pd.testing.assert_frame_equal(got, want)
    a, b = io.BytesIO(), io.BytesIO()
    want.to_parquet(a, index=False)
    got.to_parquet(b, index=False)
    assert a.getvalue() == b.getvalue()
