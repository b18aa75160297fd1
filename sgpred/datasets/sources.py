"""Raw input files as the converters read them: plain, compressed (``.gz``, ``.zst``), or members of a zip
archive read in place.

A member of an archive is named by a path through it, ``DATA.zip/recorded_trackfiles/LOC/x.csv``: the
archive file followed by the member's name. Such a path has the folder structure of the dataset as
distributed (``parent``, ``name`` and ``stem`` mean what they mean on disk), names the data in error
messages, and is picklable, so a worker process opens the member itself. Nothing of an archive is written
to disk here: ``open_input`` decompresses a member into memory (``extract`` exists for files that a library
needs by path, such as maps for lanelet2; its caller chooses the folder).

Compression is told by the name's last suffix (``.gz`` gzip, ``.zst`` zstandard) and undone by pyarrow's
codecs, so a compressed file reads exactly as its decompressed twin.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO

import pyarrow as pa

from sgpred.errors import DataError

CODECS = {".gz": "gzip", ".zst": "zstd"}  # suffix -> pyarrow codec
ARCHIVE_SUFFIX = ".zip"


@dataclass(frozen=True)
class Member:
    """A file inside a zip archive: the archive on disk and the member's name in it (``/``-separated)."""

    archive: Path
    name: str


def is_archive(path: Path) -> bool:
    """A zip archive given as a dataset root (a ``.zip`` file)."""
    return path.suffix.lower() == ARCHIVE_SUFFIX and path.is_file()


def member_of(path: Path) -> Member | None:
    """The archive member ``path`` names, or None for a path on disk (or one that does not exist)."""
    if path.exists():
        return None
    for parent in path.parents:
        if is_archive(parent):
            return Member(parent, path.relative_to(parent).as_posix())
    return None


def codec_of(path: Path) -> str | None:
    """The pyarrow codec of a compressed file's name, None for an uncompressed one."""
    return CODECS.get(path.suffix.lower())


def codec_available(codec: str) -> bool:
    """Whether this pyarrow was built with ``codec`` (wheels have gzip and zstd)."""
    return bool(pa.Codec.is_available(codec))


def strip_suffixes(path: Path, *suffixes: str) -> str:
    """The file name less one compression suffix and then one of ``suffixes``, e.g. ``vehicle_tracks_000``
    for ``vehicle_tracks_000.csv.gz`` and ``.csv``."""
    name = path.name
    if codec_of(path) is not None:
        name = name[: -len(path.suffix)]
    for suffix in suffixes:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


# ----------------------------------------------------------------------------------------------- archives


@functools.lru_cache(maxsize=8)
def _listing(archive: str, *stat: int) -> dict[str, zipfile.ZipInfo]:
    try:
        with zipfile.ZipFile(archive) as zf:
            return {info.filename: info for info in zf.infolist() if not info.is_dir()}
    except (zipfile.BadZipFile, OSError) as exc:
        raise DataError(f"unreadable zip archive: {exc}", path=archive) from None


def listing(archive: Path) -> dict[str, zipfile.ZipInfo]:
    """The archive's files (member name -> its entry in the zip directory), read once per process."""
    st = archive.stat()  # a rewritten archive is read again
    return _listing(str(archive), st.st_ino, st.st_mtime_ns, st.st_size)


def _junk(name: str) -> bool:
    """macOS archive debris: ``__MACOSX/`` copies and ``._name`` resource forks."""
    parts = PurePosixPath(name).parts
    return "__MACOSX" in parts or parts[-1].startswith("._")


def walk_archive(archive: Path, match: Callable[[str], bool]) -> list[Path]:
    """The members of ``archive`` whose file name ``match``es, as paths through it, sorted by path."""
    return sorted(
        archive.joinpath(*PurePosixPath(name).parts)
        for name in listing(archive)
        if not _junk(name) and match(PurePosixPath(name).name)
    )


def is_source_file(path: Path) -> bool:
    """A file on disk or in an archive."""
    member = member_of(path)
    return path.is_file() if member is None else member.name in listing(member.archive)


