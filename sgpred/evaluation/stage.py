"""The ``baselines`` and ``eval`` stages: typed options, run discovery, report writing, counts and warnings.

``sgpred.api.baselines`` and ``sgpred.api.evaluate`` call these; the CLI only renders their
``StageResult``. Library code: nothing here prints.

- ``fit_baselines``: one ``Selection`` per dataset (the split ``sgpred train`` makes with the same seed,
  or a run's own with ``like``), the three baseline folders of each (skipped while up to date), and a
  warning per model run that no stored baseline set matches.
- ``run_eval``: every run and baseline scored on one split (``sgpred.evaluation.evaluate``), the rows of
  Table 1, the report in the asked format (written to ``out`` or ``reports/table1.<ext>``, except the
  plain table, which is only returned unless ``out`` is given).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import sgpred.executor  # tests replace make_executor: looked up when called
from sgpred.evaluation.ablation import printed_table, report_stem
from sgpred.evaluation.baseline_options import BaselinesOptions
from sgpred.evaluation.options import EvalOptions
from sgpred.io import atomic_path, check_writable
from sgpred.options import check_int
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.training.baseline_kinds import BASELINES
from sgpred.training.devices import pick_device
from sgpred.training.run_folder import log_test_metrics

if TYPE_CHECKING:
    from sgpred.evaluation.baselines import BaselineOutcome, Selection
    from sgpred.evaluation.evaluate import Evaluation
    from sgpred.workspace import Workspace

# ------------------------------------------------------------------------------------------- baselines


@dataclass(frozen=True)
class BaselineSet:
    """The baselines of one dataset and selection, as ``fit_baselines`` left them."""

    selection: Selection
    outcomes: tuple[BaselineOutcome, ...]  # one per baseline
    folders: str  # the folders, as a glob pattern

    @property
    def skipped(self) -> bool:
        return all(o.skipped for o in self.outcomes)

    @property
    def counts(self) -> Mapping[str, Any]:
        """train_nodes, test_nodes, test_graphs (the same for the three baselines)."""
        return self.outcomes[0].counts


def _selections(options: BaselinesOptions, graphs_dir: Path, runs_dir: Path) -> tuple[list[Selection], str]:
    """The selections to fit (one per dataset, or the ``like`` run's) and the folders' suffix."""
    # lazy: keeps pandas off sgpred --help
    from sgpred.evaluation.baselines import default_selections, selection_of_run

    if options.like:
        run_dir = Path(options.like) if Path(options.like).is_dir() else runs_dir / options.like
        return [selection_of_run(run_dir)], f"like-{run_dir.name}"
    selections = default_selections(
        graphs_dir,
        seed=options.seed,
        fractions=list(options.fractions),
        target=options.target,
        every=options.every,
        datasets=list(options.datasets),
        split_by=options.split_by,
    )
    return selections, "" if options.split_by == "scene" else options.split_by


def fit_baselines(
    ws: Workspace,
    options: BaselinesOptions,
    *,
    graphs: str | Path | None = None,
    runs: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Fit and store the baselines of every selection; "skipped" when all their folders were up to date.

    Reads ``graphs`` (default WORKSPACE/graphs), writes into ``runs`` (default WORKSPACE/runs).
    ``workers``: selections fit side by side on the session's executor (sgpred.executor), each a unit
    that writes its own folders. ``info["sets"]``: a ``BaselineSet`` per dataset; ``warnings``: the
    model runs no stored set matches.
    """
    # lazy: keeps pandas off sgpred --help
    from sgpred.evaluation.baselines import FitJob, fit_unit, unmatched_runs
    from sgpred.evaluation.evaluate import worker_threads  # lazy: keeps pandas off sgpred --help

    t0 = time.perf_counter()
    check_int("workers", workers, minimum=1)
    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    runs_dir = Path(runs) if runs is not None else ws.runs
    selections, suffix = _selections(options, graphs_dir, runs_dir)
    threads = worker_threads(workers) if workers > 1 else 0  # -j 1: the caller's threads
    jobs = [FitJob(graphs_dir, runs_dir, sel, options.seed, force, suffix, threads) for sel in selections]
    fitted = sgpred.executor.make_executor(workers).map(fit_unit, jobs)
    sets = []
    for outcomes, sel in tracked(zip(fitted, selections, strict=True), progress, "baselines", len(jobs)):
        folders = str(runs_dir / f"baseline-*-{sel.dataset}{'-' + suffix if suffix else ''}")
        sets.append(BaselineSet(sel, tuple(outcomes), folders))
    counts = {
        "datasets": len(sets),
        "folders": len(BASELINES) * len(selections),
        "written": sum(not o.skipped for s in sets for o in s.outcomes),
    }
    return StageResult(
        "baselines",
        "skipped" if sets and all(s.skipped for s in sets) else "done",
        runs_dir,
        counts,
        tuple(unmatched_runs(runs_dir)),
        time.perf_counter() - t0,
        {"sets": sets},
    )


# ------------------------------------------------------------------------------------------------ eval


STDOUT = "-"  # ``out`` that means: no file, the caller prints ``info["text"]`` (standard output)


def _report_file(out: str | Path | None, reports_dir: Path, report: str) -> Path | None:
    """``out``, else ``reports/table1.<ext>`` for a file format; None: the report is only returned
    (the plain table without ``out``, or any format with ``out`` "-")."""
    from sgpred.evaluation.report import EXTENSIONS  # lazy: keeps pandas off sgpred --help

    if out is not None and str(out) == STDOUT:
        return None
    if out is not None or report in ("table", "ablation"):  # plain text: printed, a file only with out
        return None if out is None else Path(out)
    return reports_dir / f"{report_stem(report)}.{EXTENSIONS[report]}"


def _eval_counts(ev: Evaluation) -> dict[str, Any]:
    """The figures of an evaluation: runs, graphs scored, prediction time and throughput, cache hits."""
    models = ev.models
    return {
        "models": len(models),
        "baselines": len(ev.results) - len(models),
        "graphs": sum(r.graphs for r in models),
        "prediction_s": sum(r.seconds for r in models),
        "cached": sum(r.cached for r in models),
        "graphs_per_s": ev.graphs_per_second(),
        "graphs_per_s_wall": ev.graphs_per_second(wall=True),
    }


def _log_to_tensorboard(ev: Evaluation, rows: Sequence[Any], split: str) -> None:
    """The test metrics of each run trained with ``--log tensorboard`` into its TensorBoard log (its
    "all" row on its own graphs; sgpred.training.run_folder.log_test_metrics)."""
    from sgpred.evaluation.evaluate import own_split  # lazy: keeps pandas off sgpred --help
    from sgpred.evaluation.metrics import ALL  # lazy: keeps numpy off sgpred --help
    from sgpred.evaluation.report import per_seed_rows  # lazy: keeps pandas off sgpred --help

    own = {r.run: r for r in per_seed_rows(rows) if r.group == ALL and not r.tested_on and not r.peeks}
    for result in ev.models:
        row = own.get(result.run)
        if row is None or result.folder is None:
            continue
        metrics = {"l1": row.l1, "mse": row.mse, "fde3": row.fde3}
        metrics |= (
            {"l1_improvement_pct": row.l1_improvement_pct} if row.l1_improvement_pct is not None else {}
        )
        log_test_metrics(result.folder, result.config, own_split(split), metrics)


def run_eval(
    ws: Workspace,
    options: EvalOptions,
    names: Sequence[str] = (),
    *,
    runs: str | Path | None = None,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Score the runs (``names``: run names or folders, default every run in ``runs``, by default
    WORKSPACE/runs) and their baselines on each run's graphs (or ``graphs``), and write the report.

    ``graphs`` of another workspace (none of a run's scenes there) are *other data*: the run scores all
    their scenes (``split`` auto or all) or their own test split (test), its Zero and Mean (train) fit
    on its own training split, and the rows say which data trained and tested them
    (``sgpred.evaluation.other_data``).

    ``info``: ``text`` the report in ``options.report``'s format, ``table`` the plain-text table, ``rows``
    the rows as plain dicts, ``report_path`` the file written (None when none; ``out`` "-" writes none:
    ``info["stdout"]`` is then True and the caller prints ``text``), ``evaluation`` the ``Evaluation``.
    ``warnings``: eval's notes (baselines fit in memory, stale baselines skipped). ``workers``: model
    runs predicted side by side on the session's executor, each with cores / ``workers`` torch threads
    (the engine does not change the report).
    """
    from sgpred.evaluation.evaluate import evaluate  # lazy: keeps pandas off sgpred --help

    # lazy: keeps pandas off sgpred --help
    from sgpred.evaluation.report import FORMATTERS, build_rows, format_table, interval_warning, rows_as_dicts

    t0 = time.perf_counter()
    options.validate()
    check_int("workers", workers, minimum=1)
    target = _report_file(out, ws.reports, options.report)
    if target is not None:  # before any prediction: a folder, or a parent that cannot be written
        check_writable(target, folder=False)
    runs_dir = Path(runs) if runs is not None else ws.runs
    ev = evaluate(
        runs_dir,
        names,
        graphs_dir=graphs,
        split=options.split,
        device=pick_device(options.device).type,  # "auto" resolved: the cache key names the device used
        progress=progress,
        cache_dir=ws.root / "cache" / "eval" if options.cache else None,
        include_unfinished=options.include_unfinished,
        workers=workers,
        scratch_dir=ws.root / "cache",
    )
    rows = build_rows(
        ev.results,
        by=options.groups,
        reference=options.reference,
        bootstrap=options.bootstrap,
        level=options.ci,
    )
    _log_to_tensorboard(ev, rows, options.split)
    few = interval_warning(rows)  # intervals over too few test scenes: marked in the report, and said here
    ev.notes += [few] if few else []
    gps = ev.graphs_per_second()
    meta = {"graphs_per_s": gps if gps == gps else None, "notes": ev.notes}
    split, reference, by_type = ev.split, options.reference, bool(options.groups)  # split: auto resolved
    per_seed = options.per_seed
    text = FORMATTERS[options.report](
        rows, split=split, reference=reference, meta=meta, by_type=by_type, per_seed=per_seed, by=options.groups,
        results=ev.results, runs=runs_dir, graphs=graphs,  # the horizons / lateral reports read these
        bootstrap=options.bootstrap, ci=options.ci,  # for reports that make their own L1 intervals
    )  # fmt: skip
    if target is not None:
        with atomic_path(target) as tmp:
            tmp.write_text(text)
    info = {
        "text": text,
        "table": printed_table(options.report, text, rows, split=split, results=ev.results)
        or format_table(rows, split=split, reference=reference, by_type=by_type, per_seed=per_seed),
        "rows": rows_as_dicts(rows),
        "report_path": target,
        "stdout": out is not None and str(out) == STDOUT,
        "evaluation": ev,
    }
    output = target if target is not None else runs_dir
    return StageResult(
        "eval", "done", output, _eval_counts(ev), tuple(ev.notes), time.perf_counter() - t0, info
    )
