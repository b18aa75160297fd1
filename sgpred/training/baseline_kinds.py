"""The constant predictors a baseline run folder (``runs/baseline-<key>-<dataset>[-suffix]/``) holds: key,
display name, whether it peeks at the test labels.

Kept below both of its readers: ``sgpred.training.predict`` checks a baseline run's config against it,
``sgpred.evaluation.baselines`` fits the constants and writes the folders.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Baseline:
    key: str  # folder suffix and config "model"
    name: str  # display name in the report
    peeks: bool  # uses the test labels


BASELINES: tuple[Baseline, ...] = (
    Baseline("zero", "Zero", False),
    Baseline("mean", "Mean", True),
    Baseline("mean-train", "Mean (train)", False),
)
BY_KEY: dict[str, Baseline] = {b.key: b for b in BASELINES}
BASELINE_PREFIX = "baseline-"
