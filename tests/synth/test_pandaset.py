"""The synthetic PandaSet sequence: real layout and dtypes, duplicates, determinism, plausible traffic."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pandas as pd
import pytest

from sgpred.synth.pandaset import CUBOID_DTYPES, SynthConfig, generate_pandaset, simulate_pandaset


@pytest.fixture(scope="module")
def seq():
    return simulate_pandaset(SynthConfig(seed=7))


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode() + p.read_bytes())
    return h.hexdigest()


def test_layout_and_dtypes(tmp_path):
    root = generate_pandaset(tmp_path / "ps", seed=1, n_frames=12)
    seq = root / "001"
    files = sorted((seq / "annotations" / "cuboids").iterdir())
    assert [p.name for p in files] == [f"{i:02d}.pkl.gz" for i in range(12)]
    df = pd.read_pickle(files[0])
    assert list(df.columns) == list(CUBOID_DTYPES)
    assert {c: str(t) for c, t in df.dtypes.items()} == CUBOID_DTYPES
    assert isinstance(df.index, pd.RangeIndex)
    poses = json.loads((seq / "lidar" / "poses.json").read_text())
    assert len(poses) == 12 and set(poses[0]) == {"position", "heading"}
    assert set(poses[0]["heading"]) == {"w", "x", "y", "z"}
    ts = np.array(json.loads((seq / "lidar" / "timestamps.json").read_text()))
    assert ts[0] > 1.5e9 and np.all(np.abs(np.diff(ts) - 0.1) < 0.006) and np.ptp(np.diff(ts)) > 0
    assert len(json.loads((seq / "meta" / "timestamps.json").read_text())) == 12
    gps = json.loads((seq / "meta" / "gps.json").read_text())
    assert len(gps) == 12 and set(gps[0]) == {"lat", "long", "height", "xvel", "yvel"}


def test_dtypes_match_the_real_pickle(pandaset_root):
    real = pd.read_pickle(pandaset_root / "001" / "annotations" / "cuboids" / "00.pkl.gz")
    assert {c: str(t) for c, t in real.dtypes.items()} == CUBOID_DTYPES
    assert list(real.columns) == list(CUBOID_DTYPES)


def test_deterministic_from_seed(tmp_path):
    a = _digest(generate_pandaset(tmp_path / "a", seed=3, n_frames=10))
    b = _digest(generate_pandaset(tmp_path / "b", seed=3, n_frames=10))
    c = _digest(generate_pandaset(tmp_path / "c", seed=4, n_frames=10))
    assert a == b != c


def test_plain_pkl_option(tmp_path):
    root = generate_pandaset(tmp_path / "p", seed=0, n_frames=3, gzip=False)
    assert sorted(p.name for p in (root / "001" / "annotations" / "cuboids").iterdir()) == [
        "00.pkl",
        "01.pkl",
        "02.pkl",
    ]


def test_duplicates_are_sibling_pairs(seq):
    n_pairs = 0
    for df in seq.frames:
        by_uuid = df.set_index("uuid")
        fwd = df[df["cuboids.sensor_id"] == 1]
        for _, row in fwd.iterrows():
            other = by_uuid.loc[row["cuboids.sibling_id"]]
            assert other["cuboids.sensor_id"] == 0 and other["cuboids.sibling_id"] == row["uuid"]
            offset = math.hypot(
                other["position.x"] - row["position.x"], other["position.y"] - row["position.y"]
            )
            assert 0 < offset < 0.5
            n_pairs += 1
        assert (df["cuboids.sensor_id"] == 0).sum() == len(fwd)
        assert (df.loc[df["cuboids.sensor_id"] == -1, "cuboids.sibling_id"] == "-").all()
    assert n_pairs > 100


def test_object_mix(seq):
    df = pd.concat(seq.frames)
    labels = set(df["label"])
    assert {"Car", "Pedestrian", "Cones"} <= labels
    motion = set(df["attributes.object_motion"].dropna())
    assert {"Moving", "Parked"} <= motion
    assert df.loc[df["label"] == "Cones", "stationary"].all()
    assert df.loc[df["label"] == "Cones", "attributes.object_motion"].isna().all()


def test_ego_pose_matches_truth_and_follows_leader(seq):
    ego = seq.truth[seq.truth["uuid"] == "ego"].sort_values("frame")
    for pose, (_, row) in zip(seq.poses, ego.iterrows(), strict=True):
        q = pose["heading"]
        yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
        assert abs(math.remainder(yaw + math.pi / 2 - row["heading"], 2 * math.pi)) < 1e-9
    # The ego's leader brakes from 2.5 s: the IDM ego slows down by well over 1 m/s.
    speed = ego["speed"].to_numpy()
    assert speed[:25].max() - speed.min() > 1.0


def test_density_scales(tmp_path):
    small = simulate_pandaset(SynthConfig(seed=0, n_frames=3, density=0.5))
    big = simulate_pandaset(SynthConfig(seed=0, n_frames=3, n_objects=200))
    assert len(big.frames[0]) > 150 > len(small.frames[0])
