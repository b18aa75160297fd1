"""Each default the CLI shows is written once, in the library (issue 23): the command's default, the
API's keyword and the library's parameter are the same object, so a restated literal fails here."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import pytest

from sgpred import api
from sgpred.cli.graphs import build_graphs_command
from sgpred.options import default_text
from sgpred.render_options import DEFAULT_DPI, GIF_FPS, RenderOptions
from sgpred.scene.relation_params import RelationParams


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


CASES = [
    pytest.param(
        lambda: build_graphs_command, "max_distance", RelationParams.max_distance, id="cli-max-distance"
    ),
    pytest.param(
        lambda: api.build_graphs, "max_distance", RelationParams.max_distance, id="api-max-distance"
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
        pytest.param("build-graphs", "--max-distance", "[default: 50.0]", id="max-distance"),
        pytest.param("render", "--fps", f"[default: {default_text(GIF_FPS)}]", id="fps"),
        pytest.param("render", "--dpi", f"[default: {DEFAULT_DPI}]", id="dpi"),
    ],
)
def test_help_shows_the_declared_default(command: str, flag: str, shown: str) -> None:
    from typer.testing import CliRunner

    from sgpred.cli import app

    out = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "200"}).output
    line = next(line for line in out.splitlines() if flag in line)
    assert shown in line
