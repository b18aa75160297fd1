"""`sgpred convert`: one sub-command per registered dataset (sgpred.datasets.DATASETS), each from the
module its ``DatasetSpec.cli`` names (``sgpred.cli.convert_<dataset>`` for sgpred's own) exposing
``register(sub, name)``; a dataset without one gets the generic command (``--opt KEY=VALUE``)."""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.config_options import REQUIRED, command_signature, config_values, force_parameter, keyword

if TYPE_CHECKING:
    from sgpred.datasets import DatasetSpec
    from sgpred.results import StageResult

HELP = "Raw dataset files into the common track table (Parquet, hive-partitioned by dataset and scene)."

# Options every convert sub-command has.
OutOption = Annotated[
    Path | None, typer.Option("--out", "-o", help="Output track folder (default WORKSPACE/tracks).")
]
ForceOption = Annotated[
    bool, typer.Option("--force", "-f", help="Rerun even if inputs and parameters are unchanged.")
]


def convert_signature(options_type: type, root_help: str) -> inspect.Signature:
    """A typed convert command's signature: ``ROOT`` (``root_help``), ``--out``, one flag per option of
    the adapter's options dataclass ``options_type`` on the command line (its declaration: help,
    ``[default: ...]``), then ``--force``."""
    root = keyword("root", Annotated[Path, typer.Argument(help=root_help)], REQUIRED)
    return command_signature(options_type, force_parameter(), leading=(root, keyword("out", OutOption)))


def given_options(options_type: type, given: dict[str, Any]) -> dict[str, Any]:
    """The adapter's options the command line gave (what typer parsed, ``given``), as ``api.convert``'s
    keywords; one not given is left out, so the options dataclass's default holds."""
    return {key: value for key, value in config_values(options_type, given).items() if value is not None}


def run_declared_command(
    ctx: typer.Context,
    dataset: str,
    options_type: type,
    given: dict[str, Any],
    summary_rows: Callable[[StageResult, bool], dict[str, Any]],
) -> None:
    """What a convert command built by ``convert_signature`` does: ``run_command`` with its ROOT,
    ``--out``, ``--force`` and the adapter's options it was given (``given_options``)."""
    options = given_options(options_type, given)
    run_command(
        ctx,
        dataset,
        given["root"],
        out=given["out"],
        force=given["force"],
        summary_rows=summary_rows,
        **options,
    )


def register(app: typer.Typer, name: str) -> None:
    sub = typer.Typer(help=HELP, no_args_is_help=True)
    for spec in cli_specs():
        if spec.cli is not None:
            importlib.import_module(spec.cli).register(sub, spec.name)
        else:
            register_generic(sub, spec.name, spec.display_name)
    app.add_typer(sub, name=name)


_plugin_warned: list[str] = []


def cli_specs() -> tuple[DatasetSpec, ...]:
    """The registered datasets for the sub-commands; a plug-in of ``SGPRED_DATASETS`` that cannot be
    imported is one warning line at start-up (once), not a traceback: the commands of the others stay,
    and a stage that reads the registry then stops with that error as a usage error."""
    from sgpred.datasets import DATASETS, specs
    from sgpred.errors import UsageError

    try:
        return specs()
    except UsageError as exc:
        if not _plugin_warned:
            from rich.markup import escape

            from sgpred.cli._common import error_console

            error_console.print(f"[yellow]warning:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            _plugin_warned.append(str(exc))
        return tuple(DATASETS.values())


OptOption = Annotated[
    list[str] | None,
    typer.Option(
        "--opt", help="An option of the dataset's adapter, KEY=VALUE (VALUE read as JSON, else as text)."
    ),
]


def register_generic(sub: typer.Typer, name: str, display: str) -> None:
    """``sgpred convert <name> ROOT [--opt KEY=VALUE ...]`` for a dataset registered without a CLI module."""

    def convert_generic(
        ctx: typer.Context,
        root: Path = typer.Argument(..., help=f"{display} folder or file."),  # a default: help is not a type
        out: OutOption = None,
        opt: OptOption = None,
        force: ForceOption = False,
    ) -> None:
        from sgpred.errors import OptionError

        options = parse_opts(opt or [])
        try:
            run_command(ctx, name, root, out=out, force=force, summary_rows=generic_rows, **options)
        except OptionError as exc:
            if exc.path is None and exc.key in options:  # named as given: --opt KEY=..., not --KEY
                raise OptionError("opt", f"{exc.key}: {exc.message}") from None
            raise

    convert_generic.__doc__ = f"Convert {display} recordings to the track table."
    sub.command(name)(convert_generic)


def parse_opts(pairs: list[str]) -> dict[str, Any]:
    """``--opt KEY=VALUE`` pairs as keyword options (VALUE as JSON where it parses: 3, 1.5, true)."""
    import json

    from sgpred.errors import UsageError

    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"--opt must be KEY=VALUE, not {pair!r}")
        try:
            options[key.replace("-", "_")] = json.loads(text)
        except ValueError:
            options[key.replace("-", "_")] = text
    return options


def generic_rows(result: StageResult, verbose: bool) -> dict[str, Any]:
    """The summary of a generic convert: the output and the adapter's scalar counts."""
    scalars = {k: v for k, v in result.counts.items() if isinstance(v, int | float | str)}
    return {"output": str(result.output), **scalars}


def run_command(
    ctx: typer.Context,
    dataset: str,
    root: Path,
    *,
    out: Path | None,
    force: bool,
    summary_rows: Callable[[StageResult, bool], dict[str, Any]],
    **options: Any,
) -> None:
    """What every convert sub-command does: ``api.convert`` with progress bars, then its warnings and
    ``summary_rows(result, verbose)`` as the summary table (or "skipped")."""
    from sgpred import api
    from sgpred.cli._common import progress_callback, show_result, state

    st = state(ctx)
    with progress_callback(st) as progress:
        result = api.convert(
            dataset,
            root,
            workspace=st.ws,
            out=out,
            force=force,
            workers=st.workers,
            progress=progress,
            **options,
        )
    show_result(result, f"convert {dataset}", None if result.skipped else summary_rows(result, st.verbose))


def table_rows(result: StageResult) -> dict[str, Any]:
    """The summary rows every track-table convert starts with: output, scenes, tracks, rows in and out."""
    c = result.counts
    return {
        "output": str(result.output),
        "scenes": c["scenes"],
        "tracks": c["tracks"],
        "rows in": c["rows_in"],
        "rows out": c["rows_out"],
    }
