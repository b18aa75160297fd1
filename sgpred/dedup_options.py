"""The options of dedup, declared once (``sgpred.options.option``): the ``dedup`` command's flags, the
API's keywords and the manifest's params come from these fields. Kept apart from ``sgpred.dedup``
(pandas, networkx) so that ``sgpred --help`` reads them cheaply."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_float, option, validate_options


def _check_iou(value: Any, path: str | Path | None) -> None:
    if not 0.0 < check_float("iou", value, path=path) <= 1.0:
        raise OptionError("iou", f"must be in (0, 1] (got {float(value)})", path=path)


@dataclass(frozen=True)
class DedupOptions:
    """Options of dedup, checked when made (they are the manifest's params, ``asdict``)."""

    iou: float = option(
        0.2, "Boxes with IoU >= this conflict (0 < iou <= 1).", panel=OPTIONS_PANEL, check=_check_iou
    )
    exact_max_nodes: int = option(
        40, "Solve components up to this size exactly; larger ones greedily.", panel=OPTIONS_PANEL, minimum=2
    )

    def __post_init__(self) -> None:
        """The one check of every option; ``iou`` becomes a float (so the manifest is the same)."""
        validate_options(self)
        object.__setattr__(self, "iou", float(self.iou))
