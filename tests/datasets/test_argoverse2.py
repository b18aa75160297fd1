"""Argoverse 2 scenarios -> track table: the real scenario, generated train/val/test folders, bad input."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sgpred import api
from sgpred.datasets import argoverse2 as av2
from sgpred.errors import DataError, OptionError
from sgpred.synth.argoverse2 import generate_argoverse2
from sgpred.tracks import AGENT_TYPES, read_scenes, read_tracks

REAL_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"


@pytest.fixture(scope="module")
def real(shared_data, tmp_path_factory):
    ws = tmp_path_factory.mktemp("av2-real")
    result = api.convert("argoverse2", shared_data / "argoverse2", workspace=ws)
    return result, read_tracks(ws / "tracks"), read_scenes(ws / "tracks")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2-gen") / "raw"
    synth = generate_argoverse2(root, scenarios=5, seed=2, splits=("train", "val", "test"))
    return root, synth


@pytest.fixture(scope="module")
def generated_converted(generated, tmp_path_factory):
    root, synth = generated
    ws = tmp_path_factory.mktemp("av2-gen-ws")
    result = api.convert("argoverse2", root, workspace=ws)
    return result, read_tracks(ws / "tracks"), read_scenes(ws / "tracks")


def test_real_scenario_counts_and_agent_types(real):
    result, df, _ = real
    c = result.counts
    assert (c["rows_in"], c["rows_dropped"], c["rows_out"]) == (2434, 167 + 22, 2434 - 189)
    assert c["rows_dropped_by_reason"] == {"static": 189}  # static 167 + background 22, the documented rule
    assert c["object_types"] == {"background": 22, "pedestrian": 329, "riderless_bicycle": 142, "static": 167,
                                 "vehicle": 1774}  # fmt: skip
    assert c["agent_types"] == {"bicycle": 142, "car": 1774, "pedestrian": 329}
    assert dict(df["agent_type"].value_counts()) == c["agent_types"] and len(df) == 2245
    assert c["track_categories"] == {"focal": 1, "fragment": 41, "scored": 1, "unscored": 5}
    assert c["scenes"] == 1 and c["tracks"] == 48 and result.warnings == ()
    assert c["splits"] == {"none": 1} and (c["maps_found"], c["maps_missing"]) == (1, 0)


def test_real_scenario_rows(real, shared_data):
    _, df, _ = real
    raw = pd.read_parquet(
        shared_data / "argoverse2" / "forecasting" / REAL_ID / f"scenario_{REAL_ID}.parquet"
    )
    start_ms = int(round(raw["start_timestamp"].iloc[0] / 1e6))
    assert start_ms == 315986559460
    assert (df["timestamp_ms"] == start_ms + 100 * df["frame"]).all()
    assert df["frame"].min() == 0 and df["frame"].max() == 109
    assert set(df.loc[df["is_ego"], "track_id"]) == {"AV"} and (df["track_id"] == "AV").sum() == 110
    m = df.merge(raw, left_on=["track_id", "frame"], right_on=["track_id", "timestep"])
    assert len(m) == len(df)
    assert np.allclose(m["x"], m["position_x"]) and np.allclose(m["vy"], m["velocity_y"])
    assert np.allclose(m["speed"], np.hypot(m["velocity_x"], m["velocity_y"]))
    assert df["heading"].between(-math.pi, math.pi, inclusive="right").all()
    assert df["length"].isna().all() and df["motion_state"].isna().all()
    assert (df.groupby("track_id")["frame"].diff().dropna() > 0).all()  # sorted by track, frame


def test_real_scenario_scene_row(real, shared_data):
    _, _, scenes = real
    [row] = scenes.itertuples()
    folder = (shared_data / "argoverse2" / "forecasting" / REAL_ID).resolve()
    assert row.scene == REAL_ID and row.dataset == "argoverse2" and row.location == "austin"
    assert row.map_path == str(folder / f"log_map_archive_{REAL_ID}.json")
    assert row.source == str(folder / f"scenario_{REAL_ID}.parquet")
    assert pd.isna(row.split) and (row.tracks, row.rows, row.frames) == (48, 2245, 110)


def test_keep_static_stores_other(shared_data, tmp_path):
    result = api.convert("argoverse2", shared_data / "argoverse2", workspace=tmp_path, keep_static=True)
    assert result.counts["rows_out"] == 2434 and result.counts["agent_types"]["other"] == 189


def test_extra_columns_are_built_for_focal_and_scored(shared_data):
    [scenario] = av2.find_scenarios(shared_data / "argoverse2")
    df, _ = av2.convert_scenario(scenario, av2.ConvertOptions())
    per_track = df.drop_duplicates("track_id").set_index("track_id")["track_category"]
    assert (
        per_track["138951"] == "focal" and per_track["139344"] == "scored" and per_track["AV"] == "unscored"
    )
    assert (df["observed"] == (df["frame"] < 50)).all()


def test_observed_and_track_category_reach_the_track_files(real, generated_converted):
    """The real scenario: the focal track 138951 in all 110 frames, the scored one 139344; frames 0-49
    observed. Generated: one focal track per scenario, observed only in the first 5 s."""
    _, df, _ = real
    assert list(df.columns[-2:]) == ["observed", "track_category"] and df["observed"].dtype == bool
    per_track = df.drop_duplicates("track_id")["track_category"].value_counts().to_dict()
    assert per_track == {"fragment": 41, "unscored": 5, "focal": 1, "scored": 1}
    assert set(df.loc[df["track_category"] == "focal", "track_id"]) == {"138951"}
    assert (df["track_category"] == "focal").sum() == 110 and (df["observed"] == (df["frame"] < 50)).all()
    _, gen, _ = generated_converted
    assert gen.groupby("scene")["track_category"].apply(lambda c: c.eq("focal").any()).all()
    assert gen["track_category"].notna().all() and (gen["observed"] == (gen["frame"] < 50)).all()


def test_files_without_the_extension_columns_read_them_as_nulls(tmp_path):
    """Other datasets' tables (no category) are written without the columns, and read back with nulls."""
    from sgpred.errors import SchemaError
    from sgpred.tracks import EXTENSION_COLUMNS, TRACK_COLUMNS, read_scene, to_table, write_scene

    generate_argoverse2(tmp_path / "raw", scenarios=1, splits=())
    [scenario] = av2.find_scenarios(tmp_path / "raw")
    df, _ = av2.convert_scenario(scenario, av2.ConvertOptions())
    plain = df.drop(columns=list(EXTENSION_COLUMNS)).assign(dataset="other")
    file = write_scene(to_table(plain), tmp_path / "t")
    assert not set(EXTENSION_COLUMNS) & set(pq.read_schema(file).names)
    back = read_scene(tmp_path / "t", "other", df["scene"].iloc[0])
    assert list(back.columns) == list(TRACK_COLUMNS) and back["track_category"].isna().all()
    some = read_scene(tmp_path / "t", "other", df["scene"].iloc[0], columns=["frame", "track_category"])
    assert list(some.columns) == ["frame", "track_category"] and some["track_category"].isna().all()
    nulls = write_scene(to_table(plain.assign(observed=None, track_category=None)), tmp_path / "n")
    assert pq.read_schema(nulls).names == pq.read_schema(file).names  # all-null: left out too
    with pytest.raises(SchemaError, match="unknown track_category 'main'"):
        to_table(df.assign(track_category="main"))


