"""sgpred.datasets.sources: compressed files and zip archive members read in place."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pyarrow as pa
import pytest

from sgpred.datasets import sources
from sgpred.errors import DataError


def make_zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def test_members_are_paths_through_the_archive(tmp_path):
    archive = make_zip(
        tmp_path / "data.zip",
        {
            "top/a/x.csv": b"h\n1\n",
            "top/maps/L.osm": b"<osm/>",
            "__MACOSX/top/a/._x.csv": b"\0",
            "top/a/._y.csv": b"",
        },
    )
    assert sources.is_archive(archive) and not sources.is_archive(tmp_path)
    assert sources.walk_archive(archive, lambda name: name.endswith(".csv")) == [
        archive / "top" / "a" / "x.csv"
    ]
    member = sources.member_of(archive / "top" / "a" / "x.csv")
    assert member == sources.Member(archive, "top/a/x.csv")
    assert sources.member_of(archive) is None and sources.member_of(tmp_path / "nowhere" / "x.csv") is None
    assert sources.is_source_file(archive / "top" / "maps" / "L.osm")
    assert not sources.is_source_file(archive / "top" / "maps" / "M.osm")
    assert sources.read_bytes(archive / "top" / "a" / "x.csv") == b"h\n1\n"
    assert sources.first_line(archive / "top" / "a" / "x.csv") == b"h"
    with pytest.raises(DataError, match="not in the archive"):
        sources.read_bytes(archive / "top" / "a" / "z.csv")
    with pytest.raises(DataError, match="not in the archive"):
        sources.first_line(archive / "top" / "a" / "z.csv")


def test_extract_copies_a_member_once_into_a_folder_named_by_its_fingerprint(tmp_path):
    archive = make_zip(tmp_path / "data.zip", {"maps/L.osm": b"<osm/>"})
    member = archive / "maps" / "L.osm"
    first = sources.extract(member, tmp_path / "cache")
    assert first.read_bytes() == b"<osm/>" and first.parent.name == sources.member_fingerprint(member)
    first.write_bytes(b"kept")  # found there: not written again
    assert sources.extract(member, tmp_path / "cache") == first and first.read_bytes() == b"kept"
    make_zip(archive, {"maps/L.osm": b"<osm changed/>"})
    changed = sources.extract(member, tmp_path / "cache")
    assert changed != first and changed.read_bytes() == b"<osm changed/>"
    assert sources.member_fingerprint(tmp_path / "data.zip") is None


@pytest.mark.parametrize("codec", ["gzip", "zstd"])
def test_compressed_names_and_streams(tmp_path, codec):
    if not pa.Codec.is_available(codec):
        pytest.skip(f"no {codec} codec in this pyarrow")
    suffix = {"gzip": ".gz", "zstd": ".zst"}[codec]
    path = tmp_path / f"vehicle_tracks_000.csv{suffix}"
    with pa.CompressedOutputStream(str(path), codec) as out:
        out.write(b"a,b\n1,2\n")
    assert sources.codec_of(path) == codec and sources.strip_suffixes(path, ".csv") == "vehicle_tracks_000"
    assert sources.read_bytes(path) == b"a,b\n1,2\n" and sources.first_line(path) == b"a,b"
    inner = make_zip(tmp_path / "d.zip", {f"x/t.csv{suffix}": path.read_bytes()})
    assert sources.read_bytes(inner / "x" / f"t.csv{suffix}") == b"a,b\n1,2\n"


def test_unreadable_inputs_are_data_errors(tmp_path, monkeypatch):
    bad_zip = tmp_path / "bad.zip"
    bad_zip.write_bytes(b"not a zip")
    with pytest.raises(DataError, match="unreadable zip archive") as err:
        sources.walk_archive(bad_zip, lambda name: True)
    assert err.value.path == str(bad_zip)
    with pytest.raises(DataError, match="input not found"):
        sources.open_input(tmp_path / "missing.csv")
    path = tmp_path / "t.csv.zst"
    path.write_bytes(b"")
    monkeypatch.setattr(sources, "codec_available", lambda codec: False)
    with pytest.raises(DataError, match="cannot read zstd-compressed files"):
        sources.open_input(path)
