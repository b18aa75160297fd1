"""A workspace copied (``cp -r``) or moved (``mv``) whole keeps every stage skipping, and its runs are
scored on its own graphs: paths inside a workspace are recorded relative to the file that records them
(sgpred.workspace.record_path), inputs fingerprinted by content, not by place or modification time."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from sgpred import api
from sgpred.errors import DataError
from sgpred.training.predict import load_run_config

SMALL_RUN = {"model": "single", "epochs": 1, "hidden": 8, "edge_hidden": 8, "threads": 1, "name": "tiny"}


def _stages(ws: Path) -> dict[str, str]:
    """Every stage on workspace ``ws`` (raw data inside it, WORKSPACE/synth); each one's status."""
    return {
        "synth": api.synth(
            "interaction", workspace=ws, duration=8.0, vehicles=5, pedestrians=1, recordings=3
        ).status,
        "convert": api.convert("interaction", ws / "synth" / "interaction", workspace=ws).status,
        "dedup": api.dedup(workspace=ws).status,
        "build-graphs": api.build_graphs(workspace=ws).status,
        "baselines": api.baselines(workspace=ws).status,
        "train": api.train(workspace=ws, **SMALL_RUN).status,
    }


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp("movable") / "original"
    assert set(_stages(ws).values()) == {"done"}
    api.evaluate(workspace=ws, report="json")
    return ws


def _copy(src: Path, dst: Path) -> None:
    """As a user copies: ``cp -r`` (new modification times on every file)."""
    subprocess.run(["cp", "-r", str(src), str(dst)], check=True)


@pytest.mark.parametrize("how", ["copy", "move"], ids=["cp-r", "mv"])
def test_a_copied_or_moved_workspace_skips_every_stage(built: Path, tmp_path: Path, how: str) -> None:
    source = tmp_path / "source"
    _copy(built, source)  # the module's workspace stays for the other case
    target = tmp_path / "elsewhere" / "work"
    target.parent.mkdir()
    if how == "copy":
        _copy(source, target)
        shutil.rmtree(source)  # the original gone: nothing may still read it
    else:
        source.rename(target)
    assert _stages(target) == dict.fromkeys(
        ("synth", "convert", "dedup", "build-graphs", "baselines", "train"), "skipped"
    )
    config = load_run_config(target / "runs" / "tiny")
    assert Path(config["graphs"]["path"]) == target / "graphs"
    report = api.evaluate(workspace=target, report="json", cache=False)
    assert report.status == "done"
    assert report.counts["models"] == 1


def test_eval_of_a_copy_scores_the_copys_graphs(built: Path, tmp_path: Path) -> None:
    """The original changed after the copy (its graphs removed): the copy's eval does not notice."""
    original, copy = tmp_path / "original", tmp_path / "copy"
    _copy(built, original)
    _copy(original, copy)
    shutil.rmtree(original / "graphs")
    with pytest.raises(DataError):
        api.evaluate(workspace=original, report="json", cache=False)
    assert api.evaluate(workspace=copy, report="json", cache=False).status == "done"


def test_paths_inside_the_workspace_are_recorded_relative(built: Path) -> None:
    run = (built / "runs" / "tiny" / "config.json").read_text()
    assert str(built) not in run
    for folder in ("tracks", "tracks-dedup", "graphs"):
        assert str(built) not in (built / folder / "manifest.json").read_text(), folder
    baseline = next((built / "runs").glob("baseline-zero-*"))
    assert str(built) not in (baseline / "config.json").read_text()


def test_an_old_run_with_an_absolute_graphs_path_still_reads(built: Path, tmp_path: Path) -> None:
    ws = tmp_path / "old"
    _copy(built, ws)
    path = ws / "runs" / "tiny" / "config.json"
    config = json.loads(path.read_text())
    config["graphs"]["path"] = str((ws / "graphs").resolve())  # as sgpred 0.1 wrote it
    path.write_text(json.dumps(config))
    assert Path(load_run_config(ws / "runs" / "tiny")["graphs"]["path"]) == (ws / "graphs").resolve()
    assert api.evaluate(workspace=ws, report="json", cache=False).status == "done"


def test_raw_data_moved_on_its_own_reconverts_but_rebuilds_nothing_after(built: Path, tmp_path: Path) -> None:
    """convert and dedup rerun (their scene tables name the files, and the maps build-graphs reads) but
    their fingerprints are the same for the same data, so the graphs and runs stay."""
    ws = tmp_path / "ws"
    _copy(built, ws)
    raw = tmp_path / "data" / "interaction"
    raw.parent.mkdir()
    (ws / "synth" / "interaction").rename(raw)
    before = (ws / "tracks" / "manifest.json").read_text()
    assert api.convert("interaction", raw, workspace=ws).status == "done"
    after = (ws / "tracks" / "manifest.json").read_text()
    assert json.loads(after)["fingerprint"] == json.loads(before)["fingerprint"]
    assert json.loads(after)["params"]["root"] == str(raw)  # outside the workspace: absolute
    dedup_before = json.loads((ws / "tracks-dedup" / "manifest.json").read_text())["fingerprint"]
    assert api.dedup(workspace=ws).status == "done"  # its scene table copies the new paths
    assert json.loads((ws / "tracks-dedup" / "manifest.json").read_text())["fingerprint"] == dedup_before
    assert api.dedup(workspace=ws).status == "skipped"
    assert api.build_graphs(workspace=ws).status == "skipped"
    assert api.baselines(workspace=ws).status == "skipped"
    assert api.train(workspace=ws, **SMALL_RUN).status == "skipped"


@pytest.mark.parametrize(
    ("target", "recorded"),
    [
        ("ws/graphs", "../graphs"),
        ("ws/synth/interaction/maps/a.osm", "../synth/interaction/maps/a.osm"),
        ("data/raw", None),  # outside the workspace: absolute
    ],
    ids=["sibling-stage", "inside-deeper", "outside"],
)
def test_record_path_is_relative_inside_the_workspace_only(tmp_path: Path, target: str, recorded) -> None:
    from sgpred.workspace import record_path, recorded_path

    home = tmp_path / "ws" / "tracks"
    value = record_path(tmp_path / target, home)
    assert value == (recorded if recorded is not None else str(tmp_path / target))
    assert recorded_path(value, home) == tmp_path / target


def test_an_absolute_recorded_path_reads_as_it_is(tmp_path: Path) -> None:
    from sgpred.workspace import recorded_path

    assert recorded_path("/data/INTERACTION/maps/x.osm", tmp_path) == Path("/data/INTERACTION/maps/x.osm")


def test_file_fingerprints_follow_content_not_place_or_time(tmp_path: Path) -> None:
    from sgpred.workspace import fingerprint

    data = tmp_path / "a" / "raw"
    data.mkdir(parents=True)
    (data / "x.csv").write_text("1,2,3\n")
    (data / "y.csv").write_bytes(b"7" * (2 << 20))  # hashed by its head and tail
    original = fingerprint(data)
    copy = tmp_path / "b" / "raw"
    copy.parent.mkdir()
    _copy(data, copy)  # cp -r: new modification times
    assert fingerprint(copy) == original
    (copy / "x.csv").write_text("1,2,4\n")
    assert fingerprint(copy) != original
