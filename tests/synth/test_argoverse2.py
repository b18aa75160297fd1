"""Synthetic Argoverse 2 scenarios: the released layout and schema, determinism, plausible traffic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from sgpred.errors import OptionError
from sgpred.synth import argoverse2 as syn

REAL_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, syn.SynthResult]:
    root = tmp_path_factory.mktemp("av2-synth")
    return root, syn.generate_argoverse2(root, scenarios=3, seed=7, splits=("train", "val", "test"))


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout_per_split(written):
    root, res = written
    assert sorted(res.scenarios) == ["test", "train", "val"] and all(
        len(v) == 1 for v in res.scenarios.values()
    )
    for split, [sid] in res.scenarios.items():
        folder = root / split / sid
        assert sorted(p.name for p in folder.iterdir()) == [
            f"log_map_archive_{sid}.json",
            f"scenario_{sid}.parquet",
        ]
        df = pd.read_parquet(folder / f"scenario_{sid}.parquet")
        assert set(df["scenario_id"]) == {sid} and df["timestep"].max() == (49 if split == "test" else 109)
        assert (df["observed"] == (df["timestep"] < 50)).all()
        assert df["num_timestamps"].iloc[0] == df["timestep"].nunique()
        end = df["start_timestamp"].iloc[0] + (df["num_timestamps"].iloc[0] - 1) * 1e8
        assert df["end_timestamp"].iloc[0] == pytest.approx(end)
    assert res.rows == sum(pq.read_metadata(p).num_rows for p in root.rglob("scenario_*.parquet"))


def test_schema_and_map_keys_match_the_release(written, shared_data):
    root, _ = written
    real = shared_data / "argoverse2" / "forecasting" / REAL_ID
    mine = next(root.rglob("scenario_*.parquet"))
    assert (
        pq.read_schema(mine).remove_metadata()
        == pq.read_schema(real / f"scenario_{REAL_ID}.parquet").remove_metadata()
    )
    doc = json.loads(next(root.rglob("log_map_archive_*.json")).read_text())
    ref = json.loads((real / f"log_map_archive_{REAL_ID}.json").read_text())
    assert sorted(doc) == sorted(ref)
    assert list(next(iter(doc["lane_segments"].values()))) == list(next(iter(ref["lane_segments"].values())))
    assert sorted(next(iter(doc["pedestrian_crossings"].values()))) == sorted(
        next(iter(ref["pedestrian_crossings"].values()))
    )


def test_same_seed_same_bytes(written, tmp_path):
    root, _ = written
    syn.generate_argoverse2(tmp_path / "a", scenarios=3, seed=7, splits=("train", "val", "test"))
    assert _files(tmp_path / "a") == _files(root)
    syn.generate_argoverse2(tmp_path / "b", scenarios=3, seed=8, splits=("train", "val", "test"))
    assert _files(tmp_path / "b").keys().isdisjoint(_files(root).keys())


def test_traffic_is_plausible(written):
    root, _ = written
    df = pd.read_parquet(next((root / "train").rglob("scenario_*.parquet")))
    per_track = df.groupby("track_id").agg(kind=("object_type", "first"), cat=("object_category", "first"),
                                           n=("timestep", "size"))  # fmt: skip
    assert per_track.loc["AV", "n"] == 110 and per_track.loc["AV", "cat"] == 1
    focal = df["focal_track_id"].iloc[0]
    assert per_track.loc[focal, "cat"] == 3 and per_track.loc[focal, "n"] == 110
    assert set(per_track["kind"]) == {"vehicle", "cyclist", "pedestrian", "static"}
    assert (per_track.loc[per_track["n"] < 110, "cat"] == 0).all()
    speed = np.hypot(df["velocity_x"], df["velocity_y"])
    assert speed.max() < 16.0 and (speed >= 0).all()
    for _, lane in df[df["object_type"] == "vehicle"].groupby(["timestep", "position_y"]):
        x = np.sort(lane["position_x"].to_numpy())  # main-road vehicles of one lane never overlap
        assert (np.diff(x) > 4.6).all()


def test_stage_options_and_stage(tmp_path):
    opts = syn.StageOptions(scenarios=2, splits="train,val", vehicles=4)
    assert opts.splits == ("train", "val")
    for bad in ({"scenarios": 0}, {"splits": "train,dev"}, {"splits": ("val", "val")}, {"vehicles": True}):
        with pytest.raises(OptionError):
            syn.StageOptions(**bad)
    done = syn.synth_stage(tmp_path / "out", opts)
    assert done.status == "done" and done.counts["splits"] == {"train": 1, "val": 1}
    assert len(list((tmp_path / "out").rglob("scenario_*.parquet"))) == 2
    again = syn.synth_stage(tmp_path / "out", opts)
    assert again.status == "skipped" and again.counts == done.counts
