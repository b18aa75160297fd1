"""The cases stage: a graphs folder (and its scenes' lanes) -> WORKSPACE/cases, skipped when up to date.

Per scene (through ``sgpred.executor``, in the graphs index's scene order, so the output does not depend on
the number of workers): read its GraphShard, get its lanes (the graphs folder's ``lanes/<scene>.npz`` for
scenes built on inferred lanes, else the map that scenes.parquet names, through the workspace lanes cache),
cut the cases (:mod:`sgpred.forecast.cases`) and write ``shards/<scene>.pt``. The split of every scene is
the one ``sgpred train`` makes with the same seed and fractions (:func:`sgpred.training.splits.make_split`:
an official validation list becomes the test split); graphs of too few scenes to split put every case in
the test split, said in a warning. Scenes without a case and targets too short for one are counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

import sgpred.executor  # tests replace make_executor: looked up when called
from sgpred.errors import DataError, SgpredError
from sgpred.forecast.cases import CaseParams, index_rows, scene_cases
from sgpred.lanes.graph import LaneGraph
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.training.splits import make_split
from sgpred.workspace import Manifest, Stage, StageRun, Workspace, recorded_path, refuse_foreign_folder

STAGE = "cases"
SUM_KEYS = ("cases", "target_tracks", "short_tracks", "cases_without_lanes")


@dataclass(frozen=True)
class CaseJob:
    """One scene's unit of work (picklable)."""

    graphs: str
    scene: str
    location: str
    map_path: str | None
    lanes_cache: str | None
    split: str
    shard: str  # output file
    params: CaseParams


@dataclass
class CaseResult:
    scene: str
    index: pd.DataFrame | None = None
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    error: tuple[str, str | None] | None = None  # (message, path) of a DataError


def job_lanes(job: CaseJob):
    """The lanes the scene's graphs were built on (see the module docstring), or None."""
    inferred = Path(job.graphs) / "lanes" / f"{job.scene}.npz"
    if inferred.exists():
        return LaneGraph.load(inferred)
    if job.map_path and Path(job.map_path).is_file():
        from sgpred.scene.build import _map_lanes  # lazy: keeps pyarrow out of this module's import

        return _map_lanes(Path(job.map_path), None if job.lanes_cache is None else Path(job.lanes_cache))
    return None


def cut_scene(job: CaseJob) -> CaseResult:
    """Executor unit: the cases of one scene, written to ``job.shard``; data errors come back in
    ``error`` (an exception from a worker would lose its file)."""
    from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

    result = CaseResult(job.scene)
    try:
        shard = open_graphs(job.graphs).shard(job.scene)
        lanes = job_lanes(job)
        cases, counts, notes = scene_cases(shard, lanes, job.params)
        if lanes is None and cases is not None:
            notes.append(f"scene {job.scene} has no lanes: its cases have no lane hypotheses")
        result.counts, result.notes = counts, notes
        if cases is not None:
            cases.save(job.shard)
            result.index = index_rows(cases, job.location, job.split)
    except SgpredError as exc:
        result.error = (exc.message, exc.path)
    return result


def scene_splits(index: pd.DataFrame, params: CaseParams) -> tuple[dict[str, str], str | None]:
    """scene -> split (train's rules), and a warning when the scenes are too few to split."""
    scenes = index["scene"].drop_duplicates().astype(str).tolist()
    try:
        split = make_split(index, params.seed, params.fractions)
    except DataError as exc:
        return {s: "test" for s in scenes}, f"{exc.message}: every case is in the test split"
    return {s: name for name, members in split.items() for s in members}, None


def scene_table(graphs_dir: Path, ws: Workspace) -> pd.DataFrame:
    """scenes.parquet of the tracks the graphs were built from (the manifest's input), for locations and
    maps; an empty table when it is gone."""
    from sgpred.tracks import read_scenes  # lazy: keeps pyarrow out of this module's import

    manifest = Manifest.load(graphs_dir)
    source = (manifest.info or {}).get("input") if manifest is not None else None  # relative to graphs
    tracks = recorded_path(source, graphs_dir) if isinstance(source, str) else ws.latest_tracks()
    if not (tracks / "scenes.parquet").exists():
        return pd.DataFrame(columns=["scene", "location", "map_path"])
    return read_scenes(tracks)


