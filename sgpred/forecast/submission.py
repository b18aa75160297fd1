"""The submission file: one predictor's forecasts of the scored cases in the INTERPRET layout, zipped.

The layout is the one the INTERPRET single-agent evaluation script reads (NeurIPS 2020 "Regular" /
"Generalizability" tracks, interaction-dataset/INTERPRET_challenge_regular_generalizability_track,
python/metrics.py): one CSV per scenario named ``<scenario>_sub.csv``, whose header starts with
``case_id, frame_id, timestamp_ms, track_id, agent_role, agent_type`` followed by the modes' positions
``x1, y1, ..., x6, y6`` (the script reads x at column 6 and y at 7, then further pairs); one row per
predicted frame of each case, the rows of a case together. Here the scenario is the location
(e.g. DR_USA_Roundabout_FT), positions are world coordinates (m, the map's frame), mode 1 is the most
probable, ``frame_id`` / ``timestamp_ms`` are the predicted frames' (the last observed one plus 1..T),
``agent_role`` is ``agent`` and ``agent_type`` ``car``. Fewer than six modes are repeated from mode 1 so
that every row has six pairs. The zip is written atomically: a path that cannot be written is refused
before any work, and no half-written file is left.
"""

from __future__ import annotations

import csv
import io
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from sgpred.forecast.cases import CaseShard, to_world
from sgpred.forecast.metrics import Forecast
from sgpred.io import atomic_path

MODES = 6
HEADER = ["case_id", "frame_id", "timestamp_ms", "track_id", "agent_role", "agent_type"] + [
    f"{axis}{m}" for m in range(1, MODES + 1) for axis in ("x", "y")
]


def world_modes(forecast: Forecast, cases: CaseShard) -> np.ndarray:
    """(C, 6, T, 2) world positions of the first six modes (fewer: mode 1 repeated)."""
    traj = np.asarray(forecast.trajectories, dtype=np.float64)[:, :MODES]
    if traj.shape[1] < MODES:
        traj = np.concatenate([traj, np.repeat(traj[:, :1], MODES - traj.shape[1], axis=1)], axis=1)
    c, k, t, _ = traj.shape
    origin = cases.origin.numpy().astype(np.float64)
    return to_world(traj.reshape(c, k * t, 2), origin).reshape(c, k, t, 2)


def case_rows(forecast: Forecast, cases: CaseShard) -> pd.DataFrame:
    """One row per predicted frame of each case, in HEADER's columns."""
    pos = world_modes(forecast, cases)  # (C, 6, T, 2)
    c, _, t, _ = pos.shape
    steps = np.arange(1, t + 1)
    period_ms = int(round(cases.period_s * 1000))
    assert cases.case_id is not None, "cases read through open_cases carry their ids"
    data: dict[str, object] = {
        "case_id": np.repeat(cases.case_id.numpy(), t),
        "frame_id": (cases.frame.numpy()[:, None] + steps).ravel(),
        "timestamp_ms": (cases.timestamp_ms.numpy()[:, None] + period_ms * steps).ravel(),
        "track_id": np.repeat([cases.track_ids[k] for k in cases.track.tolist()], t),
        "agent_role": "agent",
        "agent_type": "car",
    }
    xy = pos.transpose(0, 2, 1, 3).reshape(c * t, MODES * 2)  # per row: x1, y1, ..., x6, y6
    for j, name in enumerate(HEADER[6:]):
        data[name] = np.round(xy[:, j], 3)
    return pd.DataFrame(data, columns=HEADER)


def write_submission(path: str | Path, parts: Mapping[str, list[pd.DataFrame]]) -> dict[str, int]:
    """Zip one CSV per scenario (``parts``: scenario -> its scenes' row tables) at ``path``, atomically.
    Returns rows per scenario."""
    counts: dict[str, int] = {}
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for scenario in sorted(parts):
                table = pd.concat(parts[scenario], ignore_index=True)
                buf = io.StringIO()
                table.to_csv(buf, index=False, quoting=csv.QUOTE_MINIMAL, lineterminator="\n")
                zf.writestr(f"{scenario}_sub.csv", buf.getvalue())
                counts[scenario] = len(table)
    return counts
