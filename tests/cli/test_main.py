"""The entry point and the shared output layer: help, global options anywhere, --json, -v, plain progress,
one-line errors (library, file system, Ctrl-C) with their exit codes, stale temporary folders, the lock."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from sgpred.cli import app, hoist_global_options
from sgpred.cli._common import PlainProgress
from sgpred.io import host_tag


def _one_error_line(code: int, err: str, expected: int = 1) -> str:
    assert code == expected, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_help_shows_defaults_no_bool_metavar_and_upper_case_arguments(sgpred_cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    code, out, _ = sgpred_cli("train", "--help")
    assert code == 0
    epochs = next(line for line in out.splitlines() if "│ --epochs" in line)
    assert "[default: 200]" in epochs
    assert "[default: WORKSPACE/graphs]" in out and "<bool>" not in out
    for args, usage in [
        (("convert", "interaction", "--help"), "Usage: sgpred convert interaction [OPTIONS] ROOT"),
        (("synth", "interaction", "--help"), "Usage: sgpred synth interaction [OPTIONS] [OUT]"),
        (("eval", "--help"), "Usage: sgpred eval [OPTIONS] [RUN]..."),
        (("baselines", "--help"), "[default: WORKSPACE/runs]"),
    ]:
        code, out, _ = sgpred_cli(*args)
        assert code == 0 and usage in out, out
        assert "{" not in out.split("\n", 3)[1] and "<bool>" not in out
    code, out, _ = sgpred_cli("render", "--help")
    assert "Usage: sgpred render [OPTIONS] SCENE" in out and "{scene}" not in out
    code, out, _ = sgpred_cli("--help")
    assert "--install-completion" in out and "--json" in out and "--no-wait" in out


def test_global_options_after_the_stage_name_unless_the_stage_has_its_own():
    cli = typer.main.get_command(app)
    assert hoist_global_options(cli, ["build-graphs", "-w", "work", "-j2", "--force", "-v"]) == (
        ["-w", "work", "-j2", "-v", "build-graphs", "--force"],
        "build-graphs",
    )
    args, name = hoist_global_options(cli, ["-q", "train", "--seed", "3", "--json", "--name", "-v"])
    assert args == ["-q", "--json", "train", "--seed", "3", "--name", "-v"] and name == "train"
    args, name = hoist_global_options(cli, ["synth", "interaction", "out", "--seed=4", "--workspace=w"])
    assert args == ["--workspace=w", "synth", "interaction", "out", "--seed=4"]
    assert name == "synth interaction"


def test_global_options_work_after_the_stage_name(sgpred_cli, tmp_path: Path):
    code, _, err = sgpred_cli("synth", "interaction", "--duration", "2", "-w", tmp_path / "ws", "-q")
    assert code == 0, err
    assert (tmp_path / "ws" / "synth" / "interaction" / "manifest.json").exists()


def test_json_prints_one_object_and_nothing_else_on_stdout(sgpred_cli, tmp_path: Path):
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", ws, "--json", "synth", "interaction", "--duration", "2")
    assert code == 0, err
    assert len(out.splitlines()) == 1
    obj = json.loads(out)
    assert obj["stage"] == "synth-interaction" and obj["status"] == "done"
    assert obj["output"] == str(ws / "synth" / "interaction") and obj["counts"]["vehicles"] >= 0
    assert obj["warnings"] == [] and obj["elapsed_s"] > 0 and obj["info"]["seed"] == 0
    code, out, _ = sgpred_cli("-w", ws, "synth", "interaction", "--duration", "2", "--json")
    assert code == 0 and json.loads(out)["status"] == "skipped"
    code, out, err = sgpred_cli("-w", ws, "--json", "build-graphs", "--tracks", tmp_path / "none")
    line = _one_error_line(code, err)
    assert json.loads(out) == {
        "stage": "build-graphs",
        "status": "error",
        "exit_code": 1,
        "error": line.removeprefix("error: "),
        "warnings": [],
    }


def test_verbose_shows_every_count_the_manifest_and_the_time(sgpred_cli, tmp_path: Path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    code, out, _ = sgpred_cli("-w", tmp_path, "synth", "interaction", "--duration", "2")
    assert code == 0 and "manifest" not in out
    code, out, _ = sgpred_cli("-w", tmp_path, "-v", "synth", "interaction", "--duration", "2")
    assert code == 0 and "skipped" in out
    assert str(tmp_path / "synth" / "interaction" / "manifest.json") in out and "vehicle_rows" in out


def test_plain_progress_one_line_per_epoch_and_per_finished_task(capsys, monkeypatch):
    clock = iter(range(0, 1000, 2))  # every report two seconds later
    monkeypatch.setattr(time, "monotonic", lambda: float(next(clock)))
    report = PlainProgress(interval=5.0)
    report("train single", 0, 3, "100 train / 20 val samples")
    for epoch in (1, 2, 3):
        for batch in range(5):
            report("batches", batch, 4)
        report("batches", 4, 4)
        report("batches", 0, 4)
        report("train single", epoch, 3, f"train L1 0.{epoch}  val L1 0.{epoch}  lr 1.0e-03")
    report.flush()
    for i in range(4):
        report("build-graphs", i, 3)
    report.flush()
    lines = capsys.readouterr().err.splitlines()
    epochs = [line for line in lines if line.startswith("train single")]
    assert len(epochs) == 4 and epochs[2].startswith(
        "train single 2/3: train L1 0.2  val L1 0.2  lr 1.0e-03 ("
    )
    assert epochs[2].endswith(" s)")
    assert not any(line.startswith("batches 4/4 done") for line in lines)  # a batch count per epoch
    assert lines[-1] == "build-graphs 3/3 done (6.0 s)"
    assert len(lines) <= 4 + 6 + 1  # at most one periodic line per task every 5 s


def test_plain_progress_off_with_quiet(sgpred_cli, tmp_path: Path, monkeypatch):
    monkeypatch.delenv("SGPRED_NO_PROGRESS", raising=False)
    code, _, err = sgpred_cli("-w", tmp_path / "a", "synth", "interaction", "--duration", "2")
    assert code == 0 and "synth interaction 1/1 done (" in err
    code, _, err = sgpred_cli("-w", tmp_path / "b", "-q", "synth", "interaction", "--duration", "2")
    assert code == 0 and err == ""


@pytest.mark.parametrize(
    "args",
    [
        ("synth", "interaction"),
        ("convert", "interaction", "{data}"),
        ("build-graphs",),
        ("train", "--epochs", "1"),
        ("render", "s", "0"),
        ("demo",),
    ],
    ids=lambda a: a[0],
)
def test_a_workspace_that_is_a_file_is_one_line_and_exit_1(sgpred_cli, tmp_path: Path, synth_tracks, args):
    ws = tmp_path / "ws"
    ws.write_text("not a folder")
    args = [a.replace("{data}", str(synth_tracks / "raw")) for a in args]
    code, out, err = sgpred_cli("-w", ws, *args)
    line = _one_error_line(code, err)
    assert line.startswith("error: ") and str(ws) in line
    assert ws.read_text() == "not a folder"


def test_file_system_errors_are_one_line_naming_the_path(sgpred_cli, tmp_path: Path, monkeypatch):
    from sgpred import api

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "ws" / "synth"))

    monkeypatch.setattr(api, "synth", denied)
    code, _, err = sgpred_cli("-w", tmp_path / "ws", "synth", "interaction")
    assert _one_error_line(code, err) == f"error: {tmp_path / 'ws' / 'synth'}: Permission denied"


def test_a_stale_temporary_folder_is_removed_and_said(sgpred_cli, tmp_path: Path, synth_tracks):
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    ws = tmp_path / "ws"
    shutil.copytree(synth_tracks, ws)
    stale = ws / f".graphs.tmp-{host_tag()}-{proc.pid}-abcd1234"
    (stale / "graphs" / "shards").mkdir(parents=True)
    live = ws / f".graphs.tmp-{host_tag()}-{os.getppid()}-efgh5678"
    live.mkdir()
    code, out, err = sgpred_cli("-w", ws, "build-graphs")
    assert code == 0, err
    assert not stale.exists() and live.exists()
    assert f"removed stale temporary folder {stale} (process {proc.pid} is gone)" in " ".join(err.split())
    code, out, err = sgpred_cli("-w", ws, "--json", "build-graphs", "--force")  # said once, not again
    assert code == 0 and not any("stale" in w for w in json.loads(out)["warnings"])


def test_a_corrupt_manifest_says_force_and_force_rebuilds(sgpred_cli, tmp_path: Path, synth_tracks):
    ws = tmp_path / "ws"
    shutil.copytree(synth_tracks, ws)
    assert sgpred_cli("-w", ws, "build-graphs")[0] == 0
    manifest = ws / "graphs" / "manifest.json"
    manifest.write_text(manifest.read_text()[:40])
    code, _, err = sgpred_cli("-w", ws, "build-graphs")
    line = _one_error_line(code, err)
    assert "unreadable manifest" in line and "--force" in line and str(manifest) in line
    code, _, err = sgpred_cli("-w", ws, "build-graphs", "--force")
    assert code == 0, err
    assert json.loads(manifest.read_text())["stage"] == "build-graphs"


def test_a_truncated_shard_or_a_deleted_index_means_rebuild(sgpred_cli, tmp_path: Path, synth_tracks):
    ws = tmp_path / "ws"
    shutil.copytree(synth_tracks, ws)
    assert sgpred_cli("-w", ws, "build-graphs")[0] == 0
    shard = next((ws / "graphs" / "shards").iterdir())
    good = shard.read_bytes()
    shard.write_bytes(good[: len(good) // 2])
    code, out, err = sgpred_cli("-w", ws, "build-graphs")
    assert code == 0 and "skipped" not in out
    assert f"{shard} changed since it was written; rebuilding" in " ".join(err.split())
    assert shard.read_bytes() == good
    (ws / "graphs" / "index.parquet").unlink()
    code, out, err = sgpred_cli("-w", ws, "--json", "build-graphs")
    obj = json.loads(out)
    assert (
        obj["status"] == "done"
        and f"{ws / 'graphs' / 'index.parquet'} is missing; rebuilding" in obj["warnings"]
    )


HOLD = """
import sys, time
from pathlib import Path
from sgpred.workspace import output_lock
with output_lock(sys.argv[1]):
    Path(sys.argv[2]).write_text("held")
    time.sleep(30)
