"""Constant baselines (Zero, Mean of the test labels, Mean of the train labels) on the runs' exact nodes.

A baseline is stored like a model run, one folder per baseline and dataset (training runs are per
dataset too), ``runs/baseline-<name>-<dataset>/`` with ``config.json`` (its constant, the target
selection and where its split came from), ``split.json`` (the scene split, same format and same
``make_split`` as a training run's) and ``metrics.json`` (its test metrics). ``predict_baseline`` has the signature and
output columns of ``sgpred.training.predict.predict_run``, so ``sgpred eval`` treats both alike and can
check that a model and the baselines were scored on the same nodes.

- Zero: always 0 (no acceleration: keep the current speed).
- Mean: the mean label of the *test* set, as the paper does. It peeks at the answers, so the report
  shows it but never uses it as the reference for "improvement over the better baseline".
- Mean (train): the mean label of the train set: the honest constant predictor.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.errors import DataError, SchemaError, SgpredError
from sgpred.evaluation.metrics import MetricAccumulator
from sgpred.io import read_json, write_json
from sgpred.training.baseline_kinds import BASELINE_PREFIX, BASELINES, Baseline
from sgpred.training.config import train_config_of
from sgpred.training.predict import (
    PREDICTION_COLUMNS,
    FlatCache,
    load_run_config,
    load_run_split,
    node_columns,
)
from sgpred.training.run_folder import is_forecast_run
from sgpred.training.splits import make_split, time_gap
from sgpred.workspace import Stage, StageRun, canonical_digest, record_path

KEY_COLUMNS = ("dataset", "scene", "frame", "track_id")
MEAN_COLUMNS = ("dataset", "label")  # what ``constants`` reads of the train nodes


def split_digest(split: Mapping[str, Sequence[str]]) -> str:
    """A short hash of a scene split (order of scenes inside a part does not matter)."""
    canon = {k: sorted(map(str, v)) for k, v in sorted(split.items())}
    return canonical_digest(canon)


def constants(train: pd.DataFrame, test: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The constant of each baseline per dataset, from the target nodes (``dataset``, ``label`` columns).

    Raises DataError when a dataset of the test set has no labelled train node (Mean (train) undefined).
    """
    out: dict[str, dict[str, float]] = {b.key: {} for b in BASELINES}
    train_mean = train.groupby("dataset")["label"].mean()
    for dataset, mean_test in test.groupby("dataset")["label"].mean().items():
        if dataset not in train_mean.index:
            raise DataError(f"no labelled train node for dataset {dataset!r}; Mean (train) is undefined")
        out["zero"][dataset] = 0.0
        out["mean"][dataset] = float(mean_test)
        out["mean-train"][dataset] = float(train_mean[dataset])
    return out


def apply_constant(nodes: pd.DataFrame, constant: Mapping[str, float]) -> pd.DataFrame:
    """Prediction rows (PREDICTION_COLUMNS) that predict ``constant[dataset]`` for every node."""
    codes, datasets = pd.factorize(nodes["dataset"])  # vectorised: set() and Series.map iterate in Python
    missing = sorted(set(datasets) - set(constant))
    if missing:
        raise DataError(f"baseline has no constant for dataset(s) {missing}")
    pred = np.array([constant[d] for d in datasets], dtype=np.float64)[codes]
    keep = [c for c in PREDICTION_COLUMNS if c != "pred"] + [c for c in ("location",) if c in nodes.columns]
    out = nodes.loc[:, keep].copy()  # eval's location column (sgpred.evaluation.locations) kept
    out.insert(list(PREDICTION_COLUMNS).index("pred"), "pred", pred)
    return out.reset_index(drop=True)


def write_baseline(
    folder: Path, baseline: Baseline, constant: Mapping[str, float], config: Mapping[str, Any], split: Mapping
) -> None:
    """Write one baseline folder's files (config.json, split.json) into ``folder`` (already created)."""
    body = {"kind": "baseline", "model": baseline.key, "name": baseline.name, "peeks": baseline.peeks}
    body.update(dict(config))
    body["constant"] = {k: float(v) for k, v in sorted(constant.items())}
    write_json(folder / "config.json", body)
    write_json(folder / "split.json", {k: list(v) for k, v in split.items()})


def is_baseline(run_dir: str | Path) -> bool:
    path = Path(run_dir) / "config.json"
    if not path.exists():
        return False
    try:
        return read_json(path).get("kind") == "baseline"
    except (json.JSONDecodeError, AttributeError):
        return False


