"""`sgpred build-graphs` (and dedup, synth) with odd output paths: one line naming the path, exit 1 (2 for a
folder it must not replace), no traceback, nothing written or left behind."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def tracks(tmp_path_factory):
    from sgpred import api

    root = tmp_path_factory.mktemp("graphs_cli")
    api.synth("interaction", root / "raw", duration=8.0, vehicles=3, pedestrians=1)
    return api.convert("interaction", root / "raw", workspace=root / "ws").output


@pytest.mark.parametrize("stage", ["build-graphs", "dedup"])
def test_odd_outputs(sgpred_cli, tracks, tmp_path, stage):
    (tmp_path / "afile").write_text("keep")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    source = "--tracks" if stage == "build-graphs" else "--input"
    cases = [
        (tmp_path / "afile", 1, "is a file, not a folder; give a folder for this output"),
        (tmp_path / "afile" / "out", 1, f"cannot be written: {tmp_path / 'afile'} is a file, not a folder"),
        (tmp_path / "mine", 2, "output folder exists and is not an sgpred stage output; choose a new one"),
    ]
    for out, want, text in cases:
        code, _, err = sgpred_cli("-w", tmp_path / "ws", stage, source, tracks, "--out", out)
        assert code == want and err.strip() == f"error: {out}: {text}", err
    assert (tmp_path / "afile").read_text() == "keep" and (
        tmp_path / "mine" / "notes.txt"
    ).read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "mine"]


def test_synth_into_a_file(sgpred_cli, tmp_path):
    (tmp_path / "afile").write_text("keep")
    for dataset in ("interaction", "pandaset"):
        code, _, err = sgpred_cli("synth", dataset, tmp_path / "afile" / "raw")
        assert (
            code == 1
            and err.startswith(f"error: {tmp_path / 'afile' / 'raw'}: cannot be written")
            and len(err.splitlines()) == 1
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]
