"""Atomic writes: an interrupted stage never leaves a half-written file that a later stage would read.

``atomic_path`` builds an output under a temporary folder beside it, ``.<name>.tmp-<host>-<pid>-<random>``,
and renames it into place. A process killed outright (kill -9, power loss) leaves that folder behind;
the next atomic write into the same folder removes the temporary folders of processes of this host that
are gone (once per folder and process), and says so in a warning on the ``sgpred`` logger.

A write that fails for want of room (a full disk, an exhausted quota, a file-size limit) fails as one
``DiskFullError`` naming the output, whatever wrote it (``atomic_path`` maps the errno, and renames a
temporary path in the error to the output's path); the previous version of the output stays in place.
``save_torch`` is ``torch.save`` through ``atomic_path``.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import Any

from sgpred.errors import DataError, DiskFullError, SgpredError

log = logging.getLogger("sgpred")

# .<name>.tmp-<host tag>-<pid>-<random> (this module's) and .<name>.old-<pid> (sgpred 0.1's renames)
_TEMP_NAME = re.compile(r"^\..+\.(?:tmp-(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-[a-z0-9_]+|old-(?P<old>\d+))$")
_swept: set[str] = set()


def host_tag() -> str:
    """A short tag of this machine's name, so that a workspace on a shared disk keeps other hosts' temps."""
    return hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (one of another user counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(folder: str | Path) -> list[str]:
    """Remove the temporary outputs in ``folder`` left by processes of this host that are gone.

    Returns one message per removed folder (each also logged as a warning); a live process's temporary
    folder, another host's, and names this module did not make are left alone.
    """
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return []
    messages = []
    mine = host_tag()
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if match is None or (match["host"] is not None and match["host"] != mine):
            continue
        pid = int(match["pid"] or match["old"])
        if process_alive(pid):
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
        if not os.path.lexists(entry.path):
            messages.append(f"removed stale temporary folder {entry.path} (process {pid} is gone)")
    for message in messages:
        log.warning(message)
    return messages


def sweep_once(folder: str | Path) -> list[str]:
    """``remove_stale_temps(folder)`` the first time this process asks for ``folder``; later: nothing."""
    key = os.path.abspath(folder)
    if key in _swept:
        return []
    _swept.add(key)
    return remove_stale_temps(folder)


# errno -> (what ran out, what to do), as the one-line error says them
NO_ROOM = {
    errno.ENOSPC: ("the disk is full (No space left on device)", "free some space"),
    errno.EDQUOT: ("the disk quota is exhausted (Disk quota exceeded)", "free some of the quota"),
    errno.EFBIG: ("file too large for this process's file-size limit (ulimit -f)", "raise the limit"),
}


def no_room(exc: OSError, path: str | Path) -> DiskFullError | None:
    """The ``DiskFullError`` of a write to ``path`` that failed with ``exc`` for want of room; None when
    ``exc`` is another error."""
    if exc.errno not in NO_ROOM:
        return None
    what, todo = NO_ROOM[exc.errno]
    return DiskFullError(f"not written: {what}; {todo} and rerun (any previous version is kept)", path=path)


def _renamed(exc: SgpredError, tmp: Path, path: Path) -> SgpredError:
    """``exc`` naming ``path`` where it names a file under the temporary output ``tmp`` (an output
    written inside another one, as a shard inside the graphs folder): the path the user knows."""
    if exc.path is not None and (exc.path == str(tmp) or exc.path.startswith(f"{tmp}{os.sep}")):
        exc.path = str(path) + exc.path[len(str(tmp)) :]
    return exc


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, else delete it.

    Works for files and folders (an existing folder at ``path`` is replaced). Stale temporary outputs of
    dead processes in the same folder are removed first (see the module docstring). A write that fails
    for want of room raises a ``DiskFullError`` naming ``path`` (or the file under it); an sgpred error
    that names a file under the temporary path names it under ``path`` instead.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_once(path.parent)
        prefix = f".{path.name}.tmp-{host_tag()}-{os.getpid()}-"
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent))
    except OSError as exc:
        full = no_room(exc, path)
        if full is None:
            raise
        raise full from exc
    target = tmp / path.name
    try:
        yield target
        if not target.exists():
            raise FileNotFoundError(f"nothing was written to {target}")
        _rename_into_place(target, path, tmp)
    except SgpredError as exc:
        _renamed(exc, target, path)
        raise
    except OSError as exc:
        named = path if exc.filename is None else Path(os.fsdecode(exc.filename))
        full = no_room(exc, named)
        if full is None:
            raise
        raise _renamed(full, target, path) from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _rename_into_place(target: Path, path: Path, tmp: Path) -> None:
    """``target`` renamed onto ``path`` (a folder replacing a folder; a file where a folder is, or a
    folder where a file is: a DataError naming ``path``, not the temporary name)."""
    if path.is_dir() and target.is_dir():
        path.rename(tmp / ".previous")  # removed with the temporary folder
        target.rename(path)
    elif path.is_dir():
        raise DataError("is a folder; give a file name for this output", path=path)
    elif target.is_dir() and path.exists():
        raise DataError("is a file, not a folder; give a folder for this output", path=path)
    else:
        os.replace(target, path)


def save_torch(path: str | Path, obj: Any) -> None:
    """``torch.save(obj)`` to ``path``, atomically. torch's own file writer turns a failed write (a full
    disk) into a RuntimeError without its errno: then the same bytes are written through Python's file,
    which keeps it (and ``atomic_path`` says what ran out). Saving to the file itself, not a buffer,
    keeps the bytes what they were (torch names the archive inside after the file)."""
    import torch

    with atomic_path(path) as tmp:
        try:
            torch.save(obj, tmp)
        except RuntimeError:
            buffer = BytesIO()
            torch.save(obj, buffer)
            with open(tmp, "wb") as f:  # raises the OSError with its errno where the write cannot be done
                f.write(buffer.getbuffer())
            raise  # the bytes could be written: the fault was not the file system's


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def read_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text())


def check_writable(path: str | Path, *, folder: bool) -> Path:
    """Refuse, before any work, an output that cannot be written, with a DataError naming ``path``: a
    file where a folder is expected (``folder``) or a folder where a file is, a parent that is a file, or
    a parent folder in which nothing can be created (permissions, a read-only or special file system).

    Nothing is left behind: the nearest existing parent is probed with a temporary folder that is removed
    at once (the missing parents are made later, by :func:`atomic_path`).
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise DataError("is a file, not a folder; give a folder for this output", path=path)
    if not folder and path.is_dir():
        raise DataError("is a folder; give a file name for this output", path=path)
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"cannot be written: {parent} is a file, not a folder", path=path)
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".sgpred-probe-", dir=parent))
    except OSError as exc:
        raise DataError(f"cannot be written: {exc.strerror or exc} in {parent}", path=path) from exc
    return path
