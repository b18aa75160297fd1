"""The shape of the command line's options: -f beside every --force, choice options whose values --help
shows and completion offers (one-line errors for others), train's help panels, and the demo taking
the --threads that train's busy-machine warning suggests."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer

from sgpred.cli import app


def _commands(cmd: Any = None, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """Every command of the tree (groups' subcommands too), with its path."""
    cmd = cmd or typer.main.get_command(app)
    yield path, cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))


def _option(path: tuple[str, ...], flag: str) -> Any:
    cmd = dict(_commands())[path]
    return next(p for p in cmd.params if flag in getattr(p, "opts", ()))


def test_every_force_option_is_also_f():
    forced = {path: _option(path, "--force") for path, cmd in _commands() if any(
        "--force" in getattr(p, "opts", ()) for p in cmd.params)}  # fmt: skip
    assert {("train",), ("baselines",), ("build-graphs",), ("dedup",), ("convert", "interaction")} <= set(
        forced
    )
    assert {path: opt.opts for path, opt in forced.items() if "-f" not in opt.opts} == {}


def test_train_f_forces_a_retrain(sgpred_cli, tmp_path: Path):
    """``train -f`` parses as --force (today: 'No such option: -f')."""
    from sgpred.synth.graphs import make_graphs_folder

    make_graphs_folder(tmp_path / "graphs", scenes=6, frames=12, dataset="interaction")
    args = ("-w", tmp_path, "-q", "train", "--epochs", "1", "--threads", "1")
    assert sgpred_cli(*args)[0] == 0
    code, out, err = sgpred_cli(*args)
    assert code == 0 and "skipped" in out, err
    code, out, err = sgpred_cli(*args, "-f")
    assert code == 0 and "skipped" not in out, err


def _library_choices() -> dict[tuple[tuple[str, ...], str], tuple[str, ...]]:
    """(command, flag) -> the values the library accepts there."""
    from sgpred.evaluation.options import EVAL_REFERENCES, EVAL_SPLITS, GROUP_BY, PREDICT_SPLITS
    from sgpred.evaluation.report import FORMATTERS
    from sgpred.executor import _ENGINES as ENGINES
    from sgpred.export import FORMATS
    from sgpred.forecast.case_options import TARGETS as CASE_TARGETS
    from sgpred.forecast.report import FORMATTERS as FORECAST_FORMATTERS
    from sgpred.models import CONV_KINDS, model_names
    from sgpred.training.config import DEVICES, LOGS, SAMPLE_ORDERS, TARGETS
    from sgpred.training.splits import SPLIT_BY

    return {
        (("train",), "--model"): model_names(),
        (("train",), "--conv"): CONV_KINDS,
        (("train",), "--order"): SAMPLE_ORDERS,
        (("train",), "--target"): TARGETS,
        (("train",), "--device"): DEVICES,
        (("train",), "--split-by"): SPLIT_BY,
        (("train",), "--log"): LOGS,
        (("baselines",), "--target"): TARGETS,
        (("baselines",), "--split-by"): SPLIT_BY,
        (("eval",), "--report"): (*FORMATTERS, *FORECAST_FORMATTERS),
        (("eval",), "--split"): EVAL_SPLITS,
        (("eval",), "--reference"): EVAL_REFERENCES,
        (("eval",), "--device"): DEVICES,
        (("eval",), "--by"): GROUP_BY,
        (("export",), "--format"): tuple(FORMATS),
        (("predict",), "--split"): PREDICT_SPLITS,
        (("predict",), "--device"): DEVICES,
        (("cases",), "--targets"): CASE_TARGETS,
        ((), "--executor"): tuple(ENGINES),
    }


CHOICES = list(_library_choices())


@pytest.mark.parametrize(("path", "flag"), CHOICES, ids=[" ".join([*p, f]) for p, f in CHOICES])
def test_a_choice_option_shows_and_completes_its_values(
    path: tuple[str, ...], flag: str, sgpred_cli, monkeypatch
):
    values = _library_choices()[(path, flag)]
    option = _option(path, flag)
    cmd = dict(_commands())[path]
    completed = [
        item.value for item in option.shell_complete(cmd.make_context("x", [], resilient_parsing=True), "")
    ]
    assert tuple(completed) == tuple(values)  # the CLI's enum is the library's tuple
    monkeypatch.setenv("COLUMNS", "400")  # eval --report's 14 values on one line
    code, out, _ = sgpred_cli(*path, "--help")
    assert code == 0 and re.search(rf"<(list\[)?{re.escape('|'.join(values))}\]?>", out), out


