"""`sgpred synth`: one sub-command per registered dataset with a generator (sgpred.datasets), each in the
module its ``DatasetSpec.synth_cli`` names (cli/synth_<dataset>.py for sgpred's own)."""

from __future__ import annotations

import importlib

import typer

HELP = "Generate small datasets in the real INTERACTION and PandaSet formats (tests, demo)."


def register(app: typer.Typer, name: str) -> None:
    from sgpred.cli.convert import cli_specs

    sub = typer.Typer(help=HELP, no_args_is_help=True)
    for spec in cli_specs():
        if spec.synth_cli is not None:
            importlib.import_module(spec.synth_cli).register(sub, spec.name)
    app.add_typer(sub, name=name)
