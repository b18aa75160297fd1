"""Sweeps (``train --seeds`` / a ``[sweep]`` table): names, planning, core shares, the load warning, runs
side by side on the executor (each as deterministic as the same run alone), failures and resume."""

from __future__ import annotations

import csv
import json
import logging
import os
from pathlib import Path

import pytest
import torch

from sgpred import api
from sgpred.errors import OptionError, UsageError
from sgpred.executor import engine_scope
from sgpred.synth.graphs import make_graphs_folder
from sgpred.training import sweep
from sgpred.training.config import TrainConfig
from sgpred.training.sweep import (
    SweepError,
    combinations,
    core_share,
    load_warning,
    parse_seeds,
    plan_sweep,
    sweep_spec,
    value_label,
)

FAST = dict(epochs=1, batch_size=16, device="cpu")
LEARNED = ("epoch", "train_l1", "val_l1", "lr")  # metrics.csv's columns that are not timings


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=5, frames=40, seed=3)


def _learned(run: Path) -> list[tuple[str, ...]]:
    with open(run / "metrics.csv") as f:
        return [tuple(row[c] for c in LEARNED) for row in csv.DictReader(f)]


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return torch.load(run / "best.pt", weights_only=True)["model"]


def _same_weights(a: Path, b: Path) -> bool:
    wa, wb = _weights(a), _weights(b)
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


# ------------------------------------------------------------------------------------ names and plans


def test_combinations_vary_the_seed_fastest_and_values_read_as_folder_names():
    grid = {"seed": [0, 1], "lr": [1e-3, 3e-4]}
    assert combinations(grid) == [
        {"lr": 1e-3, "seed": 0},
        {"lr": 1e-3, "seed": 1},
        {"lr": 3e-4, "seed": 0},
        {"lr": 3e-4, "seed": 1},
    ]
    labels = [value_label(v) for v in (3e-4, 1e-3, 0.5, 1.0, 0.01, 2e4, 128, True, False, "gatv2")]
    assert labels == ["3e-4", "1e-3", "0.5", "1", "0.01", "2e4", "128", "on", "off", "gatv2"]
    assert value_label([0.7, 0.15, 0.15]) == "0.7_0.15_0.15"


def test_a_sweep_table_plans_one_named_run_per_combination(tmp_path):
    config = tmp_path / "grid.toml"
    config.write_text('model = "recurrent"\nepochs = 3\n\n[sweep]\nlr = [1e-3, 3e-4]\nseeds = [0, 1]\n')
    grid = sweep_spec(config, None, None, {})
    assert grid == {"lr": [1e-3, 3e-4], "seed": [0, 1]}
    planned = plan_sweep(grid, base=None, config_file=config, options={})
    assert [c.name for c in planned] == [
        "recurrent5-lr1e-3-seed0",
        "recurrent5-lr1e-3-seed1",
        "recurrent5-lr3e-4-seed0",
        "recurrent5-lr3e-4-seed1",
    ]
    assert [(c.lr, c.seed, c.epochs, c.model) for c in planned][3] == (3e-4, 1, 3, "recurrent")
    named = plan_sweep(grid, base=None, config_file=config, options={"name": "mine"})
    assert named[1].name == "mine-lr1e-3-seed1"
    # an option the default name shows gets no second suffix; --name names every swept option
    every = plan_sweep({"every": [1, 10], "seed": [2]}, base=None, config_file=None, options={})
    assert [c.name for c in every] == ["single-seed2", "single-every10-seed2"]
    assert (
        plan_sweep({"every": [10]}, base=None, config_file=None, options={"name": "x"})[0].name == "x-every10"
    )
    # --seeds beside a file's seed list: --seeds wins; the file's single options stay
    assert sweep_spec(config, None, "4,5", {})["seed"] == [4, 5]


