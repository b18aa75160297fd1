"""The typed training configuration: one validation, errors by key (and file), identities unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sgpred.errors import OptionError
from sgpred.training.config import TrainConfig, build_config, identity


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("lr", float("nan"), "finite"),
        ("batch_size", True, "integer"),
        ("epochs", "ten", "integer"),
        ("threads", -1, "at least 0"),
        ("seq", 0, "at least 1"),
        ("model", "bogus", "one of"),
        ("edge_data", 1, "true or false"),
        ("fractions", [0.5, 0.5], "three"),
        ("lr_factor", 1.0, "below 1"),
    ],
)
def test_bad_values_name_their_key(key, value, words):
    with pytest.raises(OptionError, match=words) as err:
        build_config(**{"model": "recurrent", key: value})
    assert err.value.key == key and err.value.path is None
    with pytest.raises(OptionError, match=words):  # a config built directly is checked when resolved
        TrainConfig(**{"model": "recurrent", key: value}).resolved()


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_a_bad_value_from_a_config_file_names_the_file(tmp_path: Path, suffix):
    path = tmp_path / f"train{suffix}"
    if suffix == ".toml":
        path.write_text('epochs = "ten"\nbatch-size = 16\n')
    else:
        path.write_text(json.dumps({"epochs": "ten", "batch-size": 16}))
    with pytest.raises(OptionError, match="integer") as err:
        build_config(path)
    assert err.value.key == "epochs" and Path(err.value.path) == path
    assert str(path) in str(err.value)
    cfg = build_config(path, epochs=3)  # an option overrides the file's value
    assert cfg.epochs == 3 and cfg.batch_size == 16


def test_single_step_refuses_a_sequence_length():
    with pytest.raises(OptionError, match="recurrent") as err:
        build_config(model="single", seq=5)
    assert err.value.key == "seq"
    with pytest.raises(OptionError, match="not a training option"):
        build_config(sequence=5)


def test_identities_and_names_are_those_of_earlier_versions():
    """Hashes computed by the code before the configuration was typed: old runs keep being found."""
    cases = [
        ({}, "b6dff5e39814d356", "single"),
        ({"model": "recurrent", "seq": 15}, "0148b7b09a1269ae", "recurrent15"),
        (
            {"model": "recurrent", "every": 5, "batch_size": 64, "lr": 3e-4, "edge_data": False},
            "70ad6e027e7782a2",
            "recurrent5-noedge-every5-bs64",
        ),
        ({"clip": 1, "fractions": (0.6, 0.2, 0.2)}, "28761f54becc3fd6", "single"),  # ints stay ints
    ]
    for options, ident, name in cases:
        cfg = build_config(**options)
        assert identity(cfg.to_dict()) == ident and cfg.default_name() == name


def test_base_config_then_file_then_options(tmp_path: Path):
    path = tmp_path / "train.toml"
    path.write_text("lr = 0.01\n")
    cfg = build_config(path, base=TrainConfig(model="recurrent", lr=0.5, epochs=7), epochs=None, seq=3)
    assert (cfg.model, cfg.lr, cfg.epochs, cfg.seq) == ("recurrent", 0.01, 7, 3)


def test_later_options_keep_the_config_and_identity_of_default_runs():
    """split_by and log are left out of config.json (to_dict) at their defaults; log never counts."""
    base = build_config()
    assert "split_by" not in base.to_dict() and "log" not in base.to_dict()
    logged = build_config(log="tensorboard")
    assert logged.to_dict()["log"] == "tensorboard"
    assert identity(logged.to_dict()) == identity(base.to_dict()) == "b6dff5e39814d356"
    assert logged.default_name() == "single"
    by_time = build_config(split_by="time")
    assert identity(by_time.to_dict()) != identity(base.to_dict()) and by_time.default_name() == "single-time"
    for key, value in [("split_by", "frame"), ("log", "wandb"), ("log", True)]:
        with pytest.raises(OptionError) as err:
            build_config(**{key: value})
        assert err.value.key == key


def test_grown_epochs_recognises_a_run_that_differs_only_by_its_maximum():
    from sgpred.training.config import grown_epochs

    def run(**options):
        body = build_config(**options).to_dict()
        return body, {"train": body, "identity": identity(body)}

    old_body, old = run(epochs=10)
    assert grown_epochs(run(epochs=20)[0], old)
    assert not grown_epochs(run(epochs=5)[0], old)  # fewer epochs: another run
    assert not grown_epochs(run(epochs=10)[0], old)  # the same run
    assert not grown_epochs(run(epochs=20, lr=0.01)[0], old)  # something else changed too
    assert not grown_epochs(run(epochs=20)[0], {"train": {"epochs": True}, "identity": old["identity"]})
