"""Each default the CLI shows is written once, in the library (issue 23): the command's default, the
API's keyword and the library's parameter are the same object, so a restated literal fails here."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import pytest

from sgpred.evaluation.baseline_options import BaselinesOptions
from sgpred.forecast.case_options import CaseOptions
from sgpred.options import declared, default_text
from sgpred.render_options import DEFAULT_DPI, GIF_FPS, RenderOptions
from sgpred.scene.graph_options import GraphOptions
from sgpred.scene.relation_params import RelationParams
from sgpred.training.config import TrainConfig


def _default(function: Callable[..., Any], name: str) -> Any:
    return inspect.signature(function).parameters[name].default


def _render_frames() -> Callable[..., Any]:
    from sgpred.render import render_frames

    return render_frames


def _render_scene() -> Callable[..., Any]:
    from sgpred.render import render_scene

    return render_scene


def _render_options() -> Any:
    """The declaration (the CLI's --fps / --dpi and api.render's keywords come from it:
    tests/test_stage_options.py)."""
    return RenderOptions


def _build_params() -> Any:
    from sgpred.scene.build import BuildParams

    return BuildParams


def _graph_options() -> Any:
    """The declaration (the CLI's --max-distance and api.build_graphs' keyword come from it:
    tests/test_build_case_baseline_options.py)."""
    return GraphOptions


def _train_default(name: str) -> Any:
    return next(item.default for item in declared(TrainConfig) if item.name == name)


CASES = [
    pytest.param(
        _graph_options, "max_distance", RelationParams.max_distance, id="graph-options-max-distance"
    ),
    pytest.param(_build_params, "max_distance", RelationParams.max_distance, id="build-params-max-distance"),
    pytest.param(_render_options, "fps", GIF_FPS, id="render-options-fps"),
    pytest.param(_render_frames, "fps", GIF_FPS, id="render-frames-fps"),
    pytest.param(_render_scene, "fps", GIF_FPS, id="render-scene-fps"),
    pytest.param(_render_options, "dpi", DEFAULT_DPI, id="render-options-dpi"),
    pytest.param(_render_scene, "dpi", DEFAULT_DPI, id="render-scene-dpi"),
]


@pytest.mark.parametrize(("function", "name", "source"), CASES)
def test_default_is_the_one_declared(
    function: Callable[[], Callable[..., Any]], name: str, source: Any
) -> None:
    # ``is``: an equal literal written again elsewhere is another object, so restating it fails
    assert _default(function(), name) is source


@pytest.mark.parametrize(
    ("command", "flag", "shown"),
    [
        pytest.param(
            "build-graphs",
            "--max-distance",
            f"[default: {default_text(RelationParams.max_distance)}]",
            id="max-distance",
        ),
        pytest.param(
            "cases",
            "--fractions",
            f"[default: {default_text(_train_default('fractions'))}]",
            id="cases-fractions",
        ),
        pytest.param(
            "baselines",
            "--fractions",
            f"[default: {default_text(_train_default('fractions'))}]",
            id="baselines-fractions",
        ),
        pytest.param("baselines", "--every", f"[default: {_train_default('every')}]", id="baselines-every"),
        pytest.param("render", "--fps", f"[default: {default_text(GIF_FPS)}]", id="fps"),
        pytest.param("render", "--dpi", f"[default: {DEFAULT_DPI}]", id="dpi"),
    ],
)
def test_help_shows_the_declared_default(command: str, flag: str, shown: str) -> None:
    from typer.testing import CliRunner

    from sgpred.cli import app

    out = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "200"}).output
    line = next(line for line in out.splitlines() if line.lstrip("│ ").startswith(f"{flag} "))  # its row
    assert shown in line


SHARED = [("cases", CaseOptions, name) for name in ("seed", "fractions")] + [
    ("baselines", BaselinesOptions, name) for name in ("target", "every", "fractions", "split_by", "seed")
]


@pytest.mark.parametrize(("stage", "config_type", "name"), SHARED, ids=[f"{s}-{n}" for s, _, n in SHARED])
def test_the_split_options_of_cases_and_baselines_are_train_s(
    stage: str, config_type: type, name: str
) -> None:
    """Their split is train's (``option_as``): the default and the checks are train's declaration, not
    a copy of it (a list default is copied per instance, so the checks' identity tells)."""
    train = next(item for item in declared(TrainConfig) if item.name == name)
    mine = next(item for item in declared(config_type) if item.name == name)
    assert mine.default == train.default
    assert (mine.spec.check, mine.spec.parse, mine.spec.choices) == (
        train.spec.check,
        train.spec.parse,
        train.spec.choices,
    )
    assert (mine.spec.minimum, mine.spec.positive) == (train.spec.minimum, train.spec.positive)
