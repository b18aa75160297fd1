"""The reports of the label columns beyond the paper's: ``eval --report horizons`` and ``--report lateral``.

Both read the evaluated runs' prediction tables (``sgpred.training.predict``): a run trained with
``--horizon`` / ``--lateral`` has a ``pred:<column>`` and ``label:<column>`` per label column (NaN where
the node has no label there); a run on the paper's ``y`` is the column ``a@1s`` with its ``pred`` and
``label`` (the paper's label is the 1-s speed change).

horizons: per run and label column a@h: L1, MSE and FDE_h = L1 h^2 / 2 (the paper's FDE formula at
that horizon) with the scene-bootstrap 95% interval of L1 (sgpred.evaluation.uncertainty), and beside
each run Zero and Mean (train), constants on the run's very nodes (Mean (train): the mean of that
column's labels over the run's own training split and target nodes).

lateral: per run and horizon: L1 and MSE of each component (a_lon, a_lat: the labels come from the
graphs), and the displacement errors in metres from integrating the predicted acceleration over the
horizon against the recorded positions (``future`` of graphs built with ``--lateral``):
p(tau) = v_0 tau + a tau^2 / 2 in the participant's frame, v_0 = (speed, 0), at the recorded frames
tau = dt, 2 dt, .., h; ADE the mean distance over those steps, FDE at h. A 1-D model (the paper's, or
``--horizon`` without ``--lateral``) predicts a_lon = its a and a_lat = 0 (it acts along the heading);
Zero is the constant-velocity prediction. Beside them, the formula |e| h^2 / 2 of the 2-D error.

Seeds: runs that differ only in their seed (sgpred.evaluation.run_results.seed_siblings) form one row,
mean ± std over the seeds, the interval over the seeds' mean L1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, SgpredError
from sgpred.evaluation.baselines import target_nodes
from sgpred.evaluation.metrics import displacement_errors, horizon_metrics, integrate_displacement
from sgpred.evaluation.run_results import RunResult, group_indices, seed_siblings
from sgpred.evaluation.uncertainty import few_mark, few_scenes_note, l1_interval
from sgpred.scene.targets import parse_target
from sgpred.training.config import train_config_of
from sgpred.training.predict import TARGET_LABEL, TARGET_PRED, load_run_split

PAPER_COLUMN = "a@1s"  # what a run on the paper's y predicts
KEYS = ["scene", "frame", "track_id"]
GROUP_COLUMNS = ("agent_type", "is_ego", "location")  # what eval --by groups the nodes by (beside scene)


def run_columns(r: RunResult) -> dict[str, pd.DataFrame]:
    """Label column -> (dataset, scene, frame, track_id, pred, label) of the nodes labelled there."""
    df = r.preds
    names = [c.removeprefix(TARGET_PRED) for c in df.columns if c.startswith(TARGET_PRED)]
    keep = ["dataset", *KEYS, *(c for c in GROUP_COLUMNS if c in df.columns)]  # eval --by's columns too
    if not names:
        return {PAPER_COLUMN: df[[*keep, "pred", "label"]]}
    out = {}
    for name in names:
        label = df[TARGET_LABEL + name]
        part = df.loc[label.notna(), keep].copy()
        part["pred"], part["label"] = df.loc[label.notna(), TARGET_PRED + name], label[label.notna()]
        out[name] = part.reset_index(drop=True)
    return out


def _horizon(name: str) -> float:
    return parse_target(name)[1]


def _groups(results: Sequence[RunResult]) -> list[tuple[str, list[RunResult]]]:
    """(row name, runs) per model row: a seed group's runs together, the other runs alone, in order."""
    models = [r for r in results if r.kind == "model"]
    siblings = seed_siblings(models)
    groups: dict[str, list[RunResult]] = {}
    for r in models:
        key = siblings[r.run].label if r.run in siblings else r.run
        groups.setdefault(key, []).append(r)
    return [(f"{runs[0].model} [{key}]", runs) for key, runs in groups.items()]


def _mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return math.nan, None
    return float(np.mean(vals)), (float(np.std(vals, ddof=1)) if len(vals) > 1 else None)


def _cell(values: Sequence[float], digits: int = 3) -> str:
    mean, sd = _mean_std(values)
    if not math.isfinite(mean):
        return ""
    return f"{mean:.{digits}f}" + ("" if sd is None else f" ± {sd:.{digits}f}")


