"""sgpred: semantic scene graphs from recorded traffic, and relation-based motion prediction."""

import logging as _logging
import os as _os

# OpenMP threads that wait passively (sleep) instead of spinning, unless the user chose otherwise. Set
# here, before any sgpred module imports torch, because OpenMP reads it once when torch loads it; so
# every command, spawned worker and torchrun rank inherits it. It changes no result (the same weights,
# bit for bit) and on a machine whose cores are busy makes a 2-thread step several times faster:
# spinning threads take the cores that the step's slowest thread waits for (docs/training.md, "Busy
# machines"). ``OMP_WAIT_POLICY=ACTIVE`` restores OpenMP's default.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# The library's warnings go to the ``sgpred`` logger and into each stage's ``StageResult.warnings``
# (sgpred.results.collected_warnings), never to the terminal by themselves: without a handler of its own,
# Python's last-resort handler would print them to stderr. The CLI and a user's logging config still
# see them.
_logging.getLogger("sgpred").addHandler(_logging.NullHandler())

__version__ = "0.1.0"
