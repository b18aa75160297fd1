"""The recurrent model: history matters, new tracks start from zero, leavers still shape neighbours."""

from __future__ import annotations

import pytest
import torch

from sgpred.models import build_model, model_config
from sgpred.training.data import FlatGraphs, make_samples
from tests.graph_shards import shard_from_frames

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA")),
]


def _x(*speeds):
    return [[1.0, 0.0, s] for s in speeds]


def _model(device="cpu"):
    torch.manual_seed(1)
    return build_model(model_config("recurrent", 3, 5)).eval().to(device)


def _lon(d):
    return [1.0, 0.0, 0.0, 1.0, d]


def _predict(frames, seq, device="cpu"):
    """Predictions (track name -> value) for the last frame's nodes, with a sequence of ``seq`` frames."""
    flat = FlatGraphs.concat([shard_from_frames(frames)]).to(device)
    samples = make_samples(flat, seq=seq)
    last = samples.seq[-1:]  # the sample whose target is the last frame
    assert int(flat.frame[last[0, -1]]) == len(frames)
    batch = samples.batch(torch.tensor([len(samples) - 1], device=device))
    with torch.no_grad():
        pred = _model(device)(batch)
    names = [flat.track_names[int(t)] for t in flat.track[batch.last_nodes]]
    return dict(zip(names, pred.tolist(), strict=True))


# three frames: t0 follows t1 throughout; t2 is present in frame 1 only (it leaves); t3 appears in frame 3
FRAMES = [
    {"tracks": [0, 1, 2], "x": _x(5, 8, 3), "edges": [[0, 1], [0, 2]], "edge_attr": [_lon(10), _lon(4)]},
    {"tracks": [0, 1], "x": _x(6, 8), "edges": [[0, 1]], "edge_attr": [_lon(11)]},
    {"tracks": [0, 1, 3], "x": _x(7, 8, 2), "edges": [[0, 1], [2, 0]], "edge_attr": [_lon(12), _lon(6)]},
]


@pytest.mark.parametrize("device", DEVICES)
def test_prediction_depends_on_earlier_scenes(device):
    base = _predict(FRAMES, 3, device)
    changed = [dict(f) for f in FRAMES]
    changed[0] = dict(FRAMES[0], x=_x(1, 8, 3))  # t0 was slower two frames ago
    other = _predict(changed, 3, device)
    assert base["t0"] != pytest.approx(other["t0"], abs=1e-6)
    # with a sequence of one frame, the first frame cannot matter
    assert _predict(FRAMES, 1, device)["t0"] == pytest.approx(_predict(changed, 1, device)["t0"], abs=1e-6)


def test_a_track_that_left_still_shaped_its_neighbour():
    base = _predict(FRAMES, 3)
    changed = [dict(f) for f in FRAMES]
    changed[0] = dict(FRAMES[0], x=_x(5, 8, 9))  # t2 (gone by the target frame) drove differently
    other = _predict(changed, 3)
    assert "t2" not in base  # only tracks of the target frame are predicted
    assert base["t0"] != pytest.approx(other["t0"], abs=1e-6)  # t0 heard t2 in frame 1
    assert base["t1"] == pytest.approx(other["t1"], abs=1e-6)  # t1 never heard t2


def test_a_track_appearing_later_starts_from_zero():
    """t3 appears in the target frame: its prediction is what a one-frame sequence gives."""
    assert _predict(FRAMES, 3)["t3"] == pytest.approx(_predict(FRAMES, 1)["t3"], abs=1e-6)
    assert _predict(FRAMES, 3)["t1"] != pytest.approx(_predict(FRAMES, 1)["t1"], abs=1e-6)


def test_batching_sequences_equals_one_at_a_time():
    frames = FRAMES + [
        {"tracks": [0, 3], "x": _x(7.5, 2.5), "edges": [[1, 0]], "edge_attr": [_lon(6.5)]},
    ]
    flat = FlatGraphs.concat([shard_from_frames(frames)])
    samples = make_samples(flat, seq=3)
    assert len(samples) == 2  # target frames 3 and 4 have two frames of history
    model = _model()
    with torch.no_grad():
        together = model(samples.batch(torch.arange(2)))
        alone = torch.cat([model(samples.batch(torch.tensor([k]))) for k in range(2)])
    assert torch.allclose(together, alone, atol=1e-5)
