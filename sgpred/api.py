"""The Python API: one function per stage, named as the CLI stages, for notebooks, scripts and engines.

Each function takes a workspace (a path, a ``Workspace`` or None for ``$SGPRED_WORKSPACE`` /
``./sgpred-work``) and typed keyword options, runs the stage (or skips it when its inputs, parameters and
outputs are unchanged, unless ``force``), and returns a ``StageResult``. Progress goes to the optional
``progress`` callback (``sgpred.results.ProgressCallback``), never to the terminal; bad input raises a
``sgpred.errors.SgpredError`` subclass naming the file, row or key.

    from sgpred import api

    api.synth("interaction", "work/raw", recordings=4)
    api.convert("interaction", "work/raw", workspace="work")
    api.build_graphs(workspace="work")
    run = api.train(workspace="work", model="single", epochs=5)
    report = api.evaluate(workspace="work", report="markdown")
    print(report.info["text"])

The stage code lives in the stage libraries (``sgpred.datasets``, ``sgpred.dedup``, ``sgpred.scene``,
``sgpred.training``, ``sgpred.evaluation``, ``sgpred.render``, ``sgpred.synth``); this module only names
the entry points and imports each library when its stage is called, so importing it is cheap.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ParamSpec

from sgpred.datasets import get_adapter
from sgpred.datasets.convert import run_convert
from sgpred.dedup_options import DedupOptions
from sgpred.errors import OptionError, UsageError
from sgpred.evaluation.baseline_options import BaselinesOptions
from sgpred.evaluation.options import EvalOptions, PredictOptions
from sgpred.evaluation.stage import fit_baselines, run_eval
from sgpred.executor import engine_scope
from sgpred.forecast.case_options import CaseOptions
from sgpred.forecast.evaluation import ForecastEvalOptions, is_forecast_report, run_forecast_eval
from sgpred.options import config_from, keyword_signature
from sgpred.pipeline import TRAIN_REASONS, file_errors, find_pipeline_file, manifest_stage, read_pipeline
from sgpred.render_options import ExportOptions, RenderOptions
from sgpred.results import ProgressCallback, StageResult, collected_warnings, with_warnings
from sgpred.runs import diff_runs, find_run, list_runs
from sgpred.scene.graph_options import GraphOptions
from sgpred.synth.stage import run_synth
from sgpred.training.config import TrainConfig, build_config
from sgpred.training.sweep import plan_sweep, read_sweep
from sgpred.workspace import Workspace

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ProgressCallback",
    "StageResult",
    "TrainConfig",
    "Workspace",
    "baselines",
    "build_cases",
    "build_graphs",
    "convert",
    "dedup",
    "evaluate",
    "export",
    "predict",
    "render",
    "run_pipeline",
    "runs_diff",
    "runs_list",
    "synth",
    "train",
    "view",
    "write_predictions",
]

WorkspaceLike = str | Path | Workspace | None
P = ParamSpec("P")


def _stage(function: Callable[P, StageResult]) -> Callable[P, StageResult]:
    """A stage's entry point whose result also holds the warnings the library logged meanwhile (the
    ``sgpred`` logger: train's load warning, ...), so that nothing reaches the terminal by itself."""

    @functools.wraps(function)
    def call(*args: P.args, **kwargs: P.kwargs) -> StageResult:
        with collected_warnings() as logged:
            result = function(*args, **kwargs)
        return with_warnings(result, logged)

    return call


# --- convert ---


