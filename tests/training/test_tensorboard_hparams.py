"""``--log tensorboard``: the run's hparams with its final metrics when training ends, and the test
metrics once eval computes them.

The tensorboard package is an extra that this venv may lack: the tests put a recording SummaryWriter in
place of ``torch.utils.tensorboard`` (what sgpred calls of it is the same API: add_scalar, add_hparams,
flush, close). With the package installed, ``test_with_the_real_package`` also reads the event files."""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import pytest

from sgpred.synth.graphs import make_graphs_folder
from sgpred.training.config import TrainConfig
from sgpred.training.loop import train


class FakeWriter:
    """Records what sgpred writes; ``FakeWriter.made`` every writer made, in order."""

    made: list[FakeWriter] = []

    def __init__(self, log_dir: str, purge_step: int | None = None):
        self.log_dir = Path(log_dir)
        self.scalars: list[tuple[str, float, int]] = []
        self.hparams: list[tuple[dict[str, Any], dict[str, float], str | None]] = []
        self.closed = False
        FakeWriter.made.append(self)

    def add_scalar(self, tag: str, value: float, global_step: int) -> None:
        self.scalars.append((tag, float(value), int(global_step)))

    def add_hparams(self, hparam_dict: dict, metric_dict: dict, run_name: str | None = None) -> None:
        assert all(isinstance(v, bool | int | float | str) for v in hparam_dict.values()), hparam_dict
        self.hparams.append((dict(hparam_dict), dict(metric_dict), run_name))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def fake_tensorboard(monkeypatch):
    module = types.ModuleType("torch.utils.tensorboard")
    module.SummaryWriter = FakeWriter  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", module)
    FakeWriter.made = []
    return FakeWriter


@pytest.fixture
def workspace(tmp_path: Path) -> Path:
    make_graphs_folder(tmp_path / "graphs", scenes=8, frames=12, dataset="interaction")
    return tmp_path


def test_training_logs_its_hparams_with_its_final_metrics(fake_tensorboard, workspace: Path):
    result = train(
        TrainConfig(epochs=2, threads=1, log="tensorboard"), workspace / "graphs", workspace / "runs"
    )
    run_dir = result.run_dir
    writers = [w for w in fake_tensorboard.made if w.log_dir == run_dir]
    assert writers and all(w.closed for w in writers)
    epochs = [s for w in writers for s in w.scalars if s[0] == "loss/val_l1"]
    assert [step for _, _, step in epochs] == [1, 2]
    ((hparams, metrics, run_name),) = [h for w in writers for h in w.hparams]
    assert hparams["model"] == "single" and hparams["lr"] == pytest.approx(1e-3) and hparams["epochs"] == 2
    assert hparams["log"] == "tensorboard" and isinstance(hparams["fractions"], str)  # a list, as text
    assert metrics["hparam/best_val_l1"] == pytest.approx(result.summary["best_val_l1"])
    assert metrics["hparam/epochs_run"] == 2 and run_name == "hparams"


def test_eval_logs_the_test_metrics_of_a_logged_run(fake_tensorboard, workspace: Path):
    from sgpred import api

    logged = train(
        TrainConfig(epochs=1, threads=1, log="tensorboard"), workspace / "graphs", workspace / "runs"
    )
    train(TrainConfig(epochs=1, threads=1, name="plain"), workspace / "graphs", workspace / "runs")
    fake_tensorboard.made = []
    result = api.evaluate(workspace=workspace, device="cpu", bootstrap=0)
    row = next(r for r in result.info["rows"] if r["run"] == logged.run_dir.name)
    (writer,) = fake_tensorboard.made  # the logged run only; the plain one gets none
    assert writer.log_dir == logged.run_dir / "eval" and writer.closed
    best = logged.summary["best_epoch"]
    scalars = {tag: (value, step) for tag, value, step in writer.scalars}
    assert scalars["test/l1"] == (pytest.approx(row["l1"]), best)
    assert scalars["test/mse"] == (pytest.approx(row["mse"]), best)
    ((hparams, metrics, _),) = writer.hparams
    assert hparams["name"] == logged.run_dir.name
    assert metrics["hparam/test_l1"] == pytest.approx(row["l1"])
    assert metrics["hparam/best_val_l1"] == pytest.approx(logged.summary["best_val_l1"])


def test_with_the_real_package(workspace: Path):
    pytest.importorskip("tensorboard", reason="the tensorboard extra is not installed")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from sgpred import api

    logged = train(
        TrainConfig(epochs=1, threads=1, log="tensorboard"), workspace / "graphs", workspace / "runs"
    )
    api.evaluate(workspace=workspace, device="cpu", bootstrap=0)
    (events,) = (logged.run_dir / "eval").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    assert "test/l1" in acc.Tags()["scalars"]
    assert list((logged.run_dir / "hparams").glob("events.out.tfevents.*"))
