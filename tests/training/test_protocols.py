"""Training protocols: ``paper`` is today's loop unchanged; ``fast`` a one-cycle schedule over a budget."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from sgpred import models
from sgpred.errors import OptionError, UsageError
from sgpred.models import ModelSpec, register
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training.config import TrainConfig, build_config, identity
from sgpred.training.loop import train
from sgpred.training.predict import load_run_config
from sgpred.training.protocols import FAST_WARMUP, fast_preset


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=60, seed=3)


def _cfg(**kw):
    return build_config(**{"batch_size": 16, "seed": 7, "device": "cpu", **kw})


def _rows(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "metrics.json").read_text())["epochs"]


def _weights(run_dir: Path, name: str = "best.pt") -> dict:
    return torch.load(run_dir / name, weights_only=True)["model"]


def _same(a: Path, b: Path) -> bool:
    key = ("epoch", "train_l1", "val_l1", "lr")
    same_rows = [{k: r[k] for k in key} for r in _rows(a)] == [{k: r[k] for k in key} for r in _rows(b)]
    wa, wb = _weights(a), _weights(b)
    return same_rows and all(torch.equal(wa[k], wb[k]) for k in wa)


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_an_explicit_paper_protocol_is_todays_run_bit_for_bit(graphs, tmp_path, model):
    kw = dict(model=model, epochs=3, **({"seq": 3} if model == "recurrent" else {}))
    today = train(_cfg(**kw), graphs, tmp_path / "a")
    paper = train(_cfg(protocol="paper", **kw), graphs, tmp_path / "b")
    assert paper.run_dir.name == today.run_dir.name  # no -paper in the name
    assert _same(today.run_dir, paper.run_dir)
    a, b = load_run_config(today.run_dir), load_run_config(paper.run_dir)
    assert "protocol" not in a["train"] and a["identity"] == b["identity"]  # run folders made before it


@pytest.mark.parametrize(
    ("model", "seq", "preset"),
    [
        ("single", None, (100, 1e-2, 0.0)),
        ("recurrent", 10, (28, 2e-2, 0.0)),  # a short history: no warm-up
        ("recurrent", 15, (28, 2e-2, 0.5)),  # from WARMUP_PRESET_FROM_SEQ scenes on
    ],
    ids=["single", "recurrent10", "recurrent15"],
)
def test_fast_takes_its_models_preset_where_the_user_gave_nothing(model, seq, preset):
    kw = {"model": model, **({"seq": seq} if seq else {})}
    cfg = build_config(protocol="fast", **kw)
    assert (cfg.epochs, cfg.lr, cfg.history_warmup) == preset == tuple(fast_preset(model, seq).values())
    warmup = 0.25 if seq else 0.0  # a one-frame model takes none
    given = build_config(protocol="fast", epochs=200, lr=1e-3, history_warmup=warmup, **kw)  # given win
    assert (given.epochs, given.lr, given.history_warmup) == (200, 1e-3, warmup)


def test_a_registered_models_fast_preset_comes_from_its_registry_entry(monkeypatch):
    monkeypatch.setattr(models, "MODELS", dict(models.MODELS))
    register(
        ModelSpec("slowpoke", "Slowpoke", "sgpred.models.single:SingleStep", fast_epochs=3, fast_lr=5e-4)
    )
    cfg = build_config(protocol="fast", model="slowpoke")
    assert (cfg.epochs, cfg.lr) == (3, 5e-4)


def test_fast_takes_its_preset_where_the_user_gave_nothing():
    cfg = build_config(protocol="fast")
    assert (cfg.epochs, cfg.lr) == (fast_preset("single")["epochs"], fast_preset("single")["lr"])
    assert cfg.default_name() == "single-fast"
    given = build_config(protocol="fast", epochs=200, lr=1e-3)  # given values win, even the defaults
    assert (given.epochs, given.lr) == (200, 1e-3)
    assert build_config().epochs == TrainConfig().epochs  # the paper's stay the default
    assert identity(build_config(protocol="fast").to_dict()) != identity(build_config().to_dict())


def test_fast_takes_its_preset_under_a_config_file_that_sets_other_keys(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('protocol = "fast"\nepochs = 7\n')
    cfg = build_config(path)
    assert (cfg.epochs, cfg.lr) == (7, fast_preset("single")["lr"])


def test_a_fast_run_follows_one_cycle_to_its_budget(graphs, tmp_path):
    epochs, peak = 8, 4e-3
    res = train(_cfg(protocol="fast", epochs=epochs, lr=peak, patience=1), graphs, tmp_path)
    rows = _rows(res.run_dir)
    assert len(rows) == epochs and res.summary["stop_reason"] == "max epochs"  # no early stop
    rates = [r["lr"] for r in rows]  # the rate at each epoch's start
    assert rates[0] == pytest.approx(peak / 25)  # OneCycleLR's initial rate
    top = max(range(epochs), key=lambda k: rates[k])
    assert abs(top - FAST_WARMUP * epochs) <= 1 and rates[top] <= peak
    assert all(a > b for a, b in zip(rates[top:], rates[top + 1 :], strict=False))  # cosine down
    assert rates[-1] < peak / 10
    best = min(range(epochs), key=lambda k: rows[k]["val_l1"])
    assert res.summary["best_epoch"] == best + 1
    assert load_run_config(res.run_dir)["train"]["protocol"] == "fast"
    assert res.run_dir.name.endswith("-fast")


def test_a_finished_fast_run_is_not_extended_to_a_larger_budget(graphs, tmp_path):
    train(_cfg(name="budget", protocol="fast", epochs=2), graphs, tmp_path)
    with pytest.raises(UsageError, match="another configuration"):
        train(_cfg(name="budget", protocol="fast", epochs=4), graphs, tmp_path, resume=True)


def test_a_sweep_over_the_protocols_names_each_run_once_and_gives_fast_its_preset():
    from sgpred.training.sweep import plan_sweep

    configs = plan_sweep({"protocol": ["paper", "fast"]}, base=None, config_file=None, options={})
    assert [c.name for c in configs] == ["single", "single-fast"]
    assert [(c.epochs, c.lr, c.history_warmup) for c in configs] == [
        (200, 1e-3, 0.0),
        tuple(fast_preset("single").values()),
    ]


def test_an_unknown_protocol_names_the_key():
    with pytest.raises(OptionError, match="protocol"):
        build_config(protocol="slow")
    assert math.isclose(build_config(protocol="fast", lr=2e-3).lr, 2e-3)


@pytest.mark.parametrize(
    ("warmup", "epochs", "seq", "lengths"),
    [
        (0.0, 4, 5, [5, 5, 5, 5]),
        (0.5, 8, 5, [2, 3, 4, 5, 5, 5, 5, 5]),
        (1.0, 3, 6, [2, 4, 6]),
        (0.5, 8, 1, [1] * 8),
    ],
    ids=["off", "half", "whole", "one-frame"],
)
def test_history_warmup_grows_a_samples_scenes_to_all_of_seq(warmup, epochs, seq, lengths):
    from sgpred.training.protocols import history_length

    cfg = build_config(protocol="fast", model="recurrent", seq=seq, epochs=epochs, history_warmup=warmup)
    assert [history_length(cfg, e, seq) for e in range(1, epochs + 1)] == lengths


def test_history_warmup_trains_on_shorter_histories_and_validates_on_all(graphs, tmp_path, monkeypatch):
    from sgpred.training import data

    steps: list[int] = []  # the scenes of every batch built, training's and validation's, in order
    batch = data.Samples.batch
    monkeypatch.setattr(
        data.Samples, "batch", lambda self, rows: steps.append(self.seq_len) or batch(self, rows)
    )
    kw = dict(protocol="fast", model="recurrent", seq=4, epochs=4)
    whole = train(_cfg(history_warmup=0, **kw), graphs, tmp_path / "a")  # not the model's preset
    whole_steps, steps[:] = list(steps), []
    warm = train(_cfg(history_warmup=0.5, **kw), graphs, tmp_path / "b")
    assert set(whole_steps) == {4}
    # epoch 1 trains on the latest 2 of 4 scenes, validates on all 4; from epoch 2 on, all 4
    first_val = steps.index(4)
    assert first_val > 0 and set(steps[:first_val]) == {2} and set(steps[first_val:]) == {4}
    assert len(steps) == len(whole_steps)  # the same batches
    assert warm.run_dir.name.endswith("-fast-hw0.5")
    assert load_run_config(warm.run_dir)["train"]["history_warmup"] == 0.5
    rw, rh = _rows(whole.run_dir), _rows(warm.run_dir)
    assert [r["lr"] for r in rh] == [r["lr"] for r in rw]  # the same one-cycle schedule
    assert rh[0]["train_l1"] != rw[0]["train_l1"]


def test_history_warmup_needs_the_fast_protocol_and_a_share():
    assert build_config(protocol="fast", model="recurrent", history_warmup=0.5).history_warmup == 0.5
    with pytest.raises(OptionError, match="history_warmup"):
        build_config(model="recurrent", history_warmup=0.5)
    with pytest.raises(OptionError, match="history_warmup"):
        build_config(protocol="fast", model="recurrent", history_warmup=1.5)
    with pytest.raises(OptionError, match="history_warmup"):  # one frame: nothing to warm up
        build_config(protocol="fast", model="single", history_warmup=0.5)
    assert "history_warmup" not in build_config(protocol="fast").to_dict()  # off: old runs' identity


@pytest.mark.parametrize(
    ("protocol", "bptt", "window", "fast_linear"),
    [("paper", 0, None, False), ("fast", 0, 4, True), ("fast", 2, 2, True)],
    ids=["paper-autograd", "fast-whole-history", "fast-truncated"],
)
def test_the_protocol_chooses_how_the_model_backpropagates(protocol, bptt, window, fast_linear):
    from sgpred.models import build_model, model_config
    from sgpred.models.layers import Linear
    from sgpred.training.protocols import configure_backward

    cfg = build_config(protocol=protocol, model="recurrent", seq=4, bptt=bptt)
    model = build_model(model_config("recurrent", 9, 5))
    configure_backward(model, cfg, 4)
    assert model.backprop_window == window
    linears = [m for m in model.modules() if isinstance(m, Linear)]
    assert linears and {m.fast_backward for m in linears} == {fast_linear}


def test_bptt_truncates_training_only(graphs, tmp_path, monkeypatch):
    from sgpred.models import packed_lstm, recurrent

    windows: list[int] = []  # the window of every truncated_packed_lstm call (training batches only)
    truncated = packed_lstm.truncated_packed_lstm
    monkeypatch.setattr(
        recurrent,
        "truncated_packed_lstm",
        lambda *a: windows.append(a[-1]) or truncated(*a),
    )
    kw = dict(protocol="fast", model="recurrent", seq=4, epochs=2, history_warmup=0)
    whole = train(_cfg(**kw), graphs, tmp_path / "a")
    whole_windows, windows[:] = list(windows), []
    same = train(_cfg(bptt=4, name="same", **kw), graphs, tmp_path / "b")  # a window of all 4 scenes
    assert set(whole_windows) == {4} and windows == whole_windows  # validation runs without it
    assert _same(whole.run_dir, same.run_dir)  # the fast default backpropagates through all of them
    windows[:] = []
    cut = train(_cfg(bptt=1, **kw), graphs, tmp_path / "c")
    assert set(windows) == {1} and len(windows) == len(whole_windows)
    assert cut.run_dir.name.endswith("-fast-bptt1")
    assert load_run_config(cut.run_dir)["train"]["bptt"] == 1
    rw, rc = _rows(whole.run_dir), _rows(cut.run_dir)
    assert rc[0]["train_l1"] != rw[0]["train_l1"]  # another gradient from the first batch on


def test_bptt_needs_the_fast_protocol_and_a_recurrent_model():
    assert build_config(protocol="fast", model="recurrent", bptt=3).bptt == 3
    for bad in (
        dict(model="recurrent"),
        dict(protocol="fast", model="single"),
        dict(protocol="fast", model="recurrent", bptt=-1),
    ):
        with pytest.raises(OptionError, match="bptt"):
            build_config(**{"bptt": 3, **bad})
    assert "bptt" not in build_config(protocol="fast").to_dict()  # off: old runs' identity