@_stage
def convert(
    dataset: str,
    root: str | Path,
    *,
    workspace: WorkspaceLike = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Convert a dataset's raw files under ``root`` into the common track table (WORKSPACE/tracks or ``out``).

    ``dataset`` is a name of ``sgpred.datasets.dataset_names()`` ("interaction", "pandaset", "argoverse2",
    and datasets registered with ``sgpred.datasets.register`` / ``SGPRED_DATASETS``); ``options``
    are the fields of its adapter's options dataclass: INTERACTION ``maps`` (folder of ``<location>.osm``),
    ``split`` (a validation list, or "auto"), ``no_split``; PandaSet ``max_range``, ``keep_static``,
    ``filter_order``, ``cutoff_hz``, ``ego_length``, ``ego_width``. ``counts`` holds the rows, tracks and
    scenes written and what was dropped; ``warnings`` the dropped rows, unknown types and missing maps.
    ``executor`` (here and in ``dedup``, ``build_graphs``): the engine of the per-unit work, "serial",
    "process" or "ray" (see ``sgpred.executor``); None: the session's default (the CLI's ``--executor``),
    else serial for ``workers`` 1 and the process pool otherwise. The outputs do not depend on it.
    """
    with engine_scope(executor):
        return run_convert(
            get_adapter(dataset),
            root,
            workspace=workspace,
            options=options,
            out=out,
            force=force,
            workers=workers,
            progress=progress,
        )


# --- dedup ---


@_stage
def dedup(
    *,
    workspace: WorkspaceLike = None,
    input: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Remove duplicate boxes from a track folder: per frame, boxes overlapping with IoU >= ``iou``
    conflict, and a maximum independent set of the conflict graph is kept (see ``sgpred.dedup``).

    Reads ``input`` (default WORKSPACE/tracks), writes ``out`` (default WORKSPACE/tracks-dedup) with the
    same track-table layout plus report.json and frame_stats.parquet. Components above
    ``exact_max_nodes`` boxes are solved greedily. ``counts``: the report's totals (objects_in,
    conflicts, components, removed, kept, id_switches, ...); ``info["sibling_pairs"]``: how often a
    pair of sibling boxes (PandaSet's two lidars) that conflict ends with one kept.
    """
    from sgpred.dedup import run_dedup  # lazy: keeps networkx, pandas, pyarrow, shapely off sgpred --help

    opts = config_from(DedupOptions, options)  # iou, exact_max_nodes (sgpred.dedup_options)
    with engine_scope(executor):
        return run_dedup(
            Workspace.of(workspace),
            opts,
            input=input,
            out=out,
            force=force,
            workers=workers,
            progress=progress,
        )


# --- build-graphs ---


