"""Each train option is declared once (a TrainConfig field made by ``sgpred.options.option``): the
command line, the API keywords, the config-file keys, the sweep axes, the help's defaults, the checks
and the run name all come from that declaration; and run folders load back into a TrainConfig."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sgpred.errors import OptionError, SchemaError
from sgpred.options import declared, default_text
from sgpred.training.config import TrainConfig, build_config, train_config_of

PACKAGE = Path(__file__).resolve().parents[2] / "sgpred"

# One field more, e.g. a learning-rate schedule: nothing else is edited.
NEW_FIELD = """
    schedule: str = option(
        "step",
        "cosine: a cosine decay; step: a step decay",
        panel=OPTIMISATION_PANEL,
        choices=("cosine", "step"),
        name=NamePart(16, valued),
        later=True,
    )
"""
PROBE = r"""
import inspect, json, sys
from pathlib import Path
from typer.testing import CliRunner
from sgpred.cli import app
from sgpred import api
from sgpred.errors import OptionError
from sgpred.training.config import build_config, read_config_file, TrainConfig
from sgpred.training.sweep import check_sweep, plan_sweep

out = {}
runner = CliRunner()
help_text = runner.invoke(app, ["train", "--help"], env={"COLUMNS": "200"}).output
out["help"] = [line for line in help_text.splitlines() if "--schedule" in line]
out["api"] = "schedule" in inspect.signature(api.train).parameters
file = Path(sys.argv[1]) / "c.toml"
file.write_text('schedule = "cosine"\n[sweep]\nschedule = ["cosine", "step"]\n')
out["file"] = read_config_file(file)
cfg = build_config(file)
out["config"] = [cfg.schedule, cfg.default_name(), "schedule" in cfg.to_dict()]
out["default"] = [TrainConfig().resolved().default_name(), "schedule" in TrainConfig().to_dict()]
out["sweep"] = [c.name for c in plan_sweep(check_sweep({"schedule": ["cosine", "step"]}), base=None, config_file=None, options={})]
try:
    build_config(schedule="slow")
except OptionError as exc:
    out["error"] = str(exc)
print(json.dumps(out))
"""


def test_a_new_field_is_an_option_everywhere_with_no_other_edit(tmp_path: Path):
    """A copy of the package with one field added to TrainConfig: the train command has --schedule in
    its panel with its values and default, api.train takes it, a config file and a sweep table name it,
    it is checked, it names runs and config.json leaves it out at its default (runs made before it)."""
    copy = tmp_path / "sgpred"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    config = copy / "training" / "config.py"
    source = config.read_text()
    anchor = "\n    def resolved("
    assert source.count(anchor) == 1
    config.write_text(source.replace(anchor, NEW_FIELD + anchor))
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert len(out["help"]) == 1 and "<cosine|step>" in out["help"][0] and "[default: step]" in out["help"][0]
    assert out["api"] is True
    assert out["file"] == {"schedule": "cosine"}
    assert out["config"] == ["cosine", "single-cosine", True]
    assert out["default"] == ["single", False]  # at its default: the names and config.json of today
    assert out["sweep"] == ["single-cosine", "single"]  # the name shows it: no -schedule<v> suffix
    assert out["error"] == "schedule: must be one of cosine, step, not 'slow'"


def test_the_api_takes_every_declared_option_as_a_keyword():
    keywords = inspect.signature(__import__("sgpred.api").api.train).parameters
    missing = [item.name for item in declared(TrainConfig) if item.name not in keywords]
    assert missing == []
    assert keywords["lr"].default is None and keywords["lr"].kind is inspect.Parameter.KEYWORD_ONLY


@pytest.mark.parametrize(
    "name", [item.name for item in declared(TrainConfig) if item.spec.panel], ids=lambda name: name
)
def test_every_option_on_the_command_line_shows_its_declared_default(name: str):
    from sgpred.cli.train import train_command

    item = next(i for i in declared(TrainConfig) if i.name == name)
    params = inspect.signature(train_command).parameters
    param = params.get(name) or params[f"no_{name}"]  # --no-edge-data flips edge_data's True
    info = param.annotation.__metadata__[0]
    assert info.help == item.help_text() and info.rich_help_panel == item.spec.panel
    assert param.default in (None, False)  # the default is the dataclass's, never restated here
    if item.spec.default_text is None and item.default is not None and not isinstance(item.default, bool):
        assert info.help.endswith(f"  [default: {default_text(item.default)}]")  # 1e-3, 0.7,0.15,0.15


def test_help_and_checks_come_from_the_declaration():
    clip = next(i for i in declared(TrainConfig) if i.name == "clip")
    assert clip.help_text() == "Gradient norm clip  [default: 1]"
    with pytest.raises(OptionError, match="epochs: must be at least 1"):
        build_config(epochs=0)
    with pytest.raises(OptionError, match="lr_factor: must be below 1"):
        build_config(lr_factor=1.5)


def test_an_old_run_config_loads_into_a_train_config(tmp_path: Path):
    """config.json of an earlier version: later fields missing (their defaults), an unknown key ignored."""
    old = {"model": "recurrent", "seq": 15, "stride": 1, "every": 2, "seed": 3, "fractions": [0.6, 0.2, 0.2]}
    cfg = train_config_of({"train": {**old, "retired_option": 1}})
    assert (cfg.model, cfg.seq, cfg.every, cfg.seed, cfg.fractions) == (
        "recurrent",
        15,
        2,
        3,
        [0.6, 0.2, 0.2],
    )
    assert (cfg.split_by, cfg.relations, cfg.horizon, cfg.lateral) == ("scene", None, None, False)
    written = build_config(model="recurrent", seq=15, every=2, seed=3).to_dict()
    assert train_config_of({"train": written}) == build_config(model="recurrent", seq=15, every=2, seed=3)
    with pytest.raises(SchemaError, match="train"):
        train_config_of({"model_config": {}}, tmp_path / "config.json")


def test_no_module_below_the_api_reads_config_train_by_key():
    """Typed to the end: run configs are read through train_config_of, not ``config["train"][...]``."""
    readers = [
        f"{path.relative_to(PACKAGE)}:{n}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if "cli" not in path.parts and path != PACKAGE / "training" / "config.py"  # (the loader's module)
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if '["train"][' in line or '.get("train", {}).get(' in line or '["train"].get(' in line
    ]
    assert readers == []


def test_dedup_options_are_declared_once(tmp_path: Path):
    """dedup's --iou / --exact-max-nodes: one DedupOptions field each (no CLI or API default)."""
    from sgpred import api
    from sgpred.cli.dedup import dedup_command
    from sgpred.dedup_options import DedupOptions

    keywords = inspect.signature(api.dedup).parameters
    assert keywords["iou"].default is None and keywords["exact_max_nodes"].default is None
    flags = inspect.signature(dedup_command).parameters
    assert flags["iou"].default is None
    assert flags["iou"].annotation.__metadata__[0].help.endswith(f"[default: {DedupOptions().iou:g}]")
    with pytest.raises(OptionError, match="is not an option here"):
        api.dedup(workspace=tmp_path, overlap=0.5)
    with pytest.raises(OptionError, match=r"must be in \(0, 1\]"):
        DedupOptions(iou=1.5)