def test_generated_splits_maps_and_test_rows(generated, generated_converted):
    root, synth = generated
    result, df, scenes = generated_converted
    assert result.counts["splits"] == {"test": 1, "train": 2, "val": 2} and result.warnings == ()
    assert result.counts["rows_in"] == synth.rows and result.counts["maps_missing"] == 0
    for row in scenes.itertuples():
        assert row.split in ("train", "val", "test") and Path(row.map_path).is_file()
        assert Path(row.map_path).parent == Path(row.source).parent.resolve()
        assert Path(row.source).parent.parent.name == row.split
        assert row.frames == (50 if row.split == "test" else 110)
    assert set(df["agent_type"]) == {"car", "bicycle", "pedestrian"} and set(df["agent_type"]) <= set(
        AGENT_TYPES
    )
    assert result.counts["rows_dropped_by_reason"] == {"static": 5 * 110 - 60}  # one parked object each
    assert df.groupby("scene")["is_ego"].sum().eq(df.groupby("scene")["frame"].nunique()).all()


def test_any_folder_of_scenario_folders_has_no_split(tmp_path):
    generate_argoverse2(tmp_path / "raw", scenarios=2, seed=0, splits=())
    result = api.convert("argoverse2", tmp_path / "raw", workspace=tmp_path / "ws")
    assert result.counts["splits"] == {"none": 2}
    one = next((tmp_path / "raw").glob("*/scenario_*.parquet"))
    assert len(av2.find_scenarios(one)) == 1  # ROOT may be one scenario file


def _write(path: Path, table: pa.Table) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


@pytest.fixture
def one_scenario(tmp_path):
    """A generated scenario's table and a function writing a changed copy as scenario ``bad-1``."""
    generate_argoverse2(tmp_path / "gen", scenarios=1, seed=5, splits=())
    table = pq.read_table(next((tmp_path / "gen").glob("*/scenario_*.parquet")))

    def write(change) -> Path:
        df = change(table.to_pandas())
        df["scenario_id"] = "bad-1"
        return _write(tmp_path / "raw" / "bad-1" / "scenario_bad-1.parquet", pa.Table.from_pandas(df))

    return table, write


