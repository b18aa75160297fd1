"""The predict stage: a trained run's predictions as a table for users (``api.predict``, ``sgpred predict``).

One row per predicted node (a labelled target node of the split), the columns::

    dataset, scene, frame, track, type, is_ego, pred, label[, the run kind's own columns]

``track`` is the participant's track id (a string, as in the track table), ``type`` its agent type
name (sgpred.tracks.AGENT_TYPES), ``pred`` and ``label`` the acceleration a (m/s²) of the run's
primary label column. A run kind with more outputs adds its own columns after ``label``, named
``pred:<column>`` and ``label:<column>`` (``train --horizon all``: ``pred:a@2s``; ``--lateral``:
``pred:a_lat@1s``; NaN where that column has no label). They come from
``sgpred.training.predict.predict_run``, the one prediction path eval uses too, so a new run kind
(a forecasting run's K modes) adds its columns there and neither this table nor its callers change.

It sits beside eval because it answers the same questions first: which run (a model run, finished
unless asked otherwise), which graphs (the run's own, or ``graphs`` of another workspace: other data,
``split`` all) and which split.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import DataError, OptionError, UsageError
from sgpred.evaluation.baselines import is_baseline
from sgpred.evaluation.evaluate import unfinished_epochs
from sgpred.evaluation.options import PredictOptions
from sgpred.evaluation.other_data import foreign
from sgpred.forecast.cases import open_cases, to_world
from sgpred.forecast.scoring import run_entry, split_scenes
from sgpred.forecast.submission import world_modes
from sgpred.io import atomic_path, check_writable
from sgpred.results import StageResult
from sgpred.training.predict import load_run_config, load_run_split, predict_run
from sgpred.training.run_folder import is_forecast_run

if TYPE_CHECKING:
    import pandas as pd

    from sgpred.workspace import Workspace

# predict_run's key columns -> the table's names; every other column of predict_run follows ``label``
PUBLIC_NAMES = {"track_id": "track", "agent_type": "type"}
TABLE_COLUMNS = ("dataset", "scene", "frame", "track", "type", "is_ego", "pred", "label")
FORMATS = {".parquet": "parquet", ".csv": "csv"}
STDOUT = "-"


def find_run(runs_dir: Path, run: str | Path) -> Path:
    """The model run folder ``run`` names: a folder with a config.json, else ``runs_dir/run``."""
    path = Path(run)
    if not (path.is_dir() and (path / "config.json").exists()):
        path = runs_dir / str(run)
    if not (path / "config.json").exists():
        found = runs_dir.glob("*/config.json") if runs_dir.is_dir() else []
        names = sorted(c.parent.name for c in found if not is_baseline(c.parent))
        hint = f" (runs there: {', '.join(names[:6])}{' ...' if len(names) > 6 else ''})" if names else ""
        raise DataError(f"no such run (no config.json){hint}; train one with `sgpred train`", path=path)
    if is_baseline(path):
        raise UsageError("is a baseline (a constant); predict takes a model run of `sgpred train`", path=path)
    return path


def output_format(out: str | Path | None) -> str | None:
    """parquet or csv by ``out``'s suffix (``-``: csv on standard output); None for no file."""
    if out is None:
        return None
    if str(out) == STDOUT:
        return "csv"
    fmt = FORMATS.get(Path(out).suffix.lower())
    if fmt is None:
        raise OptionError(
            "out", f"must end in .parquet or .csv (or be - for CSV on stdout), not {str(out)!r}"
        )
    return fmt


def prediction_table(preds: pd.DataFrame) -> pd.DataFrame:
    """predict_run's frame with the public names, keys first; the run kind's own columns follow."""
    table = preds.rename(columns=PUBLIC_NAMES)
    rest = [c for c in table.columns if c not in TABLE_COLUMNS]
    return table[[*TABLE_COLUMNS, *rest]].reset_index(drop=True)


def _given_graphs(run_dir: Path, graphs: Path | None, split: str) -> tuple[list[str] | None, list[str]]:
    """(the scenes to predict, warnings) on ``graphs`` given for a run, checked: its layout, then whether
    they are other data (none of the run's scenes there: all their scenes, with ``split`` all) or its
    own (None: predict_run takes the run's split); a note when they are another build than its own."""
    if graphs is None:
        return None, []
    from sgpred.scene.reader import (  # lazy: keeps torch out of this module's import
        check_same_layout,
        open_graphs,
    )

    folder, trained = open_graphs(graphs), load_run_config(run_dir)["graphs"]
    check_same_layout(folder, trained, what=f"run {run_dir.name}")
    warnings = []
    if trained.get("fingerprint") not in (None, folder.fingerprint):
        warnings.append(f"the graphs at {graphs} are not the build run {run_dir.name} was trained on")
    have = set(folder.index["scene"].astype(str).unique())
    if not foreign(load_run_split(run_dir), have, what=f"run {run_dir.name}", path=graphs):
        return None, warnings
    if split != "all":
        raise OptionError(
            "split", f"is {split}, but the graphs share none of run {run_dir.name}'s scenes (other data): "
            "predict all their scenes with split all",
        )  # fmt: skip
    return sorted(have), warnings


def _check_run(run_dir: Path, options: PredictOptions) -> list[str]:
    """Refuse a run without a checkpoint, or unfinished unless asked; the warnings for one included."""
    config = load_run_config(run_dir)
    if not (run_dir / "best.pt").exists():
        raise DataError("run has no checkpoint (best.pt); it has not finished an epoch", path=run_dir)
    where = unfinished_epochs(run_dir, config)
    if where is None:
        return []
    if not options.include_unfinished:
        raise UsageError(
            f"run is unfinished ({where}); resume it with `sgpred train --resume`, or predict its best.pt "
            "so far with --include-unfinished",
            path=run_dir,
        )
    return [f"{run_dir.name} is unfinished ({where}): these are the predictions of its best.pt so far"]


