"""The executors: results in input order, and Ctrl-C on a process pool stops it without worker tracebacks."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sgpred.executor import make_executor

# Maps a slow function on two workers; a file says when the workers run. Ctrl-C must reach the parent as
# KeyboardInterrupt, and neither the workers nor the pool may print a traceback.
STALL = """
import sys, time
from pathlib import Path
from sgpred.executor import make_executor

def slow(item):
    Path(sys.argv[1], f"started-{item}").touch()
    time.sleep(60)
    return item

if __name__ == "__main__":
    try:
        list(make_executor(2).map(slow, range(4)))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
"""


@pytest.mark.parametrize("workers", [1, 2], ids=["serial", "process"])
def test_results_come_back_in_input_order(workers: int) -> None:
    # a library function: spawned workers import it by name (a test module is not importable there)
    assert list(make_executor(workers).map(math.factorial, range(7))) == [1, 1, 2, 6, 24, 120, 720]


def test_ctrl_c_stops_a_process_pool_without_worker_tracebacks(tmp_path: Path) -> None:
    script = tmp_path / "stall.py"
    script.write_text(STALL)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("started-*"))) < 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.strip() == "interrupted", err
