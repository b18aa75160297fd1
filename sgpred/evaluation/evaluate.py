"""Evaluate model runs and baselines on one split, always comparing like with like.

A model run is scored by ``sgpred.training.predict.predict_run``, a baseline by
``sgpred.evaluation.baselines.predict_baseline``; both give one row per predicted node. A model is
compared with the stored baselines of its dataset only when

1. their selection is the same: scene split (train and test parts; Mean (train) is fit on the train
   part), resolved target (all / ego / focal / scored) and frame thinning, and
2. every node the model predicts is one of the baselines' nodes with the same label (same graphs). A
   model may predict a *subset*: a recurrent model has no sample for the first frames of a recording.

When no stored baseline set matches a run (another seed, another ``--every``, rebuilt graphs), the
baselines are fit in memory on that run's own split and selection, and a note says so; the report then
shows that set separately. So the improvement of a model is never computed against a different test set.
A stored baseline that can no longer be scored (its graphs moved, or rebuilt without its scenes) is
skipped with a note, for the same reason.

On another workspace's graphs (``graphs_dir`` sharing none of a run's scenes: other data), a run scores
their scenes and its baselines are fit on its own training split instead (``other_data``).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, OptionError, SgpredError, UsageError
from sgpred.evaluation import cache
from sgpred.evaluation.baselines import (
    KEY_COLUMNS,
    MEAN_COLUMNS,
    NodeTables,
    Selection,
    apply_constant,
    baseline_selection,
    constants,
    is_baseline,
    predict_baseline,
    selection_of_run,
)
from sgpred.evaluation.locations import add_locations, graphs_locations
from sgpred.evaluation.options import EVAL_SPLITS  # auto: test, or all on other data; all: other data only
from sgpred.evaluation.other_data import (
    AUTO,
    OtherData,
    foreign,
    plan_other,
    trained_label,
    transfer_constants,
)
from sgpred.evaluation.run_results import RunResult, display_model_name
from sgpred.io import atomic_path
from sgpred.results import ProgressCallback, no_progress
from sgpred.training.baseline_kinds import BASELINE_PREFIX, BASELINES, BY_KEY
from sgpred.training.config import train_config_of
from sgpred.training.predict import (
    FlatCache,
    load_run_config,
    load_run_split,
    predict_run,
    predict_runs,
    sample_key,
)
from sgpred.training.run_folder import divergence, is_forecast_run, run_summary

Predictor = Callable[..., pd.DataFrame]


def check_split(split: str) -> str:
    """``split`` if it is one eval scores (auto, train, val, test, all; ``sgpred.evaluation.other_data``)."""
    if split not in EVAL_SPLITS:
        raise OptionError("split", f"must be auto, train, val, test or all, not {split!r}")
    return split


def own_split(split: str) -> str:
    """The split of a run's own graphs that ``split`` asks for (auto: test)."""
    return "test" if split == AUTO else split


@dataclass
class Evaluation:
    results: list[RunResult]
    split: str
    notes: list[str] = field(default_factory=list)

    @property
    def models(self) -> list[RunResult]:
        return [r for r in self.results if r.kind == "model"]

    def graphs_per_second(self, wall: bool = False) -> float:
        """Target graphs scored per second of prediction time over the model runs.

        Prediction time is what ``predict_run`` reports: building the samples from the loaded graphs and
        running the model (not reading the shards or the checkpoint); ``wall`` counts everything.
        """
        graphs = sum(r.graphs for r in self.models)
        seconds = sum(r.wall_seconds if wall else r.seconds for r in self.models)
        return graphs / seconds if seconds > 0 else float("nan")


@dataclass
class _BaselineSet:
    """The three baselines of one dataset and selection, scored on ``split``."""

    selection: Selection
    results: dict[str, RunResult]
    stored: bool
    used: bool = False

    @property
    def nodes(self) -> pd.DataFrame:
        return next(iter(self.results.values())).preds