"""


def test_no_wait_fails_in_one_line_while_another_sgpred_writes(sgpred_cli, tmp_path: Path):
    out = tmp_path / "ws" / "synth" / "interaction"
    ready = tmp_path / "ready"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(ready)])
    try:
        deadline = time.monotonic() + 30
        while not ready.exists():
            assert holder.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        code, _, err = sgpred_cli(
            "-w", tmp_path / "ws", "--no-wait", "synth", "interaction", "--duration", "2"
        )
        line = _one_error_line(code, err)
        assert (
            line
            == f"error: {out}: another sgpred (pid {holder.pid}) is writing this folder; try again when it ends"
        )
    finally:
        holder.kill()
        holder.wait()
    assert not out.exists()


# --- Ctrl-C: a subprocess of the real entry point, interrupted while a stage writes -----------------------

STALL = """
import sys, time
from pathlib import Path
from sgpred import api
from sgpred.workspace import Stage

ready, ws, mode = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]

def stall(*args, **kwargs):  # a stage that writes its output folder, slowly
    with Stage(ws / "graphs", "build-graphs", {}, {}).writing() as run:
        (run.path / "half.txt").write_text("half")
        ready.write_text("ready")
        time.sleep(60)

def slow_index(*args, **kwargs):  # the real build-graphs, stalled after its shards are written
    ready.write_text("ready")
    time.sleep(60)

