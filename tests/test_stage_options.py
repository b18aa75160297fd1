"""eval's, predict's, render's and export's options are declared once (issue 23), as dedup's and train's:
the command's flags, their help and defaults, and the API's keywords come from the stage's options
dataclass, and what the command parses reaches the API as that dataclass's values."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from sgpred import api
from sgpred.errors import UsageError
from sgpred.evaluation.options import EvalOptions, PredictOptions
from sgpred.options import config_from, declared
from sgpred.render_options import ExportOptions, RenderOptions
from tests.option_checks import check_api_keywords, check_flags_are_declared, probe_edited_copy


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


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_command_s_options_are_the_declared_ones(stage: Stage):
    check_flags_are_declared(stage.command, stage.options, stage.explicit)


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_api_takes_the_declared_options_as_keywords(stage: Stage, tmp_path: Path):
    for function_name in stage.api:
        check_api_keywords(
            getattr(api, function_name), stage.options, stage.call[function_name], tmp_path / "ws"
        )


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
    *edit, shown = stage.edit
    help_lines = probe_edited_copy(tmp_path, tuple(edit), PROBE, stage.command)
    assert any(shown in line for line in help_lines)
