"""The convert commands' options are declared once (issue 23), as dedup's and build-graphs': each
adapter's options dataclass (``sgpred.datasets.<name>_options.ConvertOptions``) is the declaration of
``sgpred convert <name>``'s flags, their help and ``[default: ...]``, and of ``api.convert``'s keywords
for that dataset; what the command parses reaches the adapter as that dataclass's values, an option the
stage sets (INTERACTION's ``cache``) is no flag, and a default changed in the declaration reaches both
the flag and the API."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from sgpred import api
from sgpred.cli.config_options import on_command_line
from sgpred.datasets import argoverse2_options, get_adapter, interaction_options, pandaset_options
from sgpred.errors import OptionError, UsageError
from sgpred.options import declared
from tests.option_checks import check_flags_are_declared, probe_edited_copy


@dataclass(frozen=True)
class Convert:
    dataset: str
    options: type  # the declaration (the adapter's options_type)
    hidden: frozenset[str]  # declared options that are no flag (the stage sets them; API only)
    given: tuple[tuple[tuple[str, ...], dict[str, Any]], ...]  # flags, and the options they give
    bad: tuple[str, Any]  # an option and a value its dataclass refuses
    edit: tuple[str, str, str]  # (file, text, text with another default)
    changed: tuple[str, Any, tuple[str, ...]]  # (option, value after the edit, one --help line shows)

    @property
    def command(self) -> str:
        return f"convert {self.dataset}"


EXPLICIT = frozenset({"root", "out", "force"})  # ROOT, --out, --force: every convert command's own

CONVERTS = [
    Convert(
        "interaction",
        interaction_options.ConvertOptions,
        frozenset({"cache"}),
        (
            (("--maps", "m", "--split", "val.txt", "--include-test-scenario"),
             {"maps": Path("m"), "split": Path("val.txt"), "include_test_scenario": True}),
            (("--no-split",), {"no_split": True}),
            (("--split", "auto"), {"split": Path("auto")}),  # a file named auto, as before
        ),
        ("no_split", "yes"),
        ("datasets/interaction_options.py", "    include_test_scenario: bool = option(\n        False,",
         "    include_test_scenario: bool = option(\n        True,"),
        ("include_test_scenario", True, ("--no-include-test-scenario", "Also convert")),
    ),
    Convert(
        "pandaset",
        pandaset_options.ConvertOptions,
        frozenset(),
        (
            (("--max-range", "inf", "--keep-static", "--filter-order", "3", "--cutoff-hz", "2",
              "--ego-length", "4.5", "--ego-width", "1.8"),
             {"max_range": math.inf, "keep_static": True, "filter_order": 3, "cutoff_hz": 2.0, "ego_length": 4.5,
              "ego_width": 1.8}),
        ),
        ("filter_order", 0),
        ("datasets/pandaset_options.py", 'option(2, "Butterworth', 'option(3, "Butterworth'),
        ("filter_order", 3, ("--filter-order", "[default: 3]")),
    ),
    Convert(
        "argoverse2",
        argoverse2_options.ConvertOptions,
        frozenset(),
        ((("--keep-static",), {"keep_static": True}),),
        ("keep_static", 1),
        ("datasets/argoverse2_options.py", "as ``other``\n        False,", "as ``other``\n        True,"),
        ("keep_static", True, ("--no-keep-static",)),
    ),
]  # fmt: skip
IDS = [convert.dataset for convert in CONVERTS]


@pytest.mark.parametrize("convert", CONVERTS, ids=IDS)
def test_the_declaration_is_the_adapter_s_options(convert: Convert):
    assert get_adapter(convert.dataset).options_type is convert.options
    assert {item.name for item in declared(convert.options)} == set(convert.options.__dataclass_fields__)


@pytest.mark.parametrize("convert", CONVERTS, ids=IDS)
def test_the_command_s_options_are_the_declared_ones(convert: Convert):
    check_flags_are_declared(convert.command, convert.options, EXPLICIT, convert.hidden)


@pytest.mark.parametrize("convert", CONVERTS, ids=IDS)
def test_the_api_takes_the_declared_options_as_keywords(convert: Convert, tmp_path: Path):
    """api.convert takes every declared option of the dataset (the hidden ones too) and refuses an
    unknown one, or a bad value, before it reads or writes anything."""
    ws = tmp_path / "ws"
    with pytest.raises(OptionError) as err:
        api.convert(convert.dataset, tmp_path / "raw", workspace=ws, colour="red")
    assert err.value.key == "colour"
    assert str(err.value).endswith("known: " + ", ".join(item.name for item in declared(convert.options)))
    key, value = convert.bad
    with pytest.raises(OptionError) as err:
        api.convert(convert.dataset, tmp_path / "raw", workspace=ws, **{key: value})
    assert err.value.key == key
    assert not ws.exists()


def _spy(monkeypatch, dataset: str) -> list[Any]:
    """The adapter's ``discover`` replaced by one that keeps the options the stage hands it."""
    seen: list[Any] = []

    def spy(self: Any, root: Path, options: Any) -> Any:
        seen.append(options)
        raise UsageError("stopped by the test")

    monkeypatch.setattr(type(get_adapter(dataset)), "discover", spy)
    return seen


