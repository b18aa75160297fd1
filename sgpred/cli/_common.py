"""What every stage command shares: global state, consoles, progress, summaries, ``--json``.

One ``sgpred`` invocation is a *session* (``session``): the results shown (for ``--json``), the library's
warnings (the ``sgpred`` logger: stale temporary folders removed, outputs that changed, waiting for a
lock) and the stdout that ``--json`` keeps for its one object.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from sgpred.results import ProgressCallback, StageResult, flatten, no_progress

console = Console()  # summaries and reports (stdout; stderr under --json)
error_console = Console(stderr=True)  # progress, warnings, errors (stderr)

T = TypeVar("T")

PLAIN_INTERVAL_S = 5.0  # plain progress: at most one periodic line per task this often


@dataclass(frozen=True)
class AppState:
    workspace: Path
    seed: int
    workers: int
    quiet: bool
    verbose: bool
    json_output: bool = False  # --json: the summary as one JSON object on stdout, nothing else there
    no_wait: bool = False  # --no-wait: fail instead of waiting for another sgpred writing the same folder
    executor: str | None = None  # --executor: the engine of the per-unit stages (None: by --workers)
    ray_timeout: float | None = None  # --ray-timeout: seconds to reach RAY_ADDRESS (None: the default)

    @classmethod
    def create(
        cls,
        *,
        workspace: Path | None,
        seed: int,
        workers: int,
        quiet: bool,
        verbose: bool,
        json_output: bool = False,
        no_wait: bool = False,
        executor: str | None = None,
        ray_timeout: float | None = None,
    ) -> AppState:
        from sgpred.workspace import Workspace

        root = Workspace.resolve(workspace).root
        return cls(root, seed, workers, quiet, verbose, json_output, no_wait, executor, ray_timeout)

    @property
    def ws(self):  # -> sgpred.workspace.Workspace (imported lazily)
        from sgpred.workspace import Workspace

        return Workspace(self.workspace)

    def seed_or_global(self, seed: int | None) -> int:
        """A command's own --seed, else the global --seed: the one rule of every seeded command."""
        return self.seed if seed is None else seed

    def global_args(self) -> list[str]:
        """The flags that a nested command line (the demo's stages) inherits from this one."""
        flags = [("--quiet", self.quiet), ("--verbose", self.verbose), ("--json", self.json_output)]
        args = [name for name, on in flags if on] + (["--no-wait"] if self.no_wait else [])
        args += ["--executor", self.executor] if self.executor else []
        args += ["--ray-timeout", str(self.ray_timeout)] if self.ray_timeout is not None else []
        return [*args, "--workers", str(self.workers)]


