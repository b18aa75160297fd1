"""The workspace: where stages find each other's outputs, and the manifests that let a stage skip itself.

Every stage output folder holds ``manifest.json``: stage name, sgpred version, parameters, the fingerprints
of its inputs, counts, timing, its own fingerprint (which the next stage records as its input) and a record
of its output files (``outputs``: relative name -> size and content hash, see :func:`content_hash`). A
stage whose inputs and parameters are unchanged and whose output files are as written skips itself;
``--force`` reruns it. Outputs are built in a temporary folder and renamed into place, so an interrupted
stage leaves nothing half-written.

Two processes writing the same output folder take turns: a ``Stage`` holds a lock on the file
``.<folder>.lock`` beside the folder (the ``filelock`` package) from its skip check to the end of its write;
the second process waits (saying so on the ``sgpred`` logger) or, after ``set_lock_wait(False)``, stops
with a DataError. The lock file is removed when the lock is released.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from sgpred import __version__
from sgpred.errors import DataError, OptionError, UsageError
from sgpred.io import atomic_path, check_writable, read_json, sweep_once, write_json
from sgpred.results import StageResult

DEFAULT_WORKSPACE = "sgpred-work"
ENV_WORKSPACE = "SGPRED_WORKSPACE"
MANIFEST = "manifest.json"

log = logging.getLogger("sgpred")


@dataclass(frozen=True)
class Workspace:
    """Named locations inside a workspace folder; each stage's default input is the previous output."""

    root: Path

    @classmethod
    def resolve(cls, path: str | Path | None = None) -> Workspace:
        return cls(Path(path or os.environ.get(ENV_WORKSPACE) or DEFAULT_WORKSPACE).expanduser())

    @classmethod
    def of(cls, workspace: str | Path | Workspace | None) -> Workspace:
        """A ``Workspace`` from a path, an existing ``Workspace``, or None (the default location)."""
        return workspace if isinstance(workspace, Workspace) else cls.resolve(workspace)

    @property
    def synth(self) -> Path:
        return self.root / "synth"

    @property
    def tracks(self) -> Path:
        return self.root / "tracks"

    @property
    def tracks_dedup(self) -> Path:
        return self.root / "tracks-dedup"

    @property
    def lanes_cache(self) -> Path:
        return self.root / "cache" / "lanes"

    @property
    def graphs(self) -> Path:
        return self.root / "graphs"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def reports(self) -> Path:
        return self.root / "reports"

    @property
    def renders(self) -> Path:
        return self.root / "renders"

    def latest_tracks(self) -> Path:
        """Deduplicated tracks when present, else the converted ones (build-graphs' default input)."""
        return self.tracks_dedup if (self.tracks_dedup / MANIFEST).exists() else self.tracks


