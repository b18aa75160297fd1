"""`sgpred synth pandaset`, `convert pandaset` and `dedup` through the real entry point (sgpred.cli.main)."""

from __future__ import annotations

import gzip
import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgpred.io import read_json
from sgpred.synth.pandaset import SynthConfig, generate_sequences
from sgpred.tracks import read_scenes, read_tracks


@pytest.fixture
def sgpred(sgpred_cli):
    """``sgpred(*args)``: ``sgpred --quiet ARGS`` -> (exit code, stdout, stderr)."""
    return lambda *args: sgpred_cli("--quiet", *args)


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, list]:
    root = tmp_path_factory.mktemp("ps_cli") / "data"
    seqs = generate_sequences(root, SynthConfig(seed=11, n_frames=30), n_sequences=2)
    return root, seqs


def test_synth_convert_dedup_round_trip(tmp_path, sgpred):
    ws = tmp_path / "ws"
    data = tmp_path / "data"
    code, out, err = sgpred("-w", str(ws), "--seed", "2", "synth", "pandaset", str(data),
                            "--frames", "30", "--sequences", "2")  # fmt: skip
    assert code == 0, err
    assert sorted(p.name for p in data.iterdir()) == ["001", "002"]
    code, out, err = sgpred("-w", str(ws), "synth", "pandaset", str(data))
    assert code == 2 and "not empty" in err

    code, out, err = sgpred("-w", str(ws), "convert", "pandaset", str(data))
    assert code == 0, err
    assert "convert pandaset" in out
    scenes = read_scenes(ws / "tracks")
    assert sorted(scenes["scene"]) == ["pandaset_001", "pandaset_002"]
    code, out, _ = sgpred("-w", str(ws), "convert", "pandaset", str(data))
    assert code == 0 and "skipped" in out

    code, out, err = sgpred("-w", str(ws), "-j", "2", "dedup")
    assert code == 0, err
    before, after = read_tracks(ws / "tracks"), read_tracks(ws / "tracks-dedup")
    assert list(after.columns) == list(before.columns)
    report = read_json(ws / "tracks-dedup" / "report.json")
    t = report["totals"]
    assert (
        t["objects_in"] == len(before)
        and t["kept"] == len(after)
        and t["removed"] == len(before) - len(after)
    )
    assert t["removed"] == (before["sensor_id"] == 1).sum() > 0  # exactly the forward-lidar duplicates
    assert set(after["sensor_id"].dropna().astype(int)) == {-1, 0}
    assert report["sibling_pairs"]["pairs_conflicting_one_kept"] == t["removed"]
    assert set(report["per_frame"]) == {"objects", "conflicts", "removed"}
    frames = pd.read_parquet(ws / "tracks-dedup" / "frame_stats.parquet")
    assert len(frames) == t["frames"] == 60 and frames["removed"].sum() == t["removed"]
    ds = read_scenes(ws / "tracks-dedup")
    assert ds["rows"].sum() == len(after)
    manifest = read_json(ws / "tracks-dedup" / "manifest.json")
    assert manifest["stage"] == "dedup" and manifest["counts"]["removed"] == t["removed"]
    code, out, _ = sgpred("-w", str(ws), "dedup")
    assert "skipped" in out
    code, out, _ = sgpred("-w", str(ws), "dedup", "--iou", "0.5")
    assert code == 0 and "skipped" not in out


def test_out_and_other_dataset(clean, tmp_path, sgpred):
    root, _ = clean
    ws = tmp_path / "ws"
    (ws / "tracks").mkdir(parents=True)
    (ws / "tracks" / "manifest.json").write_text(
        json.dumps({"stage": "convert", "version": "0", "params": {"dataset": "interaction"}, "inputs": {}})
    )
    code, _, err = sgpred("-w", str(ws), "convert", "pandaset", str(root))
    assert code == 2 and "holds interaction tracks" in err and "--out" in err
    out = tmp_path / "tracks-pandaset"
    code, _, err = sgpred("-w", str(ws), "convert", "pandaset", str(root), "--out", str(out))
    assert code == 0, err
    assert (ws / "tracks" / "manifest.json").exists() and (out / "scenes.parquet").exists()
    dd = tmp_path / "dd"
    code, _, err = sgpred("dedup", "--input", str(out), "--out", str(dd))
    assert code == 0 and (dd / "report.json").exists(), err


def test_options_are_used(clean, tmp_path, sgpred):
    root, _ = clean
    a, b = tmp_path / "a", tmp_path / "b"
    assert sgpred("convert", "pandaset", str(root / "001"), "-o", str(a))[0] == 0
    code, _, err = sgpred("convert", "pandaset", str(root / "001"), "-o", str(b),
                          "--max-range", "inf", "--keep-static", "--filter-order", "3", "--cutoff-hz", "2",
                          "--ego-length", "4.8")  # fmt: skip
    assert code == 0, err
    ta, tb = read_tracks(a), read_tracks(b)
    assert len(tb) > len(ta) and "other" in set(tb["agent_type"])
    params = read_json(b / "manifest.json")["params"]
    assert params["filter_order"] == 3 and params["cutoff_hz"] == 2.0 and params["keep_static"]
    assert set(tb.loc[tb["is_ego"], "length"]) == {4.8}
    code, _, err = sgpred("convert", "pandaset", str(root), "-o", str(b), "--cutoff-hz", "6")
    assert code == 2 and "half the frame rate" in err


