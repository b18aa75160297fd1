"""The ``sgpred`` command: one Typer sub-app per stage, joined here.

Only typer and the thin stage modules are imported at start-up; each command imports its library code
(pandas, torch, lanelet2) when it runs, so ``sgpred --help`` stays fast.

``main`` runs one command line: global options may also follow the stage name (``sgpred build-graphs -w
work``); library errors, file-system errors and Ctrl-C become one line on stderr and an exit code (1 data,
2 usage, 130 interrupted by Ctrl-C, 143 by SIGTERM: ``sgpred.interrupts`` makes SIGTERM unwind as Ctrl-C
does); under ``--json`` stdout gets one JSON object, whatever happened.
"""

from __future__ import annotations

import errno
import sys
from enum import StrEnum
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperArgument, TyperGroup

from sgpred import __version__
from sgpred.cli._common import AppState, activate, console, error_console

EXIT_DATA, EXIT_USAGE = 1, 2  # interrupted: sgpred.interrupts (130 Ctrl-C, 143 SIGTERM)


class _Argument(TyperArgument):
    """An argument shown in usage lines as click shows it (ROOT, [OUT]), not as typer's ``{root}``."""

    def get_usage_pieces(self, ctx: Any) -> list[str]:
        name = self.metavar or str(self.name).upper()
        name = name if self.required else f"[{name}]"
        return [name + ("..." if self.nargs != 1 else "")]


def _tidy(cmd: Any, ctx: Any) -> None:
    """Help that reads right under typer's rich help, for every command of the tree (once each): help
    text such as ``[default: 200]`` is text, not markup; flags show no ``<bool>``; arguments are ROOT."""
    if getattr(cmd, "_sgpred_tidy", False):
        return
    cmd._sgpred_tidy = True
    from rich.markup import escape

    rich = getattr(cmd, "rich_markup_mode", None) == "rich"
    if rich:
        cmd.help = escape(cmd.help) if cmd.help else cmd.help
        cmd.epilog = escape(cmd.epilog) if cmd.epilog else cmd.epilog
    params = [*cmd.params, *filter(None, [cmd.get_help_option(ctx)])]
    for param in params:
        if rich and getattr(param, "help", None):
            param.help = escape(param.help)
        if getattr(param, "is_flag", False) or getattr(param, "count", False):
            param.metavar = "" if param.metavar is None else param.metavar
        elif isinstance(param, TyperArgument):
            param.metavar = param.metavar or str(param.name).upper()
            if type(param) is TyperArgument:
                param.__class__ = _Argument


class SgpredGroup(TyperGroup):
    """The root group (and, on first use, each sub-app's group): tidies each command's help."""

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None:
            if type(cmd) is TyperGroup:
                cmd.__class__ = SgpredGroup
            _tidy(cmd, ctx)
        return cmd

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        _tidy(self, ctx)
        return super().parse_args(ctx, args)


app = typer.Typer(
    name="sgpred",
    cls=SgpredGroup,
    help=(
        "Semantic scene graphs from recorded traffic, and GNN motion prediction on them.\n\n"
        "Stages talk through files in a workspace folder:\n\n"
        "  sgpred convert interaction DATA_ROOT\n\n"
        "  sgpred build-graphs\n\n"
        "  sgpred train --model recurrent --seq 15\n\n"
        "  sgpred eval --report table\n\n"
        "or all of them, as a pipeline file (sgpred.toml) says: sgpred run\n\n"
        "Global options may also follow the stage name. Exit codes: 0 done or skipped, 1 bad data or files,\n"
        "2 bad usage, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM)."
    ),
    no_args_is_help=True,
    add_completion=True,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


class ExecutorName(StrEnum):
    serial = "serial"
    process = "process"
    ray = "ray"


EXECUTOR_HELP = (
    "Engine of the per-unit stages (convert, dedup, build-graphs): serial, process (a local pool of -j"
    " processes) or ray (-j tasks on the Ray cluster RAY_ADDRESS names, else a local Ray of -j CPUs)."
    " Default: serial for -j 1, else process. See docs/cluster.md."
)
RAY_TIMEOUT_HELP = (
    "Seconds to reach the Ray cluster RAY_ADDRESS names before giving up (exit 1)  [default: 5]."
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
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="No progress, only warnings, errors and the summary."
    ),
    verbose: bool = typer.Option(
        False, "--verbose", "-v", help="Also every count, the manifest and the time in summaries."
    ),
    json_output: bool = typer.Option(
        False, "--json", help="The summary as one JSON object on stdout (nothing else there)."
    ),
    no_wait: bool = typer.Option(
        False,
        "--no-wait",
        help="Fail (exit 1) instead of waiting while another sgpred writes the same output.",
    ),
    executor: ExecutorName = typer.Option(None, "--executor", envvar="SGPRED_EXECUTOR", help=EXECUTOR_HELP),
    ray_timeout: float | None = typer.Option(
        None, "--ray-timeout", envvar="SGPRED_RAY_TIMEOUT", metavar="SECONDS", help=RAY_TIMEOUT_HELP
    ),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Show the version."
    ),
) -> None:
    ctx.obj = AppState.create(
        workspace=workspace,
        seed=seed,
        workers=workers,
        quiet=quiet,
        verbose=verbose,
        json_output=json_output,
        no_wait=no_wait,
        executor=None if executor is None else ExecutorName(executor).value,
        ray_timeout=ray_timeout,
    )
    activate(ctx.obj)


