"""The Ray engine on a local two-worker Ray (started once for the module; skipped without ray).

Outputs are byte-identical whichever engine wrote them; results stream back in input order; a worker that
dies is retried and then named in one line; a unit's DataError comes back as itself, untried again;
Ctrl-C cancels the outstanding tasks.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from sgpred import api  # noqa: E402
from sgpred.errors import DataError  # noqa: E402
from sgpred.executor import ExecutorError, RayEngine, connect_ray, make_executor  # noqa: E402

ENGINES = {"serial": 1, "process": 2, "ray": 2}  # engine -> workers

# Units for the failure tests travel by value: the workers cannot import this module.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

# Maps a slow function over four units on the running Ray (RAY_ADDRESS); a file says when a unit runs.
STALL = """
import sys, time
from pathlib import Path
from sgpred.executor import make_executor

def slow(item):
    folder, i = item
    Path(folder, f"started-{i}").touch()
    time.sleep(60)
    return i

if __name__ == "__main__":
    from sgpred import interrupts

    try:
        list(make_executor(2, "ray").map(slow, [(sys.argv[1], i) for i in range(4)]))
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (interrupts.Terminated)
        print("interrupted", file=sys.stderr)
        sys.exit(interrupts.exit_code(exc))
"""


@pytest.fixture(scope="module")
def local_ray() -> Iterator[str]:
    """A local Ray of two CPUs, started as the engine starts one; its address."""
    if ray.is_initialized():
        ray.shutdown()
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("RAY_ADDRESS", raising=False)
        connect_ray(2)
        yield ray.get_runtime_context().gcs_address
    ray.shutdown()


@pytest.fixture(scope="module")
def stage_outputs(local_ray: str, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Path]]:
    """engine -> {stage: output folder}: convert, dedup and build-graphs of two generated recordings,
    run with each engine (one workspace, so the lanes cache is built once)."""
    ws = tmp_path_factory.mktemp("engines")
    raw = ws / "raw"
    api.synth("interaction", raw, workspace=ws, duration=8.0, vehicles=5, pedestrians=1, recordings=2)
    outputs = {}
    for engine, workers in ENGINES.items():
        run = dict(workspace=ws, workers=workers, executor=engine)
        tracks, dedup, graphs = ws / f"tracks-{engine}", ws / f"dedup-{engine}", ws / f"graphs-{engine}"
        assert api.convert("interaction", raw, out=tracks, **run).status == "done"
        assert api.dedup(input=tracks, out=dedup, **run).status == "done"
        assert api.build_graphs(tracks=dedup, out=graphs, **run).status == "done"
        outputs[engine] = {"convert": tracks, "dedup": dedup, "build-graphs": graphs}
    return outputs


def _data_files(folder: Path) -> dict[str, bytes]:
    """Every data file of an output folder (the manifest holds clocks and paths: left out)."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.json" and p.suffix != ".pt"
    }


@pytest.mark.parametrize("stage", ["convert", "dedup", "build-graphs"])
@pytest.mark.parametrize("engine", ["process", "ray"])
def test_outputs_are_byte_identical_to_serial(stage_outputs, stage: str, engine: str) -> None:
    serial, other = stage_outputs["serial"][stage], stage_outputs[engine][stage]
    files = _data_files(serial)
    assert any(name.endswith(".parquet") for name in files)
    assert _data_files(other) == files


@pytest.mark.parametrize("engine", ["process", "ray"])
def test_graph_shards_are_equal_to_serial(stage_outputs, engine: str) -> None:
    import torch

    serial = stage_outputs["serial"]["build-graphs"] / "shards"
    shards = sorted(p.name for p in serial.glob("*.pt"))
    assert len(shards) == 2
    assert sorted(p.name for p in (stage_outputs[engine]["build-graphs"] / "shards").glob("*.pt")) == shards
    for name in shards:
        want = torch.load(serial / name, weights_only=True)
        got = torch.load(stage_outputs[engine]["build-graphs"] / "shards" / name, weights_only=True)
        assert got.keys() == want.keys()
        for key, value in want.items():
            same = torch.equal(got[key], value) if isinstance(value, torch.Tensor) else got[key] == value
            assert same, f"{name} [{key}]"


