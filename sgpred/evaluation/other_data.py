"""Scoring a run on another workspace's graphs (``sgpred eval --graphs OTHER/graphs``): which scenes, which
baselines, and the labels that say which data trained and which data tested a row.

A run is scored on *other data* when none of the scenes of its ``split.json`` is in the graphs eval is
given (scene ids name recordings: another place or dataset shares none). When all of them are there the
graphs are the run's own (or a rebuild of them) and eval scores the run's own split, as it always did; a
partial overlap is refused (some of OTHER's scenes trained the run).

On other data (``OtherData``):

- ``--split all`` (the default there): every scene of OTHER (of the run's dataset when OTHER holds it,
  else all of OTHER's).
- ``--split test``: OTHER's test split under the run's own split rule, ``make_split`` of OTHER's index
  with the run's seed, fractions and ``--split-by``: OTHER's official validation list when its graphs
  carry one (``convert --split``; the run's rule 1), else a seeded split by scene (or time blocks).
- The baselines (``transfer_constants``): Zero; Mean (train) the mean label of the run's own training
  split on the graphs it was trained on, applied to every dataset of OTHER; Mean the mean of the labels
  scored (it peeks, as the paper's).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from sgpred.errors import DataError, OptionError
from sgpred.evaluation.locations import location_from_scene_id
from sgpred.training.config import TrainConfig, train_config_of
from sgpred.training.splits import make_split, time_gap

OTHER_SPLITS = ("all", "test")  # what eval scores on other data
AUTO = "auto"  # eval's default split: test on the run's own graphs, all on other data


@dataclass(frozen=True)
class OtherData:
    """How one run is scored on another workspace's graphs."""

    graphs: Path
    split: str  # all | test (OTHER_SPLITS)
    scenes: tuple[str, ...]  # OTHER's scenes scored
    label: str  # "tested on" of the report

    @property
    def cache_split(self) -> str:
        """The split name of the run's cache entry: one entry per graphs scored, beside its own."""
        tag = hashlib.sha256(str(self.graphs.resolve()).encode()).hexdigest()[:10]
        return f"{self.split}-on-{tag}"


def scene_of(entry: str) -> str:
    """The scene of a split entry (a scene id or a block ``scene@first:last``)."""
    from sgpred.scene.reader import parse_part  # lazy: keeps torch out of this module's import

    return parse_part(entry)[0]


def foreign(split: Mapping[str, Sequence[str]], have: set[str], *, what: str, path: Path) -> bool:
    """Whether the scenes of ``split`` are all missing from ``have`` (other data) rather than all there
    (the run's own graphs); DataError for a partial overlap."""
    mine = {scene_of(s) for part in split.values() for s in part}
    shared = mine & have
    if not shared:
        return True
    if shared == mine:
        return False
    raise DataError(
        f"the graphs hold {len(shared)} of the {len(mine)} scenes of {what}'s split (e.g. "
        f"{sorted(shared)[0]!r}): neither its own graphs nor other data; score graphs that share "
        "none of its scenes, or its own",
        path=path,
    )


def _scored_folder(folder: Any, dataset: str | None) -> Any:
    """OTHER's graphs of the run's dataset when OTHER holds it, else all of them."""
    from sgpred.scene.reader import select_dataset  # lazy: keeps torch out of this module's import

    return select_dataset(folder, dataset) if dataset in folder.datasets else folder


def other_test_split(folder: Any, train: TrainConfig) -> list[str]:
    """OTHER's test split under the run's split rule (its seed, fractions, split-by and window)."""
    by = train.split_by
    window = (int(train.seq or 1) - 1) * train.stride + 1
    gap = time_gap(window, folder.label_horizon) if by == "time" else 0
    try:
        split = make_split(folder.index, train.seed, list(train.fractions), by=by, gap=gap)
    except DataError as exc:
        raise DataError(
            f"no test split of these graphs: {exc}; score all their scenes instead", path=folder.root
        ) from exc
    if not split["test"]:
        raise DataError(
            "the run's split rule gives these graphs no test split (its test fraction is 0); score all "
            "their scenes instead",
            path=folder.root,
        )
    return list(split["test"])


def plan_other(folder: Any, config: Mapping[str, Any], split: str) -> OtherData:
    """The scenes a run scores on OTHER's graphs ``folder`` for ``split`` (auto / all / test)."""
    split = "all" if split == AUTO else split
    if split not in OTHER_SPLITS:
        raise OptionError(
            "split", f"on other data is all (every scene) or test (its own test split), not {split!r}"
        )
    datasets = list(config.get("dataset_resolved") or [])
    scored = _scored_folder(folder, datasets[0] if len(datasets) == 1 else None)
    if split == "all":
        scenes = sorted(scored.index["scene"].astype(str).unique().tolist())
    else:
        scenes = other_test_split(scored, train_config_of(config))
    root = Path(folder.root)
    return OtherData(root, split, tuple(scenes), f"{short_path(root)} ({split}): {summarise(scenes)}")


def short_path(path: str | Path) -> str:
    """A graphs folder as a report names it: its last two parts (``<workspace>/graphs``)."""
    parts = Path(path).parts
    return str(Path(*parts[-2:])) if len(parts) >= 2 else str(path)


def summarise(scenes: Iterable[str], most: int = 4) -> str:
    """``n scenes`` and, per location (the scene id less its trailing number:
    ``sgpred.evaluation.locations.location_from_scene_id``), how many (e.g. ``46 scenes
    (DR_USA_Roundabout_FT ×46)``); ``most`` locations named, and all of them when only one more would be
    left out (a "+1 more" would take the room of its name)."""
    ids = [scene_of(str(s)) for s in scenes]
    places = Counter(location_from_scene_id(s) for s in ids)
    named = len(places) if len(places) <= most + 1 else most
    shown = [place if n == 1 else f"{place} ×{n}" for place, n in sorted(places.items())[:named]]
    more = f", +{len(places) - named} more" if len(places) > named else ""
    return f"{len(ids)} scene{'' if len(ids) == 1 else 's'} ({', '.join(shown)}{more})"


def trained_label(graphs: str | Path, train_scenes: Sequence[str]) -> str:
    """The report's "trained on" of a run: its graphs and its training split."""
    return f"{short_path(graphs)} (train): {summarise(train_scenes)}"


def transfer_constants(train: pd.DataFrame, test: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The baselines' constants for ``test`` nodes of other data: Zero 0; Mean (train) the mean label of
    the run's ``train`` nodes (its own data, one dataset), for every dataset tested; Mean the test
    labels' mean per dataset (peeks)."""
    if train.empty:
        raise DataError("the run's training split has no labelled target node; Mean (train) is undefined")
    mean_train = float(train["label"].mean())
    means = test.groupby("dataset")["label"].mean()
    return {
        "zero": {str(d): 0.0 for d in means.index},
        "mean": {str(d): float(m) for d, m in means.items()},
        "mean-train": {str(d): mean_train for d in means.index},
    }
