"""`sgpred synth`: one sub-command per registered dataset with a generator (sgpred.datasets), each in the
module its ``DatasetSpec.synth_cli`` names (cli/synth_<dataset>.py for sgpred's own)."""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.config_options import REQUIRED, command_signature, config_values, force_parameter, keyword

if TYPE_CHECKING:
    from sgpred.results import StageResult

HELP = "Generate small datasets in the real INTERACTION and PandaSet formats (tests, demo)."


def register(app: typer.Typer, name: str) -> None:
    from sgpred.cli.convert import cli_specs

    sub = typer.Typer(help=HELP, no_args_is_help=True)
    for spec in cli_specs():
        if spec.synth_cli is not None:
            importlib.import_module(spec.synth_cli).register(sub, spec.name)
    app.add_typer(sub, name=name)


def synth_signature(
    options_type: type, out_help: str, *, out_required: bool, force_help: str
) -> inspect.Signature:
    """A synth command's signature: ``OUT`` (``out_help``; optional unless ``out_required``), one flag
    per option of the generator's options dataclass ``options_type`` (its declaration: help,
    ``[default: ...]``; ``--seed`` first), then ``--force`` (``force_help``)."""
    out_type: Any = Path if out_required else Path | None
    out = keyword(
        "out", Annotated[out_type, typer.Argument(help=out_help)], REQUIRED if out_required else None
    )
    return command_signature(options_type, force_parameter(force_help), leading=(out,))


def run_synth_command(
    ctx: typer.Context,
    dataset: str,
    options_type: type,
    given: dict[str, Any],
    summary_rows: Callable[[StageResult], dict[str, Any] | None],
) -> None:
    """What every synth sub-command does: ``api.synth`` with the options the command line gave (its own
    ``--seed``, else the global one; the others left out when not given, so the declared default holds)
    and progress bars, then ``summary_rows(result)`` as the summary table."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    values = config_values(options_type, given)
    seed = st.seed_or_global(values.pop("seed"))
    options = {key: value for key, value in values.items() if value is not None}
    with progress_callback(st) as progress:
        result = api.synth(
            dataset,
            given["out"],
            workspace=st.ws,
            seed=seed,
            force=given["force"],
            progress=progress,
            **options,
        )
    show_result(result, f"synth {dataset}", summary_rows(result))
