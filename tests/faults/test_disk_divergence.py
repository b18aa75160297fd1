"""Faults of the machine, not the input: a full disk or a file-size limit, and a run whose loss diverges.

The disk tests run the real command line in a subprocess whose file size is capped
(``RLIMIT_FSIZE``, as ``ulimit -f`` sets it, with SIGXFSZ ignored so that the write fails with EFBIG
instead of killing the process), the cap chosen between the sizes of the files the stage writes, so
that one of its outputs cannot be written. Each must end in exit 1 and one line that names the file and
says it is too large, keep the previous good output as it was, and leave no temporary file.
"""

from __future__ import annotations

import errno
import hashlib
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

RUN = "single-bs16"
FAST = ("--threads", "1", "--batch-size", "16")


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> Path:
    """A small workspace: tracks, graphs, baselines, a finished 1-epoch run and its markdown report."""
    from sgpred import api

    root = tmp_path_factory.mktemp("faults")
    raw, ws = root / "raw", root / "ws"
    api.synth("interaction", raw, duration=8.0, vehicles=5, pedestrians=1, recordings=3)
    api.convert("interaction", raw, workspace=ws)
    api.build_graphs(workspace=ws)
    api.train(workspace=ws, epochs=1, threads=1, batch_size=16)
    api.baselines(workspace=ws)
    api.evaluate(workspace=ws, report="markdown")
    assert (ws / "runs" / RUN / "manifest.json").exists() and (ws / "reports" / "table1.md").exists()
    return ws


@pytest.fixture
def ws(prepared: Path, tmp_path: Path) -> Path:
    """A copy of the prepared workspace, for a test to damage."""
    import shutil

    shutil.copytree(prepared, tmp_path / "ws", symlinks=True)
    return tmp_path / "ws"


def capped(limit: int, *args: object, **env: str) -> subprocess.CompletedProcess[str]:
    """``sgpred ARGS`` in a subprocess that may write no file larger than ``limit`` bytes (``env``: more
    environment variables)."""

    def cap() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run(
        [sys.executable, "-m", "sgpred", *map(str, args)],
        preexec_fn=cap,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **env},
    )


def error_line(proc: subprocess.CompletedProcess[str]) -> str:
    """The one line of a failed command: exit 1, no traceback, nothing else on stderr."""
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


