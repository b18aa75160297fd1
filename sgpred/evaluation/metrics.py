"""Error metrics for acceleration prediction, and an accumulator that aggregates them correctly.

All functions take 1-D arrays of the same length N: ``pred`` and ``label`` in m/s^2, one entry per
predicted node. The accumulator keeps *sums* (count, sum |e|, sum e^2) per group, so the mean over a test
set split into uneven batches equals the mean over all its nodes; a mean of batch means would weight the
nodes of small batches more.

FDE_3 is the paper's displacement proxy: a constant acceleration error |a - a_label| held for
t = 3 s displaces the vehicle by |a - a_label| * t^2 / 2 metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

FDE_HORIZON_S = 3.0
ALL = "all"
EGO = "ego"
OTHERS = "others"
TYPE_PREFIX = "type:"
LOCATION_PREFIX = "location:"  # eval --by location (sgpred.evaluation.locations)
SCENE_PREFIX = "scene:"  # eval --by scene


def _errors(pred: np.ndarray, label: np.ndarray) -> np.ndarray:
    pred = np.asarray(pred, dtype=np.float64).reshape(-1)
    label = np.asarray(label, dtype=np.float64).reshape(-1)
    if pred.shape != label.shape:
        raise ValueError(f"pred {pred.shape} and label {label.shape} differ in length")
    return pred - label


def l1(pred: np.ndarray, label: np.ndarray) -> float:
    """Mean absolute error over N nodes (m/s^2); NaN for N = 0."""
    e = _errors(pred, label)
    return float(np.abs(e).mean()) if e.size else float("nan")


def mse(pred: np.ndarray, label: np.ndarray) -> float:
    """Mean squared error over N nodes ((m/s^2)^2); NaN for N = 0."""
    e = _errors(pred, label)
    return float(np.square(e).mean()) if e.size else float("nan")


def fde(pred: np.ndarray, label: np.ndarray, horizon_s: float = FDE_HORIZON_S) -> np.ndarray:
    """Per-node displacement error (m) after ``horizon_s`` seconds: |a - a_label| * t^2 / 2, shape (N,)."""
    return np.abs(_errors(pred, label)) * horizon_s**2 / 2.0


@dataclass(frozen=True)
class Metrics:
    """Aggregated errors of one group of nodes."""

    n: int
    l1: float
    mse: float
    fde3: float

    def as_dict(self) -> dict[str, float | int]:
        return {"n": self.n, "l1": self.l1, "mse": self.mse, "fde3": self.fde3}


@dataclass(frozen=True)
class Sums:
    """Sufficient statistics of one group: node count, sum of |e| and sum of e^2."""

    n: int = 0
    abs_sum: float = 0.0
    sq_sum: float = 0.0

    def __add__(self, other: Sums) -> Sums:
        return Sums(self.n + other.n, self.abs_sum + other.abs_sum, self.sq_sum + other.sq_sum)

    def metrics(self, horizon_s: float = FDE_HORIZON_S) -> Metrics:
        if self.n == 0:
            nan = float("nan")
            return Metrics(0, nan, nan, nan)
        mae = self.abs_sum / self.n
        return Metrics(self.n, mae, self.sq_sum / self.n, mae * horizon_s**2 / 2.0)


class MetricAccumulator:
    """Sums of errors per group across batches; ``results()`` turns them into means once, at the end.

    Groups: ``all``; ``type:<agent_type>`` when agent types are given; ``ego`` and ``others`` when
    ``is_ego`` is given.
    """

    def __init__(self, horizon_s: float = FDE_HORIZON_S) -> None:
        self.horizon_s = horizon_s
        self._sums: dict[str, Sums] = {}

    def _add(self, key: str, e: np.ndarray) -> None:
        if e.size == 0 and key != ALL:
            return  # a group exists once it has a node
        s = Sums(int(e.size), float(np.abs(e).sum()), float(np.square(e).sum()))
        self._sums[key] = self._sums.get(key, Sums()) + s

    def update(
        self,
        pred: np.ndarray,
        label: np.ndarray,
        agent_type: np.ndarray | None = None,
        is_ego: np.ndarray | None = None,
    ) -> None:
        """Add one batch: ``pred``, ``label`` (N,); ``agent_type`` (N,) str; ``is_ego`` (N,) bool."""
        e = _errors(pred, label)
        self._add(ALL, e)
        if agent_type is not None:
            types = np.asarray(agent_type).astype(str).reshape(-1)
            if types.shape != e.shape:
                raise ValueError(f"agent_type {types.shape} does not match pred {e.shape}")
            for t in np.unique(types):
                self._add(TYPE_PREFIX + str(t), e[types == t])
        if is_ego is not None:
            ego = np.asarray(is_ego, dtype=bool).reshape(-1)
            if ego.shape != e.shape:
                raise ValueError(f"is_ego {ego.shape} does not match pred {e.shape}")
            self._add(EGO, e[ego])
            self._add(OTHERS, e[~ego])

    def merge(self, other: MetricAccumulator) -> MetricAccumulator:
        """Add another accumulator's sums (e.g. from another worker)."""
        for key, s in other._sums.items():
            self._sums[key] = self._sums.get(key, Sums()) + s
        return self

    @property
    def sums(self) -> Mapping[str, Sums]:
        return dict(self._sums)

    def results(self) -> dict[str, Metrics]:
        """Metrics per group in report order (all, types alphabetically, ego, others)."""
        order = [ALL]
        order += sorted(k for k in self._sums if k.startswith(TYPE_PREFIX))
        order += [k for k in (EGO, OTHERS) if k in self._sums]
        return {k: self._sums[k].metrics(self.horizon_s) for k in order if k in self._sums}


# --------------------------------------------------------------- horizons and displacement (beyond the paper)


def horizon_metrics(pred: np.ndarray, label: np.ndarray, horizon_s: float) -> Metrics:
    """L1, MSE and FDE_h = L1 * h^2 / 2 of one label column at horizon ``horizon_s`` (the paper's FDE
    formula at that horizon: a constant acceleration error held for h seconds). ``fde3`` holds FDE_h."""
    e = _errors(pred, label)
    return Sums(int(e.size), float(np.abs(e).sum()), float(np.square(e).sum())).metrics(horizon_s)


def integrate_displacement(
    speed: np.ndarray, a_lon: np.ndarray, a_lat: np.ndarray, taus: np.ndarray
) -> np.ndarray:
    """(N, S, 2) displacement in the participant's frame at times ``taus`` (S,) s under a constant
    acceleration (a_lon, a_lat) from the velocity (speed, 0): p(tau) = v_0 tau + a tau^2 / 2."""
    tau = np.asarray(taus, dtype=np.float64)[None, :]
    speed, a_lon, a_lat = (np.asarray(v, dtype=np.float64).reshape(-1, 1) for v in (speed, a_lon, a_lat))
    along = speed * tau + a_lon * tau**2 / 2.0
    left = np.broadcast_to(a_lat * tau**2 / 2.0, along.shape)
    return np.stack([along, left], axis=-1)


def displacement_errors(predicted: np.ndarray, recorded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ADE, FDE) per node (N,), metres: the mean over the S steps, and the last step, of the distance
    between predicted and recorded displacements (N, S, 2); every step must be recorded."""
    dist = np.linalg.norm(np.asarray(predicted, np.float64) - np.asarray(recorded, np.float64), axis=-1)
    if dist.shape[1] == 0:
        nan = np.full(dist.shape[0], np.nan)
        return nan, nan
    return dist.mean(axis=1), dist[:, -1]
