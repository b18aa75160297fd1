"""Strict checks for typed options, shared by every stage's config dataclass.

Each check returns the value (converted where that is lossless, e.g. an int given for a float) or raises
``OptionError`` naming the key: ``True`` is not an integer, NaN and infinity are not numbers here, and a
string is never parsed. Config dataclasses call these in one ``validate`` step, so a bad value is refused
before anything is written.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import MISSING, dataclass, field, fields
from functools import cache, partial
from pathlib import Path
from typing import Any, TypeVar, get_args, get_type_hints

from sgpred.errors import OptionError


def _type_name(value: Any) -> str:
    return type(value).__name__


_Number = TypeVar("_Number", int, float)


def _within(
    key: str,
    value: _Number,
    minimum: float | None,
    maximum: float | None,
    spec: str,
    path: str | Path | None,
) -> _Number:
    """``value`` if within [minimum, maximum]: the one bounds check of the number validators; ``spec``
    formats the numbers of the message ("" for integers as written, "g" for floats)."""
    if minimum is not None and value < minimum:
        raise OptionError(key, f"must be at least {minimum:{spec}}, got {value:{spec}}", path=path)
    if maximum is not None and value > maximum:
        raise OptionError(key, f"must be at most {maximum:{spec}}, got {value:{spec}}", path=path)
    return value


def check_int(
    key: str,
    value: Any,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    path: str | Path | None = None,
) -> int:
    """An integer (not a bool) within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise OptionError(key, f"must be an integer, not {_type_name(value)} {value!r}", path=path)
    return _within(key, value, minimum, maximum, "", path)


def check_float(
    key: str,
    value: object,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    path: str | Path | None = None,
) -> float:
    """A finite number (an int is accepted, a bool is not) within the bounds; ``positive``: > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise OptionError(key, f"must be a number, not {_type_name(value)} {value!r}", path=path)
    value = float(value)
    if not math.isfinite(value):
        raise OptionError(key, f"must be a finite number, got {value}", path=path)
    if positive and value <= 0:
        raise OptionError(key, f"must be positive, got {value:g}", path=path)
    return _within(key, value, minimum, maximum, "g", path)


def check_bool(key: str, value: Any, *, path: str | Path | None = None) -> bool:
    """``True`` or ``False`` (not 0, 1 or "yes")."""
    if not isinstance(value, bool):
        raise OptionError(key, f"must be true or false, not {_type_name(value)} {value!r}", path=path)
    return value


def check_choice(key: str, value: Any, choices: Collection[str], *, path: str | Path | None = None) -> str:
    """One of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise OptionError(key, f"must be one of {', '.join(choices)}, not {value!r}", path=path)
    return value


def check_choices(
    key: str, value: Any, choices: Collection[str], *, path: str | Path | None = None
) -> tuple[str, ...]:
    """A list or tuple of ``choices`` (a repeatable option's values)."""
    if isinstance(value, str) or not isinstance(value, tuple | list):
        raise OptionError(key, f"must be a list of {', '.join(choices)}, not {value!r}", path=path)
    return tuple(check_choice(key, item, choices, path=path) for item in value)


def check_str(key: str, value: Any, *, path: str | Path | None = None) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise OptionError(key, f"must be a non-empty string, not {_type_name(value)} {value!r}", path=path)
    return value


# ------------------------------------------------------------------------- options declared once
#
# A config dataclass declares each option once, as a field made by ``option(...)``: its type and default
# are the field's, everything else (help, validation, command-line spelling, run name) sits in the
# field's metadata as an ``Option``. The command line (``sgpred.cli.config_options``), the API keywords,
# the config-file keys, the sweep axes, the ``[default: ...]`` help text, the validation and the run
# name are all read from there, so adding an option is one field.

OPTION = "sgpred.option"  # the key of a field's metadata that holds its Option
OPTIONS_PANEL = "Options"  # a command's main --help panel (typer's own)