def test_no_option_lists_its_values_in_its_help_instead_of_its_type():
    """``a | b | c`` in a ``<str>`` option's help was the old way: none is left."""
    listed = [
        (" ".join(path), p.opts[0])
        for path, cmd in _commands()
        for p in cmd.params
        if re.search(r"\w \| \w", getattr(p, "help", None) or "") and "type_descriptor" in dir(p)
        and getattr(p.type_descriptor, "annotation", None) in (str, str | None)
    ]  # fmt: skip
    assert listed == []


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (("train", "--model", "transformer"), "error: --model must be one of single, recurrent, forecast, not 'transformer'"),
        (("eval", "--report", "pdf"), "error: --report must be one of table, markdown, csv, json, horizons, "
         "lateral, ablation, ablation-markdown, ablation-csv, ablation-json, forecast, forecast-markdown, "
         "forecast-csv, forecast-json, not 'pdf'"),
        (("baselines", "--split-by", "week"), "error: --split-by must be one of scene, time, not 'week'"),
        (("--executor", "slurm", "eval"), "error: --executor must be one of serial, process, ray, not 'slurm'"),
    ],
    ids=["train-model", "eval-report", "baselines-split-by", "executor"],
)  # fmt: skip
def test_a_value_outside_a_choice_is_one_line_exit_2(args, line, sgpred_cli, tmp_path: Path):
    code, out, err = sgpred_cli("-w", tmp_path, *args)
    assert code == 2 and out == ""
    assert err.strip() == line


def test_train_help_groups_its_options_in_panels(sgpred_cli, monkeypatch):
    from sgpred.cli.train import PANELS

    train = dict(_commands())[("train",)]
    unpanelled = [p.opts[0] for p in train.params if getattr(p, "opts", None) and not p.rich_help_panel]
    assert unpanelled == []  # every option of train sits in one of PANELS (--help in typer's own)
    assert len(PANELS) >= 5 and all(len(options) <= 10 for options in PANELS.values())
    monkeypatch.setenv("COLUMNS", "120")
    code, out, _ = sgpred_cli("train", "--help")
    assert code == 0
    positions = [out.index(f"╭─ {panel} ") for panel in PANELS]
    assert positions == sorted(positions) or len(set(positions)) == len(PANELS)
    model = out[out.index("╭─ Model ") : out.index("╰", out.index("╭─ Model "))]
    assert "--model" in model and "--lr" not in model


def test_the_demo_takes_the_threads_that_train_s_warning_suggests(monkeypatch, sgpred_cli, tmp_path: Path):
    from sgpred.training.sweep import load_warning

    warning = load_warning(2, cores=2, load=1.8) or ""
    hint = re.search(r"try (--threads \d+)", warning)
    assert hint is not None, warning
    calls: list[list[str]] = []

    def fake_invoke(argv: list[str]) -> int:
        calls.append([str(a) for a in argv])
        return 0

    monkeypatch.setattr("sgpred.cli.invoke", fake_invoke)
    from sgpred.cli.demo import WORKSPACES

    for work in WORKSPACES:  # the runs folders that eval lists at the end
        (tmp_path / work / "runs").mkdir(parents=True)
    code, _, err = sgpred_cli("-w", tmp_path, "demo", *hint.group(1).split(), "--epochs", "1")
    assert code == 0, err
    trains = [argv for argv in calls if "train" in argv]
    assert trains and all(argv[-2:] == hint.group(1).split() for argv in trains)


def test_a_skip_reports_the_warnings_of_the_build_again(sgpred_cli, synth_tracks: Path, tmp_path: Path):
    """The build's warnings live in its manifest: a skip's --json has them, its summary says how many."""
    import json
    import shutil

    import pandas as pd

    ws = tmp_path / "ws"
    shutil.copytree(synth_tracks, ws)
    scenes = pd.read_parquet(ws / "tracks" / "scenes.parquet")
    broken = tmp_path / "broken.osm"
    broken.write_text("<osm>not a map")  # a broken map: lanes inferred, with warnings
    scenes["map_path"] = str(broken)
    scenes.to_parquet(ws / "tracks" / "scenes.parquet", index=False)
    code, out, err = sgpred_cli("-w", ws, "--json", "build-graphs", "--allow-missing-maps")
    assert code == 0, err
    built = json.loads(out)
    assert built["status"] == "done" and built["warnings"], built
    index = pd.read_parquet(ws / "graphs" / "index.parquet")  # and the index names each graph's location
    assert set(index["location"]) == set(scenes["location"]) == {"SYN_Merge_Crossing"}
    code, out, err = sgpred_cli("-w", ws, "--json", "build-graphs", "--allow-missing-maps")
    again = json.loads(out)
    assert again["status"] == "skipped" and again["warnings"] == built["warnings"]
    assert again["info"]["warnings_when_built"] == len(built["warnings"])
    code, out, err = sgpred_cli("-w", ws, "build-graphs", "--allow-missing-maps")
    n = len(built["warnings"])
    assert code == 0 and f"skipped; {n} warning{'s' if n > 1 else ''} when built" in " ".join(out.split())
    assert all(w.split()[0] in err for w in built["warnings"])
