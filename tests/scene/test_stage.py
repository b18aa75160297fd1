"""The build-graphs stage's output folder: a file, a parent that is a file, a folder without write
permission, a user's folder or another stage's output are refused in one line naming the path, before any
work and with nothing left behind; a failed build leaves no temporary folder."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgpred import api
from sgpred.errors import DataError, UsageError
from sgpred.tracks import to_table, write_scene, write_scenes_table


def write_tracks(folder: Path, map_path: str | None = None, location: str = "") -> Path:
    """A one-scene track folder: two cars 15 m apart on a straight road (lanes inferred without a map)."""
    frames = np.arange(1, 31)
    df = pd.concat(
        [
            pd.DataFrame(
                {
                    "dataset": "test",
                    "scene": "s1",
                    "location": location,
                    "track_id": t,
                    "frame": frames,
                    "timestamp_ms": 100 * frames,
                    "agent_type": "car",
                    "x": frames + dx,
                    "y": 0.0,
                    "heading": 0.0,
                    "vx": 10.0,
                    "vy": 0.0,
                    "speed": 10.0,
                    "length": 4.5,
                    "width": 1.8,
                    "is_ego": False,
                }
            )  # fmt: skip
            for t, dx in (("a", 0.0), ("b", 15.0))
        ],
        ignore_index=True,
    )
    write_scene(to_table(df), folder)
    write_scenes_table(
        [{"dataset": "test", "scene": "s1", "location": location, "map_path": map_path, "source": "test",
          "split": None, "tracks": 2, "rows": len(df), "frames": 30}],
        folder,
    )  # fmt: skip
    return folder


def leftovers(folder: Path) -> list[str]:
    return sorted(
        p.name for p in folder.iterdir() if ".tmp-" in p.name or ".old-" in p.name or "probe" in p.name
    )


@pytest.fixture
def tracks(tmp_path) -> Path:
    return write_tracks(tmp_path / "tracks")


def test_outputs_that_cannot_be_written(tracks, tmp_path, monkeypatch):
    (tmp_path / "afile").write_text("keep")
    for out in (tmp_path / "afile", tmp_path / "afile" / "graphs"):
        with pytest.raises(DataError) as err:
            api.build_graphs(workspace=tmp_path / "ws", tracks=tracks, out=out)
        assert err.value.path == str(out) and "file, not a folder" in str(err.value)
    with pytest.raises(DataError) as err:  # a workspace that is a file: its lanes cache cannot be written
        api.build_graphs(workspace=tmp_path / "afile", tracks=tracks, out=tmp_path / "graphs")
    assert err.value.path == str(tmp_path / "afile" / "cache" / "lanes")
    assert (tmp_path / "afile").read_text() == "keep" and not leftovers(tmp_path)
    assert not (tmp_path / "graphs").exists()

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", kwargs.get("dir"))

    (tmp_path / "ws" / "cache" / "lanes").mkdir(parents=True)  # (an existing cache is not probed)
    monkeypatch.setattr(tempfile, "mkdtemp", refuse)  # a folder without write permission
    with pytest.raises(DataError) as err:
        api.build_graphs(workspace=tmp_path / "ws", tracks=tracks, out=tmp_path / "ro" / "graphs")
    assert err.value.path == str(tmp_path / "ro" / "graphs") and "Permission denied" in str(err.value)
    assert not (tmp_path / "ro").exists()


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anywhere")
def test_a_folder_without_write_permission(tracks, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(DataError, match="cannot be written"):
            api.build_graphs(workspace=tmp_path / "ws", tracks=tracks, out=ro / "graphs")
    finally:
        ro.chmod(0o755)
    assert not list(ro.iterdir())


def test_a_users_folder_or_another_stages_output_is_never_replaced(tracks, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(UsageError) as err:
        api.build_graphs(workspace=tmp_path / "ws", tracks=tracks, out=mine)
    assert err.value.path == str(mine) and (mine / "notes.txt").read_text() == "mine"
    dedup = api.dedup(workspace=tmp_path / "ws", input=tracks)  # a stage output of another stage
    with pytest.raises(UsageError, match="holds the output of dedup"):
        api.build_graphs(workspace=tmp_path / "ws", tracks=tracks, out=dedup.output)
    assert (dedup.output / "report.json").exists()


def test_a_failed_build_leaves_nothing(tmp_path):
    tracks = write_tracks(
        tmp_path / "tracks", map_path=str(tmp_path / "maps" / "Nowhere.osm"), location="Nowhere"
    )
    with pytest.raises(DataError, match="Nowhere.osm"):
        api.build_graphs(workspace=tmp_path / "ws", tracks=tracks)
    assert not (tmp_path / "ws" / "graphs").exists() and not leftovers(tmp_path / "ws")