@dataclass(frozen=True)
class NamePart:
    """How an option shows in the default run name when it differs from its default.

    ``order`` places it among the parts (fixed by the names earlier versions gave, so they stay the same);
    ``label(key, value)`` is the suffix (``None``: the base name shows it, as ``recurrent15`` shows seq),
    ``key`` the option's name or ``short`` (``bs`` for batch_size; a sweep's suffixes use it too);
    ``sweep_suffix``: a sweep still appends ``-<key><value>`` although the name shows it (horizon and
    lateral, as the sweeps of earlier versions named their runs)."""

    order: int
    label: Callable[[str, Any], str] | None = None
    short: str | None = None
    sweep_suffix: bool = False


def keyed(key: str, value: Any) -> str:
    """A run-name part ``-<key><value>`` (``-steps2``, ``-bs64``)."""
    return f"-{key}{value}"


def valued(key: str, value: Any) -> str:
    """A run-name part ``-<value>`` (``-gatv2``, ``-time``)."""
    return f"-{value}"


@dataclass(frozen=True)
class Option:
    """Everything about one option besides its type and default (those are its field's)."""

    help: str = ""
    default_text: str | None = None  # the help's "[default: ...]"; None: the default itself; "": none
    panel: str | None = None  # the --help panel (None: not on the command line, config file and API only)
    short: str | None = None  # a one-letter command-line alias, e.g. "-m"
    minimum: float | None = None  # numbers: the least value
    maximum: float | None = None  # numbers: the greatest value
    positive: bool = False  # numbers: above zero
    # numbers: the command line checks minimum / maximum itself, as click's range (``<int range> [x>=0]``
    # in --help, click's message), as the synth commands always did; the dataclass checks them too
    click_range: bool = False
    metavar: str | None = None  # the command line's name of the value in --help (TYPES), else its type
    repeat: bool = False  # a tuple of choices, one per use of the flag (``--by location --by scene``)
    negatable: bool = False  # a bool with both flags, ``--labels/--no-labels`` (else the one flipping it)
    # text: the values it takes, or a function that lists them when asked (a registry with plug-ins)
    choices: tuple[str, ...] | Callable[[], tuple[str, ...]] = ()
    check: Callable[[Any, str | Path | None], Any] | None = None  # a special check, after the type's
    parse: Callable[[str], Any] | None = None  # the command line's text -> the value (a list, say)
    name: NamePart | None = None  # whether and how it shows in the default run name
    later: bool = False  # added after runs existed: left out of their config and identity at its default
    runtime: bool = False  # changes how a run runs, not what it learns (not part of its identity)
    model: bool = False  # a model hyper-parameter (passed on to the model's config)

    def choice_values(self) -> tuple[str, ...]:
        """The values a choice option takes now (``()``: not a choice option)."""
        return self.choices() if callable(self.choices) else self.choices


def option(default: Any, help: str = "", **spec: Any) -> Any:
    """A dataclass field declaring an option (``spec``: the fields of ``Option``); a list default is
    copied per instance."""
    metadata = {OPTION: Option(help=help, **spec)}
    if isinstance(default, list):
        return field(default_factory=partial(list, default), metadata=metadata)
    return field(default=default, metadata=metadata)


def option_as(config_type: type, name: str, help: str, **spec: Any) -> Any:
    """A field declaring ``config_type``'s option ``name`` again for a stage where it means the same
    (the split of cases and baselines is train's): its default and checks (bounds, choices, ``check``,
    ``parse``, the help's default text) are that option's; ``help`` and ``spec`` (the panel, or any of
    those) this stage's. The default stays written once."""
    item = {item.name: item for item in declared(config_type)}[name]  # KeyError: no such option
    same = ("default_text", "minimum", "positive", "choices", "check", "parse")
    return option(item.default, help, **{**{key: getattr(item.spec, key) for key in same}, **spec})