def test_the_cli_option_runs_build_graphs_on_ray(stage_outputs, capsys) -> None:
    from sgpred.cli import run

    serial = stage_outputs["serial"]["build-graphs"]
    ws = serial.parent
    out = ws / "graphs-ray-cli"
    argv = ["-w", ws, "--executor", "ray", "-j", "2", "-q", "build-graphs", "--tracks", ws / "dedup-ray"]
    assert run([str(a) for a in [*argv, "--out", out]]) == 0, capsys.readouterr().err
    assert _data_files(out) == _data_files(serial)
    assert [p.read_bytes() for p in sorted((out / "shards").glob("*.pt"))] == [
        p.read_bytes() for p in sorted((serial / "shards").glob("*.pt"))
    ]


def test_usage_errors_stay_one_line_beside_rays_click(capsys) -> None:
    # ray depends on a separate click; typer vendors its own: the CLI must catch typer's exceptions
    from sgpred.cli import run

    assert run(["--bogus"]) == 2
    err = capsys.readouterr().err
    assert "No such option: --bogus" in err and "Traceback" not in err


def _wait_for_release(item: tuple[str, int]) -> int:
    """Unit 3 waits (at most a minute) until the caller has seen the first result; -1 if it never did."""
    folder, i = item
    if i != 3:
        return i
    deadline = time.monotonic() + 60
    while not Path(folder, "first-result-seen").exists():
        if time.monotonic() > deadline:
            return -1
        time.sleep(0.05)
    return i


def test_results_stream_back_in_input_order(local_ray: str, tmp_path: Path) -> None:
    # unit 3 cannot finish until the first result has come back: a map that gathered every result
    # before yielding any would give -1 for it
    items = [(str(tmp_path), i) for i in range(5)]
    results = make_executor(2, "ray").map(_wait_for_release, items)
    assert next(results) == 0
    Path(tmp_path, "first-result-seen").touch()
    assert list(results) == [1, 2, 3, 4]


def _crash_once(item: tuple[str, int]) -> int:
    folder, i = item
    marker = Path(folder, f"crashed-{i}")
    if i == 1 and not marker.exists():
        marker.touch()
        os._exit(1)  # the worker dies: a system failure
    return i * 10


def test_a_task_whose_worker_died_is_retried(local_ray: str, tmp_path: Path) -> None:
    items = [(str(tmp_path), i) for i in range(3)]
    assert list(make_executor(2, "ray").map(_crash_once, items)) == [0, 10, 20]
    assert (tmp_path / "crashed-1").exists()


def _always_crash(item: tuple[str, int]) -> int:
    if item[1] == 1:
        os._exit(1)
    return item[1]


def test_a_task_that_keeps_failing_is_named_in_one_line(local_ray: str) -> None:
    with pytest.raises(ExecutorError) as err:
        list(RayEngine(2, max_retries=1).map(_always_crash, [("x", i) for i in range(3)]))
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("unit 2 of 3 (tuple) failed after 2 attempts: WorkerCrashedError"), message


def _bad_row(item: tuple[str, int]) -> int:
    folder, i = item
    Path(folder, f"try-{i}-{time.monotonic_ns()}").touch()
    if i == 1:
        raise DataError("speed is not a number", path="vehicle_tracks_000.csv", key="line 7")
    return i


def test_a_units_data_error_comes_back_as_itself_without_a_retry(local_ray: str, tmp_path: Path) -> None:
    with pytest.raises(DataError) as err:
        list(make_executor(2, "ray").map(_bad_row, [(str(tmp_path), i) for i in range(3)]))
    assert type(err.value) is DataError
    assert str(err.value) == "vehicle_tracks_000.csv [line 7]: speed is not a number"
    assert len(list(tmp_path.glob("try-1-*"))) == 1


@pytest.mark.parametrize(
    "signum, code, said",
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "interrupted")],
    ids=["int", "term"],
)
def test_ctrl_c_cancels_the_outstanding_tasks(
    local_ray: str, tmp_path: Path, signum: int, code: int, said: str
) -> None:
    # a second driver on the module's Ray (RAY_ADDRESS): Ctrl-C ends it with one line and frees the CPUs;
    # SIGTERM too, as the same KeyboardInterrupt, with 143 (not Ray's abort with a stack dump)
    script = tmp_path / "stall.py"
    script.write_text(STALL)
    env = {**os.environ, "RAY_ADDRESS": local_ray}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
    )
    deadline = time.monotonic() + 600  # a hang guard, not a time limit
    while len(list(tmp_path.glob("started-*"))) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signum)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert err.strip() == said, err
    deadline = time.monotonic() + 20
    while ray.available_resources().get("CPU", 0) < 2:
        assert time.monotonic() < deadline, "the cancelled tasks still hold the CPUs"
        time.sleep(0.2)
    assert len(list(tmp_path.glob("started-*"))) == 2  # units 3 and 4 never started