def snapshot(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def leftovers(root: Path) -> list[str]:
    """Temporary outputs (``.<name>.tmp-*``) and lock files anywhere under ``root``."""
    return [str(p) for p in root.rglob(".*") if ".tmp-" in p.name or p.name.endswith(".lock")]


def between(small: int, large: int) -> int:
    """A file-size cap that ``small`` bytes pass and ``large`` bytes do not."""
    assert small < large, (small, large)
    return (small + large) // 2


# --- a full disk, a quota, a file-size limit ---------------------------------------------------------------


def test_training_that_cannot_write_last_pt_fails_in_one_line_and_keeps_the_previous(ws: Path):
    from sgpred.training.loop import load_checkpoint

    run = ws / "runs" / RUN
    before = (run / "last.pt").read_bytes()
    cap = between((run / "best.pt").stat().st_size, len(before))  # best.pt may be written, last.pt not
    proc = capped(cap, "-w", ws, "train", "--epochs", "3", "--resume", *FAST)
    line = error_line(proc)
    assert str(run / "last.pt") in line and "file too large" in line, line
    assert (run / "last.pt").read_bytes() == before  # the previous good checkpoint, untouched
    assert load_checkpoint(run / "last.pt")["epoch"] == 1
    load_checkpoint(run / "best.pt")
    assert not leftovers(ws)


@pytest.mark.parametrize("workers", ["1", "2"], ids=["serial", "process-pool"])
def test_build_graphs_that_cannot_write_a_shard_fails_in_one_line_and_keeps_the_graphs(ws: Path, workers):
    from sgpred.scene.reader import open_graphs

    graphs = ws / "graphs"
    before = snapshot(graphs)
    sizes = sorted(p.stat().st_size for p in (graphs / "shards").iterdir())
    proc = capped(between(sizes[0], sizes[-1]), "-w", ws, "-j", workers, "build-graphs", "--force")
    line = error_line(proc)
    named = line.removeprefix("error: ").split(":", 1)[0]
    assert Path(named).parent == graphs / "shards" and named.endswith(".pt"), line  # not a temporary path
    assert "file too large" in line and "ulimit -f" in line, line
    assert snapshot(graphs) == before
    assert len(open_graphs(graphs).index) > 0
    assert not leftovers(ws)


NO_FLAT_STORE = {"SGPRED_FLAT_STORE": "off"}  # eval loads the graphs into memory: it writes no store


def test_eval_that_cannot_write_its_report_fails_in_one_line_and_keeps_the_previous(ws: Path):
    report = ws / "reports" / "table1.md"
    before = report.read_text()
    proc = capped(len(before) // 2, "-w", ws, "eval", "--report", "markdown", "--no-cache", **NO_FLAT_STORE)
    line = error_line(proc)
    assert line.startswith(f"error: {report}: not written: file too large"), line
    assert report.read_text() == before
    assert not leftovers(ws)


def test_eval_that_cannot_write_its_cache_says_so_and_how_to_do_without(ws: Path):
    shutil.rmtree(ws / "cache" / "eval", ignore_errors=True)  # a copy keeps its cache: start without one
    proc = capped(1000, "-w", ws, "eval", **NO_FLAT_STORE)
    line = error_line(proc)
    named = Path(line.removeprefix("error: ").split(":", 1)[0])
    assert named.parent == ws / "cache" / "eval" and named.suffix == ".parquet", line
    assert "file too large" in line and "`sgpred eval --no-cache`" in line, line
    assert not leftovers(ws)


@pytest.mark.parametrize(
    "code, says",
    [
        (errno.ENOSPC, "the disk is full"),
        (errno.EDQUOT, "the disk quota is exhausted"),
        (errno.EFBIG, "file too large"),
    ],
    ids=["ENOSPC", "EDQUOT", "EFBIG"],
)
def test_a_write_without_room_is_one_disk_full_error_naming_the_output(tmp_path: Path, code: int, says: str):
    from sgpred.errors import DiskFullError
    from sgpred.io import atomic_path, write_json

    out = tmp_path / "out.json"
    write_json(out, {"good": True})

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(code, os.strerror(code))

    with pytest.raises(DiskFullError) as caught, atomic_path(out) as tmp:
        tmp.write_text("{")
        full()
    assert str(caught.value).startswith(f"{out}: not written: {says}"), caught.value
    assert "any previous version is kept" in str(caught.value)
    assert out.read_text() == '{\n  "good": true\n}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_an_error_inside_an_output_names_its_final_path_not_the_temporary_one(tmp_path: Path):
    from sgpred.errors import DiskFullError
    from sgpred.io import atomic_path

    out = tmp_path / "graphs"
    with pytest.raises(DiskFullError) as caught, atomic_path(out) as tmp:
        (tmp / "shards").mkdir(parents=True)
        with atomic_path(tmp / "shards" / "a.pt") as shard:
            shard.write_bytes(b"x")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert caught.value.path == str(out / "shards" / "a.pt")
    assert not list(tmp_path.iterdir())


# --- a run whose loss diverges -----------------------------------------------------------------------------


def summary_of(run: Path) -> dict:
    import json

    return json.loads((run / "metrics.json").read_text())["summary"]


def test_a_diverging_run_stops_at_once_with_exit_1_and_is_retrained_on_the_next_call(ws: Path, sgpred_cli):
    run = ws / "runs" / "div"
    args = ("-w", ws, "train", "--name", "div", "--lr", "1e30", "--epochs", "3", *FAST)
    code, out, err = sgpred_cli(*args)
    assert code == 1 and "Traceback" not in out + err, err
    assert err.count("\n") == 1 and err.startswith(f"error: {run}: the run diverged: train L1 became nan"), (
        err
    )
    assert "in epoch 1, batch " in err and "lower --lr (this run's: 1e+30)" in err, err
    assert not (run / "manifest.json").exists() and not (run / "best.pt").exists()
    summary = summary_of(run)
    assert summary["finished"] is False and summary["stop_reason"] == "diverged", summary
    assert summary["epochs_run"] == 0  # stopped in the first epoch, not after all three

    code, _, err = sgpred_cli(*args)  # the same again: retrained (and diverging again), not skipped
    assert code == 1 and "holds a run that diverged" in err and "training it afresh" in err, err
    code, _, err = sgpred_cli("-w", ws, "train", "--name", "div", "--epochs", "1", *FAST)  # a sane --lr
    assert code == 0, err
    assert summary_of(run)["finished"] is True and (run / "best.pt").exists()


def test_a_run_diverging_after_finite_epochs_keeps_their_checkpoints(ws: Path, sgpred_cli, monkeypatch):
    import math

    from sgpred.training import loop

    real_step, steps = loop.train_step, []

    def step_diverging_in_epoch_2(*args, **kwargs):
        loss, n = real_step(*args, **kwargs)
        steps.append(1)
        return (loss * math.nan if len(steps) > per_epoch else loss), n

    monkeypatch.setattr(loop, "train_step", step_diverging_in_epoch_2)
    per_epoch = 5  # 69 training samples in batches of 16
    run = ws / "runs" / "div2"
    code, _, err = sgpred_cli("-w", ws, "train", "--name", "div2", "--epochs", "3", *FAST)
    assert code == 1 and "train L1 became nan in epoch 2, batch 1 of 5" in err, err
    assert "last.pt (epoch 1) and best.pt (epoch 1) are kept" in err, err
    assert loop.load_checkpoint(run / "last.pt")["epoch"] == 1
    assert loop.load_checkpoint(run / "best.pt")["epoch"] == 1
    summary = summary_of(run)
    assert summary["stop_reason"] == "diverged" and summary["epochs_run"] == 1, summary
    assert "manifest.json" not in {p.name for p in run.iterdir()}


@pytest.mark.parametrize("named", [True, False], ids=["named", "all-runs"])
def test_eval_says_plainly_that_a_run_diverged(ws: Path, sgpred_cli, named: bool):
    sgpred_cli("-w", ws, "train", "--name", "div", "--lr", "1e30", "--epochs", "1", *FAST)
    code, out, err = sgpred_cli("-w", ws, "eval", *(["div"] if named else []))
    says = "run diverged (train L1 became nan in epoch 1, batch "
    hint = "train it again with a lower learning rate (`sgpred train --lr`)"
    if named:
        assert code == 1 and err.startswith(f"error: {ws / 'runs' / 'div'}: {says}") and hint in err, err
    else:  # the other runs are scored; this one is named in a warning
        assert code == 0 and f"warning: div left out: {says}" in err and hint in err, err
        assert "Single Step" in out


def test_a_run_of_an_earlier_sgpred_that_finished_diverged_is_said_so_and_retrained(ws: Path, sgpred_cli):
    """sgpred 0.x finished a diverged run: exit 0, best val L1 inf, no best.pt, a finished summary."""
    import json

    run = ws / "runs" / RUN
    metrics = json.loads((run / "metrics.json").read_text())
    metrics["summary"]["best_val_l1"] = math.inf
    (run / "metrics.json").write_text(json.dumps(metrics))
    (run / "best.pt").unlink()
    code, _, err = sgpred_cli("-w", ws, "eval", RUN)
    assert code == 1 and "run diverged (no finite validation L1 in its 1 epoch); train it again" in err, err
    code, out, err = sgpred_cli("-w", ws, "train", "--epochs", "1", *FAST)
    assert code == 0 and "holds a run that diverged" in err and "(trained)" in out, (out, err)
