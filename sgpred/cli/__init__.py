"""The ``sgpred`` command: one Typer sub-app per stage, joined here.

Only typer and the thin stage modules are imported at start-up; each command imports its library code
(pandas, torch, lanelet2) when it runs, so ``sgpred --help`` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from sgpred import __version__
from sgpred.cli._common import AppState, console, error_console

app = typer.Typer(
    name="sgpred",
    help=(
        "Semantic scene graphs from recorded traffic, and GNN motion prediction on them.\n\n"
        "Stages talk through files in a workspace folder:\n\n"
        "  sgpred convert interaction DATA_ROOT\n\n"
        "  sgpred build-graphs\n\n"
        "  sgpred train --model recurrent --seq 15\n\n"
        "  sgpred eval --report table"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        console.print(f"sgpred {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    workspace: Path = typer.Option(
        None, "--workspace", "-w", envvar="SGPRED_WORKSPACE", help="Workspace folder (default ./sgpred-work)."
    ),
    seed: int = typer.Option(0, "--seed", help="Random seed; every stage is deterministic for a given seed."),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Processes for independent units."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars, only errors and the summary."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="More detail in logs and summaries."),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Show the version."
    ),
) -> None:
    ctx.obj = AppState.create(workspace=workspace, seed=seed, workers=workers, quiet=quiet, verbose=verbose)


COMMANDS: tuple[tuple[str, str], ...] = (
    ("sgpred.cli.synth", "synth"),
    ("sgpred.cli.convert", "convert"),
    ("sgpred.cli.dedup", "dedup"),
    ("sgpred.cli.graphs", "build-graphs"),
    ("sgpred.cli.render", "render"),
    ("sgpred.cli.train", "train"),
    ("sgpred.cli.baselines", "baselines"),
    ("sgpred.cli.evaluate", "eval"),
    ("sgpred.cli.demo", "demo"),
)


def _register() -> None:
    """Attach each stage's command: every module has ``register(app, name)``."""
    import importlib

    for module, name in COMMANDS:
        importlib.import_module(module).register(app, name)


_register()


def main() -> None:
    """Console entry point: library errors become one line on stderr and a non-zero exit code."""
    from sgpred.errors import SgpredError

    try:
        code = app(standalone_mode=False)  # a command's typer.Exit(n) comes back as n here
    except SgpredError as exc:
        from rich.markup import escape  # "[line 7, column y]" in a message is text, not markup

        error_console.print(f"[bold red]error:[/] {escape(error_text(exc))}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        error_console.print("aborted")
        sys.exit(130)
    except KeyboardInterrupt:
        error_console.print("interrupted; no partial output was kept")
        sys.exit(130)
    except Exception as exc:  # click usage errors
        try:
            import click
        except ModuleNotFoundError:  # newer typer vendors click as typer._click
            from typer import _click as click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise
    sys.exit(code if isinstance(code, int) else 0)


def error_text(exc: Exception) -> str:
    """The one line shown for a library error; an option without a file is named as its flag."""
    from sgpred.errors import OptionError

    if isinstance(exc, OptionError) and exc.path is None:
        return f"--{str(exc.key).replace('_', '-')} {exc.message}"
    return str(exc)
