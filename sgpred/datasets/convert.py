"""The ``convert`` stage, shared by every dataset adapter: raw root -> a track folder with a manifest.

discover units -> refuse a foreign output folder -> skip when inputs and parameters are unchanged ->
convert the units (``sgpred.executor``, results in unit order) -> scenes.parquet, counts, info and
warnings in the manifest and the returned ``StageResult``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import sgpred.executor  # tests replace make_executor: looked up when called
from sgpred.datasets.base import ConvertPlan, DatasetAdapter, make_options
from sgpred.errors import OptionError
from sgpred.options import check_bool, check_int
from sgpred.results import ProgressCallback, StageResult, tracked
from sgpred.workspace import Stage, StageRun, Workspace, record_path, refuse_foreign_folder

STAGE = "convert"


def convert_units(
    adapter: DatasetAdapter[Any, Any, Any, Any],
    plan: ConvertPlan,
    options: Any,
    out: Path,
    workers: int,
    progress: ProgressCallback | None,
) -> list[Any]:
    """Every unit of ``plan`` converted into ``out`` (in parallel when ``workers`` > 1), in unit order."""
    jobs = adapter.jobs(plan, out, options)
    results = sgpred.executor.make_executor(workers).map(adapter.convert_unit, jobs)
    return list(tracked(results, progress, f"{STAGE} {adapter.name}", total=len(jobs)))


def scene_rows(adapter: DatasetAdapter[Any, Any, Any, Any], results: Sequence[Any]) -> list[dict[str, Any]]:
    return [row for result in results for row in adapter.scene_rows(result)]


def run_convert(
    adapter: DatasetAdapter[Any, Any, Any, Any],
    root: str | Path,
    *,
    workspace: str | Path | Workspace | None = None,
    options: Any = None,
    out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> StageResult:
    """Convert the raw files under ``root`` with ``adapter`` into ``out`` (default WORKSPACE/tracks).

    ``options``: the adapter's options dataclass, or a mapping of its fields (None: the defaults).
    Skipped (status "skipped", the warnings of the conversion that wrote it again, ``info``
    ``warnings_when_built`` their number) when the output's manifest has the same parameters and
    input fingerprints, unless ``force``. Refuses (UsageError) an output folder that is not a stage
    output, and one converted from another dataset unless ``force``.
    """
    from sgpred.tracks import write_scenes_table  # lazy: keeps pandas, pyarrow off sgpred --help

    start = time.perf_counter()
    if not isinstance(options, adapter.options_type):
        options = make_options(adapter, {} if options is None else dict(_mapping(options)))
    options = _with_cache(options, workspace)
    check_bool("force", force)
    check_int("workers", workers, minimum=1)
    root = Path(root)
    out_dir = Path(out) if out is not None else Workspace.of(workspace).tracks
    plan = adapter.discover(root, options)
    refuse_foreign_folder(out_dir, dataset=adapter.name, force=force)
    params = portable_params(adapter.params(root, options), out_dir)
    stage = Stage(out_dir, STAGE, params, inputs=adapter.input_fingerprints(plan), places=PATH_PARAMS)

    def write(run: StageRun) -> None:
        results = convert_units(adapter, plan, options, run.path, workers, progress)
        write_scenes_table(scene_rows(adapter, results), run.path, home=out_dir)
        summary = adapter.summarize(plan, options, results)
        run.counts.update(summary.counts)
        run.info.update(portable_info(summary.info, out_dir))
        run.info["sources"] = [record_path(p, out_dir) for p in plan.sources]
        run.warnings = [*plan.warnings, *summary.warnings]

    result = stage.run(write, force=force, start=start)
    assert stage.manifest is not None  # written or up to date
    # the counts and info as recorded, either way (an adapter's own types as JSON)
    return dataclasses.replace(
        result, counts=stage.manifest.counts, info={**stage.manifest.info, **result.info}
    )


PATH_PARAMS = ("root", "maps", "split", "cache")  # the adapters' parameters that name a file or folder


def portable_params(params: Mapping[str, Any], out_dir: Path) -> dict[str, Any]:
    """An adapter's parameters with each absolute path of PATH_PARAMS as the track folder records it
    (relative when inside its workspace, ``sgpred.workspace.record_path``): a workspace that holds its
    raw data (WORKSPACE/synth) and is moved or copied whole keeps its parameters, so convert skips. Raw
    data moved on its own reruns convert (its tables name the files), but these places are left out of
    its fingerprint (``Stage(places=...)``): the tracks are the same, so nothing after convert reruns."""
    out = dict(params)
    for key in PATH_PARAMS:
        value = out.get(key)
        if isinstance(value, str) and Path(value).is_absolute():
            out[key] = record_path(value, out_dir)
    return out


def portable_info(info: Mapping[str, Any], out_dir: Path) -> dict[str, Any]:
    """An adapter's manifest info with its file paths (``maps``: location -> map, ``split_file``) as the
    track folder records them (``sgpred.workspace.record_path``)."""
    out = dict(info)
    maps = out.get("maps")
    if isinstance(maps, Mapping):
        out["maps"] = {k: v if not isinstance(v, str) else record_path(v, out_dir) for k, v in maps.items()}
    if isinstance(out.get("split_file"), str):
        out["split_file"] = record_path(out["split_file"], out_dir)
    return out


def _with_cache(options: Any, workspace: str | Path | Workspace | None) -> Any:
    """An adapter option ``cache`` left unset becomes the workspace's ``cache/`` folder, where an adapter
    keeps what it must extract to read (the maps inside a zip archive of INTERACTION)."""
    if getattr(options, "cache", False) is None and not isinstance(options, type):
        return dataclasses.replace(options, cache=Workspace.of(workspace).root / "cache")
    return options


def _mapping(options: Any) -> Mapping[str, Any]:
    if not isinstance(options, Mapping):
        raise OptionError(
            "options", f"must be the adapter's options or a mapping, not {type(options).__name__}"
        )
    return options