def test_faulty_rows_are_dropped_by_reason(one_scenario, tmp_path):
    _, write = one_scenario

    def spoil(df):
        df.loc[3, "position_x"] = np.nan
        df.loc[7, "velocity_y"] = 500.0
        df.loc[9, "object_type"] = "hoverboard"
        return pd.concat([df, df.iloc[[11]]], ignore_index=True)  # an exact repeat

    write(spoil)
    result = api.convert("argoverse2", tmp_path / "raw", workspace=tmp_path / "ws")
    by = result.counts["rows_dropped_by_reason"]
    assert by["nan_position"] == 1 and by["velocity_out_of_range"] == 1 and by["duplicate_row"] == 1
    assert result.counts["rows_out"] == result.counts["rows_in"] - result.counts["rows_dropped"]
    assert result.counts["unknown_object_types"] == {"hoverboard": 1}
    text = "\n".join(result.warnings)
    assert "nan_position (first at" in text and "row 3" in text and "'hoverboard' stored as 'other'" in text
    assert "static" not in text  # the rule, not a fault


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda df: df.drop(columns=["heading"]), "lacks column(s) heading"),
        (lambda df: df.assign(position_x=df["position_x"].astype(str)), "not numbers"),
        (lambda df: df.iloc[:0], "has no rows"),
        (
            lambda df: pd.concat([df, df.iloc[[0]].assign(position_x=0.0)], ignore_index=True),
            "two different rows",
        ),
        (lambda df: df.assign(start_timestamp=np.nan), "start_timestamp is not one finite value"),
    ],
)
def test_bad_tables_are_one_line_data_errors(one_scenario, tmp_path, change, message):
    _, write = one_scenario
    path = write(change)
    with pytest.raises(DataError, match=re.escape(message)) as info:
        api.convert("argoverse2", tmp_path / "raw", workspace=tmp_path / "ws")
    assert info.value.path == str(path) and "\n" not in str(info.value)


def test_bad_files_and_folders(tmp_path, one_scenario):
    table, _ = one_scenario
    with pytest.raises(DataError, match="no Argoverse 2 scenarios"):
        av2.find_scenarios(_empty(tmp_path))
    bad = tmp_path / "junk" / "x" / "scenario_x.parquet"
    bad.parent.mkdir(parents=True)
    bad.write_text("not parquet")
    with pytest.raises(DataError, match="not a readable Parquet file"):
        api.convert("argoverse2", tmp_path / "junk", workspace=tmp_path / "ws")
    sid = table["scenario_id"][0].as_py()
    _write(tmp_path / "twice" / "a" / f"scenario_{sid}.parquet", table)
    _write(tmp_path / "twice" / "b" / f"scenario_{sid}.parquet", table)
    with pytest.raises(DataError, match=f"scenario {sid} twice"):
        av2.find_scenarios(tmp_path / "twice")
    _write(tmp_path / "renamed" / "s" / "scenario_other.parquet", table)
    with pytest.raises(DataError, match="not the file name's other"):
        api.convert("argoverse2", tmp_path / "renamed", workspace=tmp_path / "ws")


def _empty(tmp_path: Path) -> Path:
    (tmp_path / "empty").mkdir()
    return tmp_path / "empty"


def test_missing_map_is_a_warning(one_scenario, tmp_path):
    _, write = one_scenario
    write(lambda df: df)
    result = api.convert("argoverse2", tmp_path / "raw", workspace=tmp_path / "ws")
    assert result.counts["maps_missing"] == 1 and "without a log_map_archive_*.json" in result.warnings[0]


def test_options_are_checked():
    with pytest.raises(OptionError, match="keep_static"):
        av2.ConvertOptions(keep_static="yes")  # type: ignore[arg-type]
    with pytest.raises(OptionError, match="not an option of argoverse2 convert"):
        api.convert("argoverse2", ".", max_range=3)


def test_cli_convert(generated, tmp_path, sgpred_cli):
    root, _ = generated
    code, out, _ = sgpred_cli("-w", tmp_path, "convert", "argoverse2", root)
    assert code == 0 and "scenes" in out and "dropped: static" in out
    code, _, err = sgpred_cli("-w", tmp_path, "convert", "argoverse2", tmp_path / "no")
    assert code == 1 and err.strip().count("\n") == 0 and "not found" in err


def test_numeric_track_ids_become_text(one_scenario, tmp_path):
    _, write = one_scenario
    write(lambda df: df[df["track_id"] != "AV"].assign(track_id=lambda d: d["track_id"].astype("int64")))
    [scenario] = av2.find_scenarios(tmp_path / "raw")
    df, _ = av2.convert_scenario(scenario, av2.ConvertOptions())
    assert df["track_id"].map(type).eq(str).all() and not df["is_ego"].any()