def _shown(options: Any) -> dict[str, Any]:
    """The options of the command line (not those the stage sets), by name."""
    return {item.name: getattr(options, item.name) for item in on_command_line(type(options))}


@pytest.mark.parametrize("convert", CONVERTS, ids=IDS)
def test_what_the_command_parses_reaches_the_adapter_as_the_options(
    convert: Convert, sgpred_cli, monkeypatch, tmp_path: Path
):
    seen = _spy(monkeypatch, convert.dataset)
    for flags, parsed in [*convert.given, ((), {})]:
        code, _, err = sgpred_cli("-w", tmp_path, "convert", convert.dataset, tmp_path / "raw", *flags)
        assert code == 2 and "stopped by the test" in err, err
        assert _shown(seen.pop()) == _shown(convert.options(**parsed)), flags


def test_the_cache_is_set_by_the_stage_or_given_to_the_api(sgpred_cli, monkeypatch, tmp_path: Path):
    """INTERACTION's ``cache`` is no flag: the stage sets WORKSPACE/cache; the API still takes it."""
    seen = _spy(monkeypatch, "interaction")
    sgpred_cli("-w", tmp_path / "ws", "convert", "interaction", tmp_path / "raw")
    assert seen.pop().cache == tmp_path / "ws" / "cache"
    code, _, err = sgpred_cli("convert", "interaction", tmp_path / "raw", "--cache", tmp_path)
    assert code == 2 and "No such option: --cache" in err
    with pytest.raises(UsageError):
        api.convert("interaction", tmp_path / "raw", workspace=tmp_path / "ws", cache=tmp_path / "c")
    assert seen.pop().cache == tmp_path / "c"


PROBE = r"""
import json, sys
from typer.testing import CliRunner
from sgpred import api
from sgpred.cli import app
from sgpred.datasets import get_adapter
from sgpred.errors import UsageError

dataset, option = sys.argv[1:]
help_text = CliRunner().invoke(app, ["convert", dataset, "--help"], env={"COLUMNS": "250"}).output
seen = []

def spy(self, root, options):
    seen.append(getattr(options, option))
    raise UsageError("stopped")

type(get_adapter(dataset)).discover = spy
CliRunner().invoke(app, ["-w", "ws", "convert", dataset, "raw"])  # no flags: the declared default
try:
    api.convert(dataset, "raw", workspace="ws")  # no keyword: the declared default
except UsageError:
    pass
print(json.dumps({"help": help_text.splitlines(), "seen": seen}))
"""


@pytest.mark.parametrize("convert", CONVERTS, ids=IDS)
def test_a_default_changed_in_the_declaration_reaches_the_flag_and_the_api(convert: Convert, tmp_path: Path):
    """A copy of the package with one default changed where it is declared: --help shows it, and the
    command (no flag given) and the API (no keyword given) hand it to the adapter."""
    option, value, shown = convert.changed
    out = probe_edited_copy(tmp_path, convert.edit, PROBE, convert.dataset, option)
    assert any(all(text in line for text in shown) for line in out["help"]), out["help"]
    assert out["seen"] == [value, value]  # the command's, the API's
