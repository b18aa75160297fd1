"""Checks shared by the tests that a stage's options are declared once (tests/test_stage_options.py,
tests/test_build_case_baseline_options.py): the command's flags are the declaration's, the API takes
them as keywords, and a copy of the package with one default edited shows what that edit reaches."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
import typer

from sgpred.cli import app
from sgpred.cli.config_options import flag_param, on_command_line
from sgpred.errors import OptionError
from sgpred.options import declared

PACKAGE = Path(__file__).resolve().parents[1] / "sgpred"


def click_params(command: str) -> dict[str, Any]:
    """The click parameters of ``sgpred COMMAND`` (``"convert pandaset"``: a sub-command), by name."""
    found: Any = typer.main.get_command(app)
    for name in command.split():
        found = found.commands[name]
    return {p.name: p for p in found.params}


def check_flags_are_declared(
    command: str, options: type, explicit: frozenset[str], hidden: frozenset[str] = frozenset()
) -> None:
    """One flag per declared option (but ``hidden``, given through an explicit parameter), with the
    declared help (its [default: ...] from the field) and no default of its own; every other parameter
    is one of ``explicit`` (a run, a folder, a file, --force)."""
    params = click_params(command)
    flags = {flag_param(item): item for item in on_command_line(options)}
    assert {item.name for item in declared(options)} - {item.name for item in flags.values()} == hidden
    assert set(params) - {"help"} == set(flags) | explicit
    for name, item in flags.items():
        param = params[name]
        assert param.help == item.help_text(), name
        assert param.default in (None, False), name  # the dataclass's default is the only one
        assert f"--{name.replace('_', '-')}" in param.opts
        if item.spec.short:
            assert item.spec.short in param.opts
        if item.spec.negatable:
            assert param.secondary_opts == [f"--no-{name.replace('_', '-')}"]


def check_api_keywords(
    function: Callable[..., Any], options: type, args: Sequence[Any], workspace: Path
) -> None:
    """``function`` takes every declared option as a keyword defaulting to None ("not given": the
    dataclass's default) and refuses an unknown one before it reads or writes anything."""
    keywords = inspect.signature(function).parameters
    for item in declared(options):
        assert keywords[item.name].kind is inspect.Parameter.KEYWORD_ONLY, item.name
        assert keywords[item.name].default is None, item.name
    with pytest.raises(OptionError) as err:
        function(*args, workspace=workspace, colour="red")
    assert err.value.key == "colour" and "known:" in str(err.value)
    assert not workspace.exists()


def probe_edited_copy(tmp_path: Path, edit: tuple[str, str, str], probe: str, *args: str) -> Any:
    """Run ``probe`` (a Python script printing JSON) on a copy of the package with ``edit`` = (file,
    text, replacement) made in it; its JSON."""
    file, text, changed = edit
    copy = tmp_path / "sgpred"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    source = (copy / file).read_text()
    assert source.count(text) == 1, text
    (copy / file).write_text(source.replace(text, changed))
    done = subprocess.run(
        [sys.executable, "-c", probe, *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        cwd=tmp_path,  # the copy, not the checkout, is imported
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)