def run_predict(
    ws: Workspace,
    run: str | Path,
    options: PredictOptions,
    *,
    runs: str | Path | None = None,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
) -> StageResult:
    """Predict ``run`` (a name in ``runs``, default WORKSPACE/runs, or a folder) and write the table to
    ``out`` (.parquet / .csv; ``-``: CSV text in ``info["text"]``; None: no file). Everything that can
    be refused is, before the model runs; the file is written whole or not at all."""
    start = time.perf_counter()
    fmt = output_format(out)
    if fmt is not None and out is not None and str(out) != STDOUT:
        check_writable(out, folder=False)
    run_dir = find_run(Path(runs) if runs is not None else ws.runs, run)
    warnings = _check_run(run_dir, options)
    graphs_dir = None if graphs is None else Path(graphs)
    scenes, notes = _given_graphs(run_dir, graphs_dir, options.split)
    warnings += notes
    if is_forecast_run(run_dir):
        table = forecast_table(ws, run_dir, options.split, graphs_dir)
    else:
        preds = predict_run(run_dir, graphs_dir, options.split, options.device, scenes=scenes)
        table = prediction_table(preds)
    info: dict[str, Any] = {"run": run_dir.name, "split": options.split, "format": fmt, "table": table}
    info.update(stdout=str(out) == STDOUT, columns=list(table.columns))
    if str(out) == STDOUT:
        info["text"] = table.to_csv(index=False)
    elif out is not None:
        with atomic_path(out) as tmp:
            table.to_parquet(tmp, index=False) if fmt == "parquet" else table.to_csv(tmp, index=False)
    return StageResult(
        stage="predict",
        status="done",
        output=Path(out) if out is not None and str(out) != STDOUT else run_dir,
        counts=_counts(table),
        warnings=tuple(warnings),
        elapsed_s=time.perf_counter() - start,
        info=info,
    )


FORECAST_COLUMNS = ("dataset", "scene", "frame", "track", "case_id", "mode", "probability", "step")


def forecast_table(ws: Workspace, run_dir: Path, split: str, graphs: Path | None) -> pd.DataFrame:
    """A forecast run's predictions on the cases of ``split`` (cut when missing, as eval does): one row
    per case, mode and predicted step, in world coordinates (m)::

        dataset, scene, frame, track, case_id, mode, probability, step, future_frame, x, y, label_x, label_y

    ``frame`` is the case's last observed frame, ``mode`` 1 the most probable (its ``probability``),
    ``step`` 1..T the predicted frame ``future_frame`` = frame + step; ``label_x`` / ``label_y`` the
    recorded position there (NaN where the track was not observed). ``graphs``: the scene graphs the
    cases are cut from (default the run's own)."""
    import numpy as np
    import pandas as pd

    from sgpred.forecast.stage import ensure_cases  # lazy: read when called (tests replace it)

    folder = open_cases(ensure_cases(ws, graphs=graphs).output)
    entry = run_entry(run_dir, graphs=graphs)
    parts = []
    for scene in split_scenes(folder, split):
        cases = folder.shard(scene)
        forecast = entry.predictor.predict(cases)
        pos = world_modes(forecast, cases)  # (C, 6, T, 2), the most probable first
        c, k, steps, _ = pos.shape
        truth = to_world(cases.future.numpy().astype(np.float64), cases.origin.numpy().astype(np.float64))
        truth[~cases.future_mask.numpy()] = np.nan
        assert cases.case_id is not None  # a cases shard's (sgpred.forecast.cases)
        prob = np.zeros((c, k))
        given = np.asarray(forecast.probabilities)[:, :k]
        prob[:, : given.shape[1]] = given
        frame = cases.frame.numpy()
        shape = (c, k, steps)
        parts.append(pd.DataFrame({
            "dataset": cases.dataset, "scene": scene,
            "frame": np.broadcast_to(frame[:, None, None], shape).ravel(),
            "track": np.broadcast_to(np.array([cases.track_ids[i] for i in cases.track.tolist()])[:, None, None], shape).ravel(),
            "case_id": np.broadcast_to(cases.case_id.numpy()[:, None, None], shape).ravel(),
            "mode": np.broadcast_to(np.arange(1, k + 1)[None, :, None], shape).ravel(),
            "probability": np.broadcast_to(prob[:, :, None], shape).ravel(),
            "step": np.broadcast_to(np.arange(1, steps + 1)[None, None, :], shape).ravel(),
            "future_frame": (frame[:, None, None] + np.arange(1, steps + 1)[None, None, :]).repeat(k, axis=1).ravel(),
            "x": pos[..., 0].ravel(), "y": pos[..., 1].ravel(),
            "label_x": np.broadcast_to(truth[:, None, :, 0], shape).ravel(),
            "label_y": np.broadcast_to(truth[:, None, :, 1], shape).ravel(),
        }))  # fmt: skip
    return pd.concat(parts, ignore_index=True)


def _counts(table: pd.DataFrame) -> dict[str, int]:
    """Rows, and the scenes, graphs (scene, frame) and participants (scene, track) they cover."""
    return {
        "rows": len(table),
        "scenes": int(table["scene"].nunique()),
        "graphs": int(table[["scene", "frame"]].drop_duplicates().shape[0]),
        "tracks": int(table[["scene", "track"]].drop_duplicates().shape[0]),
    }
