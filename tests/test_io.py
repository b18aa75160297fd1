import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sgpred.io import atomic_path, host_tag, process_alive, remove_stale_temps, sweep_once


def dead_pid() -> int:
    """The pid of a process that has ended."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert not process_alive(proc.pid)
    return proc.pid


def test_atomic_path_names_its_temporary_folder_by_host_and_pid(tmp_path: Path):
    with atomic_path(tmp_path / "out") as tmp:
        assert tmp.parent.name.startswith(f".out.tmp-{host_tag()}-{os.getpid()}-")
        tmp.mkdir()
        (tmp / "f").write_text("1")
    with atomic_path(tmp_path / "out") as tmp:  # replacing a folder leaves no .old folder behind
        tmp.mkdir()
        (tmp / "f").write_text("2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (tmp_path / "out" / "f").read_text() == "2"


def test_stale_temporary_folders_of_dead_processes_are_removed_and_said(tmp_path: Path, caplog):
    pid = dead_pid()
    stale = tmp_path / f".graphs.tmp-{host_tag()}-{pid}-abc123"
    (stale / "graphs" / "shards").mkdir(parents=True)
    (stale / "graphs" / "shards" / "a.pt").write_bytes(b"half")
    legacy = tmp_path / f".graphs.old-{pid}"  # sgpred 0.1's name for a folder being replaced
    legacy.mkdir()
    live = tmp_path / f".graphs.tmp-{host_tag()}-{os.getppid()}-def456"
    other_host = tmp_path / f".graphs.tmp-{'0' * 8 if host_tag() != '0' * 8 else '1' * 8}-{pid}-ghi789"
    unknown = tmp_path / ".graphs.tmp-xyz"  # no pid in the name: not ours to judge
    for path in (live, other_host, unknown):
        path.mkdir()
    with caplog.at_level(logging.WARNING, logger="sgpred"):
        with atomic_path(tmp_path / "report.json") as tmp:
            tmp.write_text("{}")
    assert not stale.exists() and not legacy.exists()
    assert live.exists() and other_host.exists() and unknown.exists()
    said = [r.getMessage() for r in caplog.records]
    assert f"removed stale temporary folder {stale} (process {pid} is gone)" in said
    assert len(said) == 2


def test_a_folder_is_swept_once_per_process(tmp_path: Path):
    assert sweep_once(tmp_path) == []
    pid = dead_pid()
    stale = tmp_path / f".x.tmp-{host_tag()}-{pid}-abc"
    stale.mkdir()
    assert sweep_once(tmp_path) == []  # already swept by this process
    assert remove_stale_temps(tmp_path) == [f"removed stale temporary folder {stale} (process {pid} is gone)"]


@pytest.mark.parametrize("missing", ["nowhere", "file"])
def test_sweeping_a_missing_folder_is_nothing(tmp_path: Path, missing: str):
    (tmp_path / "file").write_text("x")
    assert remove_stale_temps(tmp_path / missing) == []