@_stage
def build_graphs(
    *,
    workspace: WorkspaceLike = None,
    tracks: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Build the scene graphs: per frame, vehicles and bicycles matched to lanes, lon / lat / int
    relations within ``max_distance`` metres along the road, label a = dv over ``label_horizon`` seconds.

    ``options`` are the fields of ``sgpred.scene.graph_options.GraphOptions`` (their defaults and help
    there; None means "not given"); a bad keyword or value raises ``sgpred.errors.OptionError`` naming it.
    The label horizon is seconds here; each scene gets it in frames of its dataset's registered frame
    period (``sgpred.datasets.DatasetSpec.frame_period_s``: 10 frames at 10 Hz, 25 at 25 Hz), so a track
    folder of several datasets has each labelled over the same time. ``delta_frames`` (if given) is the
    horizon in frames instead, the same at every dataset.

    Reads ``tracks`` (default WORKSPACE/tracks-dedup when present, else WORKSPACE/tracks) and the maps
    its scenes name; writes ``out`` (default WORKSPACE/graphs): one shard per scene and index.parquet.
    ``node_features``: groups in order, a sequence or a comma string (type, speed, heading, velocity,
    size, lanes, ego, lane_position); ``lat_change_only``: lat only where a lane change is allowed;
    ``allow_missing_maps``: infer lanes from the tracks where a map is missing or broken (else an
    error); ``k_nearest``: keep per node and relation type only the k nearest relations (None: all;
    see sgpred.scene.density); ``horizons`` (seconds, "0.5,1,2,3") and ``lateral``: extra label
    columns, the speed change at each horizon and the 2-D acceleration in the participant's frame
    (sgpred.scene.targets; default none). ``counts``: scenes, graphs, nodes, edges (and per type), labelled,
    matching counts and ``by_location`` (with ``k_nearest``, ``edges_found`` before thinning);
    ``warnings``: inferred-lane notes and the counts of unmatched or odd rows.
    """
    from sgpred.scene.build import BuildParams  # lazy: keeps pandas, pyarrow off sgpred --help
    from sgpred.scene.stage import run_build_graphs  # lazy: keeps pandas, pyarrow off sgpred --help

    params = config_from(BuildParams, options)  # the options of GraphOptions, checked
    ws = Workspace.of(workspace)
    with engine_scope(executor):
        return run_build_graphs(
            ws, params, tracks=tracks, out=out, force=force, workers=workers, progress=progress
        )


build_graphs.__signature__ = keyword_signature(build_graphs, GraphOptions)  # type: ignore[attr-defined]


# --- cases ---


def build_cases(
    *,
    workspace: WorkspaceLike = None,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Cut the forecasting cases (sgpred.forecast.cases) from the graphs: 10 observed + 30 predicted
    frames (Argoverse 2: 50 + 60), targets fully observed vehicles (Argoverse 2: focal; ``targets``
    auto, vehicles, focal or scored), one every ``stride`` frames, then every ``every``-th case; the
    split is train's for ``seed`` and ``fractions`` (three numbers, or text such as "0.7,0.15,0.15").
    ``options`` are the fields of ``sgpred.forecast.case_options.CaseOptions`` (their defaults and help
    there; None means "not given"); a bad keyword or value raises ``sgpred.errors.OptionError`` naming it.
    Reads ``graphs`` (default WORKSPACE/graphs), writes
    ``out`` (default WORKSPACE/cases). ``counts``: cases, cases_train / _val / _test, scenes,
    scenes_without_cases, target_tracks, short_tracks, cases_without_lanes.
    """
    from sgpred.forecast.cases import CaseParams  # lazy: keeps pandas off sgpred --help
    from sgpred.forecast.stage import run_cases  # lazy: keeps pandas off sgpred --help

    params = config_from(CaseParams, options)  # the options of CaseOptions, checked
    with engine_scope(executor):
        return run_cases(
            Workspace.of(workspace),
            params,
            graphs=graphs,
            out=out,
            force=force,
            workers=workers,
            progress=progress,
        )


build_cases.__signature__ = keyword_signature(build_cases, CaseOptions)  # type: ignore[attr-defined]


# --- train ---


@_stage
def train(
    config: TrainConfig | None = None,
    *,
    workspace: WorkspaceLike = None,
    graphs: str | Path | None = None,
    runs: str | Path | None = None,
    config_file: str | Path | None = None,
    resume: bool = False,
    force: bool = False,
    progress: ProgressCallback | None = None,
    seeds: str | Sequence[int] | None = None,
    sweep: Mapping[str, Sequence[Any]] | None = None,
    workers: int | None = None,
    executor: str | None = None,
    nproc: int = 1,
    **options: Any,
) -> StageResult:
    """Train a model on the workspace's graphs (WORKSPACE/graphs, or ``graphs``) into the run folder
    ``runs/<name>`` (WORKSPACE/runs, or ``runs``); the paper's protocol by default.

    The configuration is ``config`` (a ``sgpred.training.config.TrainConfig``, default the paper's),
    then the options of ``config_file`` (JSON or TOML), then ``options`` (TrainConfig fields, e.g.
    ``model="recurrent", seq=15, epochs=50``; None means "not given"). Bad values raise
    ``sgpred.errors.OptionError`` naming the key (and the file, for a value read from one).

    A finished run with the same configuration and graphs is skipped (``status`` "skipped") unless
    ``force``; an interrupted one continues from its last.pt with ``resume``. ``output`` is the run
    folder; ``counts`` its summary (epochs_run, stop_reason, best_epoch, best_val_l1, train_samples,
    batch_size, train_time_s, train_graphs_per_s, device, ...); ``info["run"]`` is "trained", "resumed"
    or "skipped". Progress: a task ``train <name>`` per epoch and a task ``batches`` per batch.

    A sweep: ``seeds`` (e.g. ``[0, 1, 2]`` or "0,1,2"), ``sweep`` (values per option, e.g.
    ``{"lr": [1e-3, 3e-4], "seed": [0, 1]}``) or the ``[sweep]`` table of ``config_file`` train one run
    per combination, each its own folder (``<name>-seed<k>``, ``<name>-lr3e-4-seed0``; see
    ``sgpred.training.sweep``), ``workers`` side by side on ``executor`` (as ``build_graphs``'s; None:
    as many as keep the usable cores busy, one per core, in one queue), each with its share of the cores
    unless ``threads`` is given; ``info["schedule"]`` says how they ran. ``output`` is then the runs folder,
    ``info["run"]`` "sweep", ``info["runs"]`` each run's outcome (name, status, output, counts,
    threads, elapsed_s; error when it failed), ``counts`` runs, trained, resumed, skipped, failed. A
    failed run does not stop the others; ``sgpred.training.sweep.SweepError`` then names it.

    ``model="forecast"`` trains the trajectory forecaster (sgpred.models.forecast) on the cases of the
    run's training scenes (WORKSPACE/cases, cut through ``build_cases`` with its defaults when there are
    none); its validation metric, ``best_val_l1``, is minADE_6 in metres (docs/forecasting.md "Model").

    ``nproc`` > 1 trains one run with DDP on that many local processes, this one rank 0 (under torchrun
    the ranks are torchrun's and ``nproc`` stays 1): the batch size is the global batch; rank 0 alone
    writes and reports; ``counts["world_size"]`` and ``info["rank"]`` say so (docs/cluster.md).
    """
    from sgpred.training.distributed import on_ranks  # lazy: keeps torch off sgpred --help
    from sgpred.training.stage import train_stage  # lazy: keeps pandas, torch off sgpred --help

    if nproc != 1 and (seeds or sweep or (config_file is not None and read_sweep(config_file))):
        raise OptionError("nproc", "trains one run on several processes; it does not combine with a sweep")
    with engine_scope(executor):
        return on_ranks(
            nproc,
            train_stage,
            config,
            workspace=workspace,
            graphs=graphs,
            runs=runs,
            config_file=config_file,
            resume=resume,
            force=force,
            progress=progress,
            options=options,
            seeds=seeds,
            sweep=sweep,
            workers=workers,
        )


dedup.__signature__ = keyword_signature(dedup, DedupOptions)  # type: ignore[attr-defined]
train.__signature__ = keyword_signature(train, TrainConfig)  # type: ignore[attr-defined]  # the options spelled out

# --- baselines ---


@_stage
def baselines(
    *,
    workspace: WorkspaceLike = None,
    graphs: str | Path | None = None,
    runs: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Fit the constant baselines Zero, Mean (the test labels' mean, as the paper; it peeks) and
    Mean (train) on the split and target nodes ``train`` uses, and store each as a run folder.

    ``options`` are the fields of ``sgpred.evaluation.baseline_options.BaselinesOptions`` (their defaults and help
    there; None means "not given"); a bad keyword or value raises ``sgpred.errors.OptionError`` naming it.
    Per dataset of ``graphs`` (default WORKSPACE/graphs; ``datasets`` to pick some), writes
    ``runs`` (default WORKSPACE/runs) ``/baseline-<zero|mean|mean-train>-<dataset>/``. The split is the
    one ``train`` makes with the same ``seed`` and ``fractions`` (three numbers, or text such as
    "0.7,0.15,0.15"), ``target`` (all / ego / auto) and
    ``every`` as train's; or, with ``like`` (a run name or folder), that run's own split and selection
    (folders then end in ``-like-<run>``); ``split_by="time"``: train's ``--split-by time`` blocks
    (folders end in ``-time``). Skipped while up to date unless ``force``. ``counts``:
    datasets, folders, written; ``info["sets"]``: per dataset its selection, constants and node counts;
    ``warnings``: model runs that no stored baseline set matches. ``workers`` / ``executor``: the
    datasets (selections) fit side by side, as ``build_graphs``'s; the folders do not depend on them.
    """
    with engine_scope(executor):
        return fit_baselines(
            Workspace.of(workspace),
            config_from(BaselinesOptions, options),  # checked when made
            graphs=graphs,
            runs=runs,
            force=force,
            workers=workers,
            progress=progress,
        )


baselines.__signature__ = keyword_signature(baselines, BaselinesOptions)  # type: ignore[attr-defined]


# --- eval ---


@_stage
def evaluate(
    runs: Sequence[str | Path] = (),
    *,
    workspace: WorkspaceLike = None,
    runs_dir: str | Path | None = None,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
    cases: str | Path | None = None,
    submission: str | Path | None = None,
    submission_of: str | None = None,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Score model runs and baselines on one split, as the paper's Table 1 (the ``eval`` stage).

    ``options`` are the fields of ``sgpred.evaluation.options.EvalOptions`` (split, report, by,
    by_type, reference, device, cache, include_unfinished, per_seed, bootstrap, ci; None means "not
    given"); a bad key or value raises ``OptionError`` naming it.

    ``runs``: run names (in ``runs_dir``, default WORKSPACE/runs) or folders; default every run there.
    Each is scored on the graphs it was trained on (or ``graphs``) and compared with the baselines of
    the very same nodes (stored ones, else fit in memory, with a warning). ``graphs`` of another
    workspace (none of a run's scenes there): ``split`` auto / all scores all their scenes, test their
    own test split; Zero and Mean (train) are fit on the run's own training split
    (sgpred.evaluation.other_data); ``split`` auto is test otherwise. ``report``: table, markdown,
    csv or json, written to ``out`` or WORKSPACE/reports/table1.<ext> (a table only to ``out``);
    ``by``: type, location and / or scene: rows per agent type (and ego / others), per location
    (sgpred.evaluation.locations) or per scene, each with its L1 interval over its own scenes
    (``by_type``: the same as ``by="type"``); ``reference``: auto (the better of Zero and
    Mean (train)), zero or mean-train; ``cache``: reuse predictions in WORKSPACE/cache/eval; ``device``:
    auto (CUDA when available), cpu or cuda; ``include_unfinished``: score interrupted runs too (marked
    "unfinished"; else left out with a note); ``out="-"``: no file (``info["stdout"]``, print ``text``).
    ``info["text"]``: the report; ``info["rows"]``: its rows as dicts; ``info["table"]``: the plain
    table; ``counts``: models, baselines, graphs, prediction_s, cached, graphs_per_s (and _wall).
    Runs that differ only in their seed are one row, mean ± std over the seeds (``per_seed``: their
    per-seed rows follow it in table / markdown / csv; json holds both, ``per_seed_rows``).
    ``bootstrap``: each row's L1 ``ci`` interval from that many resamples of the test scenes (0: none).
    ``workers`` / ``executor``: model runs predicted side by side, each a unit (as ``build_graphs``'s)
    with cores / ``workers`` torch threads; the engine does not change the report or the cache.

    ``report`` forecast, forecast-markdown, forecast-csv or forecast-json: the forecasting report
    instead (sgpred.forecast.evaluation): the forecast baselines and forecast runs on the ``cases``
    folder's split (default WORKSPACE/cases, cut from ``graphs`` first when missing or stale);
    ``info["rows"]`` holds minADE_6, minFDE_6, MR_6, minADE_1, ... per row; ``submission``: also write
    the INTERPRET submission zip of ``submission_of`` (default: the lowest minFDE_6).
    """
    opts: EvalOptions = config_from(EvalOptions, options)
    names = [str(r) for r in runs]
    if is_forecast_report(opts.report):
        fc_options = ForecastEvalOptions(
            report=opts.report,
            split=opts.split,
            bootstrap=opts.bootstrap,
            ci=opts.ci,
            include_unfinished=opts.include_unfinished,
        )
        with engine_scope(executor):
            return run_forecast_eval(
                Workspace.of(workspace), fc_options, names, runs=runs_dir, graphs=graphs, cases=cases,
                out=out, submission=submission, submission_of=submission_of, workers=workers,
                progress=progress,
            )  # fmt: skip
    if submission is not None or submission_of is not None:
        raise UsageError("--submission is written by the forecasting report: add --report forecast")
    with engine_scope(executor):
        return run_eval(
            Workspace.of(workspace),
            opts,
            names,
            runs=runs_dir,
            graphs=graphs,
            out=out,
            workers=workers,
            progress=progress,
        )


# --- predict ---


def predict(
    run: str | Path,
    *,
    workspace: WorkspaceLike = None,
    runs: str | Path | None = None,
    graphs: str | Path | None = None,
    **options: Any,
) -> pd.DataFrame:
    """A trained run's predictions: a DataFrame with one row per predicted node (a labelled target
    node of ``split``: train, val, test or all) of the run's best checkpoint.

    ``options`` are the fields of ``sgpred.evaluation.options.PredictOptions``: ``split`` (default
    test), ``device`` (auto: CUDA when available, cpu or cuda), ``include_unfinished``; None means
    "not given"; a bad key or value raises ``OptionError`` naming it.

    Columns: dataset, scene, frame, track (the track id), type (the agent type's name), is_ego, pred,
    label (m/s²), then the run kind's own (``pred:<column>`` / ``label:<column>`` for ``train
    --horizon`` / ``--lateral`` runs; see ``sgpred.evaluation.predictions``). ``run``: a name in
    ``runs`` (default WORKSPACE/runs) or a run folder. ``graphs``: default the run's own; another
    workspace's (none of the run's scenes there) with ``split="all"`` predicts all their scenes.
    Refused (``SgpredError``): an unknown run, a baseline, a run without best.pt, an unfinished run
    (unless ``include_unfinished``), graphs of another layout or without the run's scenes. The frame's
    ``attrs`` hold run, split and warnings (as ``write_predictions``'s result)."""
    result = write_predictions(run, None, workspace=workspace, runs=runs, graphs=graphs, **options)
    table = result.info["table"]
    table.attrs.update(run=result.info["run"], split=result.info["split"], warnings=list(result.warnings))
    return table


@_stage
def write_predictions(
    run: str | Path,
    out: str | Path | None,
    *,
    workspace: WorkspaceLike = None,
    runs: str | Path | None = None,
    graphs: str | Path | None = None,
    **options: Any,
) -> StageResult:
    """``predict``'s table written to ``out`` (``sgpred predict``): Parquet or CSV by its suffix, "-"
    for no file and the CSV text in ``info["text"]``, None for no file. ``options``: as ``predict``'s
    (``sgpred.evaluation.options.PredictOptions``). Everything that can be refused
    (the file name and folder, the run, the graphs) is refused before the model runs, and the file is
    written whole or not at all. ``output``: the file (else the run folder); ``counts``: rows, scenes,
    graphs, tracks; ``info``: run, split, format, columns, table (the DataFrame); ``warnings``: an
    unfinished run included, graphs of another build than the run's."""
    from sgpred.evaluation.predictions import run_predict  # lazy: keeps pandas off sgpred --help

    opts = config_from(PredictOptions, options)
    return run_predict(Workspace.of(workspace), run, opts, runs=runs, graphs=graphs, out=out)


# the options spelled out for help(), IDEs and inspect
evaluate.__signature__ = keyword_signature(evaluate, EvalOptions)  # type: ignore[attr-defined]
predict.__signature__ = keyword_signature(predict, PredictOptions)  # type: ignore[attr-defined]
write_predictions.__signature__ = keyword_signature(write_predictions, PredictOptions)  # type: ignore[attr-defined]

# --- render ---


@_stage
def render(
    scene: str,
    frame: int | None = None,
    *,
    workspace: WorkspaceLike = None,
    frames: str | tuple[int, int] | None = None,
    graphs: str | Path | None = None,
    tracks: str | Path | None = None,
    map_file: str | Path | None = None,
    out: str | Path | None = None,
    progress: ProgressCallback | None = None,
    forecast: str | Path | None = None,
    **options: Any,
) -> StageResult:
    """Draw a scene graph over its lanes: participants as oriented boxes, edges e_ij as arrows from i
    (who hears) to j coloured by type and labelled with their distance.

    ``options`` are the fields of ``sgpred.render_options.RenderOptions`` (fps, edges, labels,
    around, radius, dpi; None means "not given"); a bad key or value raises ``OptionError`` naming it.

    One ``frame`` of ``scene`` as .png / .svg, or ``frames`` (``"A:B"`` or (A, B), inclusive) as a .gif
    (``fps`` frames per second) or a folder of PNGs, to ``out`` (default WORKSPACE/renders/). Lanes:
    ``map_file``, else the graphs' per-scene lanes, else the scene's Lanelet2 map (from ``tracks``,
    default the workspace's), else lanes inferred from the tracks. ``edges``: the relation types to
    draw ("lon,int" or a sequence; default all); ``labels=False``: no distance labels (by default a
    label is drawn where it overlaps nothing). ``around``: a track id, the view a square of ``radius``
    m (default 30) around it; ``dpi``: of a PNG (default 120). A pair related both ways by one type is
    drawn once; the focal track (Argoverse 2) and the nodes with a label are marked. ``forecast``: a
    forecast run (name in WORKSPACE/runs or folder): the frame's cases' predicted modes with their
    probabilities and the ground truth are drawn over the graph (one frame only). ``output``: the file
    or folder written; ``counts["frames"]``; ``info["lanes"]``: where the lanes came from.
    """
    from sgpred.render import render_scene  # lazy: keeps pandas, pyarrow, torch off sgpred --help

    opts = config_from(RenderOptions, options)
    return render_scene(
        Workspace.of(workspace),
        scene,
        frame,
        frames=frames,
        graphs=graphs,
        tracks=tracks,
        map_file=map_file,
        out=out,
        progress=progress,
        forecast=forecast,
        **vars(opts),  # fps, edges, labels, around, radius, dpi
    )


render.__signature__ = keyword_signature(render, RenderOptions)  # type: ignore[attr-defined]


# --- view ---


@_stage
def view(
    scenes: str | Sequence[str],
    *,
    workspace: WorkspaceLike = None,
    run: str | None = None,
    frames: str | tuple[int, int] | None = None,
    graphs: str | Path | None = None,
    tracks: str | Path | None = None,
    map_file: str | Path | None = None,
    out: str | Path | None = None,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """An interactive page per scene: one self-contained HTML file (data, script and style inline; no
    server, no network) with the map, the participants and relations of every frame, a time slider
    and play button, hover details (a node's features, label and ``run``'s prediction; an edge's type,
    distance and probability) and a toggle per relation type; its state (frame, hidden types, a
    highlighted track) lives in the URL hash, e.g. ``page.html#frame=120&hide=int&node=17``.

    ``scenes``: one scene id or several; ``out``: the .html of one scene, else a folder (default
    WORKSPACE/views/<scene>.html). ``run``: a run name under WORKSPACE/runs or a run folder;
    ``frames``: only frames A..B (``"A:B"`` or (A, B), inclusive); ``graphs``, ``tracks``,
    ``map_file`` as :func:`render`'s. ``counts``: scenes, frames; ``info["pages"]``: the files written.
    """
    from sgpred.viewer import view_scenes  # lazy: keeps pandas, pyarrow, torch off sgpred --help

    return view_scenes(
        Workspace.of(workspace),
        [scenes] if isinstance(scenes, str) else list(scenes),
        graphs=graphs,
        tracks=tracks,
        map_file=map_file,
        run=run,
        frames=frames,
        out=out,
        progress=progress,
    )


# --- synth ---


@_stage
def synth(
    dataset: str,
    out: str | Path | None = None,
    *,
    workspace: WorkspaceLike = None,
    seed: int = 0,
    force: bool = False,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Generate a small dataset in the real ``dataset`` format ("interaction" or "pandaset") into ``out``
    (default WORKSPACE/synth/<dataset>); the same ``seed`` and options give byte-identical files.

    interaction: ``duration`` (s, 60), ``vehicles`` (24), ``pedestrians`` (4), ``recordings`` (1):
    a Lanelet2 map plus ``vehicle_tracks_NNN.csv`` / ``pedestrian_tracks_NNN.csv``, written as a stage
    output (skipped when up to date unless ``force``); ``counts``: vehicles, pedestrians, vehicle_rows,
    pedestrian_rows, lanelets; ``info``: map, recordings, seed, lanelets.
    pandaset: ``frames`` (80), ``objects`` (None: ~32), ``density`` (1.0), ``sequences`` (1),
    ``gzip`` (True): sequences 001/, 002/, ... in PandaSet's layout; a folder that is not empty is
    replaced only with ``force``; ``counts``: sequences, frames, cuboids, duplicates.
    """
    return run_synth(dataset, out, workspace=workspace, seed=seed, force=force, progress=progress, **options)


# --- export ---


@_stage
def export(
    scene: str,
    frame: int | None = None,
    *,
    workspace: WorkspaceLike = None,
    frames: str | tuple[int, int] | None = None,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
    **options: Any,
) -> StageResult:
    """Write a scene graph for other tools: graph ``frame`` of ``scene`` (or ``frames`` "A:B", inclusive,
    as one disjoint union) as a networkx MultiDiGraph with one typed edge per relation, in GraphML or
    node-link JSON (``format``, default from ``out``'s suffix, else graphml).

    ``options`` are the fields of ``sgpred.render_options.ExportOptions`` (``format``; None means
    "not given"); a bad key or value raises ``OptionError`` naming it.
    ``out``: the file (default WORKSPACE/exports/<scene>_<frame>.graphml), or "-" for no file and the
    text in ``info["text"]``. ``counts``: graphs, nodes, edges, edges_lon / _lat / _int. For the graph
    itself, ``sgpred.export.graph_to_networkx(shard, g)``; the attributes are listed in ``sgpred.export``.
    """
    from sgpred.export import export_scene  # lazy: keeps pandas, pyarrow off sgpred --help

    opts = config_from(ExportOptions, options)
    return export_scene(
        Workspace.of(workspace), scene, frame, frames=frames, graphs=graphs, format=opts.format, out=out
    )


export.__signature__ = keyword_signature(export, ExportOptions)  # type: ignore[attr-defined]


# --- run (the pipeline file) ---


def run_pipeline(
    file: str | Path | None = None,
    *,
    workspace: WorkspaceLike = None,
    workers: int = 1,
    executor: str | None = None,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Bring every stage of a pipeline file (``file``, default WORKSPACE/sgpred.toml; docs/pipeline.md)
    up to date, in order: synth, convert, dedup, build-graphs, baselines, each ``[[train]]`` run (and
    its sweep), eval; each through its function here.

    What reruns is each stage's own decision (its manifest: parameters, input fingerprints, files), so
    a stage whose parameters changed reruns and every stage after it sees a changed input and reruns
    too; a run whose folder holds another configuration or other graphs is retrained (``train`` alone
    refuses that without ``force``), an interrupted one resumed. Eval always rewrites its report.
    ``info["steps"]``: per stage (and run) its name, status ("done" / "skipped"), the reason and the
    output; ``counts``: stages, ran, skipped; ``warnings``: the stages' own. A bad key or value in the
    file is an ``OptionError`` naming the file and the key (``[build-graphs].max_distance``).
    """
    import time

    start = time.perf_counter()
    ws = Workspace.of(workspace)
    path = find_pipeline_file(file, ws.root)
    functions: dict[str, Callable[..., Any]] = {
        "synth": synth,
        "convert": convert,
        "dedup": dedup,
        "build-graphs": build_graphs,
        "baselines": baselines,
        "train": train,
        "eval": evaluate,
    }
    pipe = read_pipeline(path, functions)
    ws = Workspace(pipe.workspace) if pipe.workspace is not None else ws
    engine = {"workers": workers, "executor": executor, "progress": progress}
    steps: list[dict[str, Any]] = []
    warnings: list[str] = []
    for result, reason in _pipeline_steps(pipe, ws, engine):
        steps.append(
            {"stage": result.stage, "status": result.status, "reason": reason, "output": result.output}
        )
        warnings += [w for w in result.warnings if w not in warnings]
    ran = sum(s["status"] != "skipped" for s in steps)
    return StageResult(
        stage="run",
        status="done" if ran else "skipped",
        output=ws.root,
        counts={"stages": len(steps), "ran": ran, "skipped": len(steps) - ran},
        warnings=tuple(warnings),
        elapsed_s=time.perf_counter() - start,
        info={"file": str(path), "steps": steps},
    )


def _pipeline_steps(pipe: Any, ws: Workspace, engine: dict[str, Any]) -> Any:
    """Each stage of ``pipe`` run in order: (its result, why it ran or skipped)."""

    def stage(name: str, folder: Path, call: Any) -> tuple[StageResult, str]:
        with file_errors(pipe.path, name):
            return manifest_stage(folder, call)

    dataset = pipe.options("synth").get("dataset")
    if pipe.has("synth"):
        opts = pipe.options("synth")
        name = str(opts.pop("dataset", None))
        yield stage("synth", ws.synth / name, lambda: synth(name, workspace=ws, **opts))
    opts = pipe.options("convert")
    dataset = opts.pop("dataset", dataset)
    root = opts.pop("root", None if dataset is None else ws.synth / dataset)
    if dataset is None or root is None:
        raise OptionError("convert", "needs dataset and root (or a [synth] table)", path=pipe.path)
    yield stage("convert", ws.tracks, lambda: convert(dataset, root, workspace=ws, **engine, **opts))
    if pipe.has("dedup"):
        opts = pipe.options("dedup")
        yield stage("dedup", ws.tracks_dedup, lambda: dedup(workspace=ws, **engine, **opts))
    tracks = ws.tracks_dedup if pipe.has("dedup") else ws.tracks
    opts = pipe.options("build-graphs")
    yield stage(
        "build-graphs", ws.graphs, lambda: build_graphs(workspace=ws, tracks=tracks, **engine, **opts)
    )
    if pipe.has("baselines"):
        opts = pipe.options("baselines")
        had = any(ws.runs.glob("baseline-*/manifest.json"))
        with file_errors(pipe.path, "baselines"):
            result = baselines(workspace=ws, **engine, **opts)
        why = "fit (changed graphs or selection)" if had else "no output yet"
        yield result, "up to date with these graphs and this split" if result.skipped else why
    for run in pipe.train:
        yield from _train_steps(pipe.path, run, ws, engine["progress"])
    if pipe.has("eval"):
        opts = pipe.options("eval")
        with file_errors(pipe.path, "eval"):
            result = evaluate(workspace=ws, workers=engine["workers"], progress=engine["progress"], **opts)
        yield result, "a report is always rewritten (predictions are cached)"


def _train_steps(path: Path, run: Any, ws: Workspace, progress: ProgressCallback | None) -> Any:
    """The runs of one ``[[train]]`` table (one per sweep combination), each trained, resumed,
    retrained or skipped as its run folder says (``sgpred.training.stage.run_state``)."""
    from dataclasses import replace

    from sgpred.training.stage import run_state  # lazy: keeps pandas, torch off sgpred --help

    with file_errors(path, "train"):
        if run.sweep:
            configs = plan_sweep(
                run.sweep, base=None, config_file=None, options=run.options, graphs=ws.graphs
            )
        else:
            cfg = build_config(None, graphs=ws.graphs, **run.options)
            configs = [replace(cfg, name=cfg.name or cfg.default_name())]
    for cfg in configs:
        with file_errors(path, "train"):
            state = run_state(cfg, ws.graphs, ws.runs)
            result = train(
                cfg, workspace=ws, force=state == "stale", resume=state == "resume", progress=progress
            )
        reason = TRAIN_REASONS["skipped" if result.skipped else state]
        yield replace(result, stage=f"train {cfg.name}"), reason


# --- runs ---


def runs_list(*, workspace: WorkspaceLike = None, runs_dir: str | Path | None = None) -> StageResult:
    """The run folders of WORKSPACE/runs (or ``runs_dir``): ``info["runs"]``, one dict per run with its
    name, kind (model / baseline), model, status (finished / unfinished / diverged / fitted), epochs
    and best_val_l1; ``counts``: runs and per status."""
    from collections import Counter

    folder = Path(runs_dir) if runs_dir is not None else Workspace.of(workspace).runs
    rows = [r.to_dict() for r in list_runs(folder)]
    counts = {"runs": len(rows), **Counter(r["status"] for r in rows)}
    return StageResult("runs list", "done", folder, counts=counts, info={"runs": rows})


def runs_diff(
    a: str | Path,
    b: str | Path,
    *,
    workspace: WorkspaceLike = None,
    runs_dir: str | Path | None = None,
    everything: bool = False,
) -> StageResult:
    """Runs ``a`` and ``b`` (names in WORKSPACE/runs or ``runs_dir``, or folders) side by side: their
    parameters (config.json) and metrics (metrics.json), flattened to ``a.b`` keys; only what differs
    unless ``everything``. ``info["rows"]``: section (params / metrics), key, a, b, differs;
    ``counts``: rows, differing."""
    folder = Path(runs_dir) if runs_dir is not None else Workspace.of(workspace).runs
    left, right = find_run(a, folder), find_run(b, folder)
    rows = [r.to_dict() for r in diff_runs(left, right, everything=everything)]
    counts = {"rows": len(rows), "differing": sum(r["differs"] for r in rows)}
    info = {"a": left.name, "b": right.name, "rows": rows}
    return StageResult("runs diff", "done", folder, counts=counts, info=info)
