"""Dataset adapters: raw files of one source -> the common track table (sgpred.tracks).

``DATASETS`` is the one registry, used by ``sgpred.api.convert`` and by the ``sgpred convert`` CLI (one
sub-command per name, module ``sgpred.cli.convert_<name>``). Each entry names an adapter object
(``sgpred.datasets.base.DatasetAdapter``) as ``"module:attribute"``; ``get_adapter`` imports it only when
asked, so that listing datasets (and ``sgpred --help``) does not pull in pyarrow or pandas. Adding a
dataset is one adapter module and one line here.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from sgpred.errors import UsageError

if TYPE_CHECKING:
    from sgpred.datasets.base import DatasetAdapter

DATASETS: dict[str, str] = {
    "interaction": "sgpred.datasets.interaction:ADAPTER",
    "pandaset": "sgpred.datasets.pandaset:ADAPTER",
    "argoverse2": "sgpred.datasets.argoverse2:ADAPTER",
}


def dataset_names() -> tuple[str, ...]:
    """The registered dataset names, in registry order."""
    return tuple(DATASETS)


def get_adapter(name: str) -> DatasetAdapter[Any, Any, Any, Any]:
    """The adapter of dataset ``name`` (its module imported on first use); UsageError naming the known ones."""
    try:
        target = DATASETS[name]
    except KeyError:
        raise UsageError(f"unknown dataset {name!r}; known: {', '.join(sorted(DATASETS))}") from None
    module, _, attribute = target.partition(":")
    adapter: DatasetAdapter[Any, Any, Any, Any] = getattr(importlib.import_module(module), attribute)
    return adapter
