"""Command-line options made from a config dataclass's declared options (``sgpred.options.option``).

A command's function takes ``**given`` and gets its ``__signature__`` from ``config_parameters``: one
typer option per declared option that has a help panel, with the flag ``--<name>`` (underscores as
dashes), the declared alias, the help and its ``[default: ...]``, and the type (a choice option is an
enum of its values, so --help lists them and completion offers them; a ``repeat`` option takes one per
use of its flag; a ``Path`` option, or one that is a path or a word such as ``"auto"``, takes a path). A
bool option is a flag that flips its default: ``--lateral`` (default False), ``--no-edge-data`` (default
True), or a ``negatable`` one has both (``--labels/--no-labels``). Every value
defaults to None ("not given": the config file's value, else the dataclass's default stays), so no
default is written here; ``config_values`` turns what typer parsed back into the config's keywords.
"""

from __future__ import annotations

import inspect
from enum import Enum, StrEnum
from functools import cache
from pathlib import Path
from typing import Annotated, Any, get_args

import typer

from sgpred.options import Declared, declared

KEYWORD = inspect.Parameter.KEYWORD_ONLY
REQUIRED = inspect.Parameter.empty  # keyword(..., REQUIRED): an argument without a default
RERUN_HELP = "Rerun even if inputs and parameters are unchanged."


def keyword(name: str, annotation: Any, default: Any = None) -> inspect.Parameter:
    """A keyword-only parameter of a command whose signature is built (``command_signature``): the
    folders, files and arguments beside its options dataclass's fields."""
    return inspect.Parameter(name, KEYWORD, default=default, annotation=annotation)


def force_parameter(help: str = RERUN_HELP) -> inspect.Parameter:
    """The ``--force`` / ``-f`` flag of a stage that is skipped while its output is up to date."""
    return keyword("force", Annotated[bool, typer.Option("--force", "-f", help=help)], False)


def flag_param(item: Declared) -> str:
    """The command function's parameter of an option: its name, or ``no_<name>`` for a flag that
    turns a default-True option off."""
    flips_off = item.base_type is bool and item.default is True and not item.spec.negatable
    return f"no_{item.name}" if flips_off else item.name


@cache
def choice_enum(name: str, choices: tuple[str, ...]) -> type[StrEnum]:
    """An option's choices as an enum (member names are Python names: pyg-nnconv -> pyg_nnconv)."""
    return StrEnum(name.title().replace("_", ""), {v.replace("-", "_"): v for v in choices})  # type: ignore[return-value]


def option_parameter(item: Declared) -> inspect.Parameter:
    """The typer option of one declared option."""
    param, spec = flag_param(item), item.spec
    flag = f"--{param.replace('_', '-')}"
    if spec.negatable:
        flag = f"{flag}/--no-{param.replace('_', '-')}"
    flags = [flag, *([spec.short] if spec.short else [])]
    bounds: dict[str, Any] = {}
    if spec.click_range and item.base_type in (int, float):  # click's range: --help shows it
        bounds = {
            k: None if v is None else item.base_type(v)
            for k, v in (("min", spec.minimum), ("max", spec.maximum))
        }
    info = typer.Option(
        *flags, help=item.help_text(), rich_help_panel=spec.panel, metavar=spec.metavar, **bounds
    )
    if item.base_type is bool:
        if spec.negatable:  # None: neither flag given
            return inspect.Parameter(param, KEYWORD, default=None, annotation=Annotated[bool | None, info])
        return inspect.Parameter(param, KEYWORD, default=False, annotation=Annotated[bool, info])
    kind: Any = item.base_type if item.base_type in (int, float, str) else str  # a list or union: text
    if item.base_type is Path or Path in get_args(item.base_type):  # a path, or "auto" or a path: a path
        kind = Path
    if spec.choice_values():
        kind = choice_enum(item.name, spec.choice_values())
    if spec.repeat:
        kind = list[kind]
    return inspect.Parameter(param, KEYWORD, default=None, annotation=Annotated[kind | None, info])


def on_command_line(config_type: type) -> tuple[Declared, ...]:
    """The declared options the command line shows (those with a help panel)."""
    return tuple(item for item in declared(config_type) if item.spec.panel is not None)


def config_parameters(config_type: type) -> list[inspect.Parameter]:
    """One typer option per declared option of ``config_type`` on the command line, in field order."""
    return [option_parameter(item) for item in on_command_line(config_type)]


def config_values(config_type: type, given: dict[str, Any]) -> dict[str, Any]:
    """What typer parsed (``given``, by parameter name) as the config's keywords: choices as their
    text, parsed text (``--fractions``) as its value, a flag left out as None, a repeated option as
    the tuple of its values; None: not given."""
    out: dict[str, Any] = {}
    for item in on_command_line(config_type):
        value = given[flag_param(item)]
        if item.base_type is bool and not item.spec.negatable:
            value = (not item.default) if value else None
        elif item.spec.repeat:
            value = tuple(v.value if isinstance(v, Enum) else v for v in value) if value else None
        elif isinstance(value, Enum):
            value = value.value
        elif value is not None and item.spec.parse is not None:
            value = item.spec.parse(value)
        out[item.name] = value
    return out


def command_signature(
    config_type: type,
    *extra: inspect.Parameter,
    leading: tuple[inspect.Parameter, ...] = (),
    panels: tuple[str, ...] = (),
) -> inspect.Signature:
    """A command's signature: ``ctx`` (typer's Context), ``leading``, the config's options, then
    ``extra``; ordered by ``panels`` (--help shows the panels in the order of their first option)."""
    ctx = inspect.Parameter("ctx", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=typer.Context)
    params = [*leading, *config_parameters(config_type), *extra]
    params.sort(key=lambda p: panels.index(_panel(p)) if _panel(p) in panels else len(panels))
    return inspect.Signature([ctx, *params])


def listed_first(signature: inspect.Signature, names: tuple[str, ...]) -> inspect.Signature:
    """``signature`` with the parameters ``names`` first (after ``ctx``), in that order, the others as
    they were: for a command whose --help lists its options in another order than its config's fields
    (which keep the order a stage manifest's params were written in)."""
    ctx, *params = signature.parameters.values()
    params.sort(key=lambda p: names.index(p.name) if p.name in names else len(names))
    return signature.replace(parameters=[ctx, *params])


def _panel(param: inspect.Parameter) -> str | None:
    return getattr(param.annotation.__metadata__[0], "rich_help_panel", None)


def parameter_panels(signature: inspect.Signature) -> dict[str, tuple[str, ...]]:
    """The flags of each help panel of a command's ``signature`` (``--no-edge-data``, ``--graphs``)."""
    out: dict[str, tuple[str, ...]] = {}
    for param in signature.parameters.values():
        panel = _panel(param) if param.name != "ctx" else None
        if panel is not None:
            out[panel] = (*out.get(panel, ()), "--" + param.name.replace("_", "-"))
    return out
