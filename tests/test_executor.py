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
    deadline = time.monotonic() + 600  # a hang guard, not a time limit
    while len(list(tmp_path.glob("started-*"))) < 2:
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.strip() == "interrupted", err


# --- choosing the engine (no Ray needed) ---------------------------------------------------------------


def test_the_default_engine_follows_the_workers_unless_one_is_named() -> None:
    from sgpred.executor import ProcessPoolEngine, SerialExecutor, engine_scope

    assert isinstance(make_executor(1), SerialExecutor)
    assert isinstance(make_executor(3), ProcessPoolEngine)
    with engine_scope("serial"):
        assert isinstance(make_executor(3), SerialExecutor)
        with engine_scope(None):  # None leaves the default as it is
            assert isinstance(make_executor(3), SerialExecutor)
    assert isinstance(make_executor(3), ProcessPoolEngine)


def test_an_unknown_engine_is_an_option_error_by_key() -> None:
    from sgpred import api
    from sgpred.errors import OptionError

    with pytest.raises(OptionError) as err:
        api.build_graphs(workspace="never-made", executor="dask")
    assert str(err.value) == "executor: must be one of process, ray, serial, not 'dask'"


def test_ray_not_installed_is_one_usage_line(monkeypatch) -> None:
    from sgpred import executor
    from sgpred.errors import UsageError

    monkeypatch.setattr(executor, "ray_available", lambda: False)
    with pytest.raises(UsageError, match=r"^the ray executor needs Ray: pip install 'sgpred\[ray\]'"):
        executor.check_engine("ray")
    with pytest.raises(UsageError):
        list(make_executor(2, "ray").map(math.factorial, range(3)))


def test_the_cli_option_chooses_the_engine_for_the_session(tmp_path: Path, monkeypatch, capsys) -> None:
    from sgpred import api, executor
    from sgpred.cli import run

    api.synth("interaction", tmp_path / "raw", workspace=tmp_path, duration=1.0, vehicles=2, recordings=2)
    used: list[int] = []

    def spy(workers: int) -> executor.SerialExecutor:
        used.append(workers)
        return executor.SerialExecutor()

    monkeypatch.setitem(executor._ENGINES, "serial", spy)
    argv = [
        "-w",
        str(tmp_path),
        "-q",
        "convert",
        "interaction",
        str(tmp_path / "raw"),
        "--executor",
        "serial",
    ]
    assert run([*argv, "-j", "2"]) == 0, capsys.readouterr().err
    assert used == [2]
    assert isinstance(make_executor(2), executor.ProcessPoolEngine)  # the option was that invocation's
    assert run(["--executor", "dask", "dedup"]) == 2
    assert "--executor must be one of serial, process, ray, not 'dask'" in capsys.readouterr().err


def test_an_error_names_the_unit_by_its_scene_scenario_or_sequence() -> None:
    from types import SimpleNamespace

    from sgpred.executor import unit_name

    assert unit_name(SimpleNamespace(scene="DR_USA_Roundabout_FT_000", src="x.parquet")) == (
        "scene DR_USA_Roundabout_FT_000"
    )
    assert unit_name(SimpleNamespace(scenario=SimpleNamespace(scenario_id="0a1b"))) == "scenario 0a1b"
    assert unit_name(SimpleNamespace(seq=Path("pandaset/001"))) == "sequence pandaset/001"
    assert unit_name(SimpleNamespace(unit_name="recording 7")) == "recording 7"
    assert unit_name(3) == "int"