@dataclass
class Manifest:
    stage: str
    version: str
    params: dict[str, Any]
    inputs: dict[str, str]
    counts: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    duration_s: float = 0.0
    fingerprint: str = ""
    outputs: dict[str, dict[str, Any]] = field(default_factory=dict)  # empty: not recorded (sgpred 0.1)
    places: list[str] = field(default_factory=list)  # the params / inputs saying where inputs lie (Stage)
    warnings: list[str] = field(default_factory=list)  # the stage's warnings when it wrote the folder

    @classmethod
    def load(cls, folder: str | Path) -> Manifest | None:
        """The manifest in ``folder`` (None when there is none); a DataError when it cannot be read."""
        path = Path(folder) / MANIFEST
        if not path.exists():
            return None
        try:
            data = read_json(path)
            if not isinstance(data, dict) or not isinstance(data.get("outputs", {}), dict):
                raise TypeError("not a manifest object")
            known = {f.name for f in fields(cls)}  # keys of a newer sgpred are ignored
            return cls(**{k: v for k, v in data.items() if k in known})
        except (ValueError, TypeError, IsADirectoryError) as exc:
            raise DataError(
                f"unreadable manifest ({exc}); rerun its stage with --force to rebuild the folder", path=path
            ) from exc

    @classmethod
    def of_output(
        cls,
        folder: str | Path,
        stage: str,
        params: dict[str, Any],
        inputs: dict[str, str],
        *,
        fingerprint: str,
        counts: dict[str, Any],
        info: dict[str, Any],
        duration_s: float,
        places: Iterable[str] = (),
        warnings: Iterable[str] = (),
    ) -> Manifest:
        """The manifest of the output just written in ``folder`` (a stage's, a finished training run's):
        this sgpred's version, the time now and the record of its files (``record_outputs``)."""
        return cls(
            stage=stage,
            version=__version__,
            params=params,
            inputs=inputs,
            counts=counts,
            info=info,
            created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            duration_s=round(duration_s, 3),
            fingerprint=fingerprint,
            outputs=record_outputs(folder),
            places=list(places),
            warnings=[str(w) for w in warnings],
        )

    def save(self, folder: str | Path) -> None:
        """Write it as ``folder``'s manifest.json (atomically)."""
        write_json(Path(folder) / MANIFEST, self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        if not self.outputs:
            del data["outputs"]  # a manifest without a record reads as before
        if not self.places:
            del data["places"]
        if not self.warnings:
            del data["warnings"]
        return data


# --- paths recorded inside a workspace -------------------------------------------------------------------


def record_path(path: str | Path, base: str | Path, *, within: str | Path | None = None) -> str:
    """``path`` as a file in folder ``base`` records it: relative to ``base`` (posix, "../graphs") when
    it lies inside ``within`` (default ``base``'s parent, the workspace of a stage folder such as
    WORKSPACE/tracks), else absolute. So a workspace copied or moved whole still names its own files,
    and what lies outside it (a dataset under /data) stays where it is. Read back with ``recorded_path``."""
    target = Path(os.path.abspath(path))
    home = Path(os.path.abspath(base))
    scope = Path(os.path.abspath(within)) if within is not None else home.parent
    if target == scope or scope in target.parents:
        return Path(os.path.relpath(target, home)).as_posix()
    return str(target)


def recorded_path(value: str | Path, base: str | Path) -> Path:
    """A path a file in folder ``base`` recorded: a relative one joined to ``base`` (normalised), an
    absolute one (every path sgpred 0.1 recorded) as it is."""
    path = Path(value)
    return path if path.is_absolute() else Path(os.path.normpath(Path(base) / path))


def file_stamp(path: str | Path) -> str:
    """A file's size and cheap content hash (``content_hash``): the same for a copy (``cp -r`` changes
    modification times, not contents) and for the file moved, different when it is rewritten."""
    size = os.path.getsize(path)
    return f"{size}:{content_hash(path, size)}"


def entries_digest(entries: Iterable[tuple[str, str]]) -> str:
    """The one fingerprint of named files: SHA-256 (16 hex) over ``name NUL stamp`` lines, in the order
    given (``files_fingerprint``, the maps of build-graphs, INTERACTION's archive members)."""
    h = hashlib.sha256()
    for name, stamp in entries:
        h.update(f"{name}\0{stamp}\n".encode())
    return h.hexdigest()[:16]


def _present_stamp(path: Path) -> str:
    return file_stamp(path) if path.is_file() else "missing"


def files_fingerprint(
    paths: Iterable[str | Path],
    root: str | Path | None = None,
    *,
    stamp: Callable[[Path], str] = _present_stamp,
) -> str:
    """A fingerprint of files by their names relative to ``root`` (default: their common folder) and
    ``stamp`` (default: size and content, ``file_stamp``; a missing file counts as missing): independent
    of where they lie. ``stamp`` may read something else for a path that is no file on disk (an
    archive member's directory entry)."""
    files = sorted({Path(os.path.abspath(p)) for p in paths})
    if not files:
        return entries_digest(())
    base = Path(os.path.abspath(root)) if root is not None else Path(os.path.commonpath(files))
    names = (f.name if f == base else Path(os.path.relpath(f, base)).as_posix() for f in files)
    return entries_digest((name, stamp(f)) for name, f in zip(names, files, strict=True))


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


def canonical_digest(obj: Any) -> str:
    """SHA-256 (16 hex) of ``obj`` as canonical JSON (sorted keys, other values as text): the one hash of
    parameters, for a stage output's fingerprint, a training run's identity, a split's digest."""
    return hashlib.sha256(_canonical(obj).encode()).hexdigest()[:16]


def places_fingerprint(folder: str | Path) -> str:
    """A fingerprint of where a stage output's inputs lie (its manifest's ``places``: convert's root,
    maps), for a stage that copies the paths its input names (dedup copies scenes.parquet): it reruns
    when they change, though its input's ``fingerprint`` does not."""
    manifest = Manifest.load(folder)
    if manifest is None:
        return ""
    where = {k: manifest.params.get(k, manifest.inputs.get(k)) for k in manifest.places}
    return canonical_digest(where)


def fingerprint(path: str | Path) -> str:
    """A short, cheap fingerprint of a file or folder.

    A folder with a manifest is fingerprinted by the manifest's own fingerprint (so a chain of stages
    never rehashes data); other files by their names (relative to ``path``), size and content
    (``file_stamp``), not by where they lie or when they were copied: a workspace or dataset moved or
    copied whole keeps its fingerprints.
    """
    path = Path(path)
    if not path.exists():
        raise DataError("input not found", path=path)
    manifest = Manifest.load(path) if path.is_dir() else None
    if manifest is not None and manifest.fingerprint:
        return manifest.fingerprint
    if path.is_file():
        return files_fingerprint([path])
    return files_fingerprint((p for p in path.rglob("*") if p.is_file()), root=path)


# --- the record of a stage's output files -------------------------------------------------------------

FULL_HASH_BYTES = 1 << 20  # files up to 1 MiB are hashed whole
EDGE_BYTES = 64 << 10  # larger ones by their first and last 64 KiB (their size is recorded besides)


def content_hash(path: str | Path, size: int | None = None) -> str:
    """A cheap content hash: SHA-256 of the whole file up to ``FULL_HASH_BYTES``, else of its first and
    last ``EDGE_BYTES`` (a truncated, extended or rewritten file changes its size, head or tail)."""
    size = os.path.getsize(path) if size is None else size
    h = hashlib.sha256()
    with open(path, "rb") as f:
        if size <= FULL_HASH_BYTES:
            h.update(f.read())
        else:
            h.update(f.read(EDGE_BYTES))
            f.seek(size - EDGE_BYTES)
            h.update(f.read(EDGE_BYTES))
    return h.hexdigest()[:32]


def record_outputs(folder: str | Path) -> dict[str, dict[str, Any]]:
    """``{relative name: {"size", "hash"}}`` of every file under ``folder`` but its manifest, sorted."""
    folder = Path(folder)
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if rel != MANIFEST and p.is_file():
            size = p.stat().st_size
            out[rel] = {"size": size, "hash": content_hash(p, size)}
    return out


def output_changed(folder: str | Path, manifest: Manifest | None) -> str | None:
    """Whether an output's files changed since ``manifest`` recorded them: the note (also logged as a
    warning) naming the first missing or changed one; None when all are as written, or for no manifest
    (a folder written before the record existed is trusted)."""
    problem = None if manifest is None else changed_output(folder, manifest.outputs)
    if problem is not None:
        log.warning(problem)
    return problem


def changed_output(folder: str | Path, outputs: Mapping[str, Any]) -> str | None:
    """The first output of ``outputs`` (a manifest's record) that is missing or changed under ``folder``,
    as a one-line note ending in "rebuilding"; None when all are as written."""
    folder = Path(folder)
    for rel, rec in outputs.items():
        path = folder / rel
        if not path.is_file():
            return f"{path} is missing; rebuilding"
        try:
            size = path.stat().st_size
            same = size == rec["size"] and content_hash(path, size) == rec["hash"]
        except (OSError, KeyError, TypeError):
            same = False
        if not same:
            return f"{path} changed since it was written; rebuilding"
    return None


# --- one writer per output folder -----------------------------------------------------------------------

_held_locks: dict[str, list[Any]] = {}  # lock file -> [FileLock, holds]: reentrant within a process
_guard = threading.Lock()
_wait_for_locks = True


_own_processes: set[int] = set()  # the ranks this process spawned (own_processes)


def set_lock_wait(wait: bool) -> None:
    """Whether a stage waits for another process writing its output folder (True) or raises a DataError."""
    global _wait_for_locks
    _wait_for_locks = bool(wait)


def lock_file(out_dir: str | Path) -> Path:
    """The lock file of an output folder: ``.<name>.lock`` beside it."""
    out_dir = Path(out_dir)
    return out_dir.parent / f".{out_dir.name}.lock"


def _flock_holders(path: str) -> list[int]:
    """The processes holding an flock on the file ``path`` (from /proc/locks; empty where there is none)."""
    try:
        st = os.stat(path)
        table = Path("/proc/locks").read_text()
    except OSError:
        return []
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids = []
    for line in table.splitlines():
        parts = line.split()
        if "->" not in parts and len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == dev:
            pids.append(int(parts[4]))
    return pids


def own_processes(pids: Iterable[int]) -> None:
    """Mark ``pids`` as processes of this same run (the ranks ``train --nproc`` spawned): a lock one of
    them holds is waited for without a message, even under --no-wait (it is no other sgpred)."""
    _own_processes.update(pids)


def _holds_current_file(path: str) -> bool:
    """After flock: whether ``path`` still names the inode this process locked, not one its previous
    holder removed (True where /proc/locks cannot tell)."""
    if not os.path.exists(path):
        return False
    holders = _flock_holders(path)
    return not holders or os.getpid() in holders


def _take(key: str, out_dir: Path) -> Any:
    """Acquire the FileLock of ``key``, waiting (with a message) or raising as ``set_lock_wait`` says."""
    from filelock import FileLock, Timeout

    said = False
    while True:
        lock = FileLock(key)
        try:
            lock.acquire(timeout=0)
        except Timeout:
            holders = [p for p in _flock_holders(key) if p != os.getpid()]
            who = f" (pid {holders[0]})" if holders else ""
            ours = bool(set(holders) & _own_processes)  # a rank of this run: no other sgpred, just wait
            if not _wait_for_locks and not ours:
                raise DataError(
                    f"another sgpred{who} is writing this folder; try again when it ends", path=out_dir
                ) from None
            if not said and not ours:
                log.warning(f"waiting for another sgpred writing {out_dir}{who}", extra={"sgpred_live": True})
                said = True
            lock.acquire()
        if _holds_current_file(key):
            return lock
        lock.release()  # the holder removed the file while we waited: lock the new one


def acquire_output(out_dir: str | Path) -> None:
    """Take the lock of ``out_dir`` (reentrant within this process; see the module docstring)."""
    key = os.path.abspath(lock_file(out_dir))
    with _guard:
        if key in _held_locks:
            _held_locks[key][1] += 1
            return
    Path(key).parent.mkdir(parents=True, exist_ok=True)
    lock = _take(key, Path(out_dir))
    with _guard:
        _held_locks[key] = [lock, 1]


def release_output(out_dir: str | Path) -> None:
    """Give back one hold of ``out_dir``'s lock; the last one removes the lock file and unlocks it."""
    key = os.path.abspath(lock_file(out_dir))
    with _guard:
        held = _held_locks.get(key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del _held_locks[key]
    with contextlib.suppress(OSError):
        os.unlink(key)  # while still locked: a waiter on this inode sees it gone and locks a new file
    held[0].release()


@contextlib.contextmanager
def output_lock(out_dir: str | Path) -> Iterator[None]:
    """``acquire_output`` / ``release_output`` around a block (e.g. for a folder written file by file)."""
    acquire_output(out_dir)
    try:
        yield
    finally:
        release_output(out_dir)


@dataclass
class StageRun:
    """Handed to the body of a stage: write outputs under ``path``; fill ``counts``, ``info`` and the
    ``warnings`` of the build (kept in the manifest, so that a skip can report them again).

    ``result_info`` and ``result_warnings`` go to the ``StageResult`` of ``Stage.run`` only, not to the
    manifest: what this machine's caller is shown (a resolved path, a figure of this build)."""

    path: Path
    counts: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    result_info: dict[str, Any] = field(default_factory=dict)
    result_warnings: list[str] = field(default_factory=list)


class Stage:
    """One run of a stage writing one output folder.

    Usage (what every stage does, through ``run``)::

        stage = Stage(out_dir, "convert", params, inputs={"root": fingerprint(root)})
        result = stage.run(write, force=force)  # write(run: StageRun): into run.path, set run.counts
        stage.manifest  # the manifest now on disk

    ``run`` is ``check_output``, then ``up_to_date()`` (skipped) or ``writing()`` (done), timed, as a
    ``StageResult``; ``Stage.run_together`` the same for several folders made at once, all or none (the
    baselines).

    ``up_to_date()`` takes the folder's lock and keeps it when the stage must run, until ``writing()``
    ends. An unreadable old manifest is an error of ``up_to_date()`` only, so a forced run (which goes
    straight to ``writing()``) rebuilds the folder. ``notes`` collects the one-line notes worth showing
    (stale temporary folders removed, an output that changed since it was written); each is also logged.
    """

    def __init__(
        self,
        out_dir: str | Path,
        name: str,
        params: Mapping[str, Any],
        inputs: Mapping[str, str],
        *,
        places: Iterable[str] = (),
    ):
        self.out_dir = Path(out_dir)
        self.name = name
        self.params = json.loads(_canonical(dict(params)))
        # parameters / inputs that say where the inputs lie (convert's root, dedup's copy of it): a change
        # reruns the stage (its output names the files) but is left out of its fingerprint, so data moved
        # unchanged rebuilds nothing after it (see places_fingerprint)
        self.places = frozenset(places)
        self.inputs = dict(inputs)
        self.notes: list[str] = []
        self._held = False
        self._manifest_error: DataError | None = None
        self.manifest: Manifest | None = self._read_manifest()

    def _read_manifest(self) -> Manifest | None:
        try:
            manifest = Manifest.load(self.out_dir)
        except DataError as exc:
            self._manifest_error = exc
            return None
        self._manifest_error = None
        return manifest

    def _lock(self) -> None:
        if not self._held:
            acquire_output(self.out_dir)
            self._held = True

    def _unlock(self) -> None:
        if self._held:
            self._held = False
            release_output(self.out_dir)

    def __del__(self) -> None:  # a stage checked but never written gives its lock back
        with contextlib.suppress(Exception):
            self._unlock()

    def _matches(self) -> bool:
        m = self.manifest
        return (
            m is not None
            and m.stage == self.name
            and m.version == __version__
            and _canonical(m.params) == _canonical(self.params)
            and _canonical(m.inputs) == _canonical(self.inputs)
        )

    def _intact(self) -> bool:
        """Whether the recorded output files are as written (a manifest without a record: yes)."""
        assert self.manifest is not None
        problem = output_changed(self.out_dir, self.manifest)
        if problem is not None:
            self.notes.append(problem)
        return problem is None

    def up_to_date(self) -> bool:
        """Whether the output is current: same stage, version, parameters and inputs, files as written."""
        self._lock()
        try:
            self.notes += sweep_once(self.out_dir.parent)
            self.manifest = self._read_manifest()  # again: another process may have written it meanwhile
            if self._manifest_error is not None:
                raise self._manifest_error
            current = self._matches() and self._intact()
        except BaseException:
            self._unlock()
            raise
        if current:
            self._unlock()
        return current

    @contextlib.contextmanager
    def writing(self) -> Iterator[StageRun]:
        start = time.time()
        self._lock()
        try:
            self.notes += sweep_once(self.out_dir.parent)
            with atomic_path(self.out_dir) as tmp:
                tmp.mkdir(parents=True)
                run = StageRun(tmp)
                yield run
                manifest = self._new_manifest(run, start)
                manifest.save(tmp)
            self.manifest, self._manifest_error = manifest, None
        finally:
            self._unlock()

    def _new_manifest(self, run: StageRun, start: float) -> Manifest:
        params = {k: v for k, v in self.params.items() if k not in self.places}
        inputs = {k: v for k, v in self.inputs.items() if k not in self.places}
        body = {"stage": self.name, "params": params, "inputs": inputs, "counts": run.counts}
        return Manifest.of_output(
            run.path,
            self.name,
            self.params,
            self.inputs,
            fingerprint=canonical_digest(body),
            counts=json.loads(_canonical(run.counts)),
            info=json.loads(_canonical(run.info)),
            duration_s=time.time() - start,
            places=sorted(self.places),
            warnings=run.warnings,
        )

    @property
    def built_warnings(self) -> tuple[str, ...]:
        """The warnings recorded when the folder was written (a skip reports them again)."""
        return tuple(self.manifest.warnings) if self.manifest is not None else ()

    def run(
        self,
        write: Callable[[StageRun], object],
        *,
        force: bool = False,
        info: Mapping[str, Any] | None = None,
        start: float | None = None,
    ) -> StageResult:
        """The stage's output, skipped when up to date (unless ``force``), else written by ``write``.

        Refuses an output folder that is not this stage's or cannot be written first (``check_output``,
        before any work). Skipped: the manifest's counts, the warnings recorded when it was built again
        (``info["warnings_when_built"]`` their number). Done: the counts and warnings ``write`` set,
        with its ``result_info`` / ``result_warnings``. ``info`` goes to the result both ways;
        ``elapsed_s`` counts from ``start`` (a ``time.perf_counter()`` before discovery; default now).
        """
        (result,) = Stage.run_together(
            [self], lambda runs: write(runs[0]), force=force, info=info, start=start
        )
        return result

    @staticmethod
    def run_together(
        stages: Sequence[Stage],
        write: Callable[[list[StageRun]], object],
        *,
        force: bool = False,
        info: Mapping[str, Any] | None = None,
        start: float | None = None,
    ) -> list[StageResult]:
        """``run`` of stages whose folders are made together, all or none (the baselines: one fit, a
        folder per baseline): skipped when every one is up to date (unless ``force``), else all written
        by one ``write`` call, given their ``StageRun`` in the order of ``stages``; each folder moves
        into place (with its manifest) only when ``write`` has returned. One result per stage."""
        start = time.perf_counter() if start is None else start
        for stage in stages:
            check_output(stage)
        try:
            current = not force and all(stage.up_to_date() for stage in stages)
        except BaseException:  # a later one unreadable: an earlier one found stale gives its lock back
            for stage in stages:
                stage._unlock()
            raise
        if current:
            return [stage._skipped(info, start) for stage in stages]
        with contextlib.ExitStack() as writing:
            runs = [writing.enter_context(stage.writing()) for stage in stages]
            write(runs)
        return [stage._done(run, info, start) for stage, run in zip(stages, runs, strict=True)]

    def _skipped(self, info: Mapping[str, Any] | None, start: float) -> StageResult:
        assert self.manifest is not None  # up to date: it was read
        built = self.built_warnings
        return StageResult(
            self.name,
            "skipped",
            self.out_dir,
            counts=self.manifest.counts,
            warnings=built,
            elapsed_s=time.perf_counter() - start,
            info={**(info or {}), "warnings_when_built": len(built)},
        )

    def _done(self, run: StageRun, info: Mapping[str, Any] | None, start: float) -> StageResult:
        return StageResult(
            self.name,
            "done",
            self.out_dir,
            counts=dict(run.counts),
            warnings=(*run.warnings, *run.result_warnings),
            elapsed_s=time.perf_counter() - start,
            info={**(info or {}), **run.result_info},
        )


def require_stage_output(folder: str | Path, stage: str | tuple[str, ...], hint: str) -> Manifest:
    """The manifest of a previous stage's output, or a DataError that says which command makes it."""
    folder = Path(folder)
    manifest = Manifest.load(folder)
    stages = (stage,) if isinstance(stage, str) else stage
    if manifest is None:
        raise DataError(f"no {'/'.join(stages)} output here; run `{hint}` first", path=folder)
    if manifest.stage not in stages:
        raise DataError(f"expected output of {'/'.join(stages)}, found {manifest.stage}", path=folder)
    return manifest


def refuse_foreign_folder(out_dir: str | Path, *, dataset: str | None = None, force: bool = False) -> None:
    """A stage replaces its whole output folder: refuse one that holds anything but a stage output.

    With ``dataset``, also refuse (unless ``force``) a track folder converted from another dataset, so
    that converting a second dataset into the default workspace does not silently replace the first.
    """
    out_dir = Path(out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / MANIFEST).exists():
        raise UsageError(
            "output folder exists and is not an sgpred stage output; choose a new one", path=out_dir
        )
    if dataset is None or force:
        return
    existing = Manifest.load(out_dir)
    other = None if existing is None else existing.params.get("dataset")
    if other not in (None, dataset):
        raise OptionError(
            "out",
            f"{out_dir} holds {other} tracks; converting {dataset} would replace them. Choose another "
            f"out folder (e.g. WORKSPACE/tracks-{dataset}) or workspace, or force to replace them",
        )


def track_stage_folders(
    in_dir: Path, out_dir: Path, *, needs: Path, flag: str, what: str
) -> tuple[Path, Path]:
    """The (input, output) folders of a stage that reads a track folder, checked before any work: the
    input holds ``needs``, the output is another folder and no user's (a stage replaces it whole)."""
    if not needs.exists():
        raise DataError(f"no track table here; run `sgpred convert ...` first (or give {flag})", path=in_dir)
    if in_dir.resolve() == out_dir.resolve():
        raise OptionError("out", f"must differ from the {what} folder")
    refuse_foreign_folder(out_dir)
    return in_dir, out_dir


def check_output(stage: Stage) -> None:
    """Before ``stage.up_to_date()`` and ``writing()`` (both lock and write beside the folder): refuse an
    output folder that holds another stage's output or that cannot be written (a file, a parent that is
    a file, no permission), in one line naming it."""
    if stage.manifest is not None and stage.manifest.stage != stage.name:
        raise UsageError(
            f"holds the output of {stage.manifest.stage}, not {stage.name}; choose another folder",
            path=stage.out_dir,
        )
    check_writable(stage.out_dir, folder=True)
