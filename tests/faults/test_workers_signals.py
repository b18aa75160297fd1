"""Faults of the machine around the parallel stages, with real processes and real signals on small
generated data: a process-pool worker killed with SIGKILL (retried once, else one line naming its scene),
SIGTERM and SIGINT to a running stage (as ``timeout``, Slurm and a terminal send them: 143 / 130, one line,
``--json`` status "interrupted", nothing half-written, no lock, and no process of the run left alive),
and a Ray cluster that does not answer.

Each command runs as a subprocess of a driver script (``DRIVER``) that makes the stage faulty as the
FAULT variable says: the driver is a file, so the pool's spawned workers and DDP's ranks import it too
and run the faulty unit. Every process of a run carries the environment variable ``MARKER`` (inherited
from the driver), which is how the leftovers are found: processes re-parented to init included.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

MARKER = "SGPRED_FAULT_TEST"
SCENES = [f"SYN_Merge_Crossing_00{i}" for i in range(3)]
LEFTOVER = (".*.tmp-*", ".*.lock", ".*.old-*", ".sgpred-probe-*")
FAST_TRAIN = ("train", "--name", "cut", "--epochs", "2", "--threads", "1", "--batch-size", "16")
INTERRUPTED = "interrupted; no partial output was kept"

DRIVER = """
import os, signal, sys, time
from pathlib import Path

import sgpred.dedup
import sgpred.scene.stage
import sgpred.training.distributed
import sgpred.training.loop

FAULT, DIR = os.environ["FAULT"], Path(os.environ["FAULT_DIR"])
real_build = sgpred.scene.stage.build_scene
real_dedup = sgpred.dedup.dedup_job
real_step = sgpred.training.loop.train_step
real_ddp_step = sgpred.training.distributed.ddp_step


def stall():
    (DIR / f"started-{os.getpid()}").touch()
    time.sleep(120)


def faulty(job):  # in a pool worker, before a unit of build-graphs or dedup: as FAULT says
    if FAULT == "kill-once" and not (DIR / "killed").exists():
        (DIR / "killed").touch()
        os.kill(os.getpid(), signal.SIGKILL)
    if FAULT == f"kill {job.scene}":
        os.kill(os.getpid(), signal.SIGKILL)
    if FAULT == "stall":
        stall()


def build_scene(job):
    faulty(job)
    return real_build(job)


def dedup_job(job):
    faulty(job)
    return real_dedup(job)


def in_epoch_2():  # the run's last.pt holds epoch 1
    return FAULT == "stall" and any(DIR.parent.glob("ws/runs/cut/last.pt"))


def train_step(*args, **kwargs):
    if in_epoch_2():
        stall()
    return real_step(*args, **kwargs)


def ddp_step(*args, **kwargs):
    if in_epoch_2():
        stall()
    return real_ddp_step(*args, **kwargs)


sgpred.scene.stage.build_scene = build_scene
sgpred.dedup.dedup_job = dedup_job
sgpred.training.loop.train_step = train_step
sgpred.training.distributed.ddp_step = ddp_step

if __name__ == "__main__":
    from sgpred.cli import main

    sys.argv = ["sgpred", *sys.argv[1:]]
    main()
"""


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A workspace with three generated recordings converted (tracks/) and their graphs (graphs/)."""
    from sgpred import api

    ws = tmp_path_factory.mktemp("faults") / "ws"
    raw = ws / "synth" / "interaction"
    api.synth("interaction", raw, duration=8.0, vehicles=5, pedestrians=1, recordings=3)
    api.convert("interaction", raw, workspace=ws)
    api.build_graphs(workspace=ws)
    return ws


@pytest.fixture
def run_env(tmp_path: Path) -> Iterator[dict[str, str]]:
    """The environment of a run: its marker, the fault folder; after the test, no process of it alive."""
    marker = uuid.uuid4().hex
    (tmp_path / "fault").mkdir()
    env = {**os.environ, MARKER: marker, "FAULT_DIR": str(tmp_path / "fault"), "SGPRED_NO_PROGRESS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path.cwd()), os.environ.get("PYTHONPATH")]))
    env.pop("RAY_ADDRESS", None)
    yield env
    for pid in _alive(marker):  # a failed test leaves nothing running either
        os.kill(pid, signal.SIGKILL)


def _workspace(prepared: Path, tmp_path: Path, without: tuple[str, ...] = ()) -> Path:
    ws = tmp_path / "ws"
    shutil.copytree(prepared, ws)
    for name in without:
        shutil.rmtree(ws / name)
    return ws


def _start(tmp_path: Path, env: dict[str, str], fault: str, *args: object) -> subprocess.Popen:
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    return subprocess.Popen(
        [sys.executable, str(driver), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**env, "FAULT": fault},
        start_new_session=True,  # its own process group, as a job's: a group signal reaches only it
    )


def _alive(marker: str) -> list[int]:
    """The live processes (not zombies) whose environment holds ``MARKER=marker``."""
    found = []
    needle = f"{MARKER}={marker}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            found.append(int(entry.name))
    return found


def _assert_nothing_left_running(env: dict[str, str], wait_s: float = 20.0) -> None:
    """No process of the run alive (workers, ranks, the resource tracker, Ray's) within ``wait_s``."""
    deadline = time.monotonic() + wait_s
    while (pids := _alive(env[MARKER])) and time.monotonic() < deadline:
        time.sleep(0.2)
    cmdlines = [Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120] for pid in pids]
    assert not pids, f"left running: {cmdlines}"


