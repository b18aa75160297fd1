"""What every stage returns and how it reports progress: the contract between the library and its callers.

A stage (``sgpred.api``) never writes to the terminal. It reports progress through an optional
``ProgressCallback`` and returns a ``StageResult``; the CLI turns those into progress bars, warnings and a
summary table, a notebook prints them or ignores them, a Ray task sends them back to its driver.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, TypeVar

T = TypeVar("T")

Status = Literal["done", "skipped"]


class ProgressCallback(Protocol):
    """Called as work advances: ``task`` names a loop (e.g. "build-graphs", "batches"), ``done`` of
    ``total`` units are finished (``total`` None when unknown), ``status`` is a short free text."""

    def __call__(self, task: str, done: int, total: int | None, status: str = "") -> None: ...


def no_progress(task: str, done: int, total: int | None, status: str = "") -> None:
    """The default callback: report nothing."""


def tracked(
    items: Iterable[T], progress: ProgressCallback | None, task: str, total: int | None
) -> Iterator[T]:
    """Yield ``items``, reporting each one as done to ``progress`` (a start event at 0 first)."""
    report = progress or no_progress
    report(task, 0, total)
    for done, item in enumerate(items, start=1):
        yield item
        report(task, done, total)


@dataclass(frozen=True)
class StageResult:
    """The outcome of one stage run.

    ``status`` is "done" when the stage wrote its output and "skipped" when the output was up to date;
    ``output`` is the folder (or file) it wrote or found; ``counts`` the stage's figures (also in its
    manifest); ``warnings`` the problems worth a user's attention, one line each; ``info`` stage-specific
    extras a caller may show (e.g. the report text of eval).
    """

    stage: str
    status: Status
    output: Path
    counts: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    elapsed_s: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def skipped(self) -> bool:
        return self.status == "skipped"

    def __repr__(self) -> str:
        return (
            f"StageResult(stage={self.stage!r}, status={self.status!r}, output={str(self.output)!r}, "
            f"counts={len(self.counts)} keys, warnings={len(self.warnings)}, elapsed_s={self.elapsed_s:.3g})"
        )


def flatten(obj: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one level of ``a.b`` keys (counts in a summary, parameters in a runs diff)."""
    out: dict[str, Any] = {}
    for key, value in obj.items():
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
