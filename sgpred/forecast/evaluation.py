"""``sgpred eval --report forecast``: the cases (cut when needed), every predictor scored, the report
and, with ``submission``, the INTERPRET submission file of one predictor.

Which predictor goes into the submission: the one named by ``submission_of`` (a run name or a
baseline's, e.g. ``baseline-cv-lane``), else the one with the lowest minFDE_6 on the scored cases (the
summary says which). One file, one predictor: a file is what a user uploads for one method.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import OptionError, UsageError
from sgpred.io import atomic_path, check_writable, read_json
from sgpred.options import check_float, check_int
from sgpred.results import ProgressCallback, StageResult, tracked

if TYPE_CHECKING:
    from sgpred.forecast.cases import CasesFolder, CaseShard
    from sgpred.forecast.scoring import Scored
    from sgpred.workspace import Workspace


@dataclass(frozen=True)
class ForecastEvalOptions:
    """The options of eval that its forecasting report reads (their defaults: ``EvalOptions``'s)."""

    report: str
    split: str  # auto = test
    bootstrap: int
    ci: float
    include_unfinished: bool

    def validate(self) -> ForecastEvalOptions:
        from sgpred.forecast.report import FORMATTERS  # lazy: keeps pandas off sgpred --help

        if self.report not in FORMATTERS:
            raise OptionError("report", f"must be one of {', '.join(FORMATTERS)}, not {self.report!r}")
        check_int("bootstrap", self.bootstrap, minimum=0)
        if not 0 < check_float("ci", self.ci) < 1:
            raise OptionError("ci", f"must be between 0 and 1 (exclusive), got {self.ci:g}")
        return self


def is_forecast_report(report: str) -> bool:
    from sgpred.forecast.report import FORMATTERS  # lazy: keeps pandas off sgpred --help

    return report in FORMATTERS


def split_overlap_notes(scored: Sequence[Scored], scenes: Sequence[str]) -> list[str]:
    """A note per run that trained or validated on scenes scored here (its split.json)."""
    notes, scored_scenes = [], set(scenes)
    for s in scored:
        path = s.entry.run_dir / "split.json" if s.entry.run_dir is not None else None
        if path is None or not path.exists():
            continue
        split = read_json(path)
        seen = scored_scenes & {str(x) for part in ("train", "val") for x in split.get(part, [])}
        if seen:
            notes.append(
                f"{s.entry.name} trained or validated on {len(seen)} of the scored scenes: its row is optimistic"
            )
    return notes


def submission_entry(scored: Sequence[Scored], name: str | None) -> Scored:
    """The predictor of the submission: ``name``, else the lowest mean minFDE_6."""
    if name is not None:
        for s in scored:
            if name in (s.entry.name, s.entry.name.removeprefix("baseline-")):
                return s
        known = ", ".join(s.entry.name for s in scored)
        raise UsageError(f"--submission-of {name!r} is not among the scored predictors ({known})")
    return min(scored, key=lambda s: float(s.table["minFDE_6"].mean()))


def write_predictions(
    path: Path, chosen: Scored, shards: dict[str, CaseShard], folder: CasesFolder
) -> dict[str, int]:
    """The submission zip of one predictor over the scored shards, one CSV per location."""
    from sgpred.forecast.submission import case_rows, write_submission  # lazy: keeps pandas off sgpred --help

    parts: dict[str, list[Any]] = {}
    locations = folder.index.drop_duplicates("scene").set_index("scene")["location"].astype(str)
    for scene, cases in shards.items():
        rows = case_rows(chosen.entry.predictor.predict(cases), cases)
        parts.setdefault(locations.get(scene) or scene, []).append(rows)
    return write_submission(path, parts)


def report_target(out: str | Path | None, reports_dir: Path, report: str) -> Path | None:
    """The report file: ``out``, else reports/forecast.<ext> (the plain table: only with ``out``)."""
    from sgpred.forecast.report import EXTENSIONS, REPORT_STEM  # lazy: keeps pandas off sgpred --help

    if out is not None and str(out) == "-":
        return None
    if out is not None:
        return Path(out)
    return None if report == "forecast" else reports_dir / f"{REPORT_STEM}.{EXTENSIONS[report]}"


def run_forecast_eval(
    ws: Workspace,
    options: ForecastEvalOptions,
    names: Sequence[str] = (),
    *,
    runs: str | Path | None = None,
    graphs: str | Path | None = None,
    cases: str | Path | None = None,
    out: str | Path | None = None,
    submission: str | Path | None = None,
    submission_of: str | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Score the baselines and the forecast runs (``names``, default every finished one) on the cases'
    split; write the report (and the submission). ``info``: text, table, rows (dicts with minADE_6,
    minFDE_6, MR_6, ... per row), report_path, stdout, submission (path, predictor, rows)."""
    from sgpred.forecast.cases import open_cases  # lazy: keeps pandas off sgpred --help

    # lazy: keeps pandas off sgpred --help
    from sgpred.forecast.report import (
        FORMATTERS,
        ForecastReport,
        build_ablation,
        build_rows,
        format_text,
        row_dict,
    )

    # lazy: keeps pandas off sgpred --help
    from sgpred.forecast.scoring import (
        baseline_entries,
        forecast_runs,
        load_shards,
        run_entry,
        score_entry,
        split_scenes,
    )
    from sgpred.forecast.stage import ensure_cases  # lazy: keeps pandas off sgpred --help

    t0 = time.perf_counter()
    options.validate()
    if submission is not None:
        check_writable(submission, folder=False)  # before any work: nothing is written on failure
    runs_dir = Path(runs) if runs is not None else ws.runs
    run_dirs, notes = forecast_runs(runs_dir, names, include_unfinished=options.include_unfinished)
    built = ensure_cases(ws, graphs=graphs, cases=cases, workers=workers, progress=progress)
    folder = open_cases(built.output)
    split = "test" if options.split == "auto" else options.split
    scenes = split_scenes(folder, split)
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs  # the graphs the cases are cut from
    entries = baseline_entries() + [run_entry(p, graphs_dir) for p in run_dirs]
    shards = load_shards(folder, scenes)
    scored = [score_entry(e, shards, folder.index) for e in tracked(entries, progress, "eval", len(entries))]
    notes += split_overlap_notes(scored, scenes)
    rows = build_rows(scored, bootstrap=options.bootstrap, level=options.ci)
    n_cases = len(scored[0].table)
    report = ForecastReport(rows, build_ablation(rows, scored), split, n_cases, len(scenes), options.ci,
                            options.bootstrap, notes)  # fmt: skip
    text = FORMATTERS[options.report](report)
    target = report_target(out, ws.reports, options.report)
    if target is not None:
        with atomic_path(target) as tmp:
            tmp.write_text(text)
    info: dict[str, Any] = {
        "text": text,
        "table": format_text(report),
        "rows": [row_dict(r) for r in rows],
        "report_path": target,
        "stdout": out is not None and str(out) == "-",
        "split": split,
    }
    if submission is not None:
        chosen = submission_entry(scored, submission_of)
        per_scenario = write_predictions(Path(submission), chosen, shards, folder)
        info["submission"] = {"path": str(submission), "predictor": chosen.entry.name, "rows": per_scenario}
    models = [s for s in scored if s.entry.kind == "model"]
    counts = {
        "predictors": len(scored),
        "models": len(models),
        "baselines": len(scored) - len(models),
        "cases": n_cases,
        "scenes": len(scenes),
        "model_cases_per_s": (sum(len(s.table) for s in models) / sum(s.seconds for s in models))
        if models and sum(s.seconds for s in models) > 0
        else None,
    }
    output = target if target is not None else runs_dir
    return StageResult("eval", "done", output, counts, tuple(notes), time.perf_counter() - t0, info)