def _assert_no_leftovers(ws: Path) -> None:
    left = [p for pattern in LEFTOVER for p in ws.rglob(pattern)]
    assert not left, left


def _one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _wait_started(proc: subprocess.Popen, folder: Path, count: int, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while len(list(folder.glob("started-*"))) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the stage never got to its units"
        time.sleep(0.05)


# --- a worker that dies ------------------------------------------------------------------------------------


def test_a_killed_pool_worker_is_retried_once_and_the_stage_finishes(prepared, tmp_path, run_env) -> None:
    ws = _workspace(prepared, tmp_path, without=("graphs",))
    proc = _start(tmp_path, run_env, "kill-once", "-w", ws, "-j", "2", "--json", "build-graphs")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0 and err == "", err  # under --json the warning is in the object
    obj = json.loads(out)
    assert (obj["status"], obj["exit_code"]) == ("done", 0)
    line = next(w for w in obj["warnings"] if "worker" in w)
    assert line.startswith("unit ") and "(scene SYN_Merge_Crossing_00" in line, line
    assert "its worker process was killed by signal 9 (SIGKILL); running the" in line, line
    assert sorted(p.stem for p in (ws / "graphs" / "shards").glob("*.pt")) == SCENES
    assert (tmp_path / "fault" / "killed").exists()
    _assert_no_leftovers(ws)
    _assert_nothing_left_running(run_env)


@pytest.mark.parametrize(
    "stage, out", [("build-graphs", "graphs"), ("dedup", "tracks-dedup")], ids=["build-graphs", "dedup"]
)
def test_a_worker_killed_again_is_one_line_naming_its_scene(prepared, tmp_path, run_env, stage, out) -> None:
    ws = _workspace(prepared, tmp_path, without=("graphs",))
    proc = _start(tmp_path, run_env, f"kill {SCENES[1]}", "-w", ws, "-j", "2", stage)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert "Traceback" not in err and len(lines) == 2, err  # the retry's warning, then the error
    assert lines[1] == (
        f"error: unit 2 of 3 (scene {SCENES[1]}) failed after 2 attempts: its worker process was killed "
        "by signal 9 (SIGKILL)"
    ), err
    assert lines[0].startswith(f"warning: unit 2 of 3 (scene {SCENES[1]}): its worker process was killed")
    assert not (ws / out).exists()
    _assert_no_leftovers(ws)
    _assert_nothing_left_running(run_env)


POOL = """
import os, signal, sys, time
from pathlib import Path
from sgpred.executor import make_executor

DIR = Path(sys.argv[1])

def unit(i):  # no torch here: a worker starts in a fraction of a second
    (DIR / f"started-{i}").touch()
    time.sleep(120)

if __name__ == "__main__":
    list(make_executor(2).map(unit, range(4)))
"""


def test_the_workers_of_a_pool_die_with_a_parent_killed_outright(tmp_path, run_env) -> None:
    # kill -9 leaves the parent no chance to clean up: its workers end themselves (and then the
    # resource tracker, whose pipe they held open)
    script = tmp_path / "pool.py"
    script.write_text(POOL)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "fault")], env=run_env, start_new_session=True
    )
    _wait_started(proc, tmp_path / "fault", 2)
    proc.kill()
    proc.wait(timeout=30)
    _assert_nothing_left_running(run_env)


# --- SIGTERM and SIGINT ------------------------------------------------------------------------------------

PARENT, GROUP = "parent", "group"  # the signal to the sgpred process alone (timeout), or to its group


def _signal(proc: subprocess.Popen, signum: int, to: str) -> None:
    if to == PARENT:
        proc.send_signal(signum)
    else:  # as a terminal's Ctrl-C or Slurm's scancel: every process of the job
        os.killpg(proc.pid, signum)


