"""Exceptions for bad input. The CLI turns each into one line and an exit code; library code only raises."""

from __future__ import annotations

from pathlib import Path


class SgpredError(Exception):
    """Base class: a problem with what the user gave us, not a bug.

    ``path`` names the offending file or folder, ``key`` the row, column, frame or key inside it.
    """

    exit_code = 1

    def __init__(self, message: str, *, path: str | Path | None = None, key: str | int | None = None):
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.key = key

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path
            if self.key is not None:
                where += f" [{self.key}]"
            where += ": "
        elif self.key is not None:
            where = f"[{self.key}]: "
        return f"{where}{self.message}"


class DataError(SgpredError):
    """Input data is missing, malformed or inconsistent (exit code 1)."""


class DiskFullError(DataError):
    """A file could not be written for want of room: a full disk (ENOSPC), an exhausted quota (EDQUOT)
    or a file-size limit (EFBIG: ``ulimit -f``). ``path`` names the file or folder that was not written;
    the previous version of it, written atomically, is still in place (sgpred.io.atomic_path)."""


class TrainingDiverged(SgpredError):
    """A training run stopped because its loss (or validation L1) became non-finite (exit code 1)."""


class SchemaError(DataError):
    """A table or artifact does not have the layout or version this sgpred expects."""


class UsageError(SgpredError):
    """The command line asks for something impossible (exit code 2)."""

    exit_code = 2


class OptionError(UsageError):
    """An option has the wrong type or value (exit code 2).

    ``key`` is the option's library name (``batch_size``); ``path`` the config file it came from, if any.
    The CLI shows a key without a file as its flag (``--batch-size``), so library code never words its
    messages for one front end.
    """

    def __init__(self, key: str, message: str, *, path: str | Path | None = None):
        super().__init__(message, path=path, key=key)

    def __reduce__(self) -> tuple:  # picklable, so that one raised in a worker process reaches the caller
        return (type(self), (self.key, self.message), self.__dict__)

    def __str__(self) -> str:
        if self.path is not None:
            return f"{self.path} [{self.key}]: {self.message}"
        return f"{self.key}: {self.message}"
