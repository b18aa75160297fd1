"""The run folder's loss plot: integer epoch ticks, and each learning-rate drop marked."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from sgpred.training.run_folder import plot_loss  # noqa: E402


def test_loss_plot_has_integer_epoch_ticks_and_marks_lr_drops(tmp_path, monkeypatch):
    history = [
        {"epoch": e, "train_l1": 1.0 / e, "val_l1": 1.1 / e + (0.05 if e > 3 else 0.0), "lr": lr}
        for e, lr in zip(range(1, 8), [1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-5, 1e-5], strict=True)
    ]
    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figures.append(fig), close(fig)))
    plot_loss(tmp_path, history, "run")
    assert (tmp_path / "loss.png").read_bytes()[:4] == b"\x89PNG"
    ax = figures[0].axes[0]
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    drops = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert sorted(float(line.get_xdata()[0]) for line in drops) == [4.0, 6.0]
    assert [t.get_text() for t in ax.texts] == ["lr 1e-04", "lr 1e-05"]
    assert "lr drop" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_loss_plot_has_the_baselines_of_the_training_split(tmp_path, monkeypatch):
    """A run's loss.png has the Zero and Mean (train) baselines' validation L1 as horizontal lines, at
    the values the run's own predictions' labels give (Zero: mean |label| on val; Mean (train): mean
    |label - mean train label| on val)."""
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import build_config
    from sgpred.training.loop import train
    from sgpred.training.predict import predict_run

    graphs = make_graphs_folder(tmp_path / "graphs", scenes=5, frames=40, seed=3)
    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figures.append(fig), close(fig)))
    run = train(
        build_config(epochs=1, batch_size=16, seed=7, device="cpu"), graphs, tmp_path / "runs"
    ).run_dir
    val = predict_run(run, split="val")["label"]
    mean = predict_run(run, split="train")["label"].mean()
    want = {"Zero": val.abs().mean(), "Mean (train)": (val - mean).abs().mean()}
    ax = figures[-1].axes[0]
    flat = {line.get_label(): line for line in ax.get_lines() if line.get_linestyle() == "-."}
    assert len(flat) == 2
    for name, value in want.items():
        (label,) = [k for k in flat if k.startswith(f"{name} baseline")]
        ydata = flat[label].get_ydata()
        assert ydata[0] == ydata[1] == pytest.approx(value, rel=1e-5) and f"({value:.3f})" in label
    assert sum("baseline" in t.get_text() for t in ax.get_legend().get_texts()) == 2


def test_loss_plot_without_baselines_draws_none(tmp_path, monkeypatch):
    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figures.append(fig), close(fig)))
    plot_loss(tmp_path, [{"epoch": 1, "train_l1": 1.0, "val_l1": 1.0, "lr": 1e-3}], "run", {})
    assert not [line for line in figures[0].axes[0].get_lines() if line.get_linestyle() == "-."]