@dataclass(frozen=True)
class Declared:
    """One declared option of a config dataclass: its name, resolved type, default and Option."""

    name: str
    type: Any
    default: Any
    spec: Option

    @property
    def optional(self) -> bool:
        return type(None) in get_args(self.type)

    @property
    def base_type(self) -> Any:
        """The type without ``None``: int for ``int | None``; the union itself when several remain."""
        rest = [t for t in get_args(self.type) if t is not type(None)] if self.optional else [self.type]
        return rest[0] if len(rest) == 1 else self.type

    def help_text(self) -> str:
        """The help, then ``[default: ...]``: the declared text, else the default as written."""
        shown = self.spec.default_text
        if shown is None and self.spec.negatable:  # the flag that gives the default, as typer shows it
            shown = self.name.replace("_", "-") if self.default else f"no-{self.name.replace('_', '-')}"
        if shown is None and self.default is not None and not isinstance(self.default, bool):
            shown = default_text(self.default)
        return f"{self.spec.help}  [default: {shown}]" if shown else self.spec.help

    def check(self, value: Any, path: str | Path | None = None) -> None:
        """OptionError naming the key for a value of the wrong type or range (strict, as the checks)."""
        if value is None and self.optional:
            return
        kind, spec = self.base_type, self.spec
        if kind is bool:
            check_bool(self.name, value, path=path)
        elif kind is int:
            least = None if spec.minimum is None else int(spec.minimum)
            most = None if spec.maximum is None else int(spec.maximum)
            check_int(self.name, value, minimum=least, maximum=most, path=path)
        elif kind is float:
            check_float(
                self.name,
                value,
                minimum=spec.minimum,
                maximum=spec.maximum,
                positive=spec.positive,
                path=path,
            )
        elif spec.repeat:
            check_choices(self.name, value, spec.choice_values(), path=path)
        elif kind is str and spec.choice_values():
            check_choice(self.name, value, spec.choice_values(), path=path)
        elif kind is str and spec.check is None:
            check_str(self.name, value, path=path)
        if spec.check is not None:
            spec.check(value, path)


@cache
def declared(config_type: type) -> tuple[Declared, ...]:
    """The declared options of a config dataclass, in field order (fields without an Option left out)."""
    hints = get_type_hints(config_type)
    out = []
    for f in fields(config_type):
        if OPTION in f.metadata:
            default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[operator]
            out.append(Declared(f.name, hints[f.name], default, f.metadata[OPTION]))
    return tuple(out)


def validate_options(config: Any, origins: Mapping[str, str | Path] | None = None) -> None:
    """Every declared option of ``config`` checked; ``origins`` maps keys read from a file to that file."""
    config_type: type = type(config)
    for item in declared(config_type):
        item.check(getattr(config, item.name), (origins or {}).get(item.name))


def config_from(config_type: type, options: Mapping[str, Any]) -> Any:
    """``config_type`` made from the API's keywords ``options`` (None: not given, the default stays); an
    OptionError names a keyword that is no declared option."""
    known = {item.name for item in declared(config_type)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise OptionError(unknown[0], f"is not an option here; known: {', '.join(sorted(known))}")
    return config_type(**{key: value for key, value in options.items() if value is not None})


def number_text(value: float) -> str:
    """A number as names and help write it: 3e-4, 0.5, 128 (exponents for the very small and large)."""
    if value != 0 and not 1e-2 <= abs(value) < 1e4:
        mantissa, exponent = f"{value:.6e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{value:.6g}"


def default_text(value: Any) -> str:
    """A default as --help shows it: 1e-3, 200, nnconv, 0.7,0.15,0.15."""
    if isinstance(value, float):
        return number_text(value)
    if isinstance(value, list | tuple):
        return ",".join(default_text(v) for v in value)
    return str(value)


def keyword_signature(func: Callable[..., Any], config_type: type) -> inspect.Signature:
    """``func``'s signature with its ``**options`` spelled out: one keyword per declared option of
    ``config_type`` (default None: "not given"), so help(), IDEs and ``inspect`` list the API's keywords."""
    signature = inspect.signature(func)
    params = [p for p in signature.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    taken = {p.name for p in params}
    params += [
        inspect.Parameter(
            item.name, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=item.type | None
        )
        for item in declared(config_type)
        if item.name not in taken
    ]
    return signature.replace(parameters=params)
