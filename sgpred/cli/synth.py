"""`sgpred synth`: one sub-command per dataset of ``sgpred.synth.DATASETS``, each in cli/synth_<dataset>.py."""

from __future__ import annotations

import importlib

import typer

HELP = "Generate small datasets in the real INTERACTION and PandaSet formats (tests, demo)."


def register(app: typer.Typer, name: str) -> None:
    from sgpred.synth import DATASETS

    sub = typer.Typer(help=HELP, no_args_is_help=True)
    for dataset in DATASETS:
        importlib.import_module(f"sgpred.cli.synth_{dataset}").register(sub, dataset)
    app.add_typer(sub, name=name)