COMMANDS: tuple[tuple[str, str], ...] = (
    ("sgpred.cli.synth", "synth"),
    ("sgpred.cli.convert", "convert"),
    ("sgpred.cli.dedup", "dedup"),
    ("sgpred.cli.graphs", "build-graphs"),
    ("sgpred.cli.cases", "cases"),
    ("sgpred.cli.render", "render"),
    ("sgpred.cli.view", "view"),
    ("sgpred.cli.export", "export"),
    ("sgpred.cli.train", "train"),
    ("sgpred.cli.baselines", "baselines"),
    ("sgpred.cli.evaluate", "eval"),
    ("sgpred.cli.predict", "predict"),
    ("sgpred.cli.demo", "demo"),
    ("sgpred.cli.run", "run"),
    ("sgpred.cli.runs", "runs"),
)


def _register() -> None:
    """Attach each stage's command: every module has ``register(app, name)``."""
    import importlib

    for module, name in COMMANDS:
        importlib.import_module(module).register(app, name)


_register()


def _option_arity(cmd: Any) -> dict[str, bool]:
    """Each option string of ``cmd`` -> whether it takes a value."""
    out = {}
    for param in cmd.params:
        if getattr(param, "param_type_name", "") != "option":
            continue
        takes_value = not (param.is_flag or getattr(param, "count", False))
        for opt in (*param.opts, *param.secondary_opts):
            out[opt] = takes_value
    return out


def _split_option(token: str, arity: dict[str, bool]) -> tuple[str | None, bool]:
    """(the option ``token`` names in ``arity``, whether its value is the next token)."""
    name = token.split("=", 1)[0] if token.startswith("--") else token
    if name in arity:
        return name, arity[name] and "=" not in token
    if not token.startswith("--") and token[:2] in arity and arity[token[:2]]:
        return token[:2], False  # -j2
    return None, False


def hoist_global_options(cli: Any, argv: list[str]) -> tuple[list[str], str]:
    """``argv`` with the global options that follow the stage name moved before it (where the stage has
    no option of that name: train's and synth's own --seed stay theirs); and the stage's name."""
    root = _option_arity(cli)
    i = 0
    while i < len(argv) and argv[i].startswith("-") and argv[i] != "--":
        _, takes_value = _split_option(argv[i], root)
        i += 2 if takes_value else 1
    start, cmd, path = i, cli, []
    while i < len(argv) and hasattr(cmd, "commands") and argv[i] in cmd.commands:
        cmd = cmd.commands[argv[i]]
        path.append(argv[i])
        i += 1
    if not path:
        return argv, ""
    own = _option_arity(cmd)
    moved: list[str] = []
    kept: list[str] = []
    rest = argv[i:]
    j = 0
    while j < len(rest):
        token = rest[j]
        if token == "--":
            kept += rest[j:]
            break
        name, takes_value = _split_option(token, own)
        target = kept
        if name is None:
            name, takes_value = _split_option(token, root)
            target = kept if name is None else moved
        width = 2 if takes_value else 1
        target += rest[j : j + width]
        j += width
    return [*argv[:start], *moved, *argv[start:i], *kept], " ".join(path)


def error_text(exc: Exception) -> str:
    """The one line shown for a library error; an option without a file is named as its flag."""
    from sgpred.errors import OptionError

    if isinstance(exc, OptionError) and exc.path is None:
        return f"--{str(exc.key).replace('_', '-')} {exc.message}"
    return str(exc)


