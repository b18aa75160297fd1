"""build-graphs', cases' and baselines' options are declared once (issue 23), as dedup's and train's: the
command's flags, their help and defaults, and the API's keywords come from the stage's options dataclass
(``GraphOptions``, ``CaseOptions``, ``BaselinesOptions``); what the command parses reaches the stage as
that dataclass's values, and a default changed in the declaration reaches both the flag and the API."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from sgpred import api
from sgpred.errors import OptionError, UsageError
from sgpred.evaluation.baseline_options import BaselinesOptions
from sgpred.forecast.case_options import CaseOptions
from sgpred.options import config_from, declared
from sgpred.scene.graph_options import GraphOptions
from tests.option_checks import check_api_keywords, check_flags_are_declared, probe_edited_copy


def _build_params() -> type:
    from sgpred.scene.build import BuildParams

    return BuildParams


def _case_params() -> type:
    from sgpred.forecast.cases import CaseParams

    return CaseParams


@dataclass(frozen=True)
class Stage:
    command: str
    options: type  # the declaration
    made: Any  # () -> the type the API makes of the keywords (the declaration, or a subclass of it)
    explicit: frozenset[str]  # the command's parameters that are no option: folders, --force
    hidden: frozenset[str]  # declared options the command gives through an explicit parameter
    api: str  # the API function that takes the options as keywords
    stage: tuple[str, str]  # (module, function) the API hands the made options to
    args: tuple[str, ...]  # flags that set every option on the command line away from its default
    parsed: dict[str, Any]  # the options those flags give
    edit: tuple[str, str, str]  # (file, text, text with another default)
    changed: tuple[str, Any, str]  # (option, its value after the edit, what --help then shows)
    bad: tuple[str, Any]  # an option and a value its declaration refuses


STAGES = [
    Stage(
        "build-graphs",
        GraphOptions,
        _build_params,
        frozenset({"tracks", "out", "force"}),
        frozenset(),
        "build_graphs",
        ("sgpred.scene.stage", "run_build_graphs"),
        ("--max-distance", "80", "--node-features", "type,speed,heading", "--label-horizon", "2",
         "--delta-frames", "20", "--lat-change-only", "--allow-missing-maps", "--k-nearest", "2",
         "--horizons", "0.5,1", "--lateral"),
        {"max_distance": 80.0, "node_features": "type,speed,heading", "label_horizon": 2.0, "delta_frames": 20,
         "lat_change_only": True, "allow_missing_maps": True, "k_nearest": 2, "horizons": "0.5,1",
         "lateral": True},
        ("scene/graph_options.py", "        1.0,\n        \"Label horizon", "        2.0,\n        \"Label horizon"),
        ("label_horizon", 2.0, "[default: 2]"),
        ("k_nearest", 0),
    ),
    Stage(
        "cases",
        CaseOptions,
        _case_params,
        frozenset({"graphs", "out", "force"}),
        frozenset(),
        "build_cases",
        ("sgpred.forecast.stage", "run_cases"),
        ("--stride", "5", "--every", "2", "--targets", "focal", "--fractions", "0.6,0.2,0.2", "--seed", "3"),
        {"stride": 5, "every": 2, "targets": "focal", "fractions": (0.6, 0.2, 0.2), "seed": 3},
        ("forecast/case_options.py", "        10,\n", "        7,\n"),
        ("stride", 7, "[default: 7]"),
        ("targets", "everyone"),
    ),
    Stage(
        "baselines",
        BaselinesOptions,
        lambda: BaselinesOptions,
        frozenset({"graphs", "runs", "dataset", "force"}),
        frozenset({"datasets"}),  # --dataset, repeatable
        "baselines",
        ("sgpred.api", "fit_baselines"),
        ("--target", "ego", "--every", "3", "--fractions", "0.6,0.2,0.2", "--split-by", "time",
         "--like", "some-run", "--seed", "4", "--dataset", "a", "--dataset", "b"),
        {"target": "ego", "every": 3, "fractions": (0.6, 0.2, 0.2), "split_by": "time", "like": "some-run",
         "seed": 4, "datasets": ("a", "b")},
        # train's declaration: the baselines' split is train's (option_as), so its default is theirs
        ("training/config.py", "DEFAULT_FRACTIONS = (0.7, 0.15, 0.15)", "DEFAULT_FRACTIONS = (0.8, 0.1, 0.1)"),
        ("fractions", [0.8, 0.1, 0.1], "[default: 0.8,0.1,0.1]"),
        ("every", 0),
    ),
]  # fmt: skip
IDS = [stage.command for stage in STAGES]


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_command_s_options_are_the_declared_ones(stage: Stage):
    check_flags_are_declared(stage.command, stage.options, stage.explicit, stage.hidden)


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_the_api_takes_the_declared_options_as_keywords(stage: Stage, tmp_path: Path):
    function = getattr(api, stage.api)
    check_api_keywords(function, stage.options, (), tmp_path / "ws")
    key, value = stage.bad
    with pytest.raises(OptionError) as err:  # the declaration's check
        function(workspace=tmp_path / "ws", **{key: value})
    assert err.value.key == key
    assert not (tmp_path / "ws").exists()


def _spy(monkeypatch, stage: Stage) -> list[Any]:
    """The stage function the API calls replaced by one that keeps the options it was given."""
    seen: list[Any] = []
    made = stage.made()

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.append(next(a for a in (*args, *kwargs.values()) if isinstance(a, made)))
        raise UsageError("stopped by the test")

    module, name = stage.stage
    monkeypatch.setattr(importlib.import_module(module), name, spy)
    return seen


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_what_the_command_parses_reaches_the_stage_as_the_options(
    stage: Stage, sgpred_cli, monkeypatch, tmp_path: Path
):
    seen = _spy(monkeypatch, stage)
    made = stage.made()
    for flags, expected in [(stage.args, made(**stage.parsed)), ((), made())]:
        code, _, err = sgpred_cli("-w", tmp_path, stage.command, *flags)
        assert code == 2 and "stopped by the test" in err, err
        assert seen.pop() == expected


@pytest.mark.parametrize("stage", [s for s in STAGES if "seed" in s.parsed], ids=lambda s: s.command)
def test_the_split_seed_is_the_global_seed_unless_given(stage: Stage, sgpred_cli, monkeypatch, tmp_path):
    seen = _spy(monkeypatch, stage)
    for flags, seed in [
        (("--seed", "9", stage.command), 9),
        (("--seed", "9", stage.command, "--seed", "2"), 2),
    ]:
        code, _, err = sgpred_cli("-w", tmp_path, *flags)
        assert code == 2 and "stopped by the test" in err, err
        assert seen.pop().seed == seed


def test_a_made_type_adds_no_option():
    """BuildParams and CaseParams are the declarations plus what the stage works out (the label frames
    per dataset, the lane shape): the command and the API offer exactly the declared options."""
    for stage in STAGES:
        made = stage.made()
        assert declared(made) == declared(stage.options)
        assert config_from(made, {}) == made()


PROBE = r"""
import importlib, json, sys
from typer.testing import CliRunner
from sgpred.cli import app
from sgpred.errors import UsageError

