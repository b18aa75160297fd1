"""What every stage returns and how it reports progress: the contract between the library and its callers.

A stage (``sgpred.api``) never writes to the terminal. It reports progress through an optional
``ProgressCallback`` and returns a ``StageResult``; the CLI turns those into progress bars, warnings and a
summary table, a notebook prints them or ignores them, a Ray task sends them back to its driver.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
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


class _Collector(logging.Handler):
    """Keeps the messages of the ``sgpred`` logger's warnings (not its live notices, such as waiting
    for a lock, which only a terminal shows)."""

    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if not getattr(record, "sgpred_live", False):
            self.messages.append(record.getMessage())


@contextlib.contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """The warnings the library logs (the ``sgpred`` logger: train's load warning, a flat store that
    cannot be written, ...) while the block runs, in order, for a ``StageResult``'s ``warnings``.

    Nothing is printed: the package gives its logger a NullHandler (sgpred/__init__.py), so Python's
    last-resort handler stays quiet; the CLI shows them through its own handler."""
    collector = _Collector()
    logger = logging.getLogger("sgpred")
    logger.addHandler(collector)
    try:
        yield collector.messages
    finally:
        logger.removeHandler(collector)


def with_warnings(result: StageResult, messages: Iterable[str]) -> StageResult:
    """``result`` with ``messages`` added to its warnings (each once, the result's own first)."""
    merged = tuple(dict.fromkeys([*result.warnings, *messages]))
    return result if merged == result.warnings else replace(result, warnings=merged)