def case_jobs(
    ws: Workspace, graphs_dir: Path, out_dir: Path, params: CaseParams
) -> tuple[list[CaseJob], Any]:
    """One job per scene of the graphs (index order), and the split warning (or None)."""
    from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

    folder = open_graphs(graphs_dir)
    splits, warning = scene_splits(folder.index, params)
    table = scene_table(graphs_dir, ws).drop_duplicates("scene").set_index("scene")
    jobs = []
    for scene in folder.index["scene"].drop_duplicates().astype(str):
        row = table.loc[scene] if scene in table.index else None
        location = str(row["location"]) if row is not None and isinstance(row["location"], str) else ""
        map_path = row["map_path"] if row is not None and isinstance(row.get("map_path"), str) else None
        jobs.append(
            CaseJob(
                graphs=str(graphs_dir),
                scene=scene,
                location=location,
                map_path=map_path or None,
                lanes_cache=str(ws.lanes_cache),
                split=splits[scene],
                shard=str(out_dir / "shards" / f"{scene}.pt"),
                params=params,
            )
        )
    return jobs, warning


def write_index(results: list[CaseResult], out_dir: Path) -> pd.DataFrame:
    """index.parquet: the scenes' rows in scene order, case ids 0.. in that order."""
    frames = [r.index for r in results if r.index is not None]
    index = pd.concat(frames, ignore_index=True)
    index["case_id"] = range(len(index))
    index.to_parquet(out_dir / "index.parquet", index=False)
    return index


def totals(results: list[CaseResult], index: pd.DataFrame) -> dict[str, Any]:
    """Summed counts, scenes with and without cases, and cases per split."""
    out: dict[str, Any] = {k: int(sum(r.counts.get(k, 0) for r in results)) for k in SUM_KEYS}
    out["scenes"] = len(results)
    out["scenes_without_cases"] = sum(r.index is None for r in results)
    for split in ("train", "val", "test"):
        out[f"cases_{split}"] = int((index["split"] == split).sum())
    return out


def case_warnings(
    results: list[CaseResult], tot: dict[str, Any], split_warning: str | None
) -> tuple[str, ...]:
    notes = [n for r in results for n in r.notes]
    if tot["scenes_without_cases"]:
        names = [r.scene for r in results if r.index is None]
        shown = ", ".join(names[:3]) + (" ..." if len(names) > 3 else "")
        notes.append(f"{tot['scenes_without_cases']} scene(s) without a case ({shown})")
    if tot["short_tracks"]:
        notes.append(
            f"{tot['short_tracks']:,} target track(s) too short for a case (observed + predicted frames)"
        )
    if split_warning:
        notes.append(split_warning)
    return tuple(notes)


def run_cases(
    ws: Workspace,
    params: CaseParams,
    *,
    graphs: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Cut the cases (or skip when up to date, unless ``force``). ``counts``: cases (per split), scenes,
    scenes_without_cases, target_tracks, short_tracks, cases_without_lanes. No case at all is a DataError."""
    from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

    graphs_dir = Path(graphs) if graphs is not None else ws.graphs
    out_dir = Path(out) if out is not None else ws.root / "cases"
    folder = open_graphs(graphs_dir)  # refuses a folder of another stage in one line
    refuse_foreign_folder(out_dir)
    stage = Stage(out_dir, STAGE, params.to_dict(), inputs={"graphs": folder.fingerprint})

    def write(run: StageRun) -> None:
        (run.path / "shards").mkdir()
        jobs, split_warning = case_jobs(ws, graphs_dir, run.path, params)
        results = []
        for res in tracked(
            sgpred.executor.make_executor(workers).map(cut_scene, jobs), progress, STAGE, len(jobs)
        ):
            if res.error is not None:
                raise DataError(res.error[0], path=res.error[1])
            results.append(res)
        if not any(r.index is not None for r in results):
            raise DataError(f"no forecasting case in these graphs: no target ({params.targets}) is observed "
                            "for the whole window (observed + predicted frames)", path=graphs_dir)  # fmt: skip
        index = write_index(results, run.path)
        tot = totals(results, index)
        run.counts.update(tot)
        run.info["graphs"] = str(Path(graphs_dir).resolve())
        run.result_warnings = list(case_warnings(results, tot, split_warning))  # not recorded (as before)

    return stage.run(write, force=force, info={"graphs": str(graphs_dir)})


def ensure_cases(
    ws: Workspace,
    *,
    graphs: str | Path | None = None,
    cases: str | Path | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """The cases that train and eval read, cut through the stage when needed: with the folder's own
    parameters when it has some (so a ``sgpred cases --stride 5`` folder is kept, and rebuilt with
    them when the graphs changed), else with the defaults. Skipped when up to date."""
    out_dir = Path(cases) if cases is not None else ws.root / "cases"
    try:
        manifest = Manifest.load(out_dir)
    except DataError:
        manifest = None
    params = CaseParams()
    if manifest is not None and manifest.stage == STAGE:
        known = {k: v for k, v in manifest.params.items() if k in CaseParams.__dataclass_fields__}
        params = CaseParams(**{**known, "fractions": tuple(known.get("fractions", params.fractions))})
    return run_cases(ws, params, graphs=graphs, out=out_dir, workers=workers, progress=progress)
