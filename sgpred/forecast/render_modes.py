"""``sgpred render --forecast RUN``: a frame's forecasts over the scene graph.

For every case whose last observed frame is the rendered frame: its observed history (grey), its
ground-truth future (black, dashed) and the run's K predicted modes (one colour per target, opacity by
probability), each mode's end labelled with its probability. Everything is drawn in world coordinates
(the cases' target frames turned back with their origins).
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from sgpred.errors import DataError

MODE_COLOURS = ("#e6550d", "#756bb1", "#31a354", "#3182bd", "#de2d26", "#636363")


def frame_cases(cases_dir: Path, scene: str, frame: int) -> Any:
    """The CaseShard of ``scene``'s cases whose last observed frame is ``frame`` (DataError if none)."""
    import torch

    from sgpred.forecast.cases import open_cases  # lazy: keeps pandas out of this module's import

    shard = open_cases(cases_dir).shard(scene)
    rows = torch.nonzero(shard.frame == frame).squeeze(1)
    if len(rows) == 0:
        frames = sorted(set(shard.frame.tolist()))
        shown = ", ".join(map(str, frames[:8])) + (" ..." if len(frames) > 8 else "")
        raise DataError(
            f"scene {scene!r} has no forecast case at frame {frame} (cases at {shown})", path=cases_dir
        )
    count = len(shard.frame)
    values = {
        f.name: getattr(shard, f.name).index_select(0, rows)
        for f in fields(shard)
        if isinstance(getattr(shard, f.name), torch.Tensor) and len(getattr(shard, f.name)) == count
    }
    return replace(shard, **values)


def draw_forecast(ax, run_dir: Path, cases_dir: Path, scene: str, frame: int) -> list:
    """Draw the forecasts of the frame's cases (see the module docstring); returns the artists."""
    from sgpred.forecast.cases import to_world  # lazy: keeps pandas out of this module's import

    # lazy: keeps pandas, torch out of this module's import
    from sgpred.forecast.predict import load_forecaster

    cases = frame_cases(cases_dir, scene, frame)
    forecast = load_forecaster(run_dir).predict(cases)
    origin = cases.origin.numpy().astype(np.float64)
    c, k, t, _ = forecast.trajectories.shape
    modes = to_world(forecast.trajectories.reshape(c, k * t, 2).astype(np.float64), origin).reshape(
        c, k, t, 2
    )
    truth = to_world(cases.future.numpy().astype(np.float64), origin)
    history = to_world(cases.history.numpy().astype(np.float64), origin)
    artists: list = []
    for i in range(c):
        colour = MODE_COLOURS[i % len(MODE_COLOURS)]
        seen, known = history[i][cases.history_mask[i].numpy()], truth[i][cases.future_mask[i].numpy()]
        artists += ax.plot(seen[:, 0], seen[:, 1], color="#7f7f7f", lw=1.6, zorder=6)
        artists += ax.plot(known[:, 0], known[:, 1], color="black", lw=1.4, ls="--", zorder=7)
        top = float(forecast.probabilities[i].max()) or 1.0
        for m in range(k):
            p = float(forecast.probabilities[i, m])
            path = np.vstack([seen[-1:], modes[i, m]]) if len(seen) else modes[i, m]
            alpha = 0.25 + 0.75 * p / top
            artists += ax.plot(path[:, 0], path[:, 1], color=colour, lw=1.2, alpha=alpha, zorder=8)
            artists.append(ax.text(*path[-1], f"{p:.2f}", fontsize=5.5, color=colour, alpha=alpha, zorder=9))
    artists += _legend(ax, run_dir.name)
    _include(ax, np.concatenate([modes.reshape(-1, 2), truth.reshape(-1, 2)]))
    return artists


def _legend(ax, run: str) -> list:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="#7f7f7f", lw=1.6, label="observed"),
        Line2D([], [], color="black", lw=1.4, ls="--", label="ground truth"),
        Line2D([], [], color=MODE_COLOURS[0], lw=1.2, label=f"{run}: modes (probability)"),
    ]
    return [ax.legend(handles=handles, loc="upper right", fontsize=6, framealpha=0.8)]


def _include(ax, points: np.ndarray) -> None:
    """Widen the view (keeping its aspect) so that the drawn trajectories are inside it."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    lo, hi = points.min(axis=0) - 3.0, points.max(axis=0) + 3.0
    ax.set_xlim(min(x0, lo[0]), max(x1, hi[0]))
    ax.set_ylim(min(y0, lo[1]), max(y1, hi[1]))


def forecast_run(runs_dir: Path, run: str | Path) -> Path:
    """A forecast run given by name (a folder of ``runs_dir``) or path; DataError when it is neither."""
    path = Path(run)
    if not (path / "config.json").exists():
        path = runs_dir / str(run)
    if not (path / "config.json").exists():
        raise DataError(f"no run {str(run)!r} (looked in {runs_dir})", path=path)
    return path