def target_nodes(
    graphs_dir: str | Path,
    scenes: Sequence[str],
    *,
    target: str,
    every: int,
    part: str = "given",
    columns: Sequence[str] | None = None,
    flats: FlatCache | None = None,
    label: str | None = None,
) -> pd.DataFrame:
    """The labelled target nodes of ``scenes`` (scene ids or blocks ``scene@first:last``): KEY_COLUMNS +
    agent_type, is_ego, label (one row per node; ``columns``: only these). ``part``: the split's name,
    for errors; ``flats``: a cache of the split's graphs shared with other calls (eval).

    The selection is the training code's (``sgpred.training.data.make_samples`` with one graph per sample):
    ``target`` all / ego / focal / scored (already resolved, not auto) and frame thinning ``every``. A model with a longer
    sequence predicts a subset of these nodes (frames without enough history have no sample).
    """
    from sgpred.scene.reader import parse_part  # lazy: keeps torch out of this module's import
    from sgpred.training.data import make_samples  # lazy: keeps torch out of this module's import

    flats = flats or FlatCache()
    folder = flats.open(graphs_dir)
    known = set(folder.index["scene"].unique())  # not the column itself: iterating it is slow
    missing = [s for s in scenes if parse_part(s, known)[0] not in known]
    if missing:
        raise DataError(f"scene {missing[0]!r} of the split is not in these graphs", path=folder.root)
    if not scenes:
        raise DataError(f"the {part} split has no scenes", path=folder.root)
    flat = flats.load(folder, list(scenes))
    if label is not None:  # a run on a label column of the graphs (train --horizon / --lateral)
        from sgpred.training.data import select_labels  # lazy: keeps torch out of this module's import

        flat = select_labels(flat, [label])
    samples = make_samples(flat, seq=1, every=every, target=target)
    gids = samples.seq[:, -1]
    starts, ends = flat.node_ptr[gids], flat.node_ptr[gids + 1]
    counts = (ends - starts).numpy()
    offsets = np.cumsum(counts) - counts
    node = np.arange(int(counts.sum())) + np.repeat(starts.numpy() - offsets, counts)
    node = node[samples.target_mask.numpy()[node]]
    return pd.DataFrame(node_columns(flat, node, columns))


@dataclass
class NodeTables:
    """The target-node tables of one eval, by graphs, scenes, target, thinning and columns: each is made
    once, from splits read once (``flats``), and shared by the baselines that use it."""

    flats: FlatCache = field(default_factory=FlatCache)
    tables: dict[tuple, pd.DataFrame] = field(default_factory=dict)

    def get(
        self,
        graphs_dir: str | Path,
        scenes: Sequence[str],
        *,
        target: str,
        every: int,
        part: str = "given",
        columns: Sequence[str] | None = None,
        label: str | None = None,
    ) -> pd.DataFrame:
        """``target_nodes(...)`` of these arguments, made on the first call."""
        wanted = None if columns is None else tuple(columns)
        key = (str(Path(graphs_dir).resolve()), tuple(scenes), str(target), int(every), wanted, label)
        if key not in self.tables:
            self.tables[key] = target_nodes(
                graphs_dir, scenes, target=target, every=every, part=part, columns=wanted, flats=self.flats,
                label=label,
            )  # fmt: skip
        return self.tables[key]


def predict_baseline(
    run_dir: str | Path,
    graphs_dir: str | Path | None = None,
    split: str = "test",
    device: str = "cpu",
    *,
    memo: NodeTables | None = None,
) -> pd.DataFrame:
    """A baseline's predictions on one part of its split, with the columns of ``predict_run``.

    ``graphs_dir`` defaults to the graphs the baseline was fit on (``config.json`` ``graphs``);
    ``device`` is accepted for symmetry with model runs and ignored. ``memo``: node tables shared by
    calls, so the three baselines of one selection (and eval's models) read the graphs once.
    """
    config = load_run_config(run_dir, baseline=True)
    parts = load_run_split(run_dir)
    if split not in parts:
        raise DataError(f"split {split!r} not in this run's split.json ({sorted(parts)})", path=run_dir)
    graphs = Path(graphs_dir) if graphs_dir is not None else Path(config["graphs"])
    nodes = (memo or NodeTables()).get(
        graphs, parts[split], target=config["target"], every=int(config["every"]), part=split
    )
    return apply_constant(nodes, config["constant"])


@dataclass(frozen=True)
class Selection:
    """Which nodes a run predicts: its dataset, scene split, resolved target (all / ego / focal / scored), frame thinning."""

    dataset: str
    split: dict[str, list[str]]
    target: str
    every: int
    source: str  # where the split came from: "seed <n>" or "run <name>"
    label: str | None = None  # the graphs' label column a run trains on (train --horizon), None: y

    def nodes(
        self,
        graphs_dir: str | Path,
        part: str,
        *,
        columns: Sequence[str] | None = None,
        tables: NodeTables | None = None,
    ) -> pd.DataFrame:
        """The target nodes of one part of the split (``target_nodes``; ``columns``: only these)."""
        return (tables or NodeTables()).get(
            graphs_dir, self.split[part], target=self.target, every=self.every, part=part, columns=columns,
            label=self.label,
        )  # fmt: skip

    def identity(self) -> tuple:
        """What must agree for a model and a baseline to score the same nodes (val does not matter)."""
        parts = {k: self.split.get(k, []) for k in ("train", "test")}
        ident = (self.dataset, split_digest(parts), self.target, self.every)
        return ident if self.label is None else (*ident, self.label)