def _run_dirs(runs_dir: Path, names: Sequence[str]) -> list[Path]:
    hint = "run `sgpred train` (and `sgpred baselines`) first"
    if names:
        out = []
        for name in names:
            path = Path(name)
            if not (path.is_dir() and (path / "config.json").exists()):
                path = runs_dir / name
            if not (path / "config.json").exists():
                raise DataError("no such run (no config.json)", path=path)
            if is_forecast_run(path):
                raise UsageError(
                    f"run {path.name} is a forecast run; score it with `sgpred eval --report forecast`"
                )
            out.append(path)
        return out
    found = []
    if runs_dir.is_dir():  # forecast runs have their own report (--report forecast)
        found = sorted(
            p
            for p in runs_dir.iterdir()
            if p.is_dir()
            and not p.name.startswith(".")
            and (p / "config.json").exists()
            and not is_forecast_run(p)
        )
    if not found:
        raise DataError(f"no runs here; {hint}", path=runs_dir)
    return found


def _split_runs(runs_dir: Path, names: Sequence[str]) -> tuple[list[Path], list[Path]]:
    """(baseline folders, model run folders) to score; every stored baseline takes part (matched below)."""
    dirs = _run_dirs(runs_dir, names)
    base_dirs = [p for p in dirs if is_baseline(p)]
    if runs_dir.is_dir():
        base_dirs += [
            p for p in sorted(runs_dir.glob(f"{BASELINE_PREFIX}*")) if p not in base_dirs and is_baseline(p)
        ]
    return base_dirs, [p for p in dirs if not is_baseline(p)]


def unfinished_epochs(run_dir: Path, config: dict[str, Any]) -> str | None:
    """None for a finished run; else what it got to, e.g. "epoch 3 of at most 200" (interrupted)."""
    summary = run_summary(run_dir)
    if summary.get("finished"):
        return None
    return f"epoch {summary.get('epochs_run', 0)} of at most {config['train'].get('epochs', '?')}"


RETRAIN_LOWER_LR = "train it again with a lower learning rate (`sgpred train --lr`)"


def diverged(run_dir: Path) -> str | None:
    """How a run's training diverged (its loss became non-finite), None when it did not."""
    return divergence(run_summary(run_dir))


def _leave_out_unfinished(
    model_dirs: list[Path], configs: dict[Path, dict[str, Any]], named: bool, ev: Evaluation
) -> list[Path]:
    """The finished runs (unfinished or diverged ones: a note; named, an error); marks for the included
    ones."""
    keep = []
    for path in model_dirs:
        how = diverged(path)
        if how is not None:
            problem = f"run diverged ({how}); {RETRAIN_LOWER_LR}"
            if named:
                raise DataError(problem, path=path)
            ev.notes.append(f"{path.name} left out: {problem}")
            continue
        where = unfinished_epochs(path, configs[path])
        if where is None:
            keep.append(path)
            continue
        hint = "score its best.pt so far with `sgpred eval --include-unfinished`"
        if named:
            raise UsageError(
                f"run is unfinished ({where}); resume it with `sgpred train --resume` or {hint}", path=path
            )
        ev.notes.append(f"{path.name} left out: unfinished ({where}); {hint}")
    return keep


def _run_configs(model_dirs: Sequence[Path]) -> dict[Path, dict[str, Any]]:
    """Each model run's config (a cheap check that precedes any slow prediction)."""
    return {p: load_run_config(p) for p in model_dirs}


def _check_checkpoints(model_dirs: Sequence[Path]) -> None:
    """Refuse a run to score that has no best.pt (before any slow prediction)."""
    for p in model_dirs:
        if not (p / "best.pt").exists() and (how := diverged(p)) is not None:
            raise DataError(f"run diverged ({how}) before it had a checkpoint; {RETRAIN_LOWER_LR}", path=p)
        if not (p / "best.pt").exists():
            raise DataError(
                "run has no checkpoint (best.pt); train or `sgpred train --resume` it, or name the runs to evaluate",
                path=p,
            )


def _norm_keys(df: pd.DataFrame) -> pd.DataFrame:
    out = df[list(KEY_COLUMNS) + ["label"]].copy()
    out["frame"] = out["frame"].astype(np.int64)
    for c in ("dataset", "scene", "track_id"):
        out[c] = out[c].astype(str)
    return out


def _same_nodes(preds: pd.DataFrame, nodes: pd.DataFrame) -> bool:
    """Whether every predicted node is among ``nodes`` with the same label."""
    j = _norm_keys(preds).merge(_norm_keys(nodes), on=list(KEY_COLUMNS), how="left", suffixes=("", "_b"))
    if j["label_b"].isna().any() or len(j) != len(preds):
        return False
    return bool(np.allclose(j["label"], j["label_b"], atol=1e-5))


