"""SIGTERM as an interruption, like Ctrl-C: what Slurm, Kubernetes and ``timeout`` send must unwind the
same way SIGINT does (workers and engines stopped, temporary folders removed, locks released), not kill
the process where it stands.

``terminate_as_interrupt()`` (the CLI's ``main``; a Ray driver) makes SIGTERM raise ``Terminated``, a
``KeyboardInterrupt``: every ``except KeyboardInterrupt`` and ``finally`` on the way out runs as for
Ctrl-C. ``exit_code`` is 130 for SIGINT and 143 (128 + SIGTERM) for SIGTERM. A SIGTERM that arrives again
while the first one unwinds is ignored, so the clean-up is not cut short with a second traceback.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: raised where Ctrl-C's KeyboardInterrupt would be."""


_received: set[int] = set()  # the signals received since the handler was installed


def _on_terminate(signum: int, frame: Any) -> None:
    if signum in _received:
        return  # already unwinding: let the clean-up finish
    _received.add(signum)
    raise Terminated


def pending() -> bool:
    """Whether SIGTERM arrived in this process (since ``terminate_as_interrupt`` began): a worker that
    died meanwhile was most likely stopped by the same signal (sent to the whole job), so it is not
    retried."""
    return bool(_received)


def install() -> bool:
    """Make SIGTERM raise ``Terminated`` in this process (from the main thread only; whether it did).
    Ctrl-C keeps Python's own handler: a second Ctrl-C still stops a clean-up that hangs."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGTERM, _on_terminate)
    return True


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM raises ``Terminated`` inside the block (see the module docstring); the handlers before it
    are restored after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGTERM)
    _received.clear()
    install()
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)
        _received.clear()


def exit_code(exc: BaseException | None = None) -> int:
    """143 for ``Terminated`` (or a SIGTERM received), else 130."""
    if isinstance(exc, Terminated) or signal.SIGTERM in _received:
        return EXIT_TERMINATED
    return EXIT_INTERRUPTED


class Interrupted(Exception):
    """An interruption its catcher already explained (what was kept, how to continue): the one line the
    CLI shows, and the exit code (130 or 143)."""

    def __init__(self, message: str, exit_code: int = EXIT_INTERRUPTED):
        super().__init__(message)
        self.message = message
        self.exit_code = exit_code