def choice_error_text(exc: Any) -> str | None:
    """The one line for a value that is none of a choice option's (an enum made by
    sgpred.cli.config_options): the option's flag, the value and the choices; None for other bad values
    (click's usage block shows them)."""
    from enum import Enum
    from typing import get_args

    param = getattr(exc, "param", None)
    choices = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    choices = next((a for a in get_args(choices) if isinstance(a, type)), choices)  # list[Enum] (repeatable)
    if param is None or not (isinstance(choices, type) and issubclass(choices, Enum)):
        return None
    flag = max(param.opts, key=len)
    reason = str(exc.message).removeprefix("Value error, ").rstrip(".")
    bad = reason.split(" is not one of ")[0] if " is not one of " in reason else reason
    return f"{flag} must be one of {', '.join(str(c.value) for c in choices)}, not {bad}"


def os_error_text(exc: OSError) -> str:
    """The one line shown for a file-system error: the path(s), then what went wrong."""
    what = exc.strerror or str(exc)
    if exc.filename is None:
        return what
    where = str(exc.filename) if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}"
    return f"{where}: {what}"


def _fail(code: int, message: str, *, prefix: str = "[bold red]error:[/] ") -> tuple[int, str]:
    from rich.markup import escape  # "[line 7, column y]" in a message is text, not markup

    error_console.print(f"{prefix}{escape(message)}", highlight=False, soft_wrap=True)
    return code, message


def _click() -> Any:
    """The click that typer itself uses: newer typer vendors it as typer._click, and a separate click
    (ray depends on one) then has other exception classes."""
    import importlib

    try:
        return importlib.import_module("typer._click")
    except ImportError:
        return importlib.import_module("click")


def _invoke(cli: Any, argv: list[str]) -> int:
    """Parse ``argv`` and run its command; its exit code. Errors propagate (Ctrl-C as KeyboardInterrupt)."""
    try:
        with cli.make_context("sgpred", list(argv)) as ctx:
            rv = cli.invoke(ctx)
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    return rv if isinstance(rv, int) else 0


def _run(cli: Any, argv: list[str]) -> tuple[int, str | None]:
    """``_invoke`` with every failure a user can cause turned into (exit code, its one line)."""
    from sgpred import interrupts
    from sgpred.errors import SgpredError

    click = _click()
    try:
        return _invoke(cli, argv), None
    except SgpredError as exc:
        return _fail(exc.exit_code, error_text(exc))
    except interrupts.Interrupted as exc:  # a command that said what it kept (train: the last epoch)
        return _fail(exc.exit_code, exc.message, prefix="")
    except (KeyboardInterrupt, typer.Abort) as exc:  # Ctrl-C, or SIGTERM (interrupts.Terminated)
        return _fail(interrupts.exit_code(exc), "interrupted; no partial output was kept", prefix="")
    except OSError as exc:
        if exc.errno == errno.EPIPE:  # stdout closed early (sgpred ... | head): quietly
            sys.stdout = sys.stderr
            return EXIT_DATA, "broken pipe"
        return _fail(EXIT_DATA, os_error_text(exc))
    except click.exceptions.BadParameter as exc:
        line = choice_error_text(exc)
        if line is not None:  # a value outside a choice option's: one line, as sgpred's own usage errors
            return _fail(EXIT_USAGE, line)
        exc.show()
        return exc.exit_code, exc.format_message()
    except click.exceptions.ClickException as exc:
        exc.show()
        return exc.exit_code, exc.format_message()


def run(argv: list[str]) -> int:
    """``sgpred ARGV`` as a shell runs it: the exit code (see the module docstring)."""
    from sgpred import interrupts
    from sgpred.cli import _common

    cli = typer.main.get_command(app)
    complete = getattr(cli, "_main_shell_completion", None)
    if complete is not None:
        complete({}, "sgpred", None)  # exits when the shell asks for completions
    args, command = hoist_global_options(cli, list(argv))
    with interrupts.terminate_as_interrupt(), _common.cli_session():
        code, error = _run(cli, args)
        _common.print_session_json(command or "sgpred", code, error)
    return code


def invoke(argv: list[str]) -> int:
    """Run a nested command line (the demo's stages) in this session, with this one's global flags
    (--quiet, --verbose, --json, --no-wait, --executor, --workers) first. Errors and Ctrl-C propagate
    to ``main``; a non-zero exit code comes back."""
    from sgpred.cli import _common

    outer = _common.current_state()
    cli = typer.main.get_command(app)
    args, _ = hoist_global_options(cli, [*outer.global_args(), *argv])
    try:
        return _invoke(cli, args)
    finally:
        activate(outer)


def main() -> None:
    """Console entry point: ``run`` the command line, exit with its code."""
    sys.exit(run(sys.argv[1:]))