def _fit_set(graphs: Path, sel: Selection, split: str, run_name: str, tables: NodeTables) -> _BaselineSet:
    train = sel.nodes(graphs, "train", columns=MEAN_COLUMNS, tables=tables)  # a mean needs no more
    test = sel.nodes(graphs, "test", tables=tables)
    nodes = test if split == "test" else sel.nodes(graphs, split, tables=tables)
    consts = constants(train, test)
    results = {
        b.key: RunResult(
            f"fit for {run_name}",
            b.name,
            "baseline",
            apply_constant(nodes, consts[b.key]),
            0.0,
            b.key,
            consts[b.key],
            set_label=f"fit for {run_name}",
        )
        for b in BASELINES
    }
    return _BaselineSet(sel, results, stored=False)


@dataclass
class _Scorer:
    """Runs a predictor on one run folder and times it; reports each run it predicts to ``progress``."""

    graphs: Path | None
    split: str
    device: str
    progress: ProgressCallback
    total: int
    done: int = 0

    def note(self, path: Path) -> None:
        """Tell ``progress`` that the prediction of ``path`` starts."""
        self.progress("eval", self.done, self.total, f"predicting {path.name}")
        self.done += 1

    def __call__(self, fn: Predictor, path: Path) -> tuple[pd.DataFrame, float, float]:
        """Predictions, seconds inside the predictor (its own figure when it reports one), wall seconds."""
        self.note(path)
        t0 = time.perf_counter()
        stats: dict = {}
        if "stats" in inspect.signature(fn).parameters:  # predict_run times sample building + model only
            preds = fn(path, graphs_dir=self.graphs, split=self.split, device=self.device, stats=stats)
        else:
            preds = fn(path, graphs_dir=self.graphs, split=self.split, device=self.device)
        wall = time.perf_counter() - t0
        seconds = float(stats.get("seconds", wall))
        if preds is None or len(preds) == 0:
            raise DataError(f"the {self.split} split has no labelled target nodes", path=path)
        return preds, seconds, wall


def _score_stored_baselines(
    base_dirs: Sequence[Path], score: _Scorer, ev: Evaluation, memo: NodeTables
) -> dict[tuple, _BaselineSet]:
    """The stored baseline sets, by selection identity; a stale folder is skipped with a note. ``memo``:
    the target nodes per selection, shared by its three baselines (and the split's graphs with eval's
    models)."""
    sets: dict[tuple, _BaselineSet] = {}
    for path in base_dirs:
        sel = baseline_selection(path)
        config = load_run_config(path, baseline=True)
        b = BY_KEY[config["model"]]
        try:
            preds, seconds, wall = score(functools.partial(predict_baseline, memo=memo), path)
        except SgpredError as exc:  # stale (graphs moved or rebuilt): the models get baselines fit anew
            ev.notes.append(f"{path.name} skipped: {exc}; refit with `sgpred baselines --force`")
            continue
        entry = sets.setdefault(sel.identity(), _BaselineSet(sel, {}, stored=True))
        label = path.name.removeprefix(f"{BASELINE_PREFIX}{b.key}-")  # the set: <dataset>[-suffix]
        entry.results[b.key] = RunResult(
            path.name,
            b.name,
            "baseline",
            preds,
            seconds,
            b.key,
            dict(config["constant"]),
            wall_seconds=wall,
            set_label=label,
        )
    return sets


@dataclass(frozen=True)
class _PredictJob:
    """One model run to predict: a unit of the executor (small and picklable). The predictions go to
    eval's cache when ``key`` is set, else (from a worker) to a table in ``scratch``; only the process
    that made the job gets the table itself back (it needs no copy)."""

    run_dir: Path
    graphs: Path | None
    split: str
    device: str
    predict: Predictor
    cache_dir: Path | None
    key: str | None  # the cache key (None: not cached)
    scratch: Path | None  # where a worker leaves a table that is not cached
    threads: int  # torch threads of the prediction: cores / workers (eval -j 1 in-process: the caller's)
    solo: bool  # eval -j 1
    keep_split: bool  # another job reads the same split: a worker keeps it for the next
    driver: int = field(default_factory=os.getpid)
    scenes: tuple[str, ...] | None = None  # other data: the scenes scored (else the run's split's)
    cache_split: str | None = None  # other data: its cache entry's split name (OtherData.cache_split)
    also: tuple[tuple[Path, str | None], ...] = ()  # runs predicted in the same pass, with their keys

    @property
    def unit_name(self) -> str:
        return f"run {self.run_dir.name}" + (f" (+{len(self.also)} in one pass)" if self.also else "")

    @property
    def runs(self) -> tuple[tuple[Path, str | None], ...]:
        """(run folder, cache key) of every run this job predicts, its own first."""
        return ((self.run_dir, self.key), *self.also)