def test_bad_sweeps_are_refused_naming_the_key_and_the_file(tmp_path):
    config = tmp_path / "grid.toml"
    cases = {
        "[sweep]\nlr = [1e-3, -1.0]\n": ("lr", "[sweep]"),
        "[sweep]\nlearning_rate = [1e-3]\n": ("learning_rate", "cannot be swept"),
        '[sweep]\nname = ["a", "b"]\n': ("name", "cannot be swept"),
        "[sweep]\nlr = 1e-3\n": ("lr", "list of values"),
        "[sweep]\nseed = [1, 1]\n": ("seed", "twice"),
    }
    for text, (key, says) in cases.items():
        config.write_text(text)
        with pytest.raises(OptionError) as err:
            plan_sweep(sweep_spec(config, None, None, {}), base=None, config_file=config, options={})
        assert err.value.key == key and Path(err.value.path) == config and says in str(err.value), text
    for bad in ("a,b", "", "0,-1", "1,1"):
        with pytest.raises(OptionError) as err:
            parse_seeds(bad)
        assert err.value.key == "seeds"
    assert parse_seeds("0, 1,2") == [0, 1, 2] and parse_seeds([3]) == [3]
    with pytest.raises(OptionError, match="seed"):
        sweep_spec(None, None, [0, 1], {"seed": 3})
    with pytest.raises(OptionError) as err:
        sweep_spec(None, {"lr": [1e-3, 3e-4]}, None, {"lr": 1e-2})
    assert err.value.key == "lr"
    with pytest.raises(UsageError, match="share the run folder"):  # seq None resolves to 5: recurrent5 twice
        plan_sweep({"seq": [None, 5]}, base=None, config_file=None, options={"model": "recurrent"})


# ------------------------------------------------------------------------------ shares and the warning


def test_runs_side_by_side_share_the_cores(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setattr(sweep, "ray_task_cpus", lambda: None)
    assert [core_share(n) for n in (1, 2, 3, 4, 8, 16)] == [4, 4, 2, 2, 1, 1]  # a lone run takes at most 4
    assert core_share(2, batch_size=1) == 1  # batch size 1 runs on one thread alone too
    assert core_share(2, cores=2) == 1 and core_share(3, cores=2) == 1
    monkeypatch.setattr(sweep, "ray_task_cpus", lambda: 3)  # a Ray task: the CPUs Ray gave it
    assert core_share(2) == 3


def test_the_load_warning_names_load_threads_and_cores():
    line = load_warning(2, cores=2, load=2.04)
    assert line is not None and "\n" not in line
    assert "load average is 2.0" in line and "adds 2 threads on 2 cores" in line and "--threads 1" in line
    assert load_warning(2, cores=4, load=1.4) is None  # fits (within the idle margin)
    assert load_warning(1, cores=2, load=6.0) is None  # one thread: nothing to lower
    line = load_warning(4, runs=2, cores=4, load=2.0)
    assert "4 threads (2 runs side by side) on 4 cores" in line and "smaller -j" in line


def test_train_warns_once_at_the_start_when_the_load_says_its_threads_are_oversubscribed(
    graphs, tmp_path, monkeypatch, caplog
):
    monkeypatch.setattr(os, "getloadavg", lambda: (1.8, 1.0, 0.5))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    with caplog.at_level(logging.WARNING, logger="sgpred"):
        api.train(workspace=tmp_path, graphs=graphs, threads=2, **FAST)
    said = [r.getMessage() for r in caplog.records if "load average" in r.getMessage()]
    assert said == [
        "the load average is 1.8 and this training adds 2 threads on 2 cores: trainings side by side slow "
        "each other down; try --threads 1"
    ]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="sgpred"):  # a sweep warns once, for all its runs
        result = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], threads=2, **FAST)
    assert result.counts["trained"] == 2
    assert sum("load average is 1.8" in r.getMessage() for r in caplog.records) == 1
    caplog.clear()
    monkeypatch.setattr(os, "getloadavg", lambda: (0.1, 0.1, 0.1))
    with caplog.at_level(logging.WARNING, logger="sgpred"):
        api.train(workspace=tmp_path, graphs=graphs, threads=2, name="quiet", **FAST)
    assert not any("load average" in r.getMessage() for r in caplog.records)