if mode == "stub":
    for name in ("build_graphs", "convert", "train", "evaluate", "synth"):
        setattr(api, name, stall)
else:
    import sgpred.scene.stage

    sgpred.scene.stage.write_index = slow_index
from sgpred.cli import main

sys.argv = ["sgpred", "-w", str(ws), *sys.argv[4:]]
main()
"""


def _interrupt(tmp_path: Path, ws: Path, mode: str, *args: str) -> tuple[int, str]:
    """Run ``sgpred -w WS ARGS`` (``mode`` "stub": every stage function stalls in its write; "real": the
    real stages, build-graphs stalling), send SIGINT once it writes; (exit code, stderr)."""
    ready = tmp_path / "ready"
    env = {**os.environ, "SGPRED_NO_PROGRESS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-c", STALL, str(ready), str(ws), mode, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 600  # a guard against a hang, not a time limit: a loaded machine is slow
    while not ready.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.parametrize(
    "args",
    [("build-graphs",), ("convert", "interaction", "raw"), ("train",), ("eval",), ("demo",)],
    ids=lambda a: a[0],
)
def test_ctrl_c_in_any_stage_is_one_line_exit_130_and_nothing_half_written(tmp_path: Path, args):
    ws = tmp_path / "ws"
    code, err = _interrupt(tmp_path, ws, "stub", *args)
    line = _one_error_line(code, err, expected=130)
    assert line.startswith("interrupted")
    assert not ws.exists() or [p.name for p in ws.iterdir()] == []


def test_ctrl_c_in_the_real_build_graphs(tmp_path: Path, synth_tracks):
    ws = tmp_path / "ws"
    shutil.copytree(synth_tracks, ws)
    code, err = _interrupt(tmp_path, ws, "real", "build-graphs")
    assert _one_error_line(code, err, expected=130) == "interrupted; no partial output was kept"
    left = sorted(p.name for p in ws.iterdir())
    assert left == [
        "cache",
        "raw",
        "tracks",
    ]  # no graphs/, no .graphs.tmp-*, no lock (the lanes cache is kept)


def test_a_command_writing_data_to_stdout_sends_summaries_to_stderr(capsys):
    from sgpred.cli._common import AppState, activate, cli_session, reserve_stdout, summary
    from sgpred.errors import UsageError

    with cli_session():
        activate(AppState.create(workspace=None, seed=0, workers=1, quiet=True, verbose=False))
        reserve_stdout("--out -")
        summary("eval", {"runs": 2})
    captured = capsys.readouterr()
    assert captured.out == "" and "runs" in captured.err
    with cli_session():
        activate(
            AppState.create(workspace=None, seed=0, workers=1, quiet=True, verbose=False, json_output=True)
        )
        with pytest.raises(UsageError, match="--json and --out - both write to standard output"):
            reserve_stdout("--out -")


def test_nested_command_lines_inherit_the_global_flags(sgpred_cli, tmp_path: Path, monkeypatch):
    from sgpred.cli import invoke

    seen = []

    def stage(ctx: typer.Context) -> None:
        from sgpred.cli._common import state

        st = state(ctx)
        seen.append((st.quiet, st.json_output, st.no_wait, st.workers, st.workspace))
        if len(seen) == 1:
            raise typer.Exit(invoke(["-w", str(tmp_path / "inner"), "probe"]))

    app.command("probe")(stage)
    try:
        code, out, _ = sgpred_cli("-q", "--json", "--no-wait", "-j", "3", "-w", tmp_path, "probe")
    finally:
        app.registered_commands.pop()
    assert code == 0 and json.loads(out)["status"] == "done"
    assert seen == [(True, True, True, 3, tmp_path), (True, True, True, 3, tmp_path / "inner")]