@dataclass(frozen=True)
class _Predicted:
    """What a predicted run sends back: its timing and where its table is (or the table, in-process)."""

    seconds: float
    wall: float
    path: Path | None
    preds: pd.DataFrame | None = None
    scratch: bool = False  # ``path`` is a scratch table (removed once read)


_FLATS = FlatCache(capacity=2)  # this process's splits read last (a worker's; eval's own while it runs)


def _call(fn: Predictor, job: _PredictJob, stats: list[dict]) -> list[pd.DataFrame]:
    """``fn`` on the job's run, with the stats and flat cache it accepts (``predict_run`` takes both);
    a job of several runs (a sweep's, grouped for ``predict_run`` only) in one pass (``predict_runs``)."""
    kwargs: dict[str, Any] = {"graphs_dir": job.graphs, "split": job.split, "device": job.device}
    if job.also:
        return predict_runs([run for run, _ in job.runs], **kwargs, stats=stats, flats=_FLATS)
    params = inspect.signature(fn).parameters
    if "stats" in params:  # predict_run times sample building + model only
        kwargs["stats"] = stats[0]
    if "flats" in params:
        kwargs["flats"] = _FLATS
    if job.scenes is not None:  # other data (predict_run takes the scenes)
        kwargs["scenes"] = list(job.scenes)
    return [fn(job.run_dir, **kwargs)]


def predict_unit(job: _PredictJob) -> list[_Predicted]:
    """Predict the job's runs (in a worker or in eval's own process) and store their tables (see
    _PredictJob); one _Predicted per run, in ``job.runs``' order. Runs of one pass share its wall time
    evenly."""
    in_driver = os.getpid() == job.driver
    stats: list[dict] = [{} for _ in job.runs]
    t0 = time.perf_counter()
    try:
        with _torch_threads(0 if in_driver and job.solo else job.threads):
            tables = _call(job.predict, job, stats)
    finally:
        if not (in_driver or job.keep_split):
            _FLATS.clear()
    wall = (time.perf_counter() - t0) / len(job.runs)
    return [
        _store(job, run, key, preds, float(stat.get("seconds", wall)), wall, in_driver)
        for (run, key), preds, stat in zip(job.runs, tables, stats, strict=True)
    ]


def _store(
    job: _PredictJob,
    run: Path,
    key: str | None,
    preds: pd.DataFrame,
    seconds: float,
    wall: float,
    in_driver: bool,
) -> _Predicted:
    """A predicted run's table: to eval's cache (``key``), else kept (in eval's process) or to scratch."""
    if preds is None or len(preds) == 0:
        raise DataError(f"the {job.split} split has no labelled target nodes", path=run)
    meta = {"seconds": seconds, "wall": wall}
    if job.cache_dir is not None and key is not None:
        path = cache.save(job.cache_dir, run, job.cache_split or job.split, key, preds, meta)
        return _Predicted(seconds, wall, path, preds if in_driver else None)
    if in_driver or job.scratch is None:
        return _Predicted(seconds, wall, None, preds)
    path = job.scratch / f"{run.name}-{os.getpid()}-{time.monotonic_ns()}.parquet"
    with atomic_path(path) as tmp:  # a full disk: one DiskFullError naming it
        preds.to_parquet(tmp, index=False)
    return _Predicted(seconds, wall, path, None, scratch=True)