def default_selections(
    graphs_dir: str | Path,
    *,
    seed: int,
    fractions: Sequence[float],
    target: str = "auto",
    every: int = 1,
    datasets: Sequence[str] | None = None,
    split_by: str = "scene",
) -> list[Selection]:
    """One selection per dataset, made exactly as ``sgpred train`` makes its run's (same make_split).

    ``split_by="time"``: the blocks a run with a window of up to TIME_SPLIT_WINDOW frames gets."""
    from sgpred.scene.reader import (  # lazy: keeps torch out of this module's import
        open_graphs,
        select_dataset,
    )
    from sgpred.training.data import resolve_target  # lazy: keeps torch out of this module's import

    folder = open_graphs(graphs_dir)
    gap = time_gap(1, folder.label_horizon) if split_by == "time" else 0
    source = f"seed {seed}" if split_by == "scene" else f"{split_by} split"
    out = []
    for dataset in datasets or folder.datasets:
        part = select_dataset(folder, dataset)
        split = make_split(part.index, seed, list(fractions), by=split_by, gap=gap)
        out.append(Selection(dataset, split, resolve_target(target, [dataset]), every, source))
    return out


def selection_of_run(run_dir: str | Path, config: Mapping[str, Any] | None = None) -> Selection:
    """The selection a training run was made with (``like`` a run; eval's match of a run with baselines).

    ``config``: the run's config.json when already loaded.
    """
    config = load_run_config(run_dir) if config is None else config
    datasets = list(config.get("dataset_resolved") or [])
    if len(datasets) != 1:
        raise SchemaError(f"run covers datasets {datasets}; expected one", path=Path(run_dir) / "config.json")
    return Selection(
        datasets[0],
        load_run_split(run_dir),
        str(config["target_resolved"]),
        train_config_of(config, Path(run_dir) / "config.json").every,
        f"run {Path(run_dir).name}",
        (config.get("labels") or {}).get("primary"),  # train --horizon / --lateral: its label column
    )


def baseline_selection(run_dir: str | Path) -> Selection:
    """The selection a stored baseline was fit on."""
    config = load_run_config(run_dir, baseline=True)
    return Selection(
        str(config["dataset"]),
        load_run_split(run_dir),
        str(config["target"]),
        int(config["every"]),
        config["split_source"],
    )


def baseline_folder(runs_dir: str | Path, baseline: Baseline, dataset: str, suffix: str = "") -> Path:
    return Path(runs_dir) / f"{BASELINE_PREFIX}{baseline.key}-{dataset}{'-' + suffix if suffix else ''}"


@dataclass(frozen=True)
class BaselineOutcome:
    baseline: Baseline
    folder: Path
    skipped: bool
    constant: dict[str, float]
    counts: dict


def _baseline_stages(
    graphs_dir: Path, runs_dir: str | Path, selection: Selection, suffix: str
) -> tuple[list[Stage], dict[str, str]]:
    """One workspace stage per baseline folder of ``selection`` (in BASELINES' order), and their inputs
    (the graphs' fingerprint)."""
    from sgpred.workspace import fingerprint  # lazy: read when called (tests replace it)

    params = {
        "dataset": selection.dataset,
        "target": selection.target,
        "every": selection.every,
        "split": split_digest(selection.split),
        "split_source": selection.source,
    }
    inputs = {"graphs": fingerprint(graphs_dir)}
    stages = [
        Stage(
            baseline_folder(runs_dir, b, selection.dataset, suffix),
            "baselines",
            {"model": b.key, **params},
            inputs,
        )
        for b in BASELINES
    ]
    return stages, inputs


def _stored_outcomes(stages: Sequence[Stage]) -> list[BaselineOutcome]:
    """The outcomes of baseline folders that are up to date: their constants and manifest counts."""
    out = []
    for b, stage in zip(BASELINES, stages, strict=True):
        config = load_run_config(stage.out_dir, baseline=True)
        assert stage.manifest is not None  # up to date: its manifest was read
        out.append(BaselineOutcome(b, stage.out_dir, True, config["constant"], stage.manifest.counts))
    return out


