"""The run folder's loss plot: integer epoch ticks, and each learning-rate drop marked."""

from __future__ import annotations

import matplotlib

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
