"""The options of eval and predict, declared once (``sgpred.options.option``): the ``eval`` and
``predict`` commands' flags, the API's keywords (``api.evaluate``, ``api.predict``,
``api.write_predictions``), their checks and their ``[default: ...]`` help come from these fields.

Kept apart from the stage code (pandas, torch) so that ``sgpred --help`` reads them cheaply; the value
lists the library dispatches on (the report formatters) are checked against these by
tests/cli/test_options.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgpred.errors import OptionError
from sgpred.options import OPTIONS_PANEL, check_choice, option, validate_options
from sgpred.training.config import device_option

SPLITS = ("train", "val", "test")  # a run's own split.json
PREDICT_SPLITS = (*SPLITS, "all")  # all: every scene of the graphs (other data)
EVAL_SPLITS = ("auto", *PREDICT_SPLITS)  # auto: test, or all on other data (sgpred.evaluation.other_data)
EVAL_REFERENCES = ("auto", "zero", "mean-train")
GROUP_BY = ("type", "location", "scene")  # what eval --by groups the nodes by
# sgpred.evaluation.report.FORMATTERS (Table 1, the targets' and the ablation's reports), then
# sgpred.forecast.report.FORMATTERS (the forecasting report, sgpred.forecast.evaluation)
TABLE_REPORTS: tuple[str, ...] = ("table", "markdown", "csv", "json", "horizons", "lateral")
TABLE_REPORTS += ("ablation", "ablation-markdown", "ablation-csv", "ablation-json")
FORECAST_REPORTS = ("forecast", "forecast-markdown", "forecast-csv", "forecast-json")

REPORT_HELP = (
    "Table 1 as table, markdown, csv or json; horizons; lateral; ablation (per model, each ablated "
    "relation / factor a row; ablation-markdown, -csv, -json: WORKSPACE/reports/ablation.<ext>); forecast "
    "(trajectories: minADE / minFDE / MR; forecast-markdown, -csv, -json: WORKSPACE/reports/forecast.<ext>)"
)
BY_HELP = (
    "Add rows per agent type (and ego / others), per location or per scene, each with its L1 "
    "interval over its scenes (repeatable: --by location --by scene)"
)


def _check_level(value: Any, path: str | Path | None) -> None:
    if not 0 < value < 1:
        raise OptionError("ci", f"must be between 0 and 1 (exclusive), got {value:g}", path=path)


@dataclass(frozen=True)
class EvalOptions:
    """What eval scores and how it reports, checked when made.

    ``reference``: the improvement is over auto (the better of Zero and Mean (train)), zero or
    mean-train; ``cache``: reuse a model's predictions while its checkpoint, split and graphs are unchanged;
    ``device``: auto (CUDA when torch sees one, as train's), cpu or cuda; ``include_unfinished``: score
    interrupted runs too (their rows marked "unfinished"), else they are left out with a note.
    ``report`` forecast, forecast-markdown, -csv, -json: the forecasting report, which reads ``split``,
    ``bootstrap``, ``ci`` and ``include_unfinished`` (sgpred.forecast.evaluation).
    """

    split: str = option(
        "auto",
        "auto: test, and all on other data; all: other data only",
        panel=OPTIONS_PANEL,
        choices=EVAL_SPLITS,
    )
    report: str = option(
        "table", REPORT_HELP, panel=OPTIONS_PANEL, short="-r", choices=(*TABLE_REPORTS, *FORECAST_REPORTS)
    )
    # extra rows per type, location and / or scene (run_results.group_labels); one text is one group
    by: tuple[str, ...] = option((), BY_HELP, panel=OPTIONS_PANEL, choices=GROUP_BY, repeat=True)
    by_type: bool = option(False, "The same as --by type (kept for scripts).", panel=OPTIONS_PANEL)
    reference: str = option(
        "auto",
        "Improvement over: auto (the better of zero, mean-train), ...",
        panel=OPTIONS_PANEL,
        choices=EVAL_REFERENCES,
    )
    device: str = device_option("auto: CUDA when available, as train", panel=OPTIONS_PANEL)
    cache: bool = option(
        True, "Rerun every model (default: reuse WORKSPACE/cache/eval while unchanged).", panel=OPTIONS_PANEL
    )
    include_unfinished: bool = option(
        False, "Also score interrupted runs (their best.pt so far; rows marked).", panel=OPTIONS_PANEL
    )
    # table / markdown / csv: each seed group's per-seed rows under its mean ± std
    per_seed: bool = option(
        False, "Under each mean ± std row of seed siblings, each seed's row.", panel=OPTIONS_PANEL
    )
    bootstrap: int = option(
        1000,
        "Resamples of the test scenes for each row's L1 interval; 0: none.",
        panel=OPTIONS_PANEL,
        minimum=0,
    )
    ci: float = option(
        0.95, "The L1 interval's level, between 0 and 1.", panel=OPTIONS_PANEL, check=_check_level
    )

    def __post_init__(self) -> None:
        """The one check of every option; ``by`` as a tuple (one text: one group)."""
        by = (self.by,) if isinstance(self.by, str) else self.by
        object.__setattr__(self, "by", tuple(by) if isinstance(by, list) else by)
        validate_options(self)

    @property
    def groups(self) -> tuple[str, ...]:
        """What the rows are grouped by beside "all" (``by``, and type with ``by_type``), in order."""
        return tuple(g for g in GROUP_BY if g in self.by or (g == "type" and self.by_type))

    def validate(self) -> EvalOptions:
        """Also: ``report`` one of Table 1's (the forecasting report is run_forecast_eval's)."""
        check_choice("report", self.report, TABLE_REPORTS)
        return self


@dataclass(frozen=True)
class PredictOptions:
    """What to predict: the run's ``split`` on its own graphs or on ``graphs``, on ``device``;
    ``include_unfinished``: also an interrupted run (its best.pt so far). Checked when made."""

    split: str = option("test", "all: every scene (other data)", panel=OPTIONS_PANEL, choices=PREDICT_SPLITS)
    device: str = device_option("auto: CUDA when available", panel=OPTIONS_PANEL)
    include_unfinished: bool = option(
        False, "Also an interrupted run (its best.pt so far).", panel=OPTIONS_PANEL
    )

    def __post_init__(self) -> None:
        validate_options(self)
