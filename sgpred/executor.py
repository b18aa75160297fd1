"""One interface for every parallel loop over independent units (recordings, scenes).

``make_executor(workers)`` gives a serial executor for 1 and a local process pool otherwise;
``make_executor(workers, "ray")`` runs the units as Ray tasks (the cluster ``RAY_ADDRESS`` names, else a
local Ray of ``workers`` CPUs). The engine a stage uses when it names none is set for a session with
``set_default_engine`` (the CLI's ``--executor``) or for a block with ``engine_scope``. Results always
come back in input order, so a stage's output does not depend on the engine.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import math
import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol, TypeVar

from sgpred import interrupts
from sgpred.errors import OptionError, SgpredError, UsageError
from sgpred.options import check_float

logger = logging.getLogger(__name__)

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


POOL_RETRIES = 1
"""Fresh pools a process-pool map starts after a worker died (killed, out of memory), rerunning the units
not finished; a unit's own exception is never retried."""


class ProcessPoolEngine:
    """A local process pool (spawned workers: safe beside torch's threads).

    A worker that dies breaks the whole pool (concurrent.futures); the map then starts a fresh pool for
    the units not finished, ``retries`` times, saying so on the ``sgpred`` logger, and after that raises
    an ExecutorError naming the unit the dead worker was running. Ctrl-C, SIGTERM (``sgpred.interrupts``),
    an error in a unit or the caller closing the map ends every worker at once (``_stop``); workers also
    end with the process that started them, whatever ends it (``_init_worker``)."""

    def __init__(self, workers: int, *, retries: int = POOL_RETRIES):
        self.workers = workers
        self.retries = retries

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        items = list(items)
        if len(items) <= 1:
            yield from map(fn, items)
            return
        results: dict[int, Any] = {}  # finished units not yet handed out
        first = 0  # the units from ``first`` on are not handed out yet (they are, in input order)
        for attempt in range(self.retries + 1):
            todo = range(first, len(items))
            with _Pool(min(self.workers, len(todo)), len(items)) as pool:
                futures = {i: pool.submit(fn, i, items[i]) for i in todo if i not in results}
                try:
                    for i in todo:
                        value = results.pop(i) if i in results else futures.pop(i).result()
                        first = i + 1
                        yield value
                    return
                except BrokenProcessPool:
                    results.update(_finished(futures))
                    unit, how = pool.casualty(range(first, len(items)), items)
            if attempt == self.retries or interrupts.pending():
                raise ExecutorError(f"{unit} failed after {attempt + 1} attempts: its worker process {how}")
            again = len(items) - first - len(results)
            logger.warning(f"{unit}: its worker process {how}; running the {again} unfinished units again")


def _finished(futures: dict[int, Any]) -> dict[int, Any]:
    """The results of the units whose future finished before the pool broke."""
    return {i: f.result() for i, f in futures.items() if f.done() and f.exception() is None}


class _Pool:
    """One ProcessPoolExecutor of a map: its workers record which unit each runs (``started``), so that
    the unit of a worker that died can be named; leaving the block ends every worker (``_stop``)."""

    def __init__(self, workers: int, units: int):
        ctx = mp.get_context("spawn")
        self.started = ctx.RawArray("q", units)  # unit -> pid of the worker that last started it
        self.pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(self.started,)
        )
        self.processes: dict[int, Any] = {}

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> Any:
        future = self.pool.submit(_pool_unit, fn, i, item)
        self.processes.update(getattr(self.pool, "_processes", None) or {})  # private: the only handle
        return future

    def casualty(self, todo: range, items: list[Any]) -> tuple[str, str]:
        """(the unit a dead worker was running, how it died), for the error or warning line."""
        self.pool.shutdown(wait=True)  # the broken pool ends and reaps its workers: every exit code known
        dead = {pid: p.exitcode for pid, p in self.processes.items() if p.exitcode not in (None, 0)}
        # the pool ends the other workers with SIGTERM once one died: prefer another cause of death
        culprits = {pid: c for pid, c in dead.items() if c != -signal.SIGTERM} or dead
        running = [i for i in todo if self.started[i] in culprits]
        i = running[0] if running else todo[0]
        code = culprits.get(self.started[i])
        return f"unit {i + 1} of {len(items)} ({unit_name(items[i])})", _death(code)

    def __enter__(self) -> _Pool:
        return self

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is None:
            self.pool.shutdown(wait=True)
        else:  # Ctrl-C, SIGTERM, an error in a unit, the caller closing the map, a dead worker
            _stop(self.pool, self.processes.values())


