import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sgpred.errors import DataError
from sgpred.io import read_json, write_json
from sgpred.workspace import (
    MANIFEST,
    Manifest,
    Stage,
    Workspace,
    canonical_digest,
    content_hash,
    fingerprint,
    lock_file,
    require_stage_output,
    set_lock_wait,
)


def test_stage_skips_when_unchanged_and_reruns_on_change(tmp_path: Path):
    src = tmp_path / "in.txt"
    src.write_text("a")
    out = tmp_path / "out"
    stage = Stage(out, "demo", {"k": 1}, {"src": fingerprint(src)})
    assert not stage.up_to_date()
    with stage.writing() as run:
        (run.path / "data.txt").write_text("x")
        run.counts["rows"] = 1
    assert (out / "data.txt").read_text() == "x"
    assert Manifest.load(out).counts == {"rows": 1}
    assert Stage(out, "demo", {"k": 1}, {"src": fingerprint(src)}).up_to_date()
    assert not Stage(out, "demo", {"k": 2}, {"src": fingerprint(src)}).up_to_date()
    src.write_text("changed!")
    assert not Stage(out, "demo", {"k": 1}, {"src": fingerprint(src)}).up_to_date()


def test_interrupted_stage_leaves_previous_output(tmp_path: Path):
    out = tmp_path / "out"
    with Stage(out, "demo", {}, {}).writing() as run:
        (run.path / "data.txt").write_text("old")
    with pytest.raises(RuntimeError), Stage(out, "demo", {"k": 1}, {}).writing() as run:
        (run.path / "data.txt").write_text("half")
        raise RuntimeError("boom")
    assert (out / "data.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_fingerprint_of_stage_output_is_its_manifest(tmp_path: Path):
    out = tmp_path / "out"
    with Stage(out, "demo", {}, {}).writing() as run:
        (run.path / "f").write_text("1")
    assert fingerprint(out) == Manifest.load(out).fingerprint


def test_require_stage_output_names_the_command(tmp_path: Path):
    with pytest.raises(DataError, match="sgpred convert"):
        require_stage_output(tmp_path, "convert", "sgpred convert interaction ROOT")


def test_workspace_env(monkeypatch, tmp_path: Path):
    monkeypatch.setenv("SGPRED_WORKSPACE", str(tmp_path))
    assert Workspace.resolve().root == tmp_path
    assert Workspace.resolve(tmp_path / "x").graphs == tmp_path / "x" / "graphs"


def _written(out: Path, **params) -> Stage:
    stage = Stage(out, "demo", params, {})
    with stage.writing() as run:
        (run.path / "sub").mkdir()
        (run.path / "sub" / "data.bin").write_bytes(b"x" * 1000)
        (run.path / "index.txt").write_text("index")
    return stage


def test_force_rebuilds_over_an_unreadable_manifest(tmp_path: Path):
    out = tmp_path / "out"
    _written(out)
    (out / MANIFEST).write_text('{"stage": "de')  # truncated
    stage = Stage(out, "demo", {}, {})  # reading it is no error yet: a forced run never needs it
    with pytest.raises(DataError, match=r"unreadable manifest .*--force") as err:
        stage.up_to_date()
    assert err.value.path == str(out / MANIFEST)
    with stage.writing() as run:  # what --force does
        (run.path / "data.txt").write_text("new")
    assert Stage(out, "demo", {}, {}).up_to_date()
    assert sorted(p.name for p in out.iterdir()) == ["data.txt", MANIFEST]


def test_the_manifest_records_the_outputs_and_a_changed_one_means_rebuild(tmp_path: Path, caplog):
    out = tmp_path / "out"
    stage = _written(out)
    assert stage.manifest is not None
    assert sorted(stage.manifest.outputs) == ["index.txt", "sub/data.bin"]
    assert stage.manifest.outputs["index.txt"] == {"size": 5, "hash": content_hash(out / "index.txt")}
    assert Stage(out, "demo", {}, {}).up_to_date()

    (out / "sub" / "data.bin").write_bytes(b"x" * 999)  # truncated
    again = Stage(out, "demo", {}, {})
    assert not again.up_to_date()
    assert again.notes == [f"{out / 'sub' / 'data.bin'} changed since it was written; rebuilding"]
    assert again.notes[0] in caplog.text

    _written(out)
    (out / "index.txt").write_text("INDEX")  # same size, other content
    assert not Stage(out, "demo", {}, {}).up_to_date()
    _written(out)
    (out / "index.txt").unlink()
    gone = Stage(out, "demo", {}, {})
    assert not gone.up_to_date() and gone.notes == [f"{out / 'index.txt'} is missing; rebuilding"]


def test_canonical_digest_is_the_hash_every_recorded_fingerprint_was_written_with():
    # pinned: sha256 of json.dumps(obj, sort_keys=True, default=str), 16 hex (run identities, stage
    # fingerprints, split digests on disk were written so; another value would rebuild them all)
    assert canonical_digest({"b": 1, "a": Path("x/y")}) == "f1780e298d2becf4"
    assert canonical_digest({"a": Path("x/y"), "b": 1}) == "f1780e298d2becf4"


def test_a_manifest_of_an_output_is_saved_with_the_keys_of_before(tmp_path: Path):
    (tmp_path / "a.txt").write_text("a")
    made = Manifest.of_output(
        tmp_path, "train", {"x": 1}, {"g": "f"}, fingerprint="id", counts={}, info={}, duration_s=1.23456
    )
    made.save(tmp_path)
    data = read_json(tmp_path / MANIFEST)
    # no places / warnings keys when there are none (a training run's manifest.json as before)
    assert list(data) == [
        "stage",
        "version",
        "params",
        "inputs",
        "counts",
        "info",
        "created",
        "duration_s",
        "fingerprint",
        "outputs",
    ]
    assert data["duration_s"] == 1.235 and list(data["outputs"]) == ["a.txt"]
    assert Manifest.load(tmp_path) == made


def test_a_manifest_without_an_outputs_record_is_trusted_as_before(tmp_path: Path):
    out = tmp_path / "out"
    _written(out)
    data = read_json(out / MANIFEST)
    del data["outputs"]
    data["from_a_newer_sgpred"] = 1  # unknown keys are ignored
    write_json(out / MANIFEST, data)
    (out / "index.txt").write_text("changed")
    assert Stage(out, "demo", {}, {}).up_to_date()


def test_large_files_are_hashed_by_size_head_and_tail(tmp_path: Path):
    big = tmp_path / "big"
    big.write_bytes(bytes(3 << 20))
    before = content_hash(big)
    with big.open("r+b") as f:
        f.seek(1 << 20)
        f.write(b"\1")  # the middle of a large file is not read
    assert content_hash(big) == before
    with big.open("r+b") as f:
        f.seek((3 << 20) - 1)
        f.write(b"\1")
    assert content_hash(big) != before


def test_stage_removes_stale_temporary_folders_beside_its_output(tmp_path: Path):
    from sgpred.io import host_tag

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    stale = tmp_path / f".out.tmp-{host_tag()}-{proc.pid}-abc"
    (stale / "out").mkdir(parents=True)
    live = tmp_path / f".out.tmp-{host_tag()}-{os.getpid()}-def"
    live.mkdir()
    stage = _written(tmp_path / "out")
    assert not stale.exists() and live.exists()
    assert stage.notes == [f"removed stale temporary folder {stale} (process {proc.pid} is gone)"]


HOLD = """
import sys, time
from pathlib import Path
from sgpred.workspace import output_lock
with output_lock(sys.argv[1]):
    Path(sys.argv[2]).write_text("held")
    time.sleep(float(sys.argv[3]))
"""


def _hold_lock(out: Path, seconds: float) -> subprocess.Popen:
    ready = out.parent / "ready"
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(ready), str(seconds)])
    deadline = time.monotonic() + 30
    while not ready.exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    return proc


