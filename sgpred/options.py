"""Strict checks for typed options, shared by every stage's config dataclass.

Each check returns the value (converted where that is lossless, e.g. an int given for a float) or raises
``OptionError`` naming the key: ``True`` is not an integer, NaN and infinity are not numbers here, and a
string is never parsed. Config dataclasses call these in one ``validate`` step, so a bad value is refused
before anything is written.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from pathlib import Path
from typing import Any

from sgpred.errors import OptionError


def _type_name(value: Any) -> str:
    return type(value).__name__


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
    if minimum is not None and value < minimum:
        raise OptionError(key, f"must be at least {minimum}, got {value}", path=path)
    if maximum is not None and value > maximum:
        raise OptionError(key, f"must be at most {maximum}, got {value}", path=path)
    return value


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
    if minimum is not None and value < minimum:
        raise OptionError(key, f"must be at least {minimum:g}, got {value:g}", path=path)
    if maximum is not None and value > maximum:
        raise OptionError(key, f"must be at most {maximum:g}, got {value:g}", path=path)
    return value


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


def check_str(key: str, value: Any, *, path: str | Path | None = None) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise OptionError(key, f"must be a non-empty string, not {_type_name(value)} {value!r}", path=path)
    return value