def _break(seq: Path, case: str) -> Path:
    """Damage a copy of a good sequence; returns the file the error must name."""
    cub = seq / "annotations" / "cuboids"
    if case == "no poses":
        (seq / "lidar" / "poses.json").unlink()
        return seq / "lidar" / "poses.json"
    if case == "not a dataframe":
        with gzip.open(cub / "05.pkl.gz", "wb") as f:
            pickle.dump({"uuid": ["a"]}, f)
        return cub / "05.pkl.gz"
    if case == "garbage pickle":
        (cub / "05.pkl.gz").write_bytes(b"not a pickle at all")
        return cub / "05.pkl.gz"
    df = pd.read_pickle(cub / "07.pkl.gz")
    if case == "lacks columns":
        df.drop(columns=["yaw"]).to_pickle(cub / "07.pkl.gz")
        return cub / "07.pkl.gz"
    if case == "non-numeric box":
        df["position.x"] = df["position.x"].astype(object)
        df.loc[3, "position.x"] = "n/a"
        df.to_pickle(cub / "07.pkl.gz")
        return cub / "07.pkl.gz"
    if case == "frame counts":
        poses = json.loads((seq / "lidar" / "poses.json").read_text())
        (seq / "lidar" / "poses.json").write_text(json.dumps(poses[:-1]))
        return seq / "lidar" / "poses.json"
    if case == "missing frame":
        (cub / "12.pkl.gz").unlink()
        return cub
    raise ValueError(case)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("no poses", "no ego poses"),
        ("not a dataframe", "pickle holds a dict, not a pandas DataFrame"),
        ("garbage pickle", "not a readable pickle"),
        ("lacks columns", "lacks column(s) yaw"),
        ("non-numeric box", "[row 3]: non-numeric position.x ('n/a'"),
        ("frame counts", "29 poses but 30 cuboid frames"),
        ("missing frame", "frame 12 missing"),
    ],
)
def test_bad_input_is_one_line_and_no_output(clean, tmp_path, sgpred, case, message):
    root, _ = clean
    data = tmp_path / "data"
    shutil.copytree(root, data)
    named = _break(data / "002", case)
    ws = tmp_path / "ws"
    workers = "2" if case == "non-numeric box" else "1"  # one case through worker processes (spawn is slow)
    code, out, err = sgpred("-w", str(ws), "-j", workers, "convert", "pandaset", str(data))
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert str(named) in lines[0] and message in lines[0]
    assert "Traceback" not in err
    assert not (ws / "tracks").exists()
    assert not any(p.name.startswith(".tracks") for p in ws.iterdir()) if ws.exists() else True


def test_nan_box_is_dropped_and_a_folder_without_labels_skipped_with_warnings(clean, tmp_path, sgpred_cli):
    root, _ = clean
    data = tmp_path / "data"
    shutil.copytree(root, data)
    frame = data / "002" / "annotations" / "cuboids" / "07.pkl.gz"
    df = pd.read_pickle(frame)
    df.loc[3, "position.x"] = np.nan
    df.to_pickle(frame)
    (data / "003" / "lidar").mkdir(parents=True)  # a sequence without annotations
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", str(ws), "convert", "pandaset", str(data))
    assert code == 0, err
    assert f"warning: pandaset_002: dropped 1 row(s): nan_position (first at {frame} row 3" in err
    assert f"warning: skipped 1 folder(s) in {data} without annotations/cuboids/" in err and ": 003" in err
    counts = read_json(ws / "tracks" / "manifest.json")["counts"]
    assert counts["dropped_invalid"] == 1 and counts["dropped_by_reason"] == {"nan_position": 1}
    assert "invalid dropped" in out


def test_dedup_without_input(tmp_path, sgpred):
    code, _, err = sgpred("-w", str(tmp_path / "none"), "dedup")
    assert code == 1 and "run `sgpred convert" in err
    code, _, err = sgpred("-w", str(tmp_path), "dedup", "--iou", "0")
    assert code == 2 and "--iou" in err


def test_cli_ego_defaults_are_the_library_s():
    """The command writes no default of its own: --ego-length / --ego-width show the options' (issue 23)."""
    from sgpred.cli import convert_pandaset as cli
    from sgpred.datasets import pandaset as ps

    assert not hasattr(cli, "EGO_LENGTH") and not hasattr(cli, "EGO_WIDTH")
    options = ps.ConvertOptions()
    assert (options.ego_length, options.ego_width) == (ps.EGO_LENGTH, ps.EGO_WIDTH)


def test_help_has_examples(sgpred):
    for args in (["convert", "pandaset"], ["dedup"], ["synth", "pandaset"]):
        code, out, _ = sgpred(*args, "--help")
        assert code == 0 and "Examples" in out
