"""The one stage skeleton (``Stage.run``) and the helpers every stage shares: fingerprints, the input and
output folders of a track stage, the lanes cache."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from sgpred.errors import DataError, OptionError, UsageError
from sgpred.lanes.graph import LaneGraph, cached_lanes
from sgpred.workspace import (
    Manifest,
    Stage,
    StageRun,
    entries_digest,
    file_stamp,
    files_fingerprint,
    track_stage_folders,
)


def _write(run: StageRun) -> None:
    (run.path / "data.txt").write_text("hello\n")
    run.counts.update(rows=3, files=1)
    run.warnings = ["1 row dropped"]
    run.result_info["here"] = "shown now"
    run.result_warnings = ["not recorded"]


def test_run_writes_then_skips_with_the_recorded_counts_and_warnings(tmp_path: Path):
    out = tmp_path / "out"
    done = Stage(out, "demo", {"a": 1}, inputs={}).run(_write, info={"seed": 0})
    assert done.status == "done"
    assert dict(done.counts) == {"rows": 3, "files": 1}
    assert done.warnings == ("1 row dropped", "not recorded")
    assert dict(done.info) == {"seed": 0, "here": "shown now"}
    manifest = Manifest.load(out)
    assert manifest is not None and manifest.warnings == ["1 row dropped"]  # result_warnings are not
    assert "here" not in manifest.info and (out / "data.txt").read_text() == "hello\n"

    def never(run: StageRun) -> None:
        raise AssertionError("an up-to-date stage must not write")

    skipped = Stage(out, "demo", {"a": 1}, inputs={}).run(never, info={"seed": 0})
    assert skipped.status == "skipped"
    assert dict(skipped.counts) == {"files": 1, "rows": 3}
    assert skipped.warnings == ("1 row dropped",)
    assert dict(skipped.info) == {"seed": 0, "warnings_when_built": 1}


@pytest.mark.parametrize(
    ("force", "params", "expected"),
    [(True, {"a": 1}, "done"), (False, {"a": 2}, "done"), (False, {"a": 1}, "skipped")],
    ids=["forced", "other-params", "unchanged"],
)
def test_run_reruns_when_forced_or_changed(tmp_path: Path, force: bool, params: dict, expected: str):
    out = tmp_path / "out"
    Stage(out, "demo", {"a": 1}, inputs={}).run(_write)
    assert Stage(out, "demo", params, inputs={}).run(_write, force=force).status == expected


def test_run_refuses_another_stages_folder_before_writing(tmp_path: Path):
    out = tmp_path / "out"
    Stage(out, "other", {}, inputs={}).run(_write)
    with pytest.raises(UsageError, match="holds the output of other, not demo"):
        Stage(out, "demo", {}, inputs={}).run(_write, force=True)
    assert Manifest.load(out).stage == "other"  # type: ignore[union-attr]


def test_a_failed_write_leaves_the_previous_output(tmp_path: Path):
    out = tmp_path / "out"
    Stage(out, "demo", {"a": 1}, inputs={}).run(_write)

    def fail(run: StageRun) -> None:
        (run.path / "data.txt").write_text("half")
        raise DataError("bad row", path=tmp_path / "raw.csv")

    with pytest.raises(DataError, match="bad row"):
        Stage(out, "demo", {"a": 2}, inputs={}).run(fail)
    assert (out / "data.txt").read_text() == "hello\n" and Manifest.load(out).params == {"a": 1}  # type: ignore[union-attr]


def _pair(tmp_path: Path, b: int = 1) -> list[Stage]:
    return [
        Stage(tmp_path / "a", "demo", {"a": 1}, inputs={}),
        Stage(tmp_path / "b", "demo", {"b": b}, inputs={}),
    ]


def _write_each(runs: list[StageRun]) -> None:
    for run in runs:
        _write(run)


@pytest.mark.parametrize(
    ("b", "force", "expected"),
    [(1, False, "skipped"), (2, False, "done"), (1, True, "done")],
    ids=["all-current", "one-changed", "forced"],
)
def test_run_together_skips_all_or_writes_all(tmp_path: Path, b: int, force: bool, expected: str):
    """Folders made together (the baselines): skipped only when every one is current, else all rewritten
    by one write call (the unchanged one too), one result per stage."""
    first = Stage.run_together(_pair(tmp_path), _write_each)
    assert [r.status for r in first] == ["done", "done"] and [r.output for r in first] == [
        tmp_path / "a",
        tmp_path / "b",
    ]
    calls: list[int] = []
    again = Stage.run_together(
        _pair(tmp_path, b), lambda runs: (calls.append(len(runs)), _write_each(runs)), force=force
    )
    assert [r.status for r in again] == [expected] * 2 and calls == ([] if expected == "skipped" else [2])
    assert all(dict(r.counts) == {"rows": 3, "files": 1} for r in again)
    assert Manifest.load(tmp_path / "b").params == {"b": b}  # type: ignore[union-attr]


def test_run_together_writes_none_when_the_write_fails(tmp_path: Path):
    """A write that fails after filling the first folder leaves both previous outputs as they were."""
    Stage.run_together(_pair(tmp_path), _write_each)

    def fail(runs: list[StageRun]) -> None:
        (runs[0].path / "data.txt").write_text("new")
        raise DataError("bad row", path=tmp_path / "raw.csv")

    with pytest.raises(DataError, match="bad row"):
        Stage.run_together(_pair(tmp_path, 2), fail)
    assert (tmp_path / "a" / "data.txt").read_text() == "hello\n"
    assert Manifest.load(tmp_path / "b").params == {"b": 1}  # type: ignore[union-attr]
    assert Stage.run_together(_pair(tmp_path), _write_each)[0].status == "skipped"  # no lock left behind


def test_files_fingerprint_is_the_entries_digest_of_relative_names_and_stamps(tmp_path: Path):
    (tmp_path / "d").mkdir()
    a, b = tmp_path / "a.csv", tmp_path / "d" / "b.csv"
    a.write_text("1\n")
    b.write_text("2\n")
    lines = f"a.csv\0{file_stamp(a)}\nd/b.csv\0{file_stamp(b)}\nmissing.csv\0missing\n"
    expected = hashlib.sha256(lines.encode()).hexdigest()[:16]  # the format recorded in manifests
    assert files_fingerprint([b, a, tmp_path / "missing.csv"], root=tmp_path) == expected
    assert (
        entries_digest([("a.csv", file_stamp(a)), ("d/b.csv", file_stamp(b)), ("missing.csv", "missing")])
        == expected
    )
    assert files_fingerprint([a, b], stamp=lambda p: p.name.upper()) == entries_digest(
        [("a.csv", "A.CSV"), ("d/b.csv", "B.CSV")]
    )
    assert files_fingerprint([]) == hashlib.sha256(b"").hexdigest()[:16]


@pytest.mark.parametrize(
    ("make", "needs", "match", "error"),
    [
        (lambda t: None, "tracks/scenes.parquet", "no track table here.*--tracks", DataError),
        (lambda t: (t / "tracks").mkdir(), "tracks", None, None),
        (lambda t: (t / "tracks").mkdir(), "tracks/scenes.parquet", "no track table here", DataError),
    ],
    ids=["missing", "folder-is-enough", "table-missing"],
)
def test_track_stage_folders_checks_the_input(tmp_path: Path, make, needs, match, error):
    make(tmp_path)
    args = dict(needs=tmp_path / needs, flag="--tracks", what="tracks")
    if error is None:
        assert track_stage_folders(tmp_path / "tracks", tmp_path / "out", **args) == (
            tmp_path / "tracks",
            tmp_path / "out",
        )
    else:
        with pytest.raises(error, match=match):
            track_stage_folders(tmp_path / "tracks", tmp_path / "out", **args)


def test_track_stage_folders_refuses_the_input_as_output_and_a_users_folder(tmp_path: Path):
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    with pytest.raises(OptionError, match="must differ from the input folder"):
        track_stage_folders(tracks, tracks, needs=tracks, flag="--input", what="input")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(UsageError, match="not an sgpred stage output"):
        track_stage_folders(tracks, mine, needs=tracks, flag="--input", what="input")


def _graph(source: str = "toy") -> LaneGraph:
    from sgpred.lanes.lanelet2_map import assemble

    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    none = np.array([-1], dtype=np.int64)
    return assemble(
        lane_ids=np.arange(1, dtype=np.int64), lines=[line], succ=[[]], left=none, right=none,
        left_change=np.zeros(1, bool), right_change=np.zeros(1, bool), conflicting=set(), source=source,
    )  # fmt: skip


@pytest.mark.parametrize("sidecar", [None, "errors"], ids=["npz-only", "with-sidecar"])
def test_cached_lanes_builds_once_and_rebuilds_a_damaged_entry(tmp_path: Path, sidecar):
    built = []

    def build():
        built.append(1)
        return _graph(), (["an error"] if sidecar else None)

    entry = tmp_path / "cache" / "map-abc-v1.npz"
    first = cached_lanes(entry, build, sidecar=sidecar)
    again = cached_lanes(entry, build, sidecar=sidecar)
    assert len(built) == 1 and again[1] == first[1]
    np.testing.assert_array_equal(again[0].points, first[0].points)
    if sidecar:
        assert json.loads((tmp_path / "cache" / "map-abc-v1.errors.json").read_text()) == ["an error"]
    entry.write_bytes(b"not a zip")
    cached_lanes(entry, build, sidecar=sidecar)
    assert len(built) == 2 and LaneGraph.load(entry).source == "toy"
    assert cached_lanes(None, build, sidecar=sidecar)[0].source == "toy" and len(built) == 3