@dataclass
class Session:
    """One ``sgpred`` invocation: what it showed, and where its JSON goes."""

    state: AppState | None = None
    results: list[StageResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # the library's warnings, in order
    shown: set[str] = field(default_factory=set)  # warnings already printed
    stdout: IO[str] | None = None  # the real stdout while --json sends everything else to stderr
    stdout_taken: str | None = None  # what a command writes to stdout itself (e.g. "the report")


session = Session()


def state(ctx: typer.Context) -> AppState:
    """The global options; a default state when a command is invoked without the root callback."""
    obj = ctx.find_root().obj
    if isinstance(obj, AppState):
        return obj
    return AppState.create(workspace=None, seed=0, workers=1, quiet=False, verbose=False)


def current_state() -> AppState:
    """The state of the command running now (the root callback's), else the defaults."""
    if session.state is not None:
        return session.state
    return AppState.create(workspace=None, seed=0, workers=1, quiet=False, verbose=False)


def activate(st: AppState) -> None:
    """Called by the root callback: ``st`` becomes the session's state; --json, --no-wait, --executor,
    --ray-timeout and -v (Ray's own log lines) apply."""
    from sgpred.executor import configure_ray, set_default_engine
    from sgpred.workspace import set_lock_wait

    session.state = st
    if st.json_output and session.stdout is None:  # first: a bad option below is reported as JSON too
        session.stdout = sys.stdout
        sys.stdout = sys.stderr  # anything else a command prints goes to stderr
    set_lock_wait(not st.no_wait)
    set_default_engine(st.executor)
    configure_ray(timeout=st.ray_timeout, verbose=st.verbose)


class _NoteHandler(logging.Handler):
    """The ``sgpred`` logger's warnings: shown at once (live notices always; others unless --json,
    which puts them in its object)."""

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if getattr(record, "sgpred_live", False):
            error_console.print(message, highlight=False, soft_wrap=True, markup=False)
            return
        session.notes.append(message)
        if not current_state().json_output:
            warn(message)


@contextlib.contextmanager
def cli_session() -> Iterator[Session]:
    """A fresh session for one invocation; restores stdout and the logger afterwards."""
    global session
    session = Session()
    handler = _NoteHandler(level=logging.WARNING)
    logger = logging.getLogger("sgpred")
    logger.addHandler(handler)
    try:
        yield session
    finally:
        logger.removeHandler(handler)
        if session.stdout is not None:
            sys.stdout = session.stdout
        from sgpred.executor import RAY_CONNECT_TIMEOUT_S, configure_ray, set_default_engine

        set_default_engine(None)  # --executor, --ray-timeout and -v were this invocation's
        configure_ray(timeout=RAY_CONNECT_TIMEOUT_S, verbose=False)


def reserve_stdout(what: str) -> None:
    """A command that writes data to stdout (``eval --out -``) calls this first: summaries then go to
    stderr; under --json (which owns stdout) it is a usage error."""
    from sgpred.errors import UsageError

    if current_state().json_output:
        raise UsageError(f"--json and {what} both write to standard output; choose one")
    session.stdout_taken = what


def _summary_console() -> Console:
    return error_console if session.stdout_taken else console


def _plain_enabled(st: AppState) -> bool:
    return not (st.quiet or os.environ.get("SGPRED_NO_PROGRESS"))


def make_progress(st: AppState) -> Progress:
    """A rich progress display on stderr; off with --quiet, SGPRED_NO_PROGRESS or when stderr is no terminal."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[status]}"),
        console=error_console,
        disable=not _plain_enabled(st) or not error_console.is_terminal,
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
    _summary_console().print(table)


def skipped(stage: str, out_dir: Path, built_warnings: int = 0) -> None:
    """The line of a skipped stage; ``built_warnings``: how many warnings its build had (shown again)."""
    when_built = (
        f"; {built_warnings} warning{'' if built_warnings == 1 else 's'} when built" if built_warnings else ""
    )
    _summary_console().print(
        f"{stage}: inputs and parameters unchanged, skipped{when_built} ({out_dir}); use --force to rerun"
    )


def warn(message: str) -> None:
    from rich.markup import escape

    session.shown.add(message)
    error_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


@dataclass
class _Task:
    start: float
    last: float  # when its last line was printed (or it started)
    done: int = 0
    total: int | None = None
    status: str = ""
    shown_done: int = 0
    inner: bool = False  # restarts (a batch count per epoch): no "finished" lines
    pending: bool = False  # finished; its line waits for the next other task (or the end)
    finished: float = 0.0


class PlainProgress:
    """Progress as plain lines on stderr, for logs and pipes: a task's line when its status changes (an
    epoch ends: the status and the time since the previous line), when it finishes, and otherwise at most
    every ``interval`` seconds."""

    def __init__(self, interval: float = PLAIN_INTERVAL_S):
        self.interval = interval
        self.tasks: dict[str, _Task] = {}

    def _line(self, task: str, t: _Task, text: str) -> None:
        total = "?" if t.total is None else t.total
        error_console.print(f"{task} {t.done}/{total}{text}", highlight=False, soft_wrap=True, markup=False)
        t.last, t.shown_done = time.monotonic(), t.done

    def flush(self, but: str | None = None) -> None:
        """Print the finished tasks' lines (except ``but``'s)."""
        for name, t in self.tasks.items():
            if t.pending and name != but:
                t.pending = False
                self._line(name, t, f" done ({t.finished - t.start:.1f} s)")

    def __call__(self, task: str, done: int, total: int | None, status: str = "") -> None:
        now = time.monotonic()
        t = self.tasks.setdefault(task, _Task(start=now, last=now))
        self.flush(but=task)
        if done < t.done:
            t.inner, t.pending = True, False
        t.done, t.total = done, total
        if status and status != t.status:
            t.status = status
            self._line(task, t, f": {status} ({now - t.last:.1f} s)")
        elif total is not None and done >= total and not t.inner and t.shown_done < done:
            t.pending, t.finished = True, now
        elif now - t.last >= self.interval and done > t.shown_done:
            self._line(task, t, f" ({now - t.start:.0f} s)")


@contextlib.contextmanager
def progress_callback(st: AppState) -> Iterator[ProgressCallback]:
    """A ``ProgressCallback`` for the API: one rich bar per task on a terminal, plain lines (PlainProgress)
    when stderr is not one; nothing with --quiet or SGPRED_NO_PROGRESS."""
    if not _plain_enabled(st):
        yield no_progress
    elif not error_console.is_terminal:
        plain = PlainProgress()
        yield plain
        plain.flush()
    else:
        with make_progress(st) as bar:
            tasks: dict[str, Any] = {}

            def report(task: str, done: int, total: int | None, status: str = "") -> None:
                if task not in tasks:
                    tasks[task] = bar.add_task(task, total=total, completed=done, status=status)
                else:
                    bar.update(tasks[task], completed=done, total=total, status=status)

            yield report


def record_result(result: StageResult) -> None:
    """Note a stage's result for --json (and show its details under -v); ``show_result`` does this, a
    command that renders its own summary calls it."""
    session.results.append(result)
    st = current_state()
    if st.verbose and not st.json_output:
        summary(f"{result.stage}: details", detail_rows(result))


def show_result(result: StageResult, title: str, rows: Mapping[str, Any] | None = None) -> None:
    """A stage's warnings, then "skipped" or its summary table (under -v also every count, the manifest
    and the time); under --json nothing: the session prints the result as JSON at the end."""
    if not current_state().json_output:
        for message in result.warnings:
            if message not in session.shown:
                warn(message)
        if result.skipped:
            skipped(title, result.output, int(result.info.get("warnings_when_built", 0) or 0))
        elif rows is not None:
            summary(title, rows)
    record_result(result)


def detail_rows(result: StageResult) -> dict[str, Any]:
    """-v: where the manifest is, the time, and every count (nested ones as ``a.b``)."""
    manifest = Path(result.output) / "manifest.json"
    rows: dict[str, Any] = {
        "status": result.status,
        "manifest": str(manifest) if manifest.is_file() else "(none)",
        "elapsed (s)": round(result.elapsed_s, 3),
    }
    rows.update(_flat(result.counts))
    return rows


def _flat(counts: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v if isinstance(v, int | float | str) else str(v) for k, v in flatten(counts).items()}


class _Unserialisable(Exception):
    pass


def jsonable(obj: Any) -> Any:
    """``obj`` as JSON values (paths as text, numpy scalars as numbers, NaN as null); raises for others."""
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [jsonable(v) for v in obj]
    if type(obj).__module__ == "numpy" and getattr(obj, "ndim", None) == 0:
        return jsonable(obj.item())
    raise _Unserialisable(type(obj).__name__)


def result_json(result: StageResult, notes: Iterable[str] = ()) -> dict[str, Any]:
    """A result as one JSON object: stage, status, output, counts, warnings (the library's notes too),
    elapsed_s and the entries of ``info`` that are JSON values."""
    info, counts = {}, {}
    for key, value in result.info.items():
        with contextlib.suppress(_Unserialisable):
            info[str(key)] = jsonable(value)
    with contextlib.suppress(_Unserialisable):
        counts = jsonable(result.counts)
    warnings = [*dict.fromkeys([*notes, *result.warnings])]
    return {
        "stage": result.stage,
        "status": result.status,
        "output": str(result.output),
        "counts": counts if isinstance(counts, dict) else {},
        "warnings": warnings,
        "elapsed_s": round(result.elapsed_s, 3),
        "info": info,
    }


def session_json(command: str, code: int, error: str | None) -> dict[str, Any]:
    """The one object of --json, with the exit code whatever happened: a stage's result; several (the
    demo) under "results"; the error's message and ``status`` "error" or "interrupted" when it failed."""
    results = [result_json(r) for r in session.results]
    if len(results) == 1 and error is None and code == 0:
        only = results[0]
        only["warnings"] = [*dict.fromkeys([*session.notes, *only["warnings"]])]
        return {**only, "exit_code": code}
    obj: dict[str, Any] = {"stage": command, "status": exit_status(code), "exit_code": code}
    if error is not None:
        obj["error"] = error
    if results:
        obj["results"] = results
    obj["warnings"] = [*dict.fromkeys(session.notes)]
    return obj


