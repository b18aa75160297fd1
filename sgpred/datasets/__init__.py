"""Dataset adapters: raw files of one source -> the common track table (sgpred.tracks).

``DATASETS`` is the one registry of datasets: ``sgpred.api.convert`` / ``synth``, the ``sgpred convert``
and ``sgpred synth`` sub-commands, build-graphs (the frame period) and the reports (the display name)
all read it. Each entry is a ``DatasetSpec`` that names its code as ``"module:attribute"`` or module
paths, imported only when asked (as trajdata does), so that listing datasets (and ``sgpred --help``)
does not pull in pyarrow, pandas or torch.

Adding a dataset is one adapter module and one line here, or, without touching sgpred's files,
``register(DatasetSpec(...))`` from your own code, or a module named in the ``SGPRED_DATASETS``
environment variable (``"pkg.module,other.module"``) that calls ``register`` when imported (read on the
first look at the registry, also by the CLI; keep such a module light). See docs/architecture.md,
"Adding a dataset".
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sgpred.errors import OptionError, UsageError

if TYPE_CHECKING:
    from sgpred.datasets.base import DatasetAdapter

PLUGINS_ENV = "SGPRED_DATASETS"


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset's entry: everything sgpred knows of it before importing its code.

    ``frame_period_s`` is the time between two frames of its recordings: build-graphs turns its label
    horizon (seconds) into frames with it, per scene. ``adapter`` is the ``DatasetAdapter`` object as
    ``"module:attribute"`` (its ``options_type`` is the track-table options); ``cli`` a module with
    ``register(sub, name)`` adding the ``sgpred convert <name>`` command (None: a generic command with
    ``--opt KEY=VALUE``); ``synth`` the generator module (``StageOptions``, ``synth_stage``) and
    ``synth_cli`` its command's module (``register(sub, name)``), both None for a dataset with no generator.
    """

    name: str  # registry name and the tracks' ``dataset`` column, e.g. "interaction"
    display_name: str  # in reports, e.g. "INTERACTION"
    frame_period_s: float
    adapter: str
    cli: str | None = None
    synth: str | None = None
    synth_cli: str | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise OptionError("name", f"must be letters, digits, - or _, not {self.name!r}")
        period = self.frame_period_s
        if isinstance(period, bool) or not isinstance(period, int | float) or not 0 < period < 3600:
            raise OptionError(
                "frame_period_s", f"of dataset {self.name} must be positive seconds, not {period!r}"
            )
        if ":" not in self.adapter:
            raise OptionError(
                "adapter", f"of dataset {self.name} must be 'module:attribute', not {self.adapter!r}"
            )

    def load_adapter(self) -> DatasetAdapter[Any, Any, Any, Any]:
        """The adapter object (its module imported now)."""
        module, _, attribute = self.adapter.partition(":")
        adapter: DatasetAdapter[Any, Any, Any, Any] = getattr(importlib.import_module(module), attribute)
        return adapter

    def options_type(self) -> type:
        """The track-table options dataclass (the adapter's ``options_type``)."""
        return self.load_adapter().options_type


DATASETS: dict[str, DatasetSpec] = {}


def register(spec: DatasetSpec, *, replace: bool = False) -> DatasetSpec:
    """Add ``spec`` to the registry (a third party's dataset needs no file of sgpred changed). A name
    already registered is a UsageError unless ``replace``."""
    if spec.name in DATASETS and not replace and DATASETS[spec.name] != spec:
        raise UsageError(f"dataset {spec.name!r} is already registered")
    DATASETS[spec.name] = spec
    return spec


register(DatasetSpec("interaction", "INTERACTION", 0.1, "sgpred.datasets.interaction:ADAPTER",
                     cli="sgpred.cli.convert_interaction", synth="sgpred.synth.interaction",
                     synth_cli="sgpred.cli.synth_interaction"))  # fmt: skip
register(DatasetSpec("pandaset", "PandaSet", 0.1, "sgpred.datasets.pandaset:ADAPTER",
                     cli="sgpred.cli.convert_pandaset", synth="sgpred.synth.pandaset",
                     synth_cli="sgpred.cli.synth_pandaset"))  # fmt: skip
register(DatasetSpec("argoverse2", "Argoverse 2", 0.1, "sgpred.datasets.argoverse2:ADAPTER",
                     cli="sgpred.cli.convert_argoverse2", synth="sgpred.synth.argoverse2",
                     synth_cli="sgpred.cli.synth_argoverse2"))  # fmt: skip

_loaded_plugins: set[str] = set()


def load_plugins() -> None:
    """Import the modules ``SGPRED_DATASETS`` names (once each); each registers its datasets."""
    for module in filter(None, (m.strip() for m in os.environ.get(PLUGINS_ENV, "").split(","))):
        if module in _loaded_plugins:
            continue
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise UsageError(f"{PLUGINS_ENV}: cannot import dataset module {module!r}: {exc}") from None
        _loaded_plugins.add(module)


def specs() -> tuple[DatasetSpec, ...]:
    """The registered datasets (plug-ins included), in registry order."""
    load_plugins()
    return tuple(DATASETS.values())


def dataset_names() -> tuple[str, ...]:
    """The registered dataset names, in registry order."""
    return tuple(spec.name for spec in specs())


def synth_names() -> tuple[str, ...]:
    """The datasets with a generator (``sgpred synth <name>``), in registry order."""
    return tuple(spec.name for spec in specs() if spec.synth is not None)


def find_spec(name: str) -> DatasetSpec | None:
    """The entry of dataset ``name``, None when it is not registered."""
    load_plugins()
    return DATASETS.get(name)


def get_spec(name: str) -> DatasetSpec:
    """The entry of dataset ``name``; UsageError naming the known ones."""
    spec = find_spec(name)
    if spec is None:
        raise UsageError(f"unknown dataset {name!r}; known: {', '.join(sorted(DATASETS))}")
    return spec


def get_adapter(name: str) -> DatasetAdapter[Any, Any, Any, Any]:
    """The adapter of dataset ``name`` (its module imported on first use); UsageError naming the known ones."""
    return get_spec(name).load_adapter()


def display_name(name: str) -> str:
    """How reports name dataset ``name`` ("INTERACTION"); an unregistered name as it is."""
    spec = find_spec(name)
    return name if spec is None else spec.display_name


def frame_period_s(name: str) -> float | None:
    """The frame period (s) of dataset ``name``; None when it is not registered."""
    spec = find_spec(name)
    return None if spec is None else spec.frame_period_s
