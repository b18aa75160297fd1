"""The options of Argoverse 2's convert, declared once (``sgpred.options.option``): the ``sgpred convert
argoverse2`` flags, their help and the API's keywords come from these fields. Kept apart from
``sgpred.datasets.argoverse2`` (pandas, pyarrow) so that ``sgpred --help`` reads them cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.options import OPTIONS_PANEL, check_bool, option


@dataclass(frozen=True)
class ConvertOptions:
    """Parameters of the conversion (recorded in the manifest)."""

    keep_static: bool = option(  # keep static / background / construction / unknown objects as ``other``
        False,
        "Keep static, background, construction and unknown objects (as agent_type other).",
        panel=OPTIONS_PANEL,
    )

    def __post_init__(self) -> None:
        check_bool("keep_static", self.keep_static)
