"""``sgpred.api.synth``: both generators through the API, deterministic for a seed, checked options."""

from __future__ import annotations

from pathlib import Path

import pytest

from sgpred import api
from sgpred.datasets import synth_names
from sgpred.errors import OptionError, UsageError
from sgpred.workspace import MANIFEST, Workspace

DATASETS = synth_names()

TINY = {
    "interaction": {"duration": 8.0, "vehicles": 3, "pedestrians": 1, "recordings": 2},
    "pandaset": {"frames": 4, "sequences": 2},
    "argoverse2": {"scenarios": 3, "vehicles": 3},
}


def _files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` but the manifest (which holds the time it was written)."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != MANIFEST
    }


def test_every_dataset_is_tested() -> None:
    assert set(TINY) == set(DATASETS)


@pytest.mark.parametrize("dataset", DATASETS)
def test_same_seed_same_bytes(dataset: str, tmp_path: Path) -> None:
    events: list[tuple[str, int, int | None]] = []
    a = api.synth(
        dataset,
        tmp_path / "a",
        seed=3,
        progress=lambda t, d, n, s="": events.append((t, d, n)),
        **TINY[dataset],
    )
    b = api.synth(dataset, tmp_path / "b", seed=3, **TINY[dataset])
    c = api.synth(dataset, tmp_path / "c", seed=4, **TINY[dataset])
    assert a.status == b.status == "done" and a.output == tmp_path / "a"
    assert a.stage == f"synth-{dataset}" and a.counts == b.counts and a.elapsed_s >= 0
    files = _files(a.output)
    assert len(files) > 4 and files == _files(b.output) != _files(c.output)
    assert events[0][1] == 0 and events[-1][1] == events[-1][2] == (3 if dataset == "argoverse2" else 2)


def test_interaction_counts_and_skip(tmp_path: Path) -> None:
    first = api.synth("interaction", tmp_path / "raw", seed=1, **TINY["interaction"])
    assert (
        first.counts["lanelets"] == 13 and first.counts["vehicles"] == 6 and first.counts["pedestrians"] == 2
    )
    assert (
        first.info["map"] == tmp_path / "raw" / "maps" / "SYN_Merge_Crossing.osm"
        and first.info["map"].exists()
    )
    assert first.info["recordings"] == 2 and first.info["seed"] == 1
    assert sorted(p.name for p in (tmp_path / "raw" / "recorded_trackfiles" / "SYN_Merge_Crossing").iterdir()) == [
        "pedestrian_tracks_000.csv", "pedestrian_tracks_001.csv", "vehicle_tracks_000.csv", "vehicle_tracks_001.csv",
    ]  # fmt: skip
    again = api.synth("interaction", tmp_path / "raw", seed=1, **TINY["interaction"])
    assert again.skipped and again.counts == first.counts
    assert (
        api.synth("interaction", tmp_path / "raw", seed=1, force=True, **TINY["interaction"]).status == "done"
    )
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(UsageError, match="not an sgpred stage output"):
        api.synth("interaction", tmp_path / "mine")


def test_default_output_is_in_the_workspace(tmp_path: Path) -> None:
    res = api.synth("interaction", workspace=tmp_path, **TINY["interaction"])
    assert res.output == Workspace(tmp_path).synth / "interaction" and (res.output / MANIFEST).exists()


def test_pandaset_counts_and_refuses_a_full_folder(tmp_path: Path) -> None:
    res = api.synth("pandaset", tmp_path / "ps", seed=0, frames=3, sequences=2, gzip=False)
    assert res.counts["sequences"] == 2 and res.counts["frames"] == 6
    assert res.counts["cuboids"] > res.counts["duplicates"] > 0 and res.info["seed"] == 0
    assert sorted(p.name for p in (tmp_path / "ps" / "002" / "annotations" / "cuboids").iterdir()) == [
        "00.pkl", "01.pkl", "02.pkl",
    ]  # fmt: skip
    with pytest.raises(OptionError, match="not empty") as exc:
        api.synth("pandaset", tmp_path / "ps", frames=3)
    assert exc.value.key == "force"
    assert api.synth("pandaset", tmp_path / "ps", frames=3, force=True).counts["sequences"] == 1
    assert sorted(p.name for p in (tmp_path / "ps").iterdir()) == ["001"]


@pytest.mark.parametrize(
    "dataset, options, key",
    [
        ("interaction", {"recordings": 0}, "recordings"),
        ("interaction", {"duration": 0.5}, "duration"),
        ("interaction", {"sequences": 2}, "sequences"),
        ("pandaset", {"frames": 1}, "frames"),
        ("pandaset", {"gzip": 1}, "gzip"),
        ("pandaset", {"density": -1.0}, "density"),
        ("nuscenes", {}, "dataset"),
    ],
)
def test_bad_options_name_their_key(dataset: str, options: dict, key: str, tmp_path: Path) -> None:
    with pytest.raises(OptionError) as exc:
        api.synth(dataset, tmp_path / "out", **options)
    assert exc.value.key == key
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("dataset", DATASETS)
def test_an_output_that_cannot_be_written_is_one_data_error(dataset: str, tmp_path: Path) -> None:
    from sgpred.errors import DataError

    (tmp_path / "afile").write_text("keep")
    for out in (tmp_path / "afile", tmp_path / "afile" / "raw"):
        with pytest.raises(DataError) as exc:
            api.synth(dataset, out, **TINY[dataset])
        assert exc.value.path == str(out) and "file, not a folder" in str(exc.value)
    with pytest.raises(DataError) as exc:  # the workspace itself is a file
        api.synth(dataset, workspace=tmp_path / "afile", **TINY[dataset])
    assert exc.value.path == str(tmp_path / "afile" / "synth" / dataset)
    assert (tmp_path / "afile").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing else, no temporary folder


def test_interaction_refuses_another_stages_output(tmp_path: Path) -> None:
    from sgpred.workspace import Stage

    with Stage(tmp_path / "tracks", "convert", {}, inputs={}).writing() as run:
        (run.path / "scenes.parquet").write_text("")
    with pytest.raises(UsageError, match="holds the output of convert"):
        api.synth("interaction", tmp_path / "tracks", **TINY["interaction"])
    assert (tmp_path / "tracks" / "scenes.parquet").exists()
