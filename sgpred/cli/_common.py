"""What every stage command shares: global state, consoles, progress bars, summaries, stage skipping."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgpred.results import ProgressCallback, StageResult

console = Console()  # summaries and reports (stdout)
error_console = Console(stderr=True)  # progress, warnings, errors (stderr)

T = TypeVar("T")


@dataclass(frozen=True)
class AppState:
    workspace: Path
    seed: int
    workers: int
    quiet: bool
    verbose: bool

    @classmethod
    def create(
        cls, *, workspace: Path | None, seed: int, workers: int, quiet: bool, verbose: bool
    ) -> AppState:
        from sgpred.workspace import Workspace

        return cls(Workspace.resolve(workspace).root, seed, workers, quiet, verbose)

    @property
    def ws(self):  # -> sgpred.workspace.Workspace (imported lazily)
        from sgpred.workspace import Workspace

        return Workspace(self.workspace)


def state(ctx: typer.Context) -> AppState:
    """The global options; a default state when a command is invoked without the root callback."""
    obj = ctx.find_root().obj
    if isinstance(obj, AppState):
        return obj
    return AppState.create(workspace=None, seed=0, workers=1, quiet=False, verbose=False)


def make_progress(st: AppState) -> Progress:
    """A rich progress display on stderr; off with --quiet, SGPRED_NO_PROGRESS or when stderr is no terminal."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[status]}"),
        console=error_console,
        disable=st.quiet or bool(os.environ.get("SGPRED_NO_PROGRESS")) or not error_console.is_terminal,
        transient=False,
    )


@contextlib.contextmanager
def progress(st: AppState) -> Iterator[Progress]:
    """``make_progress`` as a context manager."""
    with make_progress(st) as bar:
        yield bar


def track(st: AppState, items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar."""
    with progress(st) as bar:
        task = bar.add_task(description, total=total, status="")
        for item in items:
            yield item
            bar.advance(task)


def summary(title: str, rows: Mapping[str, Any]) -> None:
    """A short two-column summary table on stdout."""
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("what", style="bold")
    table.add_column("value", justify="right")
    for key, value in rows.items():
        if isinstance(value, float):
            value = f"{value:,.4g}" if abs(value) < 1e4 else f"{value:,.0f}"
        elif isinstance(value, int):
            value = f"{value:,}"
        table.add_row(str(key), str(value))
    console.print(table)


def skipped(stage: str, out_dir: Path) -> None:
    console.print(f"{stage}: inputs and parameters unchanged, skipped ({out_dir}); use --force to rerun")


def warn(message: str) -> None:
    error_console.print(f"[yellow]warning:[/] {message}", highlight=False, soft_wrap=True)


@contextlib.contextmanager
def progress_callback(st: AppState) -> Iterator[ProgressCallback]:
    """A ``ProgressCallback`` for the API that draws one rich bar per task (off as ``make_progress``)."""
    with make_progress(st) as bar:
        tasks: dict[str, Any] = {}

        def report(task: str, done: int, total: int | None, status: str = "") -> None:
            if task not in tasks:
                tasks[task] = bar.add_task(task, total=total, completed=done, status=status)
            else:
                bar.update(tasks[task], completed=done, total=total, status=status)

        yield report


def show_result(result: StageResult, title: str, rows: Mapping[str, Any] | None = None) -> None:
    """A stage's warnings, then "skipped" or its summary table."""
    for message in result.warnings:
        warn(message)
    if result.skipped:
        skipped(title, result.output)
    elif rows is not None:
        summary(title, rows)