@contextlib.contextmanager
def _torch_threads(threads: int) -> Iterator[None]:
    """Torch's CPU threads set to ``threads`` inside the block (0: as they are), then restored."""
    if not threads:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def worker_threads(workers: int) -> int:
    """Torch threads per unit: this machine's cores shared out among ``workers`` (at least one).

    A function of ``workers`` alone, never of the engine or of how many units there are: the last bits
    of a prediction may depend on torch's thread count (as a training's do), so every engine predicts
    a run with the same threads for the same ``-j``."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, cores // max(1, workers))


@dataclass
class _ModelScoring:
    """How eval predicts its model runs: where, on how many workers, with which predictor."""

    graphs: Path | None
    split: str
    device: str
    predict: Predictor
    cache_dir: Path | None
    workers: int
    scratch: Path | None  # for the tables that workers do not cache
    others: dict[Path, OtherData] = field(default_factory=dict)  # the runs scored on other data

    def split_of(self, path: Path) -> str:
        """The split a run is scored on (other data: all or test of OTHER)."""
        return self.others[path].split if path in self.others else self.split

    def cache_split(self, path: Path) -> str:
        """The split name of a run's cache entry (other data: one per graphs scored)."""
        return self.others[path].cache_split if path in self.others else self.split

    def where(self, config: dict[str, Any]) -> Path:
        """The graphs a run is scored on: eval's ``graphs``, else the ones it was trained on."""
        return self.graphs if self.graphs is not None else Path(config["graphs"]["path"])

    def key(self, path: Path, config: dict[str, Any]) -> str | None:
        """The run's cache key (None: no cache, or an input missing)."""
        if self.cache_dir is None:
            return None
        return cache.prediction_key(path, self.where(config), self.cache_split(path), self.device)

    def jobs(self, misses: Sequence[Path], configs: dict[Path, dict[str, Any]]) -> list[_PredictJob]:
        """One job per run to predict, or per pass (``passes``); runs on the same split tell their
        worker to keep it."""
        passes = self.passes(misses, configs)
        firsts = [group[0] for group in passes]
        splits = [self._split_key(p, configs[p]) for p in firsts]
        threads = worker_threads(self.workers)
        return [
            _PredictJob(
                p,
                self.graphs,
                self.split_of(p),
                self.device,
                self.predict,
                self.cache_dir,
                self.key(p, configs[p]),
                self.scratch,
                threads,
                self.workers == 1,
                splits.count(splits[k]) > 1,
                scenes=self.others[p].scenes if p in self.others else None,
                cache_split=self.others[p].cache_split if p in self.others else None,
                also=tuple((q, self.key(q, configs[q])) for q in passes[k][1:]),
            )
            for k, p in enumerate(firsts)
        ]

    def passes(self, misses: Sequence[Path], configs: dict[Path, dict[str, Any]]) -> list[list[Path]]:
        """The runs to predict, grouped into one pass per ``predict.sample_key`` (the seeds of a sweep on
        one split: the samples and batches made once, every model on each batch), in the order of their
        first run. Only for ``predict_run`` in eval's own process (``-j 1``; with ``-j N`` the runs go
        side by side instead) on the runs' own graphs."""
        if self.predict is not predict_run or self.workers != 1:
            return [[p] for p in misses]
        groups: dict[Any, list[Path]] = {}
        for p in misses:
            try:
                key: Any = (
                    None
                    if p in self.others
                    else sample_key(p, configs[p], self.where(configs[p]), self.split)
                )
            except (SgpredError, KeyError, ValueError, TypeError):  # predicting it alone says what is wrong
                key = None
            groups.setdefault(key if key is not None else ("alone", p), []).append(p)
        return list(groups.values())

    def _split_key(self, path: Path, config: dict[str, Any]) -> tuple:
        other = self.others.get(path)
        if other is None:
            return _split_key(path, self.where(config), self.split)
        return (str(other.graphs.resolve()), other.scenes)


def _split_key(run_dir: Path, graphs: Path, split: str) -> tuple:
    """Which split's graphs a run reads (runs with equal keys share one read in a worker)."""
    try:
        return (str(graphs.resolve()), tuple(load_run_split(run_dir).get(split, ())))
    except SgpredError:  # predicting it will say what is wrong
        return (str(run_dir),)


def _model_result(
    path: Path, config: dict[str, Any], preds: pd.DataFrame, seconds: float, wall: float, cached: bool
) -> RunResult:
    """The report's record of a predicted model run (marked when unfinished)."""
    name = display_model_name(train_config_of(config))
    if unfinished_epochs(path, config) is not None:  # included with include_unfinished: marked
        name = f"{name[:-1]}, unfinished)" if name.endswith(")") else f"{name} (unfinished)"
    return RunResult(
        path.name, name, "model", preds, seconds, wall_seconds=wall, cached=cached, config=config, folder=path
    )