def _read_member(member: Member) -> bytes:
    path = member.archive / member.name
    if member.name not in listing(member.archive):
        raise DataError("not in the archive", path=path)
    try:
        with zipfile.ZipFile(member.archive) as zf:
            return zf.read(member.name)
    except (zipfile.BadZipFile, NotImplementedError, OSError, EOFError) as exc:
        raise DataError(f"unreadable archive member: {exc}", path=path) from None


# ---------------------------------------------------------------------------------------------- reading


def open_input(path: Path) -> pa.NativeFile:
    """The decompressed bytes of a file on disk or in an archive, as a pyarrow input stream.

    DataError when the file is missing or compressed with a codec this pyarrow lacks.
    """
    member = member_of(path)
    if member is not None:
        raw: pa.NativeFile = pa.BufferReader(_read_member(member))
    elif path.is_file():
        raw = pa.OSFile(str(path))
    else:
        raise DataError("input not found", path=path)
    codec = codec_of(path)
    if codec is None:
        return raw
    if not codec_available(codec):
        raise DataError(f"this pyarrow cannot read {codec}-compressed files", path=path)
    return pa.CompressedInputStream(raw, codec)


def read_bytes(path: Path) -> bytes:
    """All decompressed bytes of a file (for small files and error paths); DataError when unreadable."""
    try:
        with open_input(path) as stream:
            return bytes(stream.read())
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"unreadable file: {exc}", path=path) from None


def first_line(path: Path, limit: int = 1 << 20) -> bytes:
    """The first line of a file, without its end; reads no more than needed of a large one (plain or
    gzip, on disk or in an archive: Python's zipfile and gzip decompress in small steps)."""
    try:
        member = member_of(path)
        if member is not None and codec_of(path) in (None, "gzip"):
            if member.name not in listing(member.archive):
                raise DataError("not in the archive", path=path)
            with zipfile.ZipFile(member.archive) as zf, zf.open(member.name) as fh:
                return _readline(fh, path, limit)
        if member is None and codec_of(path) == "gzip" and path.is_file():
            with open(path, "rb") as fh:
                return _readline(fh, path, limit)
        return _first_line(path, limit)
    except (OSError, EOFError, zipfile.BadZipFile, pa.ArrowException) as exc:
        raise DataError(f"unreadable file: {exc}", path=path) from None


def _readline(fh: IO[bytes], path: Path, limit: int) -> bytes:
    """The first line of an open file, decompressed when ``path`` names a gzip file."""
    if codec_of(path) == "gzip":
        with gzip.GzipFile(fileobj=fh) as gz:
            return gz.readline(limit).split(b"\n", 1)[0]
    return fh.readline(limit).split(b"\n", 1)[0]


def _first_line(path: Path, limit: int) -> bytes:
    chunks: list[bytes] = []
    with open_input(path) as stream:
        while sum(map(len, chunks)) < limit:
            chunk = bytes(stream.read(1 << 16))
            chunks.append(chunk)
            if not chunk or b"\n" in chunk:
                break
    return b"".join(chunks).split(b"\n", 1)[0]


# ------------------------------------------------------------------------------- fingerprints, extraction


def member_fingerprint(path: Path) -> str | None:
    """A fingerprint of an archive member from the zip directory (name, size, CRC-32), None for a path on
    disk. Cheap: nothing is decompressed."""
    member = member_of(path)
    return None if member is None else _fingerprint(member)


def _fingerprint(member: Member) -> str:
    info = listing(member.archive).get(member.name)
    if info is None:
        raise DataError("not in the archive", path=member.archive / member.name)
    text = f"{member.name}\0{info.file_size}\0{info.CRC:08x}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def extract(path: Path, folder: Path) -> Path:
    """An archive member copied as it is to ``folder/<fingerprint>/<name>`` (once: a later call finds it
    there), for libraries that need a file path. The folder is named by the member's fingerprint, so a
    changed member never reuses an old copy."""
    member = member_of(path)
    if member is None:
        raise ValueError(f"{path} is not an archive member")
    target = Path(folder) / _fingerprint(member) / path.name
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_bytes(_read_member(member))
    os.replace(tmp, target)
    return target