@pytest.mark.parametrize(
    "args, signum, to, started",
    [
        (("-j", "2", "build-graphs"), signal.SIGTERM, PARENT, 2),
        (("-j", "2", "build-graphs"), signal.SIGTERM, GROUP, 2),
        (("-j", "2", "build-graphs"), signal.SIGINT, GROUP, 2),
        (FAST_TRAIN, signal.SIGTERM, PARENT, 1),
        (FAST_TRAIN, signal.SIGINT, GROUP, 1),
        ((*FAST_TRAIN, "--nproc", "2"), signal.SIGTERM, PARENT, 1),  # rank 1 may wait in a collective
    ],
    ids=["pool-term", "pool-term-group", "pool-int", "train-term", "train-int", "ddp-term"],
)
def test_sigterm_and_sigint_end_the_stage_its_workers_and_its_lock(
    prepared, tmp_path, run_env, args, signum, to, started
) -> None:
    ws = _workspace(prepared, tmp_path, without=() if "train" in args else ("graphs",))
    before = sorted(p.relative_to(ws) for p in ws.rglob("*"))
    proc = _start(tmp_path, run_env, "stall", "-w", ws, "--json", *args)
    _wait_started(proc, tmp_path / "fault", started)
    _signal(proc, signum, to)
    out, err = proc.communicate(timeout=120)
    code = 128 + signum
    assert proc.returncode == code, err
    line = _one_line(err)
    if "train" in args:
        assert line == "interrupted; last.pt holds epoch 1: continue with the same command and --resume"
    else:
        assert line == INTERRUPTED
        assert sorted(p.relative_to(ws) for p in ws.rglob("*")) == before  # no graphs/, nothing else
    obj = json.loads(out)
    assert obj["stage"] == ("train" if "train" in args else "build-graphs")
    assert (obj["status"], obj["exit_code"], obj["error"]) == ("interrupted", code, line)
    _assert_no_leftovers(ws)
    _assert_nothing_left_running(run_env)
    if args == FAST_TRAIN and signum == signal.SIGTERM:  # resumable: --resume finishes it from last.pt
        resumed = _start(tmp_path, run_env, "", "-w", ws, "-q", *args, "--resume")
        _, err = resumed.communicate(timeout=300)
        assert resumed.returncode == 0, err
        summary = json.loads((ws / "runs" / "cut" / "metrics.json").read_text())["summary"]
        assert summary["finished"] and summary["epochs_run"] == 2


def test_json_carries_the_status_and_exit_code_of_every_exit_path(sgpred_cli, tmp_path) -> None:
    # done and skipped (exit 0), an error (1), and a command that ends with an exit code of its own
    ws = tmp_path / "ws"
    synth = ("-w", ws, "--json", "synth", "interaction", "--duration", "2")
    for status in ("done", "skipped"):
        code, out, _ = sgpred_cli(*synth)
        assert (code, json.loads(out)["status"], json.loads(out)["exit_code"]) == (0, status, 0)
    code, out, _ = sgpred_cli("-w", ws, "--json", "build-graphs", "--tracks", tmp_path / "none")
    assert (code, json.loads(out)["status"], json.loads(out)["exit_code"]) == (1, "error", 1)
    code, out, _ = sgpred_cli("-w", ws, "--json", "--ray-timeout", "0", "build-graphs")
    assert (code, json.loads(out)["status"], json.loads(out)["exit_code"]) == (2, "error", 2)
    assert json.loads(out)["error"] == "--ray-timeout must be positive, got 0"


# --- Ray ---------------------------------------------------------------------------------------------------


def _free_loopback_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_ray_address_nothing_listens_on_is_one_line_within_the_timeout(prepared, tmp_path, run_env) -> None:
    pytest.importorskip("ray")
    ws = _workspace(prepared, tmp_path, without=("graphs",))
    env = {**run_env, "RAY_ADDRESS": f"127.0.0.1:{_free_loopback_port()}"}
    start = time.monotonic()
    args = ("-w", ws, "--executor", "ray", "-j", "2", "--ray-timeout", "2", "build-graphs")
    proc = _start(tmp_path, env, "", *args)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    line = _one_line(err)
    assert line.startswith(f"error: the Ray cluster at RAY_ADDRESS={env['RAY_ADDRESS']} does not answer"), (
        line
    )
    assert time.monotonic() - start < 60
    assert not (ws / "graphs").exists()
    _assert_no_leftovers(ws)
    _assert_nothing_left_running(run_env)


@pytest.mark.parametrize(
    "signum, to", [(signal.SIGTERM, PARENT), (signal.SIGINT, GROUP)], ids=["term", "int"]
)
def test_an_interrupted_driver_of_a_local_ray_leaves_none_of_rays_processes(
    prepared, tmp_path, run_env, signum, to
) -> None:
    pytest.importorskip("ray")
    ws = _workspace(prepared, tmp_path, without=("graphs",))
    proc = _start(tmp_path, run_env, "stall", "-w", ws, "--executor", "ray", "-j", "2", "build-graphs")
    _wait_started(proc, tmp_path / "fault", 2)
    _signal(proc, signum, to)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    assert _one_line(err) == INTERRUPTED
    assert not (ws / "graphs").exists()
    _assert_no_leftovers(ws)
    _assert_nothing_left_running(run_env, wait_s=60)  # the raylet, the GCS, its workers and agents