def _cached(scoring: _ModelScoring, path: Path, config: dict[str, Any]) -> RunResult | None:
    """A run's predictions from eval's cache while its inputs are unchanged, else None."""
    key = scoring.key(path, config)
    hit = (
        None
        if key is None or scoring.cache_dir is None
        else cache.load(scoring.cache_dir, path, scoring.cache_split(path), key)
    )
    if hit is None:
        return None
    preds, meta = hit
    return _model_result(path, config, preds, float(meta["seconds"]), float(meta["wall"]), True)


def _score_models(
    model_dirs: Sequence[Path], configs: dict[Path, dict[str, Any]], scoring: _ModelScoring, score: _Scorer
) -> Iterator[tuple[Path, RunResult]]:
    """Each model run's result, in order: from eval's cache, else predicted on the executor (each run a
    unit: its table streams to the cache or scratch folder and is read back here, one at a time)."""
    from sgpred.executor import make_executor  # lazy: read when called (tests replace it)

    cached = {p: _cached(scoring, p, configs[p]) for p in model_dirs}
    misses = [p for p in model_dirs if cached[p] is None]
    jobs = scoring.jobs(misses, configs)
    predicted = make_executor(scoring.workers).map(predict_unit, _announced(iter(jobs), score))
    ready: dict[Path, _Predicted] = {}  # predicted in a pass with an earlier run, not yet yielded
    runs_of_jobs = iter([run for run, _ in job.runs] for job in jobs)
    for path in model_dirs:
        hit = cached[path]
        if hit is None:
            while path not in ready:
                ready.update(zip(next(runs_of_jobs), next(predicted), strict=True))
            done = ready.pop(path)
            preds = done.preds if done.preds is not None else pd.read_parquet(done.path)
            if done.scratch and done.path is not None:
                done.path.unlink(missing_ok=True)  # read: no longer needed
            hit = _model_result(path, configs[path], preds, done.seconds, done.wall, False)
        yield path, hit
    for _ in predicted:  # none left: lets the executor finish (and shut its workers down) in order
        pass


def _announced(jobs: Iterator[_PredictJob], score: _Scorer) -> Iterator[_PredictJob]:
    """The jobs, each reported to ``progress`` as it is handed to the executor."""
    for job in jobs:
        for run, _ in job.runs:
            score.note(run)
        yield job


def _made_once(
    sets: dict[tuple, _BaselineSet],
    key: tuple,
    fit: Callable[[], _BaselineSet],
    note: Callable[[], str],
    ev: Evaluation,
) -> _BaselineSet:
    """``sets[key]``, fit on the first call and said once in the notes: the runs of one selection share
    one fitted set (a stored set that does not match, or other data)."""
    entry = sets.get(key)
    if entry is None:
        entry = sets[key] = fit()
        ev.notes.append(note())
    return entry


def _match_baselines(
    result: RunResult,
    path: Path,
    config: dict[str, Any],
    where: Path,
    sets: dict[tuple, _BaselineSet],
    ev: Evaluation,
    tables: NodeTables,
) -> _BaselineSet:
    """The baseline set scored on the run's very nodes: a stored one, else one fit on the run's own split."""
    sel = selection_of_run(path, config)
    entry = sets.get(sel.identity())
    if entry is None or not _same_nodes(result.preds, entry.nodes):
        # no stored set for this split/target, or one on other graphs: fit on the graphs this run used
        entry = _made_once(
            sets,
            (*sel.identity(), "fit", str(where)),
            lambda: _fit_set(where, sel, ev.split, path.name, tables),
            lambda: (
                f"{path.name}: no stored baselines match its split/target/graphs; Zero and Mean fit on "
                f"its own split (`sgpred baselines --like {path.name}` stores them)"
            ),
            ev,
        )
        if not _same_nodes(result.preds, entry.nodes):
            raise DataError("its predictions are not on the nodes of its own split and target", path=path)
    return entry


def _other_set(
    result: RunResult,
    path: Path,
    config: dict[str, Any],
    other: OtherData,
    sets: dict[tuple, _BaselineSet],
    ev: Evaluation,
    tables: NodeTables,
) -> _BaselineSet:
    """The baselines of a run scored on other data: Zero and Mean (train) fit on the run's own training
    split (the graphs it was trained on), Mean on the labels scored; shared by runs with one selection."""
    sel = selection_of_run(path, config)
    own = Path(config["graphs"]["path"])
    entry = _made_once(
        sets,
        ("other", *sel.identity(), str(own), str(other.graphs.resolve()), other.scenes),
        lambda: _fit_other(own, sel, other, path.name, tables),
        lambda: (
            f"{path.name}: scored on other data ({other.label}); Zero and Mean (train) fit on its own "
            f"training split ({trained_label(own, sel.split.get('train', []))}), Mean on the labels scored"
        ),
        ev,
    )
    if not _same_nodes(result.preds, entry.nodes):
        raise DataError("its predictions are not on the target nodes of the scenes scored", path=path)
    return entry


