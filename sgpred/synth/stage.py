"""The ``synth`` stage: pick a dataset's generator, check its options, write its output folder.

Each generator module (a registered dataset's ``DatasetSpec.synth``, sgpred.datasets) provides ``StageOptions`` (a frozen dataclass that
checks itself) and ``synth_stage(out_dir, options, force=, progress=)``, which holds that dataset's checks,
writing and counts; this module only resolves the output folder and the options by name.
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path
from typing import Any

from sgpred.datasets import get_spec, synth_names
from sgpred.errors import OptionError
from sgpred.options import check_bool, check_choice
from sgpred.results import ProgressCallback, StageResult
from sgpred.workspace import Workspace


def generator(dataset: str) -> Any:
    """The generator module of ``dataset`` (its ``DatasetSpec.synth``); an OptionError naming the datasets
    that have one."""
    module = get_spec(check_choice("dataset", dataset, synth_names())).synth
    assert module is not None  # synth_names lists only datasets with a generator
    return importlib.import_module(module)


def stage_options(dataset: str, seed: int, options: dict[str, Any]) -> Any:
    """The dataset's ``StageOptions`` from keyword options; an unknown key is an ``OptionError``."""
    module = generator(dataset)
    names = [f.name for f in dataclasses.fields(module.StageOptions) if f.name != "seed"]
    for key in options:
        if key not in names:
            raise OptionError(key, f"is not an option of synth {dataset} (options: {', '.join(names)})")
    return module.StageOptions(seed=seed, **options)


def run_synth(
    dataset: str,
    out: str | Path | None = None,
    *,
    workspace: str | Path | Workspace | None = None,
    seed: int = 0,
    force: bool = False,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> StageResult:
    """Generate ``dataset`` into ``out`` (default ``WORKSPACE/synth/<dataset>``); see ``sgpred.api.synth``."""
    opts = stage_options(dataset, seed, options)
    out_dir = Path(out) if out is not None else Workspace.of(workspace).synth / dataset
    return generator(dataset).synth_stage(out_dir, opts, force=check_bool("force", force), progress=progress)
