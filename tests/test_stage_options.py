"""eval's, predict's, render's and export's options are declared once (issue 23), as dedup's and train's:
the command's flags, their help and defaults, and the API's keywords come from the stage's options
dataclass, and what the command parses reaches the API as that dataclass's values."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import typer

from sgpred import api
from sgpred.cli import app
from sgpred.cli.config_options import flag_param, on_command_line
from sgpred.errors import OptionError, UsageError
from sgpred.evaluation.options import EvalOptions, PredictOptions
from sgpred.options import config_from, declared
from sgpred.render_options import ExportOptions, RenderOptions

PACKAGE = Path(__file__).resolve().parents[1] / "sgpred"


@dataclass(frozen=True)
class Stage:
    command: str
    options: type
    explicit: frozenset[str]  # the command's parameters that are no option: runs, folders, files
    api: tuple[str, ...]  # the API functions that take the options as keywords
    call: dict[str, tuple[Any, ...]]  # per API function, its positional arguments
    positional: tuple[str, ...]  # the command's arguments
    args: tuple[str, ...]  # flags that set options away from their defaults
    parsed: dict[str, Any]  # the options those flags give
    edit: tuple[str, str, str, str]  # (file, text, text with another default, what --help then shows)


STAGES = [
    Stage(
        "eval",
        EvalOptions,
        frozenset({"run", "graphs", "runs", "out", "cases", "submission", "submission_of"}),
        ("evaluate",),
        {"evaluate": ()},
        (),
        ("--by", "location", "--by", "scene", "--no-cache", "--bootstrap", "5", "-r", "csv", "--device", "cpu"),
        {"by": ("location", "scene"), "cache": False, "bootstrap": 5, "report": "csv", "device": "cpu"},
        ("evaluation/options.py", "        1000,\n", "        999,\n", "[default: 999]"),
    ),
    Stage(
        "predict",
        PredictOptions,
        frozenset({"run", "out", "graphs", "runs"}),
        ("predict", "write_predictions"),
        {"predict": ("single",), "write_predictions": ("single", None)},
        ("single",),
        ("--split", "val", "--include-unfinished"),
        {"split": "val", "include_unfinished": True},
        ("evaluation/options.py", 'option("test", "all: every', 'option("val", "all: every', "[default: val]"),
    ),
    Stage(
        "render",
        RenderOptions,
        frozenset({"scene", "frame", "frames", "graphs", "tracks", "map_file", "out", "forecast"}),
        ("render",),
        {"render": ("toy", 1)},
        ("toy", "1"),
        ("--no-labels", "--dpi", "200", "--edges", "lon,int", "--around", "7", "--radius", "10"),
        {"labels": False, "dpi": 200, "edges": "lon,int", "around": "7", "radius": 10.0},
        ("render_options.py", "DEFAULT_DPI = 120 ", "DEFAULT_DPI = 150 ", "[default: 150]"),
    ),
    Stage(
        "export",
        ExportOptions,
        frozenset({"scene", "frame", "frames", "graphs", "out"}),
        ("export",),
        {"export": ("toy", 1)},
        ("toy", "1"),
        ("--format", "json"),
        {"format": "json"},
        ("render_options.py", "        None,\n        \"File format", "        \"json\",\n        \"File format",
         "[default: json]"),
    ),
]  # fmt: skip
IDS = [stage.command for stage in STAGES]


def _click_params(command: str) -> dict[str, Any]:
    return {p.name: p for p in typer.main.get_command(app).commands[command].params}  # type: ignore[attr-defined]


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_command_s_options_are_the_declared_ones(stage: Stage):
    """One flag per declared option, with the declared help (its [default: ...] from the field), no
    default of its own; every other parameter is a run, a folder or a file."""
    params = _click_params(stage.command)
    options = {flag_param(item): item for item in on_command_line(stage.options)}
    assert [item.name for item in options.values()] == [item.name for item in declared(stage.options)]
    assert set(params) - {"help"} == set(options) | stage.explicit
    for name, item in options.items():
        param = params[name]
        assert param.help == item.help_text(), name
        assert param.default in (None, False), name  # the dataclass's default is the only one
        assert f"--{name.replace('_', '-')}" in param.opts
        if item.spec.short:
            assert item.spec.short in param.opts
        if item.spec.negatable:
            assert param.secondary_opts == [f"--no-{name.replace('_', '-')}"]


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_api_takes_the_declared_options_as_keywords(stage: Stage, tmp_path: Path):
    for function_name in stage.api:
        function = getattr(api, function_name)
        keywords = inspect.signature(function).parameters
        for item in declared(stage.options):
            assert keywords[item.name].kind is inspect.Parameter.KEYWORD_ONLY, item.name
            assert keywords[item.name].default is None, item.name  # "not given": the dataclass's default
        with pytest.raises(OptionError) as err:  # refused before anything is read or written
            function(*stage.call[function_name], workspace=tmp_path / "ws", colour="red")
        assert err.value.key == "colour" and "known:" in str(err.value)
    assert not (tmp_path / "ws").exists()


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_what_the_command_parses_reaches_the_api_as_the_options(
    stage: Stage, sgpred_cli, monkeypatch, tmp_path: Path
):
    seen: list[dict[str, Any]] = []

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.append(kwargs)
        raise UsageError("stopped by the test")

    monkeypatch.setattr(api, stage.api[-1], spy)
    names = {item.name for item in declared(stage.options)}
    for flags, expected in [(stage.args, stage.options(**stage.parsed)), ((), stage.options())]:
        code, _, err = sgpred_cli("-w", tmp_path, stage.command, *stage.positional, *flags)
        assert code == 2 and "stopped by the test" in err, err
        given = {key: value for key, value in seen.pop().items() if key in names}
        assert config_from(stage.options, given) == expected


PROBE = r"""
import json, sys
from typer.testing import CliRunner
from sgpred.cli import app

out = CliRunner().invoke(app, [sys.argv[1], "--help"], env={"COLUMNS": "250"}).output
print(json.dumps(out.splitlines()))
"""


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_a_default_changed_in_the_declaration_shows_in_help(stage: Stage, tmp_path: Path):
    """A copy of the package with one default changed in the options dataclass: --help shows it."""
    copy = tmp_path / "sgpred"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    file, text, changed, shown = stage.edit
    source = (copy / file).read_text()
    assert source.count(text) == 1, text
    (copy / file).write_text(source.replace(text, changed))
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, stage.command],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,  # the copy, not the checkout, is imported
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert any(shown in line for line in json.loads(done.stdout))
