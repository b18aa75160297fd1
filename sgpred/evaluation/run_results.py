"""What every report of evaluated runs shares: the run (``RunResult``), its display name, the groups of
its prediction rows and its seed siblings.

Table 1 (``report``), the relation ablation (``ablation``) and the per-horizon reports (``targets``) all
read these; they live here, below the three, so that none of the reports imports another.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sgpred.evaluation.locations import locations_of
from sgpred.evaluation.metrics import ALL, EGO, LOCATION_PREFIX, OTHERS, SCENE_PREFIX, TYPE_PREFIX
from sgpred.evaluation.options import GROUP_BY
from sgpred.models import find_model
from sgpred.training.config import TrainConfig, train_config_of

PEEK_NOTE = (
    "Mean uses the test labels' mean (as the paper does): it peeks at the answers and is never the reference."
)


@dataclass
class RunResult:
    """One evaluated run: its predictions on the split and how long predicting took."""

    run: str  # folder name
    model: str  # display name
    kind: str  # "model" or "baseline"
    preds: pd.DataFrame
    seconds: float = 0.0
    baseline: str | None = None  # baseline key for kind == "baseline"
    constant: dict[str, float] = field(default_factory=dict)  # baseline constant per dataset
    refs: dict[str, dict[str, float]] = field(default_factory=dict)  # model: matching baselines' constants
    wall_seconds: float = 0.0  # including reading graphs and checkpoint
    set_label: str = ""  # baseline: which baseline set (folder suffix, or "fit for <run>"); model: its set
    cached: bool = False  # predictions (and their timing) came from eval's cache
    config: dict[str, Any] = field(default_factory=dict)  # model: its config.json (groups seed siblings)
    trained_on: str = ""  # eval on other data (sgpred.evaluation.other_data): the data that trained it
    tested_on: str = ""  # ... and the data it is scored on ("" on a run's own graphs)
    folder: Path | None = None  # model: its run folder (eval logs its test metrics there, --log tensorboard)

    @property
    def graphs(self) -> int:
        return int(self.preds[["dataset", "scene", "frame"]].drop_duplicates().shape[0])


def display_model_name(train: TrainConfig) -> str:
    """The paper's name for a model run's config: Single Step, Single Step (no edge data), RecurrentT.

    Options beyond the paper's (another layer, more message-passing steps) are appended in brackets.
    """
    model = train.model
    spec = find_model(model)
    name = model if spec is None else spec.display("?" if train.seq is None else train.seq)
    extra = []
    if train.edge_data is False:
        extra.append("no edge data")
    if train.conv and train.conv != "nnconv":
        extra.append(str(train.conv))
    if train.steps not in (None, 1):
        extra.append(f"{train.steps} steps")
    if spec is not None and spec.sequence and train.stride not in (None, 1):
        extra.append(f"stride {train.stride}")
    return f"{name} ({', '.join(extra)})" if extra else name


def group_by(by: bool | Sequence[str]) -> tuple[str, ...]:
    """``by`` as the GROUP_BY names it holds, in that order (True: type, the old ``by_type``)."""
    if isinstance(by, bool):
        return ("type",) if by else ()
    unknown = [b for b in by if b not in GROUP_BY]
    if unknown:
        raise ValueError(f"groups are {', '.join(GROUP_BY)}, not {unknown[0]!r}")
    return tuple(b for b in GROUP_BY if b in by)


def group_labels(part: pd.DataFrame, by: bool | Sequence[str]) -> list[np.ndarray]:
    """Each grouping that ``by`` asks for, as the (N,) group name of every prediction row of ``part``:
    with type, the agent type (``type:car``) and ego / others; location, the location
    (``location:DR_USA_Roundabout_FT``, sgpred.evaluation.locations); scene, the scene (``scene:<id>``).
    Labels rather than masks: a report by scene of 25,000 scenarios costs one pass, not one per scene."""
    names = group_by(by)
    out = []
    if "type" in names:
        out.append(np.char.add(TYPE_PREFIX, part["agent_type"].to_numpy().astype(str)))
        out.append(np.where(part["is_ego"].to_numpy().astype(bool), EGO, OTHERS))
    if "location" in names:
        out.append(np.char.add(LOCATION_PREFIX, locations_of(part).to_numpy().astype(str)))
    if "scene" in names:
        out.append(np.char.add(SCENE_PREFIX, part["scene"].to_numpy().astype(str)))
    return out


def group_indices(part: pd.DataFrame, by: bool | Sequence[str]) -> dict[str, np.ndarray | None]:
    """The report's groups of one dataset's prediction rows -> their row positions (None: every row):
    ``all``, then the groups of ``group_labels`` (each grouping's names sorted). In report order."""
    out: dict[str, np.ndarray | None] = {ALL: None}
    for labels in group_labels(part, by):
        out.update({str(k): v for k, v in pd.Series(np.arange(len(labels))).groupby(labels).indices.items()})
    return out


SEED_SUFFIX = re.compile(r"-seed\d+$")


@dataclass(frozen=True)
class Sibling:
    """A model run's place among the runs that differ from it only in their seed."""

    group: int  # the same number for the runs of one group
    label: str  # the group's name: the runs' name without -seed<k> ("a+b" when they share none)
    seed: int


def _sibling_key(r: RunResult) -> str | None:
    """What a model run learns apart from its seed, and on which graphs (None: no config to compare)."""
    if r.kind != "model" or not isinstance(r.config.get("train"), dict):
        return None
    train = train_config_of(r.config)
    if isinstance(train.seed, bool) or not isinstance(train.seed, int):
        return None
    body = train.learned("seed")
    graphs = r.config.get("graphs")
    fingerprint = graphs.get("fingerprint") if isinstance(graphs, dict) else None
    return json.dumps([r.model, body, fingerprint], sort_keys=True, default=str)


def seed_siblings(results: Sequence[RunResult]) -> dict[str, Sibling]:
    """Run name -> its ``Sibling`` entry, for the model runs that have seed siblings.

    A group is the runs with equal configs but for the seed, when their seeds are distinct; where a seed
    repeats (an older ``single`` beside ``single-seed0``..), the runs named ``<stem>-seed<k>`` of one stem
    form it, if those seeds are distinct."""
    by_key: dict[str, list[RunResult]] = {}
    for r in results:
        key = _sibling_key(r)
        if key is not None:
            by_key.setdefault(key, []).append(r)
    out: dict[str, Sibling] = {}
    for number, members in enumerate(by_key.values()):
        members = _distinct_seeds(members)
        if len(members) < 2:
            continue
        stems = list(dict.fromkeys(SEED_SUFFIX.sub("", m.run) for m in members))
        label = stems[0] if len(stems) == 1 else "+".join(m.run for m in members)
        out.update({m.run: Sibling(number, label, train_config_of(m.config).seed) for m in members})
    return out


def _distinct_seeds(members: list[RunResult]) -> list[RunResult]:
    def distinct(rs: list[RunResult]) -> bool:
        return len({train_config_of(r.config).seed for r in rs}) == len(rs)

    if distinct(members):
        return members
    named = [m for m in members if SEED_SUFFIX.search(m.run)]
    if len({SEED_SUFFIX.sub("", m.run) for m in named}) == 1 and distinct(named):
        return named
    return []