command, module, name, option = sys.argv[1:]
help_text = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "250"}).output
seen = []

def spy(*args, **kwargs):
    seen.append([getattr(a, option) for a in (*args, *kwargs.values()) if hasattr(a, option)][0])
    raise UsageError("stopped")

setattr(importlib.import_module(module), name, spy)
CliRunner().invoke(app, ["-w", "ws", command])  # the command, no flags: the declared default
from sgpred import api
try:
    getattr(api, {"build-graphs": "build_graphs", "cases": "build_cases"}.get(command, command))(workspace="ws")
except UsageError:
    pass
print(json.dumps({"help": help_text.splitlines(), "seen": [list(v) if isinstance(v, tuple) else v for v in seen]}))
"""


@pytest.mark.parametrize("stage", STAGES, ids=IDS)
def test_a_default_changed_in_the_declaration_reaches_the_flag_and_the_api(stage: Stage, tmp_path: Path):
    """A copy of the package with one default changed where it is declared: --help shows it, and the
    command (no flag given) and the API (no keyword given) hand it to the stage."""
    option, value, shown = stage.changed
    out = probe_edited_copy(tmp_path, stage.edit, PROBE, stage.command, *stage.stage, option)
    flag = f"--{option.replace('_', '-')}"
    assert any(flag in line and shown in line for line in out["help"]), out["help"]
    assert out["seen"] == [value, value]  # the command's, the API's