def test_the_api_returns_the_load_warning_and_prints_nothing(
    graphs, tmp_path, monkeypatch, capsys, sgpred_cli
):
    monkeypatch.setattr(os, "getloadavg", lambda: (1.8, 1.0, 0.5))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(logging.getLogger("sgpred"), "propagate", False)  # no logging set up, as a script
    result = api.train(workspace=tmp_path, graphs=graphs, threads=2, **FAST)
    assert [w for w in result.warnings if "load average is 1.8" in w] == [
        "the load average is 1.8 and this training adds 2 threads on 2 cores: trainings side by side slow "
        "each other down; try --threads 1"
    ]
    assert capsys.readouterr().err == ""  # not Python's last-resort handler on stderr
    sweep_result = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], threads=2, **FAST)
    assert sum("load average is 1.8" in w for w in sweep_result.warnings) == 1
    assert capsys.readouterr().err == ""
    # the CLI prints it, once, and --json holds it
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--threads", "2", "--epochs", "1",
                              "--batch-size", "16", "--device", "cpu", "--name", "cli", "--seed", "3")  # fmt: skip
    assert code == 0 and err.count("load average is 1.8") == 1
    code, out, _ = sgpred_cli("-w", tmp_path, "--json", "train", "--graphs", graphs, "--threads", "2",
                              "--epochs", "1", "--batch-size", "16", "--device", "cpu", "--name", "cli",
                              "--seed", "3", "--force")  # fmt: skip
    assert code == 0 and sum("load average is 1.8" in w for w in json.loads(out)["warnings"]) == 1


# ----------------------------------------------------------------------------------------- running


def test_a_seed_sweep_trains_one_folder_per_seed_then_skips_them(graphs, tmp_path):
    reports: list[tuple[str, int, int | None, str]] = []

    def progress(task: str, done: int, total: int | None, status: str = "") -> None:
        reports.append((task, done, total, status))

    result = api.train(
        workspace=tmp_path, graphs=graphs, seeds="0,1", workers=1, threads=1, progress=progress, **FAST
    )
    assert result.status == "done" and result.output == tmp_path / "runs" and result.info["run"] == "sweep"
    runs = result.info["runs"]
    assert [(r["name"], r["status"]) for r in runs] == [
        ("single-bs16-seed0", "trained"),
        ("single-bs16-seed1", "trained"),
    ]
    assert result.counts["runs"] == 2 and result.counts["trained"] == 2 and result.counts["failed"] == 0
    for seed, run in enumerate(runs):
        config = json.loads((Path(run["output"]) / "config.json").read_text())
        assert config["train"]["seed"] == seed and (Path(run["output"]) / "manifest.json").exists()
        assert run["counts"]["epochs_run"] == 1 and run["threads"] == 1
    assert _learned(tmp_path / "runs" / "single-bs16-seed0") != _learned(
        tmp_path / "runs" / "single-bs16-seed1"
    )
    sweeps = [r for r in reports if r[0] == "sweep"]
    assert sweeps[-1][1:3] == (2, 2) and "single-bs16-seed1 trained: best val L1" in sweeps[-1][3]
    assert any(r[0] == "train single-bs16-seed0" for r in reports)  # one at a time: the run's epochs too
    again = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], threads=1, **FAST)
    assert again.status == "skipped" and [r["status"] for r in again.info["runs"]] == ["skipped", "skipped"]
    assert again.info["runs"][1]["counts"]["best_val_l1"] == runs[1]["counts"]["best_val_l1"]


def test_runs_side_by_side_get_their_core_share_and_match_the_same_run_alone(graphs, tmp_path):
    result = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], workers=2, executor="process", **FAST)
    assert result.counts["concurrent"] == 2 and result.counts["trained"] == 2
    share = core_share(2, FAST["batch_size"])
    swept = tmp_path / "runs" / "single-bs16-seed1"
    config = json.loads((swept / "config.json").read_text())
    assert config["runtime"]["threads"] == share and result.info["runs"][1]["threads"] == share
    alone = api.train(workspace=tmp_path, graphs=graphs, seed=1, threads=share, name="alone", **FAST)
    assert _learned(swept) == _learned(alone.output)
    assert _same_weights(swept, alone.output)


