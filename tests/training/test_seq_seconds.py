"""``train --seq 1.5s``: a window in seconds, turned into scenes at the training graphs' registered frame
period when the run is prepared (10 Hz generated graphs here; 25 Hz: tests/datasets/test_plugin_dataset.py).
A plain integer stays scenes (its config and identity: tests/training/test_config.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sgpred import api
from sgpred.errors import OptionError
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training.config import build_config, scenes_of_seconds

TINY = dict(epochs=1, batch_size=16, device="cpu", threads=1)  # as the command line below gives them


@pytest.fixture(scope="module")
def graphs_10hz(tmp_path_factory) -> Path:
    """Generated graphs of the INTERACTION dataset (registered at 10 Hz)."""
    return make_graphs_folder(
        tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=30, seed=3, dataset="interaction"
    )


@pytest.mark.parametrize(
    ("seq", "stride", "scenes"),
    [
        pytest.param("1.5s", 1, 15, id="1.5s"),
        pytest.param("0.5s", 1, 5, id="0.5s"),
        pytest.param("1.5s", 2, 8, id="1.5s-stride2"),  # 7.5 windows of 0.2 s: rounded half up
        pytest.param("0.01s", 1, 1, id="under-a-frame"),
    ],
)
def test_seconds_become_scenes_at_10_hz(graphs_10hz, seq, stride, scenes):
    cfg = build_config(None, graphs=graphs_10hz, model="recurrent", seq=seq, stride=stride)
    assert (cfg.seq, cfg.seq_seconds) == (scenes, float(seq[:-1]))
    assert cfg.default_name().startswith(f"recurrent{scenes}")


@pytest.mark.parametrize(
    ("seconds", "period", "scenes"),
    [
        pytest.param(1.5, 0.1, 15, id="10hz"),
        pytest.param(1.5, 0.04, 38, id="25hz-37.5-up"),
        pytest.param(0.5, 0.04, 13, id="25hz-12.5-up"),
        pytest.param(1.0, 0.04, 25, id="25hz-whole"),
    ],
)
def test_scenes_of_seconds_rounds_half_up(seconds, period, scenes):
    assert scenes_of_seconds(seconds, period) == scenes


def test_a_run_in_seconds_records_both_and_is_the_run_of_its_scenes(graphs_10hz, tmp_path, sgpred_cli):
    code, _, err = sgpred_cli(
        "-q", "-w", tmp_path, "train", "--graphs", graphs_10hz, "--model", "recurrent", "--seq", "0.5s",
        "--epochs", "1", "--batch-size", "16", "--threads", "1", "--device", "cpu",
    )  # fmt: skip
    assert code == 0, err
    config = json.loads((tmp_path / "runs" / "recurrent5-bs16" / "config.json").read_text())
    assert config["train"]["seq"] == 5 and config["train"]["seq_seconds"] == 0.5
    # the same window in scenes is the same run (seq_seconds is recorded, not part of the identity)
    again = api.train(workspace=tmp_path, graphs=graphs_10hz, model="recurrent", seq=5, **TINY)
    assert again.status == "skipped", again.info


@pytest.mark.parametrize(
    ("options", "match"),
    [
        pytest.param(dict(model="recurrent", seq="1.5"), "scenes .* or seconds", id="no-suffix"),
        pytest.param(dict(model="recurrent", seq="0s"), "scenes .* or seconds", id="zero"),
        pytest.param(dict(model="recurrent", seq="-1s"), "scenes .* or seconds", id="negative"),
        pytest.param(dict(model="recurrent", seq="fasts"), "scenes .* or seconds", id="not-a-number"),
        pytest.param(dict(model="single", seq="1s"), "recurrent model only", id="single-model"),
        pytest.param(dict(model="recurrent", seq_seconds=1.5), "recorded", id="seq-seconds-given"),
    ],
)
def test_bad_seconds_are_one_option_error(graphs_10hz, options, match):
    with pytest.raises(OptionError, match=match) as err:
        build_config(None, graphs=graphs_10hz, **options)
    assert err.value.key in ("seq", "seq_seconds")


def test_seconds_need_graphs_of_a_registered_dataset(tmp_path):
    with pytest.raises(OptionError, match="frame period") as err:
        build_config(None, model="recurrent", seq="1s")  # no graphs to take the period from
    assert err.value.key == "seq"
    unknown = make_graphs_folder(tmp_path / "graphs", scenes=2, frames=10, dataset="synth")
    with pytest.raises(OptionError, match="registered dataset") as err:
        build_config(None, graphs=unknown, model="recurrent", seq="1s")
    assert err.value.key == "seq"


def test_a_bad_seq_on_the_command_line_is_one_usage_line(graphs_10hz, tmp_path, sgpred_cli):
    code, _, err = sgpred_cli(
        "-w", tmp_path, "train", "--graphs", graphs_10hz, "--model", "recurrent", "--seq", "2x"
    )
    assert code == 2 and "Traceback" not in err and "seq" in err, err
    assert not (tmp_path / "runs").exists()