def test_waiting_for_a_rank_of_the_same_run_is_not_announced(tmp_path: Path, caplog, monkeypatch):
    from sgpred import workspace

    monkeypatch.setattr(workspace, "_own_processes", set())
    out = tmp_path / "out"
    holder = _hold_lock(out, 1.0)
    try:
        workspace.own_processes([holder.pid])  # as train --nproc marks the ranks it spawned
        set_lock_wait(False)  # --no-wait refuses another sgpred's lock, not a rank's of this run
        start = time.monotonic()
        _written(out)  # still waits for it
        assert time.monotonic() - start > 0.3
        assert "waiting for another sgpred" not in caplog.text
    finally:
        set_lock_wait(True)
        holder.wait()


def test_a_second_process_waits_for_the_lock_or_fails_without_waiting(tmp_path: Path, caplog):
    out = tmp_path / "out"
    holder = _hold_lock(out, 1.5)
    try:
        set_lock_wait(False)
        with pytest.raises(DataError, match=rf"another sgpred \(pid {holder.pid}\) is writing"):
            Stage(out, "demo", {}, {}).up_to_date()
        set_lock_wait(True)
        start = time.monotonic()
        stage = _written(out)  # waits for the holder, then writes
        assert time.monotonic() - start > 0.3
        assert f"waiting for another sgpred writing {out} (pid {holder.pid})" in caplog.text
    finally:
        set_lock_wait(True)
        holder.wait()
    assert stage.manifest is not None and not lock_file(out).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "ready"]


def test_the_lock_is_held_from_the_check_to_the_end_of_the_write(tmp_path: Path):
    out = tmp_path / "out"
    stage = Stage(out, "demo", {}, {})
    assert not stage.up_to_date() and lock_file(out).exists()  # must run: the lock stays
    with stage.writing() as run:
        assert Stage(out, "demo", {}, {}).up_to_date() is False  # the same process may look again
        (run.path / "f").write_text("1")
    assert not lock_file(out).exists()
    assert Stage(out, "demo", {}, {}).up_to_date() and not lock_file(out).exists()
