"""The options of the cases stage, declared once (``sgpred.options.option``): the ``cases`` command's
flags, the API's keywords, their checks and the cases manifest's params come from these fields; the
split's (``seed``, ``fractions``) are train's (``sgpred.training.config.TrainConfig``). ``CaseParams``
(``sgpred.forecast.cases``) adds the fixed shape of a case. Kept apart from ``sgpred.forecast.cases``
(numpy, pandas, torch) so that ``sgpred --help`` reads them cheaply.

The field order is the manifest's params order, which cases folders cut before keep: a new option goes
last, and the command lists them in its own order (``sgpred.cli.cases``).
"""

from __future__ import annotations

from dataclasses import dataclass

from sgpred.options import OPTIONS_PANEL, option, option_as
from sgpred.training.config import TrainConfig

TARGETS: tuple[str, ...] = ("auto", "vehicles", "focal", "scored")


@dataclass(frozen=True)
class CaseOptions:
    """Options of the cases stage; made and checked as ``sgpred.forecast.cases.CaseParams``.

    ``fractions`` may be text ("0.7,0.15,0.15"); ``CaseParams`` keeps three floats.
    """

    stride: int = option(
        10,
        "Frames between two cases' last observed frames (not Argoverse 2).",
        panel=OPTIONS_PANEL,
        minimum=1,
    )
    every: int = option(1, "Keep every K-th case of a scene (quick runs).", panel=OPTIONS_PANEL, minimum=1)
    targets: str = option(
        "auto",
        "Whose futures: auto is focal for Argoverse 2, else vehicles.",
        panel=OPTIONS_PANEL,
        choices=TARGETS,
    )
    seed: int = option_as(
        TrainConfig, "seed", "Split seed (default: the global --seed).", panel=OPTIONS_PANEL
    )
    fractions: tuple[float, ...] = option_as(
        TrainConfig, "fractions", "Train,val,test shares (as train).", panel=OPTIONS_PANEL
    )