def test_a_failing_run_is_named_and_the_others_finish(graphs, tmp_path, sgpred_cli):
    foreign = tmp_path / "runs" / "single-bs16-seed1"
    foreign.mkdir(parents=True)
    (foreign / "config.json").write_text('{"identity": "another", "train": {"epochs": 1}}')
    (foreign / "metrics.json").write_text('{"summary": {"finished": true}}')  # a finished foreign run
    with pytest.raises(SweepError) as err:
        api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1, 2], threads=1, **FAST)
    message = str(err.value)
    assert (
        message.startswith("run single-bs16-seed1 of the sweep failed: ")
        and "another configuration" in message
    )
    assert err.value.exit_code == 2
    statuses = [r["status"] for r in err.value.result.info["runs"]]
    assert statuses == ["trained", "failed", "trained"]
    for seed in (0, 2):
        assert (tmp_path / "runs" / f"single-bs16-seed{seed}" / "manifest.json").exists()
    code, out, stderr = sgpred_cli(
        "-w", tmp_path, "train", "--graphs", graphs, "--seeds", "0,1,2", "--epochs", "1", "--threads", "1",
        "--batch-size", "16",
    )  # fmt: skip
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: run single-bs16-seed1 of the sweep")
    assert "Traceback" not in stderr
    assert "single-bs16-seed0" in out and "skipped" in out and "failed" in out  # the runs' table
    # no -j: chosen (seed 1 was the one run left, at the share of the slots the whole sweep has)
    assert f"one at a time (chosen for {sweep.available_cores()} usable cores" in " ".join(out.split())


def test_resume_continues_an_interrupted_or_shorter_run_and_starts_the_rest(graphs, tmp_path):
    api.train(workspace=tmp_path, graphs=graphs, seeds=[0], threads=1, **FAST)
    longer = {**FAST, "epochs": 2}
    with pytest.raises(SweepError, match="--resume"):  # one at a time (-j 1), as the pool adds nothing here
        api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], threads=1, workers=1, **longer)
    # the failed sweep trained seed 1 meanwhile; seed 2 has no folder yet: --resume starts it
    result = api.train(
        workspace=tmp_path, graphs=graphs, seeds=[0, 1, 2], threads=1, workers=1, resume=True, **longer
    )
    assert [(r["name"], r["status"]) for r in result.info["runs"]] == [
        ("single-bs16-seed0", "resumed"),
        ("single-bs16-seed1", "skipped"),
        ("single-bs16-seed2", "trained"),
    ]
    assert [r["counts"]["epochs_run"] for r in result.info["runs"]] == [2, 2, 2]


def test_a_grid_from_a_config_file_on_the_command_line(graphs, tmp_path, sgpred_cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    config = tmp_path / "grid.toml"
    config.write_text("epochs = 1\n\n[sweep]\nlr = [1e-3, 3e-4]\n")
    code, out, err = sgpred_cli(
        "-w", tmp_path, "-j", "1", "train", "--graphs", graphs, "--config", config, "--seeds", "0",
        "--threads", "1", "--batch-size", "16",
    )  # fmt: skip
    assert code == 0, err
    names = ["single-bs16-lr1e-3-seed0", "single-bs16-lr3e-4-seed0"]
    assert all(name in out for name in names) and "sweep of 2 runs (2 trained)" in out
    assert "one at a time (-j), 1 thread each" in " ".join(out.split())  # -j given: the user's choice
    lrs = [json.loads((tmp_path / "runs" / n / "config.json").read_text())["train"]["lr"] for n in names]
    assert lrs == [1e-3, 3e-4]
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--seeds", "0", "--seed", "1")
    assert code == 2 and "--seeds" in err


def test_a_sweep_on_ray_runs_each_run_on_the_cpus_of_its_task(graphs, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    if ray.is_initialized():
        ray.shutdown()
    try:
        result = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1], workers=2, executor="ray", **FAST)
    finally:
        ray.shutdown()
    assert [r["status"] for r in result.info["runs"]] == ["trained", "trained"]
    assert [r["threads"] for r in result.info["runs"]] == [1, 1]  # a task of one CPU: one thread
    alone = api.train(workspace=tmp_path, graphs=graphs, seed=0, threads=1, name="alone", **FAST)
    assert _learned(tmp_path / "runs" / "single-bs16-seed0") == _learned(alone.output)
    assert _same_weights(tmp_path / "runs" / "single-bs16-seed0", alone.output)