def _death(code: int | None) -> str:
    if code is None:
        return "died"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "an unknown signal"
        return f"was killed by signal {-code} ({name})"
    return f"exited with code {code}"


_started: Any = None  # in a worker: the pool's ``started`` array


def _init_worker(started: Any) -> None:
    """In a worker: Ctrl-C is the parent's to handle (it stops the pool), so workers print no traceback;
    the worker dies with its parent (Linux), even one killed outright; it notes the unit it starts."""
    global _started
    _started = started
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()


def _die_with_parent() -> None:
    """SIGKILL to this process when its parent dies (Linux's PR_SET_PDEATHSIG; elsewhere nothing)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    parent = mp.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # it died before the prctl
        os._exit(1)


def _pool_unit(fn: Callable[[T], R], i: int, item: T) -> R:
    """In a worker: note that it runs unit ``i``, then run it."""
    if _started is not None:
        _started[i] = os.getpid()
    return fn(item)


def _stop(pool: ProcessPoolExecutor, processes: Iterable[Any]) -> None:
    """Cancel what has not started and end the workers now, without waiting for their current unit."""
    processes = [*processes, *getattr(pool, "_processes", {}).values()]
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(timeout=5)
            if process.exitcode is None:
                process.kill()
                process.join(timeout=5)


class ExecutorError(SgpredError):
    """A unit's task could not finish (its worker or node died, out of memory) after its retries, or the
    engine could not start (exit code 1)."""


# --- Ray ---------------------------------------------------------------------------------------------

RAY_MAX_RETRIES = 3
"""Retries of a task whose worker or node failed (a unit's own exception is never retried)."""

LOOKAHEAD = 4
"""Tasks submitted at most this many times ``workers`` ahead of the result awaited (bounds the driver)."""

RAY_MISSING = "the ray executor needs Ray: pip install 'sgpred[ray]' (or 'ray>=2.9')"

CANCEL_WAIT_S = 30.0
"""How long a stopped map waits for its cancelled tasks to end."""

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


def _import_ray() -> Any:
    if not ray_available():
        raise UsageError(RAY_MISSING)
    import ray

    return ray


RAY_CONNECT_TIMEOUT_S = 5.0
"""How long the driver tries to reach the Ray cluster RAY_ADDRESS names before it gives up (--ray-timeout)."""

_ray_options: dict[str, Any] = {"timeout": RAY_CONNECT_TIMEOUT_S, "verbose": False}


def configure_ray(*, timeout: float | None = None, verbose: bool | None = None) -> None:
    """The connect timeout (seconds) and whether Ray's own log lines reach the terminal (the CLI's
    --ray-timeout and -v); None leaves a setting as it is."""
    if timeout is not None:
        _ray_options["timeout"] = check_float("ray_timeout", timeout, positive=True)
    if verbose is not None:
        _ray_options["verbose"] = bool(verbose)


def connect_ray(workers: int) -> Any:
    """The ``ray`` module, initialised: as it is, else on the cluster ``RAY_ADDRESS`` names (an
    ExecutorError when it does not answer within the connect timeout), else a new local Ray of ``workers``
    CPUs (no dashboard; Ray's log lines off the terminal unless ``configure_ray(verbose=True)``). SIGTERM
    then unwinds the driver as Ctrl-C does (``sgpred.interrupts``; Ray's core worker would abort with a
    stack dump), and a local Ray is shut down with the driver."""
    ray = _import_ray()
    if ray.is_initialized():
        return ray
    address = os.environ.get("RAY_ADDRESS") or None
    timeout = float(_ray_options["timeout"])
    os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")  # tasks left behind by a failed map
    verbose = bool(_ray_options["verbose"])
    quiet: dict[str, Any] = {"logging_level": logging.INFO if verbose else logging.ERROR}
    quiet["log_to_driver"] = verbose
    if address is not None:
        _check_answers(address, timeout)
        # the GCS connect retries about once a second: as many as the timeout has seconds
        os.environ.setdefault("RAY_gcs_server_port_wait_time_s", str(max(1, math.ceil(timeout))))
    try:
        if address is None:
            ray.init(address="local", num_cpus=workers, include_dashboard=False, **quiet)
        else:
            ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        what = f"connect to the Ray cluster at RAY_ADDRESS={address}" if address else "start a local Ray"
        raise ExecutorError(f"could not {what}: {_first_line(exc)}") from exc
    if not verbose:
        _quiet_driver()
    interrupts.install()
    return ray


def _check_answers(address: str, timeout: float) -> None:
    """An ExecutorError in one line when a TCP connection to ``address`` (host:port, or ray://host:port)
    is refused or not accepted within ``timeout`` seconds; other forms (auto) are left to Ray."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ExecutorError(
            f"the Ray cluster at RAY_ADDRESS={address} does not answer ({exc.strerror or exc}; waited at "
            f"most {timeout:g} s); start it, correct RAY_ADDRESS (or unset it for a local Ray), or give "
            "--ray-timeout more seconds"
        ) from None


def _quiet_driver() -> None:
    """Ray prints its raylet's notices (a worker died, a task is retried) on the driver's stdout whatever
    ``log_to_driver`` says: they go to the ``sgpred.executor`` logger (debug) instead; the error that
    ends a map says what failed, in one line."""
    try:
        from ray._private import worker  # private: left alone when it is not there
    except ImportError:
        return

    def to_log(data: dict[str, Any], ignore_prefix: bool = False) -> None:
        for line in data.get("lines", ()):
            logger.debug("ray (%s): %s", data.get("pid"), line)

    if hasattr(worker, "print_to_stdstream"):
        worker.print_to_stdstream = to_log


def _run_unit(fn: Callable[[T], R], item: T) -> R:
    """In a Ray worker: one thread per task (threads = cores / tasks), then the unit."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)
    return fn(item)


class RayEngine:
    """Each unit a Ray task of one CPU; at most ``workers`` run at once. Results come back in input
    order, each as its turn comes; a task whose worker died is retried ``max_retries`` times."""

    def __init__(self, workers: int, *, max_retries: int = RAY_MAX_RETRIES):
        self.workers = workers
        self.max_retries = max_retries

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        items = list(items)
        if not items:
            return
        ray = connect_ray(self.workers)
        task = ray.remote(_run_unit).options(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)
        window = _Window(ray, lambda i: task.remote(fn, items[i]), len(items), self.workers)
        try:
            for i, item in enumerate(items):
                yield self._result(ray, window.ready(i), f"unit {i + 1} of {len(items)} ({unit_name(item)})")
        except BaseException:  # Ctrl-C, SIGTERM, a failed unit, or the caller closing the generator
            window.cancel()
            raise

    def _result(self, ray: Any, ref: Any, unit: str) -> Any:
        from ray.exceptions import RayError, RayTaskError

        try:
            return ray.get(ref)
        except RayTaskError as err:  # the unit raised: as the serial path would
            cause = err.cause
            if isinstance(cause, SgpredError | OSError):
                raise cause from None
            if isinstance(cause, BaseException):
                cause.add_note(f"in {unit}")
                raise cause from err
            raise
        except RayError as err:
            attempts = self.max_retries + 1
            raise ExecutorError(f"{unit} failed after {attempts} attempts: {_first_line(err)}") from err


class _Window:
    """The tasks of one map: submitted in input order while fewer than ``running`` are unfinished and
    the newest is fewer than LOOKAHEAD * ``running`` ahead of the one awaited."""

    def __init__(self, ray: Any, submit: Callable[[int], Any], total: int, running: int):
        self.ray, self.submit, self.total, self.running = ray, submit, total, running
        self.refs: dict[int, Any] = {}  # submitted, not yet handed out
        self.unfinished: set[Any] = set()
        self.next = 0

    def ready(self, i: int) -> Any:
        """The finished task of unit ``i`` (submitting others meanwhile)."""
        while True:
            while (
                self.next < self.total
                and len(self.unfinished) < self.running
                and self.next - i < LOOKAHEAD * self.running
            ):
                ref = self.refs[self.next] = self.submit(self.next)
                self.unfinished.add(ref)
                self.next += 1
            if self.refs[i] not in self.unfinished:
                return self.refs.pop(i)
            done, _ = self.ray.wait(list(self.unfinished), num_returns=1)
            self.unfinished.difference_update(done)

    def cancel(self) -> None:
        """Stop every unfinished task (a running one's worker is ended) and wait until they have stopped,
        so that none writes into an output folder after the caller removed it."""
        refs = list(self.unfinished)
        for ref in refs:
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        with contextlib.suppress(Exception):
            self.ray.wait(refs, num_returns=len(refs), timeout=CANCEL_WAIT_S, fetch_local=False)
        self.refs.clear()
        self.unfinished.clear()


UNIT_NAMES = {"scene": "scene", "scenario": "scenario", "seq": "sequence", "src": "file", "files": "files"}
"""Job attributes that name a unit in an error, and the word for each."""


def unit_name(item: Any) -> str:
    """How an error names a unit: its ``unit_name``, else its scene, scenario, sequence or file(s)."""
    if isinstance(getattr(item, "unit_name", None), str):
        return item.unit_name
    for attr, word in UNIT_NAMES.items():
        value = getattr(item, attr, None)
        if value is None:
            continue
        value = getattr(value, "scenario_id", value)  # an Argoverse 2 scenario
        if isinstance(value, tuple | list):
            value = ", ".join(str(getattr(v, "path", v)) for v in value)
        return f"{word} {value}"
    return type(item).__name__


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return f"{type(exc).__name__}: {text.splitlines()[0]}"


# --- choosing an engine ------------------------------------------------------------------------------

_ENGINES: dict[str, Callable[[int], Any]] = {
    "serial": lambda workers: SerialExecutor(),
    "process": ProcessPoolEngine,
    "ray": RayEngine,
}

_default_engine: str | None = None


def engine_names() -> list[str]:
    return sorted(_ENGINES)


def check_engine(engine: str | None) -> str | None:
    """``engine`` when it is a known engine (or None); OptionError "executor" otherwise; UsageError for
    an engine whose library is not installed (ray)."""
    if engine is None:
        return None
    if not isinstance(engine, str) or engine not in _ENGINES:
        raise OptionError("executor", f"must be one of {', '.join(engine_names())}, not {engine!r}")
    if engine == "ray" and not ray_available():
        raise UsageError(RAY_MISSING)
    return engine


def default_engine() -> str | None:
    """The engine ``make_executor`` uses when none is named (None: by the number of workers)."""
    return _default_engine


def set_default_engine(engine: str | None) -> None:
    """The engine ``make_executor`` uses when none is named (None: serial for 1 worker, else process)."""
    global _default_engine
    _default_engine = check_engine(engine)


@contextlib.contextmanager
def engine_scope(engine: str | None) -> Iterator[None]:
    """``engine`` the default inside the block (None: leave the default as it is)."""
    global _default_engine
    if engine is None:
        yield
        return
    before, _default_engine = _default_engine, check_engine(engine)
    try:
        yield
    finally:
        _default_engine = before


def make_executor(workers: int = 1, engine: str | None = None) -> Executor:
    """An executor of ``workers`` (at least 1): ``engine`` by name, else the default engine, else serial
    for 1 worker and the process pool otherwise."""
    engine = engine or _default_engine
    if engine is None:
        engine = "serial" if workers <= 1 else "process"
    if engine not in _ENGINES:
        raise ValueError(f"unknown executor {engine!r}; known: {engine_names()}")
    return _ENGINES[engine](max(1, workers))