def _fit_other(
    own: Path, sel: Selection, other: OtherData, run_name: str, tables: NodeTables
) -> _BaselineSet:
    """The three baselines for a run on other data (``other_data.transfer_constants``), labelled."""
    if not own.is_dir():
        raise DataError(
            "Mean (train) is fit on the run's training split of the graphs it was trained on, which are "
            "not there",
            path=own,
        )
    train = sel.nodes(own, "train", columns=MEAN_COLUMNS, tables=tables)
    test = tables.get(  # on the run's own label column (train --horizon / --lateral), as its predictions
        other.graphs, other.scenes, target=sel.target, every=sel.every, part=other.split, label=sel.label
    )
    consts = transfer_constants(train, test)
    trained = {
        "zero": "nothing (a constant 0)",
        "mean": "its test labels (peeks)",
        "mean-train": trained_label(own, sel.split.get("train", [])),
    }
    results = {
        b.key: RunResult(
            f"refit for {run_name}",
            b.name,
            "baseline",
            apply_constant(test, consts[b.key]),
            0.0,
            b.key,
            consts[b.key],
            set_label=f"refit for {run_name}",
            trained_on=trained[b.key],
            tested_on=other.label,
        )
        for b in BASELINES
    }
    return _BaselineSet(sel, results, stored=False)


def _plan_others(
    model_dirs: Sequence[Path], configs: dict[Path, dict[str, Any]], graphs: Path | None, split: str
) -> dict[Path, OtherData]:
    """The runs that ``graphs`` are other data for (none of their scenes there), with what they score;
    ``split`` all is refused for a run on its own graphs (and without graphs)."""
    wrong = OptionError(
        "split", "all scores every scene of other data (graphs that share none of a run's scenes) only"
    )
    if graphs is None or not model_dirs:
        if split == "all":
            raise wrong
        return {}
    from sgpred.scene.reader import check_same_layout  # lazy: keeps torch out of this module's import

    folder = _FLATS.open(graphs)
    have = set(folder.index["scene"].astype(str).unique())
    out = {}
    for path in model_dirs:
        check_same_layout(folder, configs[path]["graphs"], what=f"run {path.name}")  # predict_run's, early
        if foreign(load_run_split(path), have, what=f"run {path.name}", path=graphs):
            out[path] = plan_other(folder, configs[path], split)
        elif split == "all":
            raise wrong
    return out


def _own_baselines(base_dirs: Sequence[Path], graphs: Path | None, split: str) -> list[Path]:
    """The stored baselines to score: all on their own graphs; on ``graphs``, those not of other data
    (their scenes there; scenes of none of them: other data gets baselines refit per run)."""
    if graphs is None:
        return list(base_dirs)
    if split == "all":
        return []
    have = set(_FLATS.open(graphs).index["scene"].astype(str).unique())
    keep = []
    for path in base_dirs:
        try:
            if foreign(load_run_split(path), have, what=path.name, path=graphs):
                continue
        except SgpredError:  # scoring it says what is wrong (a note)
            pass
        keep.append(path)
    return keep


def _shown_baselines(sets: dict[tuple, _BaselineSet]) -> list[RunResult]:
    """The sets paired with a model, and the stored sets of datasets that no model covers."""
    covered = {s.selection.dataset for s in sets.values() if s.used}
    show = [s for s in sets.values() if s.used or (s.stored and s.selection.dataset not in covered)]
    return [entry.results[b.key] for entry in show for b in BASELINES if b.key in entry.results]


