"""The training loop: run folder, determinism, exact resume, checkpoints, skip/refuse rules, predictions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from sgpred.errors import DataError, SchemaError, UsageError
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training.config import build_config
from sgpred.training.loop import Callbacks, train
from sgpred.training.predict import PREDICTION_COLUMNS, load_run_config, predict_run

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA")),
]


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=60, seed=3)


def _cfg(**kw):
    base = dict(epochs=3, batch_size=16, seed=7, device="cpu")
    base.update(kw)
    return build_config(**base)


def _metrics(run_dir: Path) -> list[dict]:
    rows = json.loads((run_dir / "metrics.json").read_text())["epochs"]
    return [{k: r[k] for k in ("epoch", "train_l1", "val_l1", "lr")} for r in rows]


@pytest.mark.parametrize("device", DEVICES)
def test_run_folder_layout(graphs, tmp_path, device):
    res = train(_cfg(device=device), graphs, tmp_path)
    run = res.run_dir
    assert run.name == "single-bs16"
    for name in (
        "config.json",
        "split.json",
        "best.pt",
        "last.pt",
        "metrics.csv",
        "metrics.json",
        "loss.png",
        "manifest.json",
    ):
        assert (run / name).exists(), name
    assert len((run / "metrics.csv").read_text().splitlines()) == 1 + 3
    config = load_run_config(run)
    assert config["graphs"]["node_features"][-1] == "speed"
    assert config["target_resolved"] == "all"
    split = json.loads((run / "split.json").read_text())
    assert set(split) == {"train", "val", "test"} and all(split.values())
    for ck in ("best.pt", "last.pt"):  # plain containers only, the model config as config.json holds it
        data = torch.load(run / ck, weights_only=True)
        assert "model" in data and data["model_config"] == config["model_config"]
        assert type(data["model_config"]) is dict and data["model_config"]["model"] == "single"
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["info"]["model_config"] == config["model_config"]
    assert list(manifest) == [  # the keys (and order) of every finished run's manifest.json so far
        *("stage", "version", "params", "inputs", "counts", "info", "created", "duration_s", "fingerprint"),
        "outputs",
    ]
    assert manifest["fingerprint"] == config["identity"] and manifest["stage"] == "train"
    last = torch.load(run / "last.pt", weights_only=True)
    assert last["epoch"] == 3 and "optimizer" in last and "scheduler" in last
    assert res.summary["finished"] and res.summary["best_epoch"] >= 1


def test_same_seed_gives_identical_metrics(graphs, tmp_path):
    a = train(_cfg(name="a"), graphs, tmp_path)
    b = train(_cfg(name="b"), graphs, tmp_path)
    assert _metrics(a.run_dir) == _metrics(b.run_dir)
    wa = torch.load(a.run_dir / "last.pt", weights_only=True)["model"]
    wb = torch.load(b.run_dir / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    c = train(_cfg(name="c", seed=8), graphs, tmp_path)
    assert _metrics(c.run_dir) != _metrics(a.run_dir)


@pytest.mark.parametrize("model", ["single", "recurrent", "recurrent-blockwise"])
def test_no_result_depends_on_uninitialised_memory(graphs, tmp_path, monkeypatch, model):
    """Training switches off deterministic mode's NaN fill of new tensors (it costs time); with the fill
    on, a read of memory that was allocated but never written would turn the weights into NaN or
    change them, so both runs must agree bit for bit. ``blockwise`` takes the LSTM's large-batch path."""
    from sgpred.models import packed_lstm
    from sgpred.training import loop

    kind = model.split("-")[0]
    kw = dict(model=kind, epochs=2, **({"seq": 3} if kind == "recurrent" else {}))
    if model.endswith("blockwise"):
        monkeypatch.setattr(packed_lstm, "BLOCKWISE_FROM", 0)
    fast = train(_cfg(name="fast", **kw), graphs, tmp_path)
    assert torch.utils.deterministic.fill_uninitialized_memory  # the caller's setting came back
    plain = loop.set_determinism

    def with_fill(*args, **kwargs):
        n = plain(*args, **kwargs)
        torch.utils.deterministic.fill_uninitialized_memory = True
        return n

    monkeypatch.setattr(loop, "set_determinism", with_fill)
    filled = train(_cfg(name="filled", **kw), graphs, tmp_path)
    assert _metrics(fast.run_dir) == _metrics(filled.run_dir)
    wa = torch.load(fast.run_dir / "last.pt", weights_only=True)["model"]
    wb = torch.load(filled.run_dir / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


@pytest.mark.parametrize(
    ("model", "protocol"),
    [(m, p) for p in ("paper", "fast") for m in ("single", "recurrent")] + [("recurrent", "fast-hw")],
    ids=lambda v: str(v),
)
def test_resume_equals_uninterrupted(graphs, tmp_path, model, protocol):
    kw = dict(model=model, epochs=4, protocol=protocol, **({"seq": 3} if model == "recurrent" else {}))
    if protocol == "fast-hw":  # a history warm-up cut at epoch 2, inside it (epochs 1-3: 1, 2, 3 scenes)
        kw.update(protocol="fast", history_warmup=0.75)
    whole = train(_cfg(name="whole", **kw), graphs, tmp_path)

    class Interrupt(Exception):
        pass

    def stop_after_two(row):
        if row["epoch"] == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        train(_cfg(name="cut", **kw), graphs, tmp_path, callbacks=Callbacks(on_epoch=stop_after_two))
    with pytest.raises(UsageError, match="--resume"):
        train(_cfg(name="cut", **kw), graphs, tmp_path)
    resumed = train(_cfg(name="cut", **kw), graphs, tmp_path, resume=True)
    assert resumed.status == "resumed"
    assert _metrics(resumed.run_dir) == _metrics(whole.run_dir)
    wa = torch.load(whole.run_dir / "best.pt", weights_only=True)["model"]
    wb = torch.load(resumed.run_dir / "best.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_threads_default_to_the_cores_and_a_resumed_run_keeps_its_count(graphs, tmp_path, monkeypatch):
    from sgpred.training import loop

    monkeypatch.setattr(loop.os, "sched_getaffinity", lambda pid: {0, 1})  # two cores
    seen = []
    on_epoch = Callbacks(on_epoch=lambda row: seen.append(torch.get_num_threads()))
    before = torch.get_num_threads()
    res = train(_cfg(name="auto", epochs=1), graphs, tmp_path, callbacks=on_epoch)
    assert load_run_config(res.run_dir)["runtime"]["threads"] == 2 and seen == [2]
    assert torch.get_num_threads() == before  # the caller's setting comes back
    seen.clear()
    res = train(_cfg(name="paper", epochs=1, batch_size=1), graphs, tmp_path, callbacks=on_epoch)
    assert load_run_config(res.run_dir)["runtime"]["threads"] == 1 and seen == [1]  # batch 1: one thread
    seen.clear()
    res = train(_cfg(name="paper2", epochs=1, batch_size=1, threads=2), graphs, tmp_path, callbacks=on_epoch)
    assert seen == [2]  # unless asked for

    class Interrupt(Exception):
        pass

    def stop(row):
        raise Interrupt

    with pytest.raises(Interrupt):
        train(_cfg(name="cut", threads=1), graphs, tmp_path, callbacks=Callbacks(on_epoch=stop))
    seen.clear()
    resumed = train(_cfg(name="cut"), graphs, tmp_path, resume=True, callbacks=on_epoch)  # threads 0
    assert resumed.status == "resumed" and set(seen) == {1}
    assert load_run_config(resumed.run_dir)["runtime"]["threads"] == 1


def test_finished_run_is_skipped_and_a_changed_one_refused(graphs, tmp_path):
    train(_cfg(name="r"), graphs, tmp_path)
    assert train(_cfg(name="r"), graphs, tmp_path).status == "skipped"
    with pytest.raises(UsageError, match="--force"):
        train(_cfg(name="r", lr=1e-2), graphs, tmp_path)
    assert train(_cfg(name="r", lr=1e-2), graphs, tmp_path, force=True).status == "trained"
    with pytest.raises(UsageError, match="nothing to resume"):
        train(_cfg(name="never"), graphs, tmp_path, resume=True)


def test_edge_data_matters_on_synthetic_graphs(graphs, tmp_path):
    with_edges = train(_cfg(epochs=12, batch_size=8), graphs, tmp_path).summary["best_val_l1"]
    without = train(_cfg(epochs=12, batch_size=8, edge_data=False), graphs, tmp_path).summary["best_val_l1"]
    assert with_edges < 0.6 * without


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_predictions_cover_the_labelled_test_nodes(graphs, tmp_path, model):
    kw = {"seq": 4, "stride": 2} if model == "recurrent" else {"every": 3}
    res = train(_cfg(model=model, epochs=2, **kw), graphs, tmp_path)
    stats: dict = {}
    df = predict_run(res.run_dir, stats=stats)
    assert list(df.columns) == list(PREDICTION_COLUMNS)
    split = json.loads((res.run_dir / "split.json").read_text())
    assert set(df["scene"]) <= set(split["test"]) and len(df) > 0
    assert not df.duplicated(["scene", "frame", "track_id"]).any()
    assert stats["nodes"] == len(df)
    if model == "single":  # every 3rd frame (frames start at 1)
        assert ((df["frame"] - 1) % 3 == 0).all()
    else:  # no target frame without 3 * 2 frames of history
        assert df["frame"].min() >= 1 + 6
    assert df["pred"].notna().all()
    val = predict_run(res.run_dir, split="val")
    assert set(val["scene"]) == set(split["val"])


def test_ego_target_predicts_only_the_ego(tmp_path):
    graphs = make_graphs_folder(tmp_path / "ego", scenes=4, frames=50, seed=1, dataset="pandaset", ego=True)
    res = train(build_config(epochs=1, device="cpu"), graphs, tmp_path / "runs")  # default batch size
    config = load_run_config(res.run_dir)
    assert config["target_resolved"] == "ego" and res.run_dir.name == "single"
    assert config["batch_size_resolved"] == 32  # a small training split gets the small default
    df = predict_run(res.run_dir)
    assert df["is_ego"].all() and len(df) > 0


def test_bad_input_is_a_clear_error(graphs, tmp_path):
    with pytest.raises(UsageError, match="consecutive frames"):
        train(_cfg(model="recurrent", seq=200), graphs, tmp_path)
    with pytest.raises(UsageError, match="seq: applies"):
        _cfg(model="single", seq=5)
    with pytest.raises(DataError, match="build-graphs"):
        train(_cfg(), tmp_path / "nothing", tmp_path)
    res = train(_cfg(epochs=1), graphs, tmp_path / "runs")
    (res.run_dir / "best.pt").rename(res.run_dir / "moved.pt")
    with pytest.raises(DataError, match="checkpoint"):
        predict_run(res.run_dir)
    (res.run_dir / "moved.pt").rename(res.run_dir / "best.pt")
    other = make_graphs_folder(
        tmp_path / "other",
        scenes=3,
        frames=30,
        info={
            "format_version": 1,
            "node_features": ["a"] * 9,
            "edge_features": ["lon", "lat", "int", "prob", "dist"],
        },
    )
    with pytest.raises(SchemaError, match="node_features"):
        predict_run(res.run_dir, graphs_dir=other)
    old = make_graphs_folder(tmp_path / "old", scenes=3, frames=30, info={"format_version": 0})
    with pytest.raises(SchemaError, match="format"):
        predict_run(res.run_dir, graphs_dir=old)
    with pytest.raises(DataError, match="too few"):
        train(_cfg(), make_graphs_folder(tmp_path / "two", scenes=2, frames=30), tmp_path)


def test_cli_error_is_one_line(graphs, tmp_path):
    exe = Path(sys.executable).with_name("sgpred")
    out = subprocess.run(
        [
            str(exe),
            "-w",
            str(tmp_path),
            "train",
            "--graphs",
            str(graphs),
            "--model",
            "recurrent",
            "--seq",
            "500",
        ],
        capture_output=True,
        text=True,
        env={"SGPRED_NO_PROGRESS": "1", "PATH": "/usr/bin:/bin"},
    )
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and "consecutive frames" in out.stderr


class _Payload:
    """A class instance pickled into a file: torch's safe loader refuses it."""


def _state(run_dir: Path, name: str = "last.pt") -> dict:
    return torch.load(run_dir / name, weights_only=True)["model"]


def test_a_finished_run_extends_to_more_epochs_as_if_trained_so(graphs, tmp_path):
    whole = train(_cfg(name="whole", epochs=4), graphs, tmp_path)
    first = train(_cfg(name="grow", epochs=2), graphs, tmp_path)
    assert first.summary["finished"]
    with pytest.raises(UsageError, match="at most 2 epochs; extend it to 4 with --resume"):
        train(_cfg(name="grow", epochs=4), graphs, tmp_path)
    grown = train(_cfg(name="grow", epochs=4), graphs, tmp_path, resume=True)
    assert grown.status == "resumed" and grown.summary["epochs_run"] == 4
    assert _metrics(grown.run_dir) == _metrics(whole.run_dir)
    wa, wb = _state(whole.run_dir), _state(grown.run_dir)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    config = load_run_config(grown.run_dir)
    assert config["train"]["epochs"] == 4 and config["identity"] == load_run_config(whole.run_dir)["identity"]
    assert train(_cfg(name="grow", epochs=4), graphs, tmp_path).status == "skipped"
    with pytest.raises(UsageError, match="another configuration"):  # fewer epochs: another run
        train(_cfg(name="grow", epochs=3), graphs, tmp_path, resume=True)


def test_an_early_stopped_run_is_skipped_when_only_its_maximum_grows(graphs, tmp_path):
    res = train(_cfg(name="early", epochs=30, patience=1, lr=0.5), graphs, tmp_path)
    assert res.summary["stop_reason"] == "early stop" and res.summary["epochs_run"] < 30
    again = train(_cfg(name="early", epochs=60, patience=1, lr=0.5), graphs, tmp_path, resume=True)
    assert again.status == "skipped" and again.summary == res.summary


def test_a_run_stopped_before_its_first_epoch_leaves_nothing_that_blocks_another(graphs, tmp_path):
    class Interrupt(Exception):
        pass

    def stop(info):
        raise Interrupt

    with pytest.raises(Interrupt):
        train(_cfg(name="r"), graphs, tmp_path, callbacks=Callbacks(on_start=stop))
    assert (tmp_path / "r" / "config.json").exists() and not (tmp_path / "r" / "last.pt").exists()
    assert train(_cfg(name="r", lr=1e-2, epochs=1), graphs, tmp_path).status == "trained"


def test_a_time_split_trains_a_single_recording_without_leakage(tmp_path):
    from sgpred.scene.reader import parse_part

    one = make_graphs_folder(tmp_path / "one", scenes=1, frames=240, seed=2)
    res = train(_cfg(model="recurrent", seq=3, stride=2, epochs=1, split_by="time"), one, tmp_path / "runs")
    assert res.run_dir.name == "recurrent3-stride2-bs16-time"
    config = load_run_config(res.run_dir)
    assert config["split"]["method"] == "time" and config["split"]["gap_frames"] == 15 + 10
    split = json.loads((res.run_dir / "split.json").read_text())
    blocks = {k: parse_part(v[0])[1] for k, v in split.items()}
    assert blocks["train"][1] + 25 < blocks["val"][0] and blocks["val"][1] + 25 < blocks["test"][0]
    for part in ("val", "test"):
        df = predict_run(res.run_dir, split=part)
        first, last = blocks[part]
        # predicted frames lie in the block, with the window's history (2 * 2 frames) inside it too
        assert df["frame"].min() >= first + 4 and df["frame"].max() <= last
        assert set(df["scene"]) == {"scene00"}


def test_tensorboard_log_beside_the_metrics_without_changing_the_run(graphs, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    plain = train(_cfg(name="plain", epochs=2), graphs, tmp_path)
    logged = train(_cfg(name="logged", epochs=2, log="tensorboard"), graphs, tmp_path)
    assert load_run_config(plain.run_dir)["identity"] == load_run_config(logged.run_dir)["identity"]
    assert _metrics(plain.run_dir) == _metrics(logged.run_dir)
    (events,) = logged.run_dir.glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    assert {"loss/train_l1", "loss/val_l1", "lr", "graphs_per_s"} <= set(acc.Tags()["scalars"])
    val = [(e.step, e.value) for e in acc.Scalars("loss/val_l1")]
    assert val == [(r["epoch"], pytest.approx(r["val_l1"], rel=1e-6)) for r in _metrics(logged.run_dir)]
    assert not list(plain.run_dir.glob("events.out.tfevents.*"))


def test_tensorboard_log_without_the_package_is_refused_before_anything_is_written(
    graphs, tmp_path, monkeypatch
):
    from sgpred.errors import OptionError

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import raises ImportError
    with pytest.raises(OptionError, match=r"sgpred\[tensorboard\]") as err:
        train(_cfg(log="tensorboard"), graphs, tmp_path / "runs")
    assert err.value.key == "log" and not (tmp_path / "runs").exists()


def test_a_shard_or_checkpoint_holding_a_class_is_one_line_naming_the_file(tmp_path):
    graphs = make_graphs_folder(tmp_path / "g", scenes=3, frames=30)
    shards = sorted((graphs / "shards").glob("*.pt"))
    for shard in shards:
        torch.save({"format_version": 1, "x": _Payload()}, shard)
    with pytest.raises(SchemaError) as err:
        train(_cfg(epochs=1), graphs, tmp_path / "runs")
    text = str(err.value)
    assert Path(err.value.path) in shards and text.startswith(f"{err.value.path}: not a sgpred shard")
    assert "rebuild with `sgpred build-graphs --force`" in text
    assert "\n" not in text and "weights_only" not in text
    good = make_graphs_folder(tmp_path / "g2", scenes=3, frames=30)
    res = train(_cfg(epochs=1), good, tmp_path / "runs")
    torch.save({"format": 1, "model": _Payload()}, res.run_dir / "best.pt")
    with pytest.raises(DataError) as err:
        predict_run(res.run_dir)
    text = str(err.value)
    assert text.startswith(f"{res.run_dir / 'best.pt'}: not a sgpred checkpoint") and "\n" not in text
    assert "weights_only" not in text and "train --force" in text