@dataclass(frozen=True)
class Resampling:
    """eval's ``--bootstrap`` (resamples; 0: no interval column) and ``--ci`` (level) for these reports;
    ``shown``: the intervals written so far (for the few-scenes footnote)."""

    n: int = 1000
    level: float = 0.95
    shown: list = field(default_factory=list, compare=False)

    def header(self, what: str) -> list[str]:
        return [f"{what} {self.level * 100:g}% CI"] if self.n > 0 else []


def _interval(tables: Sequence[pd.DataFrame], boot: Resampling) -> list[str]:
    """The scene-bootstrap interval of L1 over the seeds' tables ("1 scene" when it has none); no cell
    when the interval is off."""
    if boot.n <= 0:
        return []
    ci = l1_interval(list(tables), n=boot.n, level=boot.level)
    boot.shown.append(ci)
    if ci.degenerate:
        return [f"{ci.scenes} scene{'' if ci.scenes == 1 else 's'}"]
    return [f"[{ci.lo:.3f}, {ci.hi:.3f}]{few_mark(ci)}"]  # as report.py writes an interval


def grouped_tables(
    tables: Sequence[pd.DataFrame], by: Sequence[str]
) -> list[tuple[str, list[pd.DataFrame], list[np.ndarray | None]]]:
    """(group, the tables' rows of it, their row positions; None: all) for "all" and, with eval's
    ``by``, each type, location or scene (``run_results.group_indices``) that one of the seeds' ``tables``
    holds."""
    if not by:
        return [("all", list(tables), [None] * len(tables))]
    per_table = [group_indices(df, by) for df in tables]
    names = list(dict.fromkeys(g for rows in per_table for g in rows))
    out = []
    none: np.ndarray = np.zeros(0, np.int64)
    for g in names:
        at: list[np.ndarray | None] = [None if g == "all" else rows.get(g, none) for rows in per_table]
        out.append((g, [df if i is None else df.iloc[i] for df, i in zip(tables, at, strict=True)], at))
    return out


def _few_notes(boot: Resampling) -> list[str]:
    return few_scenes_note(boot.shown)


