"""The dataset-adapter contract: what every source of raw recordings provides to ``convert``.

An adapter names its dataset, finds the units of work in a raw folder (``discover``: recordings,
sequences, scenarios), converts one unit into the output track folder (``convert_unit``: a picklable
top-level function, run by ``sgpred.executor`` in worker processes), and summarises the per-unit results
into the stage's counts, manifest info and warnings. Its parameters are one frozen options dataclass,
validated when built. The stage around it (skip check, foreign-folder refusal, executor, scenes table,
manifest) is ``sgpred.datasets.convert.run_convert``, shared by every adapter.

A new dataset is one module with an adapter object and one ``register(DatasetSpec(...))`` line in
``sgpred/datasets/__init__.py`` (or that call in a third party's module: docs/architecture.md).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

from sgpred.errors import OptionError

Opts = TypeVar("Opts")  # the adapter's options dataclass
P = TypeVar("P", bound="ConvertPlan")  # what discover found
J = TypeVar("J")  # one unit of work, bound to an output folder (picklable)
R = TypeVar("R")  # what converting one unit returned (picklable)


class ConvertPlan(Protocol):
    """What ``discover`` found: the units to convert, the raw files they read, and problems worth a
    warning (shown before the per-unit warnings)."""

    @property
    def units(self) -> Sequence[Any]: ...

    @property
    def sources(self) -> Sequence[Path]: ...

    @property
    def warnings(self) -> Sequence[str]: ...


@dataclass(frozen=True)
class UnitPlan:
    """A plan that is only a list of units (one raw folder or file each), for adapters that need no more."""

    root: Path
    units: tuple[Any, ...]
    sources: tuple[Path, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ConvertSummary:
    """The per-unit results folded into the stage's figures: ``counts`` and ``info`` go to the manifest
    (the stage adds ``info["sources"]``), ``warnings`` to the user after the plan's own."""

    counts: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


class DatasetAdapter(Protocol[Opts, P, J, R]):
    """One dataset's raw files -> the common track table (sgpred.tracks)."""

    name: str  # registry name and the ``dataset`` column, e.g. "interaction"
    options_type: type[Opts]  # a frozen dataclass that validates itself when built
    map_hint: str  # how a scene gets its map, for build-graphs' error when one is missing

    def params(self, root: Path, options: Opts) -> dict[str, Any]:
        """The manifest parameters: a rerun with equal parameters and inputs is skipped."""
        ...

    def discover(self, root: Path, options: Opts) -> P:
        """Find the units under ``root`` (cheap: headers and names, no conversion)."""
        ...

    def input_fingerprints(self, plan: P) -> dict[str, str]:
        """Fingerprints of exactly the files the plan reads (the manifest's inputs)."""
        ...

    def jobs(self, plan: P, out: Path, options: Opts) -> Sequence[J]:
        """The plan's units bound to the folder being written (what ``convert_unit`` takes)."""
        ...

    @property
    def convert_unit(self) -> Callable[[J], R]:
        """A top-level function: convert one job, write its scene files into its folder, return counts."""
        ...

    def scene_rows(self, result: R) -> list[dict[str, Any]]:
        """The scenes.parquet rows (SCENE_SCHEMA) of one unit's result."""
        ...

    def summarize(self, plan: P, options: Opts, results: Sequence[R]) -> ConvertSummary:
        """Counts, manifest info and warnings over all units, in unit order."""
        ...


def make_options(adapter: DatasetAdapter[Any, Any, Any, Any], values: Mapping[str, Any]) -> Any:
    """The adapter's options from keyword values; OptionError for a key it does not have."""
    known = [f.name for f in dataclasses.fields(adapter.options_type)]
    for key in values:
        if key not in known:
            raise OptionError(key, f"is not an option of {adapter.name} convert; known: {', '.join(known)}")
    return adapter.options_type(**values)


def check_path(key: str, value: Any, *, optional: bool = False) -> Path | None:
    """A path given as a ``Path`` or a non-empty string (None allowed when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, Path):
        return value
    if isinstance(value, str) and value:
        return Path(value)
    raise OptionError(key, f"must be a path, not {type(value).__name__} {value!r}")


def walk_files(root: Path, match: Callable[[str], bool]) -> list[Path]:
    """The files under folder ``root`` whose name ``match``es, sorted by path. Symlinked folders are
    followed (``Path.rglob`` does not enter them in Python 3.11), except a link back to a folder on its own
    walk path (a loop); a folder linked twice is walked twice."""
    found: list[Path] = []
    chains: dict[str, frozenset[str]] = {}  # walked folder -> real paths of it and its walked ancestors
    for folder, dirs, files in os.walk(str(Path(root)), followlinks=True):
        parent = chains.get(os.path.dirname(folder), frozenset())
        chain = chains[folder] = parent | {os.path.realpath(folder)}
        dirs[:] = [d for d in dirs if os.path.realpath(os.path.join(folder, d)) not in chain]
        found.extend(Path(folder, name) for name in files if match(name))
    return sorted(p for p in found if p.is_file())