def test_a_plain_run_is_no_sweep(graphs, tmp_path):
    run = api.train(TrainConfig(**FAST, threads=1), workspace=tmp_path, graphs=graphs)
    assert (
        run.info == {"run": "trained", "name": "single-bs16"}
        and run.output == tmp_path / "runs" / "single-bs16"
    )


# ------------------------------------------------------------------------- scheduling without -j


def _cpu(**options) -> TrainConfig:
    return TrainConfig(**{**FAST, **options})


def test_without_j_a_sweep_takes_one_slot_per_core_within_its_threads(monkeypatch):
    monkeypatch.setattr(sweep, "available_cores", lambda: 2)
    three = [_cpu(seed=s) for s in range(3)]
    assert sweep.auto_slots(three) == 2  # runs x threads <= cores
    assert sweep.auto_slots(three[:1]) == 1 and sweep.auto_slots([]) == 1
    assert sweep.auto_slots([_cpu(seed=s, threads=2) for s in range(3)]) == 1  # --threads 2: one at a time
    assert sweep.auto_slots([_cpu(seed=s, threads=2) for s in range(3)], cores=8) == 3
    assert sweep.auto_slots([_cpu(seed=s, device="cuda") for s in range(3)]) == 1  # one GPU: one run
    with engine_scope("serial"):  # --executor serial
        assert sweep.auto_slots(three) == 1


def test_without_j_the_runs_share_one_queue_and_each_matches_the_same_run_alone(
    graphs, tmp_path, monkeypatch
):
    monkeypatch.setattr(sweep, "available_cores", lambda: 2)
    lengths = {"epochs": [40, 1, 2]}  # a long run, then two short ones: a freed slot takes the third
    result = api.train(
        workspace=tmp_path, graphs=graphs, sweep=lengths, threads=None, **{**FAST, "epochs": None}
    )
    long_run, short, shorter = result.info["runs"]
    assert result.counts["concurrent"] == 2 and result.counts["scheduled"] == "auto"
    first_free, last_free = sorted((short["finished_at"], long_run["finished_at"]))
    # the third waited for a slot and took the first freed one, not a second wave after both (which
    # slot frees first is the start-up's race: one epoch against forty, each a few milliseconds)
    assert first_free <= shorter["started_at"] < last_free
    threads = {r["threads"] for r in result.info["runs"]}
    assert len(threads) == 1 and result.info["schedule"].startswith(
        "2 side by side (chosen for 2 usable cores)"
    )
    for run, epochs in zip(result.info["runs"], lengths["epochs"], strict=True):
        alone = api.train(
            workspace=tmp_path,
            graphs=graphs,
            threads=run["threads"],
            name=f"alone{epochs}",
            **{**FAST, "epochs": epochs},
        )
        assert _learned(Path(run["output"])) == _learned(alone.output)
        assert _same_weights(Path(run["output"]), alone.output)


def test_a_chosen_schedule_gives_a_run_the_share_of_the_whole_sweep_not_of_the_runs_left(
    graphs, tmp_path, monkeypatch
):
    monkeypatch.setattr(sweep, "available_cores", lambda: 2)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    for seed in (0, 1):  # finished before: the sweep below has one run left, trained here, alone
        api.train(
            workspace=tmp_path, graphs=graphs, seed=seed, threads=1, name=f"single-bs16-seed{seed}", **FAST
        )
    result = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1, 2], **FAST)
    assert [r["status"] for r in result.info["runs"]] == ["skipped", "skipped", "trained"]
    assert result.info["runs"][2]["threads"] == 1  # its share of 2 slots, as if the sweep had run whole
    assert result.counts["concurrent"] == 1 and result.counts["slots"] == 2
    assert result.info["schedule"] == (
        "one at a time (chosen for 2 usable cores, threads as for 2 side by side), 1 thread each"
    )
    given = api.train(workspace=tmp_path, graphs=graphs, seeds=[0, 1, 2], workers=1, **FAST)  # -j 1
    assert given.counts["scheduled"] == "-j" and given.info["schedule"] == "one at a time (-j), 1 thread each"
