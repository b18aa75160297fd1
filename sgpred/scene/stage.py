"""The build-graphs stage: a track folder (and its maps) -> a graphs folder, skipped when up to date.

Input: WORKSPACE/tracks-dedup when it has a manifest, else WORKSPACE/tracks (or ``tracks``). Output:
WORKSPACE/graphs (or ``out``) with ``shards/<scene>.pt``, ``index.parquet``, ``lanes/`` for scenes on
inferred lanes, and ``manifest.json``. The stage is skipped when its parameters, the track folder and
the maps it reads are unchanged. Scenes run through ``sgpred.executor`` (in scenes.parquet order, so the
output does not depend on the number of workers); see :mod:`sgpred.scene.build` for one scene.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import sgpred.executor  # tests replace make_executor: looked up when called
from sgpred.errors import DataError, OptionError
from sgpred.io import check_writable
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.scene.build import (
    BuildParams,
    SceneResult,
    build_scene,
    manifest_info,
    map_fingerprints,
    resolve_label_horizon,
    scene_jobs,
    totals,
    write_index,
)
from sgpred.workspace import Stage, StageRun, Workspace, fingerprint, record_path, track_stage_folders

STAGE = "build-graphs"

PROBLEMS: dict[str, str] = {
    "unmatched": "vehicle rows matched to no lane",
    "outside_map": "vehicle rows outside the map",
    "nan_heading": "vehicle rows with a NaN heading (not matched)",
    "single_participant_frames": "frames with one participant (graphs without edges)",
    "maps_missing": "scenes whose map was missing or broken (lanes inferred)",
}
"""Totals worth a warning when not zero, and how the warning names them."""


def graph_folders(ws: Workspace, tracks: str | Path | None, out: str | Path | None) -> tuple[Path, Path]:
    """(input, output) folders: the given ones or the workspace defaults, checked."""
    in_dir = Path(tracks) if tracks is not None else ws.latest_tracks()
    out_dir = Path(out) if out is not None else ws.graphs
    return track_stage_folders(
        in_dir, out_dir, needs=in_dir / "scenes.parquet", flag="--tracks", what="tracks"
    )


def build_all_scenes(
    in_dir: Path,
    out_dir: Path,
    lanes_cache: Path,
    params: BuildParams,
    workers: int,
    progress: ProgressCallback | None,
) -> list[SceneResult]:
    """Build every scene's shard into ``out_dir/shards``; the first scene's data error is raised."""
    shards = out_dir / "shards"
    shards.mkdir()
    jobs = scene_jobs(in_dir, shards, lanes_cache, params)
    results = []
    for res in tracked(
        sgpred.executor.make_executor(workers).map(build_scene, jobs), progress, STAGE, len(jobs)
    ):
        if res.error is not None:
            message, path, key = res.error
            if res.option_error and key is not None:  # e.g. a horizon of no whole frames (--horizons)
                raise OptionError(key, message)
            raise DataError(message, path=path, key=key)
        results.append(res)
    return results


def build_warnings(results: list[SceneResult], tot: dict[str, Any]) -> tuple[str, ...]:
    """The scenes' notes (e.g. a map replaced by inferred lanes), then one line per non-zero problem."""
    notes = [note for res in results for note in res.notes]
    problems = [f"{tot[key]:,} {text}" for key, text in PROBLEMS.items() if tot[key]]
    return (*notes, *problems)


def run_build_graphs(
    ws: Workspace,
    params: BuildParams,
    *,
    tracks: str | Path | None = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Build the graphs folder (or skip it when up to date, unless ``force``).

    ``counts`` holds the totals of :func:`sgpred.scene.build.totals` (also the manifest's counts; on a
    skip, the manifest's); ``warnings`` the scenes' notes and the problem counts (``PROBLEMS``).
    """
    in_dir, out_dir = graph_folders(ws, tracks, out)
    params = resolve_label_horizon(params, in_dir)  # seconds -> frames of each dataset
    if not ws.lanes_cache.is_dir():  # the lanes cache is written too (e.g. a workspace that is a file)
        check_writable(ws.lanes_cache, folder=True)
    probe = scene_jobs(in_dir, out_dir / "shards", ws.lanes_cache, params)
    inputs = {"tracks": fingerprint(in_dir), "maps": map_fingerprints(probe)}
    stage = Stage(out_dir, STAGE, params.to_dict(), inputs=inputs)

    def write(run: StageRun) -> None:
        results = build_all_scenes(in_dir, run.path, ws.lanes_cache, params, workers, progress)
        write_index(results, run.path)
        tot = totals(results)
        run.warnings = list(build_warnings(results, tot))
        run.counts.update(tot)
        run.info.update(manifest_info(params, results))
        run.info["input"] = record_path(in_dir, out_dir)
        if params.k_nearest is not None:  # shown in the summary; absent for the default (all relations)
            run.result_info.update(k_nearest=params.k_nearest, max_distance=params.max_distance)

    return stage.run(write, force=force, info={"input": str(in_dir.resolve())})
