"""A trained forecast run as a predictor: ``load_forecaster(run_dir).predict(cases) -> Forecast``.

The predictor reads the graphs the run was trained on (config.json's graphs path, or ``graphs``), the
run's relations, and best.pt; ``predict`` takes one scene's CaseShard (sgpred.forecast.cases), joins it
to that scene's graph windows (sgpred.forecast.model_data) and runs the model in batches of
``batch_size`` cases without gradients. Modes come sorted by probability, most probable first.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sgpred.errors import DataError
from sgpred.forecast.metrics import Forecast
from sgpred.forecast.model_data import forecast_samples
from sgpred.models import is_forecast_model, model_from_checkpoint
from sgpred.scene.reader import GraphsFolder, open_graphs
from sgpred.training.config import train_config_of
from sgpred.training.data import load_flat
from sgpred.training.loop import load_checkpoint
from sgpred.training.run_folder import config_model

DEFAULT_BATCH = 1024  # cases per forward pass


class Forecaster:
    """The model of a forecast run with the graphs it reads; ``predict`` per scene's cases."""

    def __init__(
        self, model: torch.nn.Module, graphs: GraphsFolder, relations: Any, name: str, batch_size: int
    ):
        self.model = model.eval()
        self.graphs = graphs
        self.relations = relations
        self.name = name
        self.batch_size = batch_size
        self._flat: tuple[str, Any] | None = None  # the last scene's graphs
        self._scenes = frozenset(graphs.index["scene"].astype(str).unique())

    def __repr__(self) -> str:
        return f"Forecaster({self.name!r}, {self.model!r})"

    def scene_graphs(self, scene: str, *, reload: bool = False):
        """The FlatGraphs of one scene (the run's relations), kept for the next call of the same scene."""
        if reload or self._flat is None or self._flat[0] != scene:
            if scene not in self._scenes:
                raise DataError(f"the run's graphs have no scene {scene!r}", path=self.graphs.root)
            self._flat = (scene, load_flat(self.graphs, [scene], store=False, relations=self.relations))
        return self._flat[1]

    @torch.no_grad()
    def predict(self, cases: Any):
        """CaseShard of C cases -> Forecast: (C, K, T, 2) trajectories in the target frame, (C, K)
        probabilities, both float32, modes by probability (highest first)."""
        k, t = int(self.model.modes), int(self.model.horizon)
        if len(cases.frame) == 0:
            return Forecast(np.zeros((0, k, t, 2), np.float32), np.zeros((0, k), np.float32))
        samples = forecast_samples(self.scene_graphs(cases.scene), [cases], split=cases.scene)
        trajectories, probabilities = [], []
        for rows in torch.arange(len(samples)).split(self.batch_size):
            traj, logits = self.model(samples.batch(rows))
            prob = torch.softmax(logits, dim=1)
            order = torch.argsort(prob, dim=1, descending=True, stable=True)
            trajectories.append(traj.gather(1, order.view(*order.shape, 1, 1).expand_as(traj)))
            probabilities.append(prob.gather(1, order))
        return Forecast(
            trajectories=torch.cat(trajectories).numpy().astype(np.float32),
            probabilities=torch.cat(probabilities).numpy().astype(np.float32),
        )


def load_forecaster(
    run_dir: str | Path, *, graphs: str | Path | None = None, batch_size: int = DEFAULT_BATCH
) -> Forecaster:
    """The predictor of the forecast run in ``run_dir`` (its best.pt); ``graphs``: the graphs folder
    its cases were cut from (default: the one it was trained on, else the workspace's beside runs/).
    A run of another model, or one without a checkpoint, is one DataError naming it."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.exists():
        raise DataError("not a run folder (no config.json)", path=run_dir)
    config = json.loads(config_path.read_text())
    model_kind = config_model(config)
    if not is_forecast_model(model_kind):
        raise DataError(
            f"not a forecast run (model {model_kind}); train one with --model forecast", path=run_dir
        )
    model = model_from_checkpoint(load_checkpoint(run_dir / "best.pt"))
    folder = open_graphs(_graphs_path(config, run_dir, graphs))
    return Forecaster(model, folder, train_config_of(config).relations, run_dir.name, batch_size)


def _graphs_path(config: dict, run_dir: Path, graphs: str | Path | None) -> Path:
    if graphs is not None:
        return Path(graphs)
    trained_on = Path(config.get("graphs", {}).get("path", ""))
    return trained_on if (trained_on / "manifest.json").exists() else run_dir.parent.parent / "graphs"