def _test_metrics(preds: pd.DataFrame) -> dict[str, Any]:
    """A baseline's metrics.json body: its metrics per group on the test nodes."""
    acc = MetricAccumulator()
    acc.update(
        preds["pred"].to_numpy(),
        preds["label"].to_numpy(),
        preds["agent_type"].to_numpy(),
        preds["is_ego"].to_numpy(),
    )
    return {"split": "test", "groups": {k: m.as_dict() for k, m in acc.results().items()}}


def _fit_and_write(
    graphs_dir: Path,
    selection: Selection,
    stages: Sequence[Stage],
    runs: Sequence[StageRun],
    inputs: Mapping[str, str],
    seed: int,
) -> list[BaselineOutcome]:
    """Fit the constants on the selection's train and test nodes and write each baseline's folder
    (``runs``: the folders being written of ``stages``, one per baseline, in BASELINES' order)."""
    tables = NodeTables()  # the graphs folder opened once
    train = selection.nodes(graphs_dir, "train", columns=MEAN_COLUMNS, tables=tables)  # a mean needs no more
    test = selection.nodes(graphs_dir, "test", tables=tables)
    consts = constants(train, test)
    counts = {
        "train_nodes": len(train),
        "test_nodes": len(test),
        "test_graphs": int(test[["scene", "frame"]].drop_duplicates().shape[0]),
    }
    config = {
        "dataset": selection.dataset,
        "graphs": str(graphs_dir),
        "graphs_fingerprint": inputs["graphs"],
        "seed": seed,
        "target": selection.target,
        "every": selection.every,
        "split_source": selection.source,
        "split_digest": split_digest(selection.split),
    }
    out = []
    for b, stage, run in zip(BASELINES, stages, runs, strict=True):
        metrics = _test_metrics(apply_constant(test, consts[b.key]))
        folder = stage.out_dir  # its graphs recorded relative to it inside its workspace
        where = {"graphs": record_path(graphs_dir, folder, within=folder.parent.parent)}
        write_baseline(run.path, b, consts[b.key], {**config, **where}, selection.split)
        write_json(run.path / "metrics.json", metrics)
        run.counts.update(counts)
        run.info["constant"] = consts[b.key]
        out.append(BaselineOutcome(b, folder, False, consts[b.key], counts))
    return out


def run_baselines(
    graphs_dir: str | Path,
    runs_dir: str | Path,
    selection: Selection,
    *,
    seed: int,
    force: bool = False,
    suffix: str = "",
) -> list[BaselineOutcome]:
    """Fit the baselines of one dataset's ``selection``; write ``runs_dir/baseline-<key>-<dataset>[-suffix]/``.

    One stage per folder, run together (``Stage.run_together``): skipped when all of them are up to
    date with these graphs and this selection, else all fitted and written.
    """
    graphs_dir = Path(graphs_dir).resolve()
    stages, inputs = _baseline_stages(graphs_dir, runs_dir, selection, suffix)
    written: list[BaselineOutcome] = []
    results = Stage.run_together(
        stages, lambda runs: written.extend(_fit_and_write(graphs_dir, selection, stages, runs, inputs, seed)),
        force=force,
    )  # fmt: skip
    return _stored_outcomes(stages) if results[0].status == "skipped" else written


@dataclass(frozen=True)
class FitJob:
    """The baselines of one selection to fit: a unit of the executor (its folders are its output)."""

    graphs_dir: Path
    runs_dir: Path
    selection: Selection
    seed: int
    force: bool = False
    suffix: str = ""
    threads: int = 0  # torch threads in a worker process (0: as they are)
    driver: int = field(default_factory=os.getpid)

    @property
    def unit_name(self) -> str:
        return f"dataset {self.selection.dataset}"


def fit_unit(job: FitJob) -> list[BaselineOutcome]:
    """``run_baselines`` of one job; in a worker process with its share of the cores."""
    if os.getpid() != job.driver and job.threads:
        import torch

        torch.set_num_threads(job.threads)
    return run_baselines(
        job.graphs_dir, job.runs_dir, job.selection, seed=job.seed, force=job.force, suffix=job.suffix
    )


def unmatched_runs(runs_dir: Path) -> list[str]:
    """Warnings for model runs that no stored baseline set matches (eval fits baselines for those)."""
    if not runs_dir.is_dir():
        return []
    runs = [p for p in sorted(runs_dir.iterdir()) if (p / "config.json").exists()]
    stored = {baseline_selection(p).identity() for p in runs if is_baseline(p)}
    out = []
    for p in runs:
        if is_baseline(p) or is_forecast_run(p):
            continue
        try:
            identity = selection_of_run(p).identity()
        except SgpredError:
            continue
        if identity not in stored:
            out.append(
                f"run {p.name} has another split or target selection than the stored baselines; `sgpred eval` "
                f"fits baselines on its split in memory (store them with `sgpred baselines --like {p.name}`)"
            )
    return out
