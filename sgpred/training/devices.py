"""Where a run computes: its device and its CPU threads.

Below the three that choose them: the training loop, the DDP ranks (sgpred.training.distributed: a
rank's GPU and its share of the cores) and sweeps (sgpred.training.sweep: runs side by side share the
cores).
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

from sgpred.errors import OptionError

if TYPE_CHECKING:
    import torch

LOAD_MARGIN = 0.5  # load average an idle machine shows (daemons, the shell) before the warning counts it


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def pick_device(name: str) -> torch.device:
    """The torch device ``--device`` names (auto: a GPU when torch sees one)."""
    import torch  # lazy: planning a sweep (sgpred run, api) imports this module without torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise OptionError("device", "cuda asked for, but torch sees no CUDA device")
    return torch.device(name)


MAX_AUTO_THREADS = 4


def auto_threads(batch_size: int | None = None) -> int:
    """The CPU threads a run gets by default: the cores this process may use, at most MAX_AUTO_THREADS;
    one for batch size 1, whose tensors are too small to split.

    Measured on 2 idle cores (docs/training.md): two threads train the default batch sizes 1.3-1.6x
    faster than one; batch size 1 was at best as fast (within 6%) and, interleaved in one process, 8-15%
    slower. More than 2 threads were not measured; the cap is a guess that the matrices here (about a
    thousand rows) gain little from more. Several trainings sharing the cores should each get
    ``--threads 1``: oversubscribed threads wait for each other.
    """
    if batch_size == 1:
        return 1
    return max(1, min(available_cores(), MAX_AUTO_THREADS))


def load_warning(
    threads: int, *, runs: int = 1, cores: int | None = None, load: float | None = None
) -> str | None:
    """The one-line warning when the machine's load average plus ``threads`` (this command's training
    threads, over ``runs`` runs) exceeds its cores; None when they fit, or when one thread is all it
    takes (nothing to lower). Measured (docs/training.md): two 2-thread trainings on 2 cores slow each
    other several times over."""
    cores = cores or available_cores()
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:  # no load average on this system
            return None
    if threads <= 1 or load + threads <= cores + LOAD_MARGIN:
        return None
    if runs == 1:
        what, hint = f"{threads} threads", f"--threads {max(1, math.floor(cores - load))}"
    else:
        what = f"{threads} threads ({runs} runs side by side)"
        hint = "--threads 1 or a smaller -j" if threads > runs else "a smaller -j (-j 1: one at a time)"
    return (
        f"the load average is {load:.1f} and this training adds {what} on {cores} cores: trainings "
        f"side by side slow each other down; try {hint}"
    )
