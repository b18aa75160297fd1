"""``sgpred.api.train``: a run on generated graphs, progress reports, skipped when rerun."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sgpred import api
from sgpred.errors import OptionError
from sgpred.synth.graphs import make_graphs_folder


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=40, seed=3)


def test_train_reports_progress_and_is_skipped_when_rerun(graphs, tmp_path):
    reports: list[tuple[str, int, int | None, str]] = []

    def progress(task: str, done: int, total: int | None, status: str = "") -> None:
        reports.append((task, done, total, status))

    options = dict(epochs=2, batch_size=16, seed=7, device="cpu", threads=1)
    run = api.train(workspace=tmp_path, graphs=graphs, progress=progress, **options)
    assert run.stage == "train" and run.status == "done" and run.info["run"] == "trained"
    assert run.output == tmp_path / "runs" / "single-bs16" and (run.output / "manifest.json").exists()
    assert run.counts["epochs_run"] == 2 and run.counts["finished"] and run.counts["best_val_l1"] > 0
    epochs = [r for r in reports if r[0] == "train single-bs16"]
    assert [r[1:3] for r in epochs] == [(0, 2), (1, 2), (2, 2)]
    assert "val samples" in epochs[0][3] and epochs[-1][3].startswith("train L1 ")
    # one plain line per epoch: train / val L1, learning rate and the epoch's time
    assert re.fullmatch(r"train L1 [\d.]+  val L1 [\d.]+  lr [\d.e+-]+  time \d+\.\d s", epochs[-1][3])
    assert any(r[0] == "batches" and r[1] > 0 for r in reports)

    again = api.train(api.TrainConfig(**options), workspace=tmp_path, graphs=graphs)
    assert again.status == "skipped" and again.skipped and again.output == run.output
    assert again.counts["best_val_l1"] == run.counts["best_val_l1"]


def test_bad_options_are_refused_before_anything_is_written(graphs, tmp_path):
    with pytest.raises(OptionError) as err:
        api.train(workspace=tmp_path, graphs=graphs, lr=float("nan"))
    assert err.value.key == "lr"
    config = tmp_path / "bad.toml"
    config.write_text("threads = -1\n")
    with pytest.raises(OptionError) as err:
        api.train(workspace=tmp_path, graphs=graphs, config_file=config)
    assert err.value.key == "threads" and Path(err.value.path) == config
    assert not (tmp_path / "runs").exists()


def test_a_finished_run_with_a_damaged_file_is_retrained_and_says_why(graphs, tmp_path, caplog):
    options = dict(epochs=1, batch_size=16, seed=7, device="cpu", threads=1)
    run = api.train(workspace=tmp_path, graphs=graphs, **options)
    assert "best.pt" in run.output.joinpath("manifest.json").read_text()  # the outputs are recorded
    weights = (run.output / "best.pt").read_bytes()
    (run.output / "best.pt").write_bytes(weights[: len(weights) // 2])  # truncated behind sgpred's back
    with caplog.at_level("WARNING", logger="sgpred"):
        again = api.train(workspace=tmp_path, graphs=graphs, **options)
    assert again.status == "done" and again.info["run"] == "trained"
    assert any("best.pt changed since it was written; rebuilding" in r.getMessage() for r in caplog.records)
    assert (run.output / "best.pt").read_bytes() == weights  # deterministic: the same weights again
    assert api.train(workspace=tmp_path, graphs=graphs, **options).status == "skipped"


def test_a_run_folder_being_written_by_another_process_is_refused_without_waiting(graphs, tmp_path):
    import subprocess
    import sys
    import time

    from sgpred.errors import DataError
    from sgpred.workspace import set_lock_wait

    run_dir = tmp_path / "runs" / "single-bs16"
    ready = tmp_path / "held"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time, pathlib; from sgpred.workspace import output_lock\n"
            "with output_lock(sys.argv[1]):\n"
            "    pathlib.Path(sys.argv[2]).touch(); time.sleep(60)",
            str(run_dir),
            str(ready),
        ]
    )
    try:
        deadline = time.monotonic() + 30
        while not ready.exists():
            assert holder.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        set_lock_wait(False)
        with pytest.raises(DataError, match="another sgpred"):
            api.train(workspace=tmp_path, graphs=graphs, epochs=1, batch_size=16, device="cpu", threads=1)
    finally:
        set_lock_wait(True)
        holder.kill()
        holder.wait()
    assert not (run_dir / "config.json").exists()