def evaluate(
    runs_dir: str | Path,
    names: Sequence[str] = (),
    *,
    graphs_dir: str | Path | None = None,
    split: str = "auto",
    device: str = "cpu",
    predict: Predictor | None = None,
    progress: ProgressCallback | None = None,
    cache_dir: str | Path | None = None,
    include_unfinished: bool = False,
    workers: int = 1,
    scratch_dir: str | Path | None = None,
) -> Evaluation:
    """Score the named runs (default: every run in ``runs_dir``) and their baselines on ``split``.

    ``cache_dir``: keep each model run's predictions there (sgpred.evaluation.cache) and reuse them
    while the checkpoint, config, split and graphs are unchanged. ``progress`` hears of each run as
    its prediction starts (task "eval", status "predicting <run>"). An unfinished (interrupted) run is
    left out with a note (an error when named) unless ``include_unfinished``; then its row is marked.
    ``workers``: model runs predicted side by side on the session's executor (sgpred.executor), each a
    unit with cores / ``workers`` torch threads whose table goes to ``cache_dir`` (else, from a worker,
    to a temporary folder in ``scratch_dir``); the outputs do not depend on the engine. Each split is
    read once per process and shared by the runs and baselines there.

    ``graphs_dir`` that share none of a run's scenes are other data (``sgpred.evaluation.other_data``):
    the run scores their scenes (``split`` auto / all) or their test split (test) against baselines
    fit on its own training split; ``split`` auto is test on a run's own graphs.
    """
    check_split(split)
    runs_dir = Path(runs_dir)
    ev = Evaluation([], own_split(split))
    base_dirs, model_dirs = _split_runs(runs_dir, names)
    configs = _run_configs(model_dirs)
    if not include_unfinished:
        model_dirs = _leave_out_unfinished(model_dirs, configs, bool(names), ev)
    _check_checkpoints(model_dirs)
    if predict is None:
        predict = predict_run
    graphs = None if graphs_dir is None else Path(graphs_dir)
    cache_path = None if cache_dir is None else Path(cache_dir)
    tables = NodeTables(flats=_FLATS)
    scored: list[Path] = []  # the graphs folders scored: the scenes' locations come from their indexes
    try:
        others = _plan_others(model_dirs, configs, graphs, split)
        base_dirs = _own_baselines(base_dirs, graphs, split)
        score = _Scorer(graphs, ev.split, device, progress or no_progress, len(base_dirs) + len(model_dirs))
        with _scratch(scratch_dir, bool(model_dirs) and _out_of_process(workers)) as scratch:
            scoring = _ModelScoring(graphs, ev.split, device, predict, cache_path, workers, scratch, others)
            sets = _score_stored_baselines(base_dirs, score, ev, tables)
            for path, result in _score_models(model_dirs, configs, scoring, score):
                config = configs[path]
                if path in others:
                    entry = _other_set(result, path, config, others[path], sets, ev, tables)
                    result.trained_on, result.tested_on = (
                        entry.results["mean-train"].trained_on,
                        others[path].label,
                    )
                else:
                    entry = _match_baselines(result, path, config, scoring.where(config), sets, ev, tables)
                scored.append(others[path].graphs if path in others else scoring.where(config))
                entry.used = True
                result.refs = {k: v.constant for k, v in entry.results.items()}
                result.set_label = next(iter(entry.results.values())).set_label  # its baselines' set
                ev.results.append(result)
    finally:
        _FLATS.clear()  # eval's splits go with it
    ev.results.extend(_shown_baselines(sets))
    known = graphs_locations([*scored, *([graphs] if graphs is not None else [])])
    for r in ev.results:
        add_locations(r.preds, known)  # eval --by location (sgpred.evaluation.locations)
    ev.split = _split_label([others.get(p) for p in model_dirs], ev.split)
    if not ev.results:
        raise DataError("nothing to evaluate: no model runs and no baselines", path=runs_dir)
    return ev


def _split_label(others: Sequence[OtherData | None], own: str) -> str:
    """The split the report names: the runs' (own: ``own``; other data: all / test), "a / b" if mixed."""
    names = list(dict.fromkeys(own if o is None else o.split for o in others)) or [own]
    return " / ".join(names)


def _out_of_process(workers: int) -> bool:
    """Whether the session's executor for ``workers`` may run units in other processes."""
    from sgpred.executor import SerialExecutor, make_executor  # lazy: read when called (tests replace it)

    return not isinstance(make_executor(workers), SerialExecutor)


@contextlib.contextmanager
def _scratch(parent: str | Path | None, needed: bool) -> Iterator[Path | None]:
    """A temporary folder for the tables that workers do not cache (None when not needed)."""
    if not needed:
        yield None
        return
    if parent is not None:
        Path(parent).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".eval-scratch-", dir=parent) as tmp:
        yield Path(tmp)
