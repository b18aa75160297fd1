"""The forecasting baselines as predictors (``predict(cases) -> Forecast``), in the target frame.

They read only what a model may read: the observed history and the lanes ahead (never the future, nor
the recorded speed of the last step). The velocity is the last observed step's displacement over one
period, v = (h[H-1] - h[H-2]) / dt.

- ``ConstantVelocity`` (``cv``): one mode, p(t) = v t.
- ``ConstantAcceleration`` (``ca``): one mode along v's direction, s(t) = |v| t + a t^2 / 2 with the
  longitudinal acceleration a = (|v(H-1)| - |v(H-1-k)|) / (k dt) over the last k = ACCEL_STEPS steps
  (0.4 s: one step's difference of 10 Hz positions is mostly noise); a braking target stops where its
  speed reaches 0 instead of reversing.
- ``LaneConstantVelocity`` (``cv-lane``): one mode per lane hypothesis (up to 6, ranked by the
  hypotheses' probabilities, normalised to sum to 1): the target moves |v| t along the course of the
  hypothesis' centerline, starting where it is and in its heading: the centerline's displacement from
  its first point (the target's projection), rotated so that its first segment points along the
  target's heading. So the mode turns where the lane turns, but a car beside the centerline of a wide
  lanelet (DR_USA_Roundabout_FT's are up to 18 m wide; the projection can lie 7 m away, its direction
  tens of degrees off) neither jumps onto it nor heads off along its direction. (Moving along the
  centerline itself with the target's lateral offset kept was measured worse on interaction-full's
  validation split: minADE_1 2.44 m against 2.07 m, minFDE_6 3.67 against 3.65.) A case without a lane
  gets the constant-velocity mode. Modes are padded to 6 with copies of the first at probability 0, which no
  min-over-modes metric can prefer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sgpred.forecast.metrics import Forecast

if TYPE_CHECKING:
    from sgpred.forecast.cases import CaseShard

ACCEL_STEPS = 4
MODES = 6
CHUNK = 4096  # cases per vectorised step of the lane baseline (bounds memory)


def last_velocity(history: np.ndarray, period_s: float, back: int = 0) -> np.ndarray:
    """(C, 2) velocity of the observed step ``back`` steps before the last one (0: the last)."""
    h = history.shape[1]
    return (history[:, h - 1 - back] - history[:, h - 2 - back]) / period_s


def observed(cases: CaseShard) -> tuple[np.ndarray, float, np.ndarray]:
    """(history (C, H, 2) float64, period s, last velocity (C, 2)) of the cases."""
    hist = cases.history.numpy().astype(np.float64)
    return hist, cases.period_s, last_velocity(hist, cases.period_s)


def times(horizon: int, period_s: float) -> np.ndarray:
    """(T,) seconds after the last observed step of each future step."""
    return period_s * np.arange(1, horizon + 1)


def single_mode(trajectories: np.ndarray) -> Forecast:
    """A Forecast of one mode (C, T, 2) at probability 1."""
    c = len(trajectories)
    return Forecast(trajectories[:, None].astype(np.float32), np.ones((c, 1), np.float32))


class ConstantVelocity:
    name = "cv"
    title = "constant velocity"

    def predict(self, cases: CaseShard) -> Forecast:
        _, dt, v = observed(cases)
        t = times(cases.horizon, dt)
        return single_mode(v[:, None, :] * t[None, :, None])


class ConstantAcceleration:
    name = "ca"
    title = "constant acceleration"

    def predict(self, cases: CaseShard) -> Forecast:
        hist, dt, v = observed(cases)
        k = min(ACCEL_STEPS, hist.shape[1] - 2)
        speed = np.linalg.norm(v, axis=1)
        a = (
            (speed - np.linalg.norm(last_velocity(hist, dt, back=k), axis=1)) / (k * dt)
            if k > 0
            else 0 * speed
        )
        t = times(cases.horizon, dt)[None, :]
        stop = np.where(a < 0, speed / np.maximum(-a, 1e-9), np.inf)[:, None]  # when the speed reaches 0
        te = np.minimum(t, stop)
        s = speed[:, None] * te + 0.5 * a[:, None] * te**2
        direction = v / np.maximum(speed, 1e-9)[:, None]
        return single_mode(s[..., None] * direction[:, None, :])


class LaneConstantVelocity:
    name = "cv-lane"
    title = "constant velocity along the lane"

    def predict(self, cases: CaseShard) -> Forecast:
        _, dt, v = observed(cases)
        dist = np.linalg.norm(v, axis=1)[:, None] * times(cases.horizon, dt)[None, :]  # (C, T)
        lanes = cases.lanes.numpy().astype(np.float64)[:, :MODES]
        mask = cases.lane_mask.numpy()[:, :MODES]
        prob = np.where(mask, cases.lane_prob.numpy()[:, :MODES].astype(np.float64), 0.0)
        order = np.argsort(-prob, axis=1, kind="stable")  # most probable first (the stage ranks them so)
        lanes = np.take_along_axis(lanes, order[:, :, None, None], axis=1)
        mask, prob = np.take_along_axis(mask, order, axis=1), np.take_along_axis(prob, order, axis=1)
        parts = [along_lanes(lanes[i : i + CHUNK], dist[i : i + CHUNK]) for i in range(0, len(lanes), CHUNK)]
        c, t = dist.shape
        traj = np.concatenate(parts) if parts else np.zeros((0, lanes.shape[1], t, 2))
        cv = v[:, None, :] * times(cases.horizon, dt)[None, :, None]
        no_lane = ~mask.any(axis=1)
        traj[no_lane, 0] = cv[no_lane]
        mask[no_lane, 0], prob[no_lane, 0] = True, 1.0
        traj = np.where(mask[:, :, None, None], traj, traj[:, :1])  # absent modes: copies of the first
        prob = prob / np.maximum(prob.sum(axis=1, keepdims=True), 1e-12)
        out = np.repeat(traj[:, :1], MODES, axis=1)
        out[:, : traj.shape[1]] = traj
        p = np.zeros((c, MODES))
        p[:, : prob.shape[1]] = prob
        return Forecast(out.astype(np.float32), p.astype(np.float32))


def along_lanes(lanes: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(C, L, T, 2) positions ``dist`` (C, T) metres along each lane polyline ``lanes`` (C, L, P, 2),
    from the target (the origin) in its heading (+x): the lane's course from its first point, rotated so
    that its first segment points along +x (see the module docstring); past the last point the polyline
    is extended along its last segment."""
    seg = np.diff(lanes, axis=2)  # (C, L, P-1, 2)
    seg_len = np.linalg.norm(seg, axis=-1)
    arc = np.concatenate([np.zeros(lanes.shape[:2] + (1,)), np.cumsum(seg_len, axis=2)], axis=2)
    unit = seg / np.maximum(seg_len, 1e-9)[..., None]
    d = dist[:, None, :]  # (C, 1, T)
    idx = (arc[:, :, None, 1:-1] <= d[..., None]).sum(axis=-1)  # (C, L, T) segment of each distance
    start = np.take_along_axis(lanes, idx[..., None], axis=2)
    s0 = np.take_along_axis(arc, idx, axis=2)
    on_lane = start + (d - s0)[..., None] * np.take_along_axis(unit, idx[..., None], axis=2)
    rel = on_lane - lanes[:, :, :1]  # the course from the lane's first point
    c, s = unit[:, :, :1, 0], unit[:, :, :1, 1]  # cos, sin of the first segment's direction
    return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)


BASELINES: dict[str, Any] = {
    cls.name: cls for cls in (ConstantVelocity, LaneConstantVelocity, ConstantAcceleration)
}


def baseline(name: str):
    """The baseline predictor of ``name`` (cv, cv-lane, ca)."""
    return BASELINES[name]()