def exit_status(code: int) -> str:
    """The ``status`` of --json for an exit code: done, interrupted (130 Ctrl-C, 143 SIGTERM) or error."""
    from sgpred.interrupts import EXIT_INTERRUPTED, EXIT_TERMINATED

    if code == 0:
        return "done"
    return "interrupted" if code in (EXIT_INTERRUPTED, EXIT_TERMINATED) else "error"


def print_session_json(command: str, code: int, error: str | None) -> None:
    """Under --json: the session's object, on one line of the real stdout."""
    if session.stdout is None:
        return
    session.stdout.write(json.dumps(session_json(command, code, error), allow_nan=False) + "\n")
    session.stdout.flush()


def warn_all(result: StageResult) -> None:
    """A result's warnings, each once (none under --json: they are in its JSON)."""
    if current_state().json_output:
        return
    for message in result.warnings:
        if message not in session.shown:
            warn(message)


def show_rows(title: str, columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """A table with a header (``runs list``, ``runs diff``); nothing under --json."""
    if current_state().json_output:
        return
    table = Table(title=title, title_justify="left")
    for name in columns:
        table.add_column(str(name))
    for row in rows:
        table.add_row(*("-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v) for v in row))
    _summary_console().print(table)


def show_steps(title: str, steps: Sequence[Mapping[str, Any]]) -> None:
    """Each stage of ``sgpred run``: ran or skipped, and why."""
    show_rows(
        title,
        ("stage", "status", "why"),
        [[s["stage"], "ran" if s["status"] != "skipped" else "skipped", s["reason"]] for s in steps],
    )
