"""The synth commands' options are declared once (issue 23), as convert's: each generator's options
dataclass (``sgpred.synth.<name>_options``) is the declaration of ``sgpred synth <name>``'s flags, their
help, ``[default: ...]`` and click range (``<int range> [x>=1]``), and of ``api.synth``'s keywords; what
the command parses reaches the generator as that dataclass's values (``--seed``, else the global one),
and a default changed in the declaration reaches the flag and the API."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from sgpred import api
from sgpred.datasets import get_spec
from sgpred.errors import OptionError, UsageError
from sgpred.synth import argoverse2_options, interaction_options, pandaset_options
from tests.option_checks import check_flags_are_declared, probe_edited_copy


@dataclass(frozen=True)
class Synth:
    dataset: str
    options: type  # the declaration (the generator's StageOptions is it, or adds to it)
    given: tuple[str, ...]  # flags that set every option away from its default
    parsed: dict[str, Any]  # the options those flags give
    bad: tuple[str, Any]  # an option and a value its dataclass refuses
    edit: tuple[str, str, str]  # (file, text, text with another default)
    changed: tuple[str, Any, str]  # (option, its value after the edit, what its --help line then shows)


SYNTHS = [
    Synth(
        "interaction",
        interaction_options.StageOptions,
        ("--seed", "3", "--duration", "12", "--vehicles", "5", "--pedestrians", "1", "--recordings", "2"),
        {"seed": 3, "duration": 12.0, "vehicles": 5, "pedestrians": 1, "recordings": 2},
        ("recordings", 0),
        ("synth/interaction_options.py", "        24, \"Vehicles", "        30, \"Vehicles"),
        ("vehicles", 30, "[default: 30]"),
    ),
    Synth(
        "pandaset",
        pandaset_options.SynthOptions,
        ("--seed", "4", "--frames", "20", "--objects", "7", "--density", "0.5", "--sequences", "2", "--no-gzip"),
        {"seed": 4, "frames": 20, "objects": 7, "density": 0.5, "sequences": 2, "gzip": False},
        ("frames", 1),
        ("synth/pandaset_options.py", "option(80, ", "option(40, "),
        ("frames", 40, "[default: 40]"),
    ),
    Synth(
        "argoverse2",
        argoverse2_options.StageOptions,
        ("--seed", "5", "--scenarios", "2", "--splits", "val,test", "--vehicles", "3"),
        {"seed": 5, "scenarios": 2, "splits": ("val", "test"), "vehicles": 3},
        ("vehicles", 41),
        ("synth/argoverse2_options.py", "option(4, ", "option(6, "),
        ("scenarios", 6, "[default: 6]"),
    ),
]  # fmt: skip
IDS = [synth.dataset for synth in SYNTHS]


def _spy(monkeypatch, dataset: str) -> list[Any]:
    """The generator's ``synth_stage`` replaced by one that keeps the options the stage hands it."""
    seen: list[Any] = []

    def spy(out_dir: Path, options: Any, **kwargs: Any) -> Any:
        seen.append(options)
        raise UsageError("stopped by the test")

    monkeypatch.setattr(importlib.import_module(str(get_spec(dataset).synth)), "synth_stage", spy)
    return seen


@pytest.mark.parametrize("synth", SYNTHS, ids=IDS)
def test_the_command_s_options_are_the_declared_ones(synth: Synth):
    check_flags_are_declared(f"synth {synth.dataset}", synth.options, frozenset({"out", "force"}))


@pytest.mark.parametrize("synth", SYNTHS, ids=IDS)
def test_the_api_takes_the_declared_options_and_refuses_others(synth: Synth, monkeypatch, tmp_path: Path):
    with pytest.raises(OptionError) as err:
        api.synth(synth.dataset, tmp_path / "out", colour="red")
    assert err.value.key == "colour"
    key, value = synth.bad
    with pytest.raises(OptionError) as err:
        api.synth(synth.dataset, tmp_path / "out", **{key: value})
    assert err.value.key == key
    assert not (tmp_path / "out").exists()
    seen = _spy(monkeypatch, synth.dataset)
    with pytest.raises(UsageError):
        api.synth(synth.dataset, tmp_path / "out", **synth.parsed)
    made = seen.pop()
    assert made == type(made)(**synth.parsed)


@pytest.mark.parametrize("synth", SYNTHS, ids=IDS)
def test_what_the_command_parses_reaches_the_generator_as_the_options(
    synth: Synth, sgpred_cli, monkeypatch, tmp_path: Path
):
    seen = _spy(monkeypatch, synth.dataset)
    for flags, parsed in [(synth.given, synth.parsed), ((), {}), (("--seed", "9"), {"seed": 9})]:
        code, _, err = sgpred_cli(
            "-w", tmp_path, "--seed", "9", "synth", synth.dataset, tmp_path / "o", *flags
        )
        assert code == 2 and "stopped by the test" in err, err
        made = seen.pop()
        assert made == type(made)(**{"seed": 9, **parsed}), flags  # no --seed: the global one


PROBE = r"""
import importlib, json, sys
from typer.testing import CliRunner
from sgpred import api
from sgpred.cli import app
from sgpred.datasets import get_spec
from sgpred.errors import UsageError

dataset, option = sys.argv[1:]
help_text = CliRunner().invoke(app, ["synth", dataset, "--help"], env={"COLUMNS": "250"}).output
seen = []

def spy(out_dir, options, **kwargs):
    seen.append(getattr(options, option))
    raise UsageError("stopped")

importlib.import_module(get_spec(dataset).synth).synth_stage = spy
CliRunner().invoke(app, ["-w", "ws", "synth", dataset, "out"])  # no flags: the declared default
try:
    api.synth(dataset, "out", workspace="ws")  # no keyword: the declared default
except UsageError:
    pass
print(json.dumps({"help": help_text.splitlines(), "seen": seen}))
"""


@pytest.mark.parametrize("synth", SYNTHS, ids=IDS)
def test_a_default_changed_in_the_declaration_reaches_the_flag_and_the_api(synth: Synth, tmp_path: Path):
    option, value, shown = synth.changed
    out = probe_edited_copy(tmp_path, synth.edit, PROBE, synth.dataset, option)
    flag = f"--{option.replace('_', '-')}"
    assert any(flag in line and shown in line for line in out["help"]), out["help"]
    assert out["seen"] == [value, value]  # the command's, the API's