def _markdown(title: str, header: Sequence[str], body: Sequence[Sequence[str]], notes: Sequence[str]) -> str:
    align = ["---" if k < 2 else "---:" for k in range(len(header))]
    lines = [f"**{title}**", "", "| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join([*lines, "", *notes]) + "\n"


# ------------------------------------------------------------------------------------------ horizons


def train_means(r: RunResult, column: str, runs: Path | None) -> dict[str, float] | None:
    """Mean (train) of ``column`` per dataset: its labels over the run's own training split and target
    nodes (as the paper's Mean (train) over y), or None when the run folder cannot be found."""
    run_dir = (runs or Path(".")) / r.run
    graphs = (r.config.get("graphs") or {}).get("path")
    if not (run_dir / "split.json").exists() or graphs is None:
        return None

    try:
        nodes = target_nodes(
            graphs, load_run_split(run_dir)["train"], target=str(r.config["target_resolved"]),
            every=train_config_of(r.config).every, part="train", columns=("dataset", "label"),
            label=None if column == PAPER_COLUMN and not (r.config.get("labels")) else column,
        )  # fmt: skip
    except (SgpredError, KeyError):
        return None
    return {str(k): float(v) for k, v in nodes.groupby("dataset")["label"].mean().items()}


def _constant_l1(tables: Sequence[pd.DataFrame], const: Sequence[Mapping[str, float] | None]) -> list[float]:
    out = []
    for df, c in zip(tables, const, strict=True):
        if c is None or not set(df["dataset"]) <= set(c):
            out.append(math.nan)
            continue
        pred = df["dataset"].map(c).to_numpy(np.float64)
        out.append(horizon_metrics(pred, df["label"].to_numpy(), 1.0).l1)
    return out


def horizon_rows(
    results: Sequence[RunResult],
    runs: Path | None = None,
    boot: Resampling | None = None,
    by: Sequence[str] = (),
) -> list[list[str]]:
    """The horizons report's cells: per model row and column (and with ``by`` per group: a Group cell
    after the model's), the model, Zero and Mean (train)."""
    boot = boot or Resampling()
    body = []
    for name, members in _groups(results):
        per_run = [run_columns(r) for r in members]
        columns = sorted({c for cols in per_run for c in cols if c.split("@")[0] == "a"}, key=_horizon)
        for column in columns:
            have = [(r, cols[column]) for r, cols in zip(members, per_run, strict=True) if column in cols]
            h = _horizon(column)
            means_by_run = [train_means(r, column, runs) for r, _ in have]
            for group, tables, _ in grouped_tables([df for _, df in have], by):
                ms = [horizon_metrics(df["pred"].to_numpy(), df["label"].to_numpy(), h) for df in tables]
                zero = [horizon_metrics(np.zeros(len(df)), df["label"].to_numpy(), h) for df in tables]
                means = _constant_l1(tables, means_by_run)
                seeds = str(len(have)) if len(have) > 1 else ""
                body.append([
                    name, *([group] if by else []), column, f"{h:g}", _cell([m.l1 for m in ms]), *_interval(tables, boot),
                    _cell([m.mse for m in ms]), _cell([m.fde3 for m in ms]), _cell([z.l1 for z in zero]),
                    _cell([z.mse for z in zero]), _cell([z.fde3 for z in zero]), _cell(means),
                    str(int(np.mean([m.n for m in ms]))), seeds,
                ])  # fmt: skip
    return body


HORIZON_LEFT = ["Model", "Target", "h (s)", "L1"]  # then the interval, when on
HORIZON_RIGHT = ["MSE", "FDE_h", "Zero L1", "Zero MSE", "Zero FDE_h", "Mean (train) L1", "nodes", "seeds"]
HORIZON_NOTES = (
    "L1, MSE in m/s^2, (m/s^2)^2; FDE_h = L1 h^2 / 2 (m), the paper's FDE formula at horizon h. Zero and "
    "Mean (train) (the column's mean over the run's training split) on the run's very nodes. L1 CI: "
    "scene bootstrap over the test scenes (eval --bootstrap, --ci). Seeds: mean ± std over runs that differ only in their seed.",
)


def format_horizons(rows: Sequence[Any] = (), *, results: Sequence[RunResult] = (), split: str = "test",
                    runs: str | Path | None = None, bootstrap: int = 1000, ci: float = 0.95,
                    by: Sequence[str] = (), **_: object) -> str:  # fmt: skip
    """``eval --report horizons``: Markdown table of every model run's label columns a@h (with eval's
    ``by``, a row per group too)."""
    boot = Resampling(bootstrap, ci)
    body = horizon_rows(results, None if runs is None else Path(runs), boot, by)
    header = _with_group(HORIZON_LEFT, by) + boot.header("L1") + HORIZON_RIGHT
    return _markdown(f"Horizons ({split} split)", header, body, [*HORIZON_NOTES, *_few_notes(boot)])


def _with_group(left: Sequence[str], by: Sequence[str]) -> list[str]:
    """The left columns with a Group column after Model when eval groups the rows (``by``)."""
    return [left[0], *(["Group"] if by else []), *left[1:]]


# ------------------------------------------------------------------------------------------- lateral


@dataclass
class Futures:
    """Per prediction row: speed at t, the recorded displacement (n, S, 2) and its mask, the lateral
    label columns (name -> (n,), NaN unlabelled), the frame period (ms)."""

    speed: np.ndarray
    future: np.ndarray
    future_mask: np.ndarray
    labels: dict[str, np.ndarray]
    period_ms: float


class FutureTables:
    """The graphs' recorded futures and lateral labels of scenes, read once per graphs folder and scene."""

    def __init__(self) -> None:
        self.tables: dict[tuple[str, str], tuple[pd.DataFrame, dict[str, np.ndarray]]] = {}

    def scene(self, graphs: str, scene: str) -> tuple[pd.DataFrame, dict[str, np.ndarray]]:
        key = (str(Path(graphs).resolve()), scene)
        if key not in self.tables:
            from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

            shard = open_graphs(graphs).shard(scene)
            fm = shard.future_mask
            if shard.future is None or fm is None or shard.y_targets is None or shard.y_targets_mask is None:
                raise DataError("the lateral report needs graphs built with --lateral", path=graphs)
            counts = (shard.node_ptr[1:] - shard.node_ptr[:-1]).numpy()
            keys = pd.DataFrame({
                "frame": np.repeat(shard.frame.numpy(), counts).astype(np.int64),
                "track_id": np.asarray(shard.track_ids, dtype=object)[shard.track.numpy()].astype(str),
            })  # fmt: skip
            y, m = shard.y_targets.numpy().astype(np.float64), shard.y_targets_mask.numpy()
            arrays = {
                f"label:{n}": np.where(m[:, k], y[:, k], np.nan) for k, n in enumerate(shard.targets or [])
            }
            arrays |= {"speed": shard.speed.numpy().astype(np.float64), "future": shard.future.numpy(),
                       "future_mask": fm.numpy()}  # fmt: skip
            self.tables[key] = (keys, arrays)
        return self.tables[key]

    def align(self, graphs: str, preds: pd.DataFrame, period_ms: float) -> Futures:
        """The futures of ``preds``' rows (every row must be a node of the graphs)."""
        parts: dict[str, list[np.ndarray]] = {}
        order = []
        for scene, rows in preds.groupby("scene", sort=False):
            keys, arrays = self.scene(graphs, str(scene))
            index = pd.Series(np.arange(len(keys)), index=pd.MultiIndex.from_frame(keys))
            at = index.reindex(pd.MultiIndex.from_arrays(
                [rows["frame"].astype(np.int64).to_numpy(), rows["track_id"].astype(str).to_numpy()]
            )).to_numpy()  # fmt: skip
            if np.isnan(at.astype(np.float64)).any():
                raise DataError(f"predictions of scene {scene} are not nodes of these graphs", path=graphs)
            for name, values in arrays.items():
                parts.setdefault(name, []).append(values[at.astype(np.int64)])
            order.append(rows.index.to_numpy())
        back = np.argsort(np.concatenate(order), kind="stable")
        cat = {name: np.concatenate(v)[back] for name, v in parts.items()}
        labels = {k: v for k, v in cat.items() if k.startswith("label:")}
        return Futures(cat["speed"], cat["future"], cat["future_mask"], labels, period_ms)


def _graphs_of(r: RunResult, graphs: str | Path | None) -> tuple[str, float]:
    """The graphs a run was scored on, and their frame period (ms) from the manifest."""
    from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

    path = str(graphs) if graphs is not None else str((r.config.get("graphs") or {}).get("path"))
    period = open_graphs(path).targets.get("frame_period_ms")
    if not isinstance(period, int | float) or isinstance(period, bool) or period <= 0:
        raise DataError("the lateral report needs graphs built with --lateral (one frame period)", path=path)
    return path, float(period)


def lateral_metrics(
    preds: pd.DataFrame,
    fut: Futures,
    h: float,
    lon: np.ndarray,
    lat: np.ndarray,
    rows: np.ndarray | None = None,
) -> dict:
    """L1 / MSE per component, ADE / FDE from the integration and the formula's FDE over horizon h, on
    the rows with both component labels and every step to h recorded (of ``rows``, positions, when
    given: one group of eval --by)."""
    steps = int(round(h * 1000.0 / fut.period_ms))
    y_lon, y_lat = fut.labels[f"label:a_lon@{h:g}s"], fut.labels[f"label:a_lat@{h:g}s"]
    ok = np.isfinite(y_lon) & np.isfinite(y_lat) & fut.future_mask[:, :steps].all(axis=1)
    if rows is not None:
        ok &= np.isin(np.arange(len(ok)), rows)
    taus = np.arange(1, steps + 1) * fut.period_ms / 1000.0
    disp = integrate_displacement(fut.speed[ok], lon[ok], lat[ok], taus)
    ade, fde = displacement_errors(disp, fut.future[ok, :steps])
    e_lon, e_lat = lon[ok] - y_lon[ok], lat[ok] - y_lat[ok]
    return {
        "n": int(ok.sum()), "l1_lon": float(np.abs(e_lon).mean()), "l1_lat": float(np.abs(e_lat).mean()),
        "mse_lon": float((e_lon**2).mean()), "mse_lat": float((e_lat**2).mean()),
        "ade": float(ade.mean()), "fde": float(fde.mean()),
        "fde_formula": float((np.hypot(e_lon, e_lat) * h**2 / 2.0).mean()),
        "table": pd.DataFrame({"dataset": preds["dataset"].to_numpy()[ok], "scene": preds["scene"].to_numpy()[ok],
                               "pred": np.hypot(e_lon, e_lat), "label": np.zeros(int(ok.sum()))}),
    }  # fmt: skip


def run_components(r: RunResult) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Horizon -> the run's predicted (a_lon, a_lat) per prediction row: its lateral columns, or a
    1-D run's a along the heading (a_lat = 0)."""
    df = r.preds
    cols = {c.removeprefix(TARGET_PRED) for c in df.columns if c.startswith(TARGET_PRED)}
    out: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for name in sorted(cols or {PAPER_COLUMN}, key=_horizon):
        component, h = name.split("@")[0], _horizon(name)
        pred = df[TARGET_PRED + name] if cols else df["pred"]
        if component == "a_lon" and f"a_lat@{h:g}s" in cols:
            out[h] = (pred.to_numpy(np.float64), df[f"{TARGET_PRED}a_lat@{h:g}s"].to_numpy(np.float64))
        elif component == "a" and not any(c.startswith("a_lon@") for c in cols):
            out[h] = (pred.to_numpy(np.float64), np.zeros(len(df)))
    return out


LATERAL_KEYS = ("l1_lon", "l1_lat", "mse_lon", "mse_lat", "ade", "fde", "fde_formula")


def lateral_rows(
    results: Sequence[RunResult],
    graphs: str | Path | None = None,
    boot: Resampling | None = None,
    by: Sequence[str] = (),
) -> list[list[str]]:
    """The lateral report's cells: per model row and horizon (and with ``by`` per group: a Group cell
    after the model's), the model and Zero (constant velocity)."""
    boot = boot or Resampling()
    tables = FutureTables()
    body: list[list[str]] = []
    for name, members in _groups(results):
        per_run = []
        for r in members:
            path, period = _graphs_of(r, graphs)
            fut = tables.align(path, r.preds.reset_index(drop=True), period)
            per_run.append((r, fut, run_components(r)))
        for h in sorted({h for _, _, comps in per_run for h in comps}):
            have = [(r, fut, comps[h]) for r, fut, comps in per_run if h in comps]
            frames = [r.preds.reset_index(drop=True) for r, _, _ in have]
            for group, _, masks in grouped_tables(frames, by):
                _lateral_group(body, name, group if by else None, h, have, frames, masks, boot)
    return body


def _lateral_group(
    body: list[list[str]],
    name: str,
    group: str | None,
    h: float,
    have: list,
    frames: list[pd.DataFrame],
    masks: list[np.ndarray | None],
    boot: Resampling,
) -> None:
    """The model's and Zero's rows of one horizon and group (None: no Group cell) appended to ``body``."""
    runs = list(zip(frames, have, masks, strict=True))
    model = [lateral_metrics(df, fut, h, pl[0], pl[1], rows=m) for df, (_, fut, pl), m in runs]
    zero = [np.zeros(len(fut.speed)) for _, (_, fut, _), _ in runs]
    zeros = [
        lateral_metrics(df, fut, h, z, z, rows=m) for (df, (_, fut, _), m), z in zip(runs, zero, strict=True)
    ]
    seeds = str(len(have)) if len(have) > 1 else ""
    zero_name = "Zero (constant velocity) [" + name.rsplit(" [", 1)[-1]
    for label, ms in ((name, model), (zero_name, zeros)):
        cells = [label, *([] if group is None else [group]), f"{h:g}"]
        cells += [_cell([m[k] for m in ms]) for k in LATERAL_KEYS]
        cells += _interval([m["table"] for m in ms], boot)
        body.append([*cells, str(int(np.mean([m["n"] for m in ms]))), seeds])


LATERAL_LEFT = ["Model", "h (s)", "L1 lon", "L1 lat", "MSE lon", "MSE lat", "ADE (m)", "FDE (m)",
                "FDE formula (m)"]  # fmt: skip
LATERAL_NOTES = (
    "Components in the participant's frame at t (m/s^2); ADE / FDE: the predicted acceleration integrated "
    "over h from v_0 = (speed, 0) against the recorded positions (m); FDE formula: |e| h^2 / 2 of the 2-D "
    "error e. A 1-D model acts along the heading (a_lat = 0); Zero: constant velocity. error CI: "
    "scene bootstrap of the mean 2-D acceleration error |e|. Seeds: mean ± std over runs that differ only in their seed.",
)


def format_lateral(rows: Sequence[Any] = (), *, results: Sequence[RunResult] = (), split: str = "test",
                   graphs: str | Path | None = None, bootstrap: int = 1000, ci: float = 0.95,
                   by: Sequence[str] = (), **_: object) -> str:  # fmt: skip
    """``eval --report lateral``: Markdown table per model run and horizon (graphs built with --lateral;
    with eval's ``by``, a row per group too)."""
    boot = Resampling(bootstrap, ci)
    body = lateral_rows(results, graphs, boot, by)
    header = _with_group(LATERAL_LEFT, by) + boot.header("error") + ["nodes", "seeds"]
    notes = [*LATERAL_NOTES, *_few_notes(boot)]
    return _markdown(f"Lateral component ({split} split)", header, body, notes)
