"""One interface for every parallel loop over independent units (recordings, scenes).

``make_executor(workers)`` gives a serial executor for 1 and a local process pool otherwise. Another
engine (a cluster, Ray, Dask) plugs in with ``register_executor(name, factory)`` and is chosen by name.
Results always come back in input order, so a stage's output does not depend on the engine.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Maps a picklable top-level function over items, yielding results in order as they are ready."""

    workers: int

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]: ...


class SerialExecutor:
    workers = 1

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        for item in items:
            yield fn(item)


class ProcessPoolEngine:
    """A local process pool (spawned workers: safe beside torch's threads)."""

    def __init__(self, workers: int):
        self.workers = workers

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        items = list(items)
        if len(items) <= 1:
            yield from map(fn, items)
            return
        ctx = mp.get_context("spawn")
        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(items)), mp_context=ctx, initializer=_ignore_interrupts
        )
        try:
            yield from pool.map(fn, items)
        except BaseException:  # Ctrl-C, an error in a unit, or the caller closing the generator
            _stop(pool)
            raise
        pool.shutdown(wait=True)


def _ignore_interrupts() -> None:
    """In a worker: Ctrl-C is the parent's to handle (it stops the pool), so workers print no traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now, without waiting for their current unit."""
    processes = list(getattr(pool, "_processes", {}).values())  # private, but the only handle on them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=5)


_ENGINES: dict[str, Callable[[int], Any]] = {
    "serial": lambda workers: SerialExecutor(),
    "process": ProcessPoolEngine,
}


def register_executor(name: str, factory: Callable[[int], Executor]) -> None:
    """Make an engine available to ``make_executor(..., engine=name)``."""
    _ENGINES[name] = factory


def make_executor(workers: int = 1, engine: str | None = None) -> Executor:
    if engine is None:
        engine = "serial" if workers <= 1 else "process"
    if engine not in _ENGINES:
        raise ValueError(f"unknown executor {engine!r}; known: {sorted(_ENGINES)}")
    return _ENGINES[engine](max(1, workers))
