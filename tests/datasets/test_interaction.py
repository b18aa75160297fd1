"""sgpred.datasets.interaction: both layouts, headings, row faults, maps, split; and every real row."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from sgpred.datasets import get_adapter
from sgpred.datasets import interaction as ia
from sgpred.errors import DataError, OptionError
from sgpred.tracks import TRACK_COLUMNS, read_scene, read_scenes, read_tracks, write_scenes_table

VEH = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
PED = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"
V12 = "case_id," + VEH


def veh_lines(
    track: int, frames: range, x0: float = 1000.0, vx: float = 10.0, kind: str = "car"
) -> list[str]:
    return [
        f"{track},{f},{100 * f},{kind},{x0 + vx * 0.1 * (f - frames[0]):.3f},1000.5,{vx},0,0.01,4.5,1.8"
        for f in frames
    ]


def write(path: Path, header: str, lines: list[str]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join([header, *lines]) + "\n")
    return path


def recording(
    root: Path, location: str = "DR_TEST", number: str = "000", peds: list[str] | None = None
) -> Path:
    folder = root / "recorded_trackfiles" / location
    write(folder / f"vehicle_tracks_{number}.csv", VEH, veh_lines(1, range(1, 6)) + veh_lines(2, range(3, 9)))
    if peds is not None:
        write(folder / f"pedestrian_tracks_{number}.csv", PED, peds)
    return folder


def convert(root: Path, out: Path, **kw) -> tuple[ia.Plan, ia.Totals]:
    plan = ia.discover(root, **kw)
    out.mkdir(parents=True, exist_ok=True)
    totals = ia.Totals()
    scenes = []
    for job in ia.with_out(plan.jobs, out):
        result = ia.convert_job(job)
        totals.add(result)
        scenes.extend(result.scenes)
    write_scenes_table([vars(s) for s in scenes], out)
    return plan, totals


def test_registry_imports_the_adapter():
    assert get_adapter("interaction") is ia.ADAPTER


def test_vehicles_and_pedestrians_of_one_recording_are_one_scene(tmp_path):
    peds = [f"P1,{f},{100 * f},pedestrian/bicycle,1010,{995 + 0.12 * f:.3f},0,1.2" for f in range(2, 7)]
    recording(tmp_path / "in", peds=peds)
    (tmp_path / "in" / "maps").mkdir()
    (tmp_path / "in" / "maps" / "DR_TEST.osm").write_text("<osm/>")
    plan, totals = convert(tmp_path / "in", tmp_path / "out")
    assert [j.scene for j in plan.jobs] == ["DR_TEST_000"]
    assert plan.maps == {"DR_TEST": str((tmp_path / "in" / "maps" / "DR_TEST.osm").resolve())}
    df = read_scene(tmp_path / "out", "interaction", "DR_TEST_000")
    assert list(df.columns) == list(TRACK_COLUMNS)
    assert len(df) == 5 + 6 + 5 == totals.rows_out == totals.rows_in
    assert set(df.track_id) == {"1", "2", "P1"}
    ped = df[df.track_id == "P1"]
    assert (ped.agent_type == "pedestrian_bicycle").all()
    assert ped.length.isna().all() and ped.width.isna().all()
    np.testing.assert_allclose(ped.heading, np.pi / 2)
    car = df[df.track_id == "1"]
    np.testing.assert_allclose(car.heading, 0.01)
    np.testing.assert_allclose(car.speed, 10.0)
    assert (car.frame.to_numpy() == np.arange(1, 6)).all() and (car.timestamp_ms == 100 * car.frame).all()
    assert not df.is_ego.any() and df.motion_state.isna().all()
    scenes = read_scenes(tmp_path / "out")
    assert scenes.map_path.tolist() == [plan.maps["DR_TEST"]]
    assert scenes.loc[0, "tracks"] == 3 and scenes.loc[0, "frames"] == 8


def test_rows_are_stored_sorted_by_track_id_text_then_frame(tmp_path):
    lines = veh_lines(10, range(5, 8)) + veh_lines(9, range(1, 4))[::-1] + veh_lines(100, range(2, 4))
    write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", VEH, lines)
    convert(tmp_path / "in", tmp_path / "out")
    df = read_tracks(tmp_path / "out")
    assert list(zip(df.track_id, df.frame, strict=True)) == sorted(zip(df.track_id, df.frame, strict=True))
    assert df.track_id.tolist()[:4] == ["10", "10", "10", "100"]


def test_psi_is_wrapped_and_unknown_agent_types_become_other(tmp_path):
    lines = [f"1,{f},{100 * f},Truck_Bus,1000,1000,-1,0,{np.pi + 0.5},10,2.5" for f in (1, 2)]
    lines += [f"2,{f},{100 * f},tram,1000,1010,1,0,-7,30,2.5" for f in (1, 2)]
    write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", VEH, lines)
    _, totals = convert(tmp_path / "in", tmp_path / "out")
    df = read_tracks(tmp_path / "out")
    np.testing.assert_allclose(df[df.track_id == "1"].heading, 0.5 - np.pi)
    np.testing.assert_allclose(df[df.track_id == "2"].heading, -7 + 2 * np.pi)
    assert df.heading.between(-np.pi, np.pi, inclusive="right").all()
    assert df.set_index("track_id").agent_type.to_dict() == {"1": "truck", "2": "other"}
    assert totals.unknown_agent_types == {"tram": 2}


def test_pedestrian_heading_carries_over_when_standing():
    # one track: standing, walking north, standing, walking east, standing; a second that never moves
    vx = np.array([0, 0, 0, 0, 0, 1.0, 0, 0, 0.01, 0.0])
    vy = np.array([0, 1.0, 1.0, 0, 0.01, 0, 0, 0, 0, 0.0])
    psi = np.full(10, np.nan)
    h = ia._heading(psi, vx, vy, starts=np.array([0, 9]))
    np.testing.assert_allclose(h[:9], [np.pi / 2] * 5 + [0, 0, 0, 0])
    assert h[9] == 0.0  # atan2(0, 0) for a track that never moves


def test_v12_cases_are_scenes_with_their_own_track_ids(tmp_path):
    rows = []
    for case in (1, 7):
        for track in (1, 2):
            rows += [f"{case}.0,{line}" for line in veh_lines(track, range(1, 4))]
    rows.append("7.0,3,1,100,pedestrian/bicycle,1001,1001,0.5,0.5,,,")
    write(tmp_path / "in" / "DR_USA_Intersection_EP0_val.csv", V12, rows)
    plan, totals = convert(tmp_path / "in", tmp_path / "out")
    scenes = read_scenes(tmp_path / "out").set_index("scene")
    assert list(scenes.index) == ["DR_USA_Intersection_EP0_val_case1", "DR_USA_Intersection_EP0_val_case7"]
    assert scenes.tracks.tolist() == [2, 3] and scenes.rows.tolist() == [6, 7]
    assert (scenes.split == "val").all() and (scenes.location == "DR_USA_Intersection_EP0").all()
    case7 = read_scene(tmp_path / "out", "interaction", "DR_USA_Intersection_EP0_val_case7")
    ped = case7[case7.track_id == "3"].iloc[0]
    assert ped.agent_type == "pedestrian_bicycle" and np.isnan(ped.length)
    assert ped.heading == pytest.approx(np.pi / 4)
    assert totals.rows_in == totals.rows_out == 13


def test_v12_case_id_must_be_whole_and_root_may_be_one_file(tmp_path):
    path = write(tmp_path / "in" / "x_train.csv", V12, [f"1.5,{line}" for line in veh_lines(1, range(1, 3))])
    with pytest.raises(DataError, match="case_id 1.5 is not a whole number") as err:
        convert(path, tmp_path / "out")
    assert err.value.key == "line 2"
    path.write_text("\n".join([V12, *(f"3.0,{line}" for line in veh_lines(1, range(1, 3)))]) + "\n")
    plan, totals = convert(path, tmp_path / "out2")
    assert [s for s in read_scenes(tmp_path / "out2").scene] == ["x_train_case3"]
    assert plan.warnings and "names no location" in plan.warnings[0]


def test_split_list_marks_listed_recordings_val(tmp_path):
    root = tmp_path / "in"
    recording(root, number="000")
    recording(root, number="004")
    (root / "recorded_trackfiles" / "validation-set-list_x.txt").write_text(
        "DR_OTHER \nvehicle_tracks_000\n\nDR_TEST \nvehicle_tracks_004\nvehicle_tracks_009"
    )
    convert(root, tmp_path / "out")
    split = read_scenes(tmp_path / "out").set_index("scene").split.to_dict()
    assert split == {"DR_TEST_000": "train", "DR_TEST_004": "val"}
    convert(root, tmp_path / "out2", split=None)
    assert read_scenes(tmp_path / "out2").split.isna().all()


def test_nan_positions_and_exact_duplicates_are_dropped_and_counted(tmp_path):
    lines = veh_lines(1, range(1, 6))
    lines[1] = lines[1].replace("1000.5", "NaN")  # y
    lines[2] = lines[2].replace(",10.0,0,", ",,0,")  # vx empty
    lines.append(lines[3])  # an exact repeat
    lines.append("5," + lines[4].split(",", 1)[1].replace("1000.5", "", 1))  # another track, y empty
    path = write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", VEH, lines)
    _, totals = convert(tmp_path / "in", tmp_path / "out")
    assert totals.rows_in == 7
    assert dict(totals.dropped) == {"nan_position": 2, "nan_velocity": 1, "duplicate_row": 1}
    assert totals.rows_out == totals.rows_in - sum(totals.dropped.values()) == 3
    df = read_tracks(tmp_path / "out")
    assert df.frame.tolist() == [1, 4, 5]
    assert path.exists()


@pytest.mark.parametrize(
    ("header", "lines", "message", "key"),
    [
        (VEH.replace(",vy", ""), ["1,1,100,car,1,2,3,0,4,1"], "missing column(s) vy", "header"),
        (
            VEH,
            ["1,1,100,car,1,2,3,0,0,4,1", "1,2,200,car,abc,2,3,0,0,4,1"],
            "non-numeric value 'abc'",
            "line 3, column x",
        ),
        (VEH, ["1,1.5,100,car,1,2,3,0,0,4,1"], "non-integer value '1.5'", "line 2, column frame_id"),
        (VEH, ["1,1,100,car,1,2,3,0,0,4,1", "1,2,200,car,1,2"], "row has 6 fields", "line 3"),
        (VEH, [], "empty file (a header but no rows)", "line 2"),
        (
            VEH,
            ["1,1,100,car,1,2,3,0,0,4,1", "1,1,100,car,1,2.5,3,0,0,4,1"],
            "duplicate rows for track '1' frame 1 disagree in y",
            "line 3",
        ),
    ],
)
def test_bad_files_raise_one_data_error_naming_the_place(tmp_path, header, lines, message, key):
    path = write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", header, lines)
    with pytest.raises(DataError) as err:
        convert(tmp_path / "in", tmp_path / "out")
    assert message in err.value.message and err.value.key == key and err.value.path == str(path)
    assert "\n" not in str(err.value)


def test_empty_file_and_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no INTERACTION recordings"):
        ia.discover(tmp_path / "empty")
    path = tmp_path / "in" / "vehicle_tracks_000.csv"
    path.parent.mkdir()
    path.write_bytes(b"")
    with pytest.raises(DataError, match="empty file") as err:
        ia.discover(tmp_path / "in")
    assert err.value.path == str(path)


def test_clashing_ids_between_vehicle_and_pedestrian_files(tmp_path):
    recording(tmp_path / "in", peds=["2,1,100,pedestrian/bicycle,1,1,0,1"])
    with pytest.raises(DataError, match="also a vehicle id"):
        convert(tmp_path / "in", tmp_path / "out")


def test_missing_map_is_a_warning(tmp_path):
    recording(tmp_path / "in")
    plan = ia.discover(tmp_path / "in")
    assert plan.maps == {"DR_TEST": None}
    assert any("no Lanelet2 map" in w for w in plan.warnings)
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "DR_TEST.osm").write_text("<osm/>")
    assert ia.discover(tmp_path / "in", maps_dir=maps).maps["DR_TEST"] == str(
        (maps / "DR_TEST.osm").resolve()
    )


def test_rows_beyond_the_physical_bounds_are_dropped_and_counted(tmp_path):
    lines = veh_lines(1, range(1, 11))
    lines[1] = lines[1].replace(",1000.5,", ",1e308,")  # y absurd
    lines[2] = lines[2].replace(",1000.5,", ",-2e7,")  # y beyond 1e7 m
    lines[3] = lines[3].replace(",10.0,0,", ",151,0,")  # 151 m/s
    lines[4] = lines[4].replace(",4.5,1.8", ",0,1.8")  # zero length
    lines[5] = lines[5].replace(",4.5,1.8", ",4.5,inf")  # infinite width
    lines[6] = lines[6].replace(",4.5,1.8", ",51,1.8")  # 51 m long
    lines[7] = lines[7].replace(",1000.5,", ",inf,")  # not finite: nan_position as before
    path = write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", VEH, lines)
    peds = ["P1,1,100,pedestrian/bicycle,1000,1000,1,0", "P1,2,200,pedestrian/bicycle,1000.1,1e9,1,0"]
    write(tmp_path / "in" / "LOC" / "pedestrian_tracks_000.csv", PED, peds)
    _, totals = convert(tmp_path / "in", tmp_path / "out")
    assert dict(totals.dropped) == {
        "position_out_of_range": 3, "velocity_out_of_range": 1, "bad_size": 3, "nan_position": 1
    }  # fmt: skip
    df = read_tracks(tmp_path / "out")
    assert sorted(zip(df.track_id, df.frame, strict=True)) == [("1", 1), ("1", 9), ("1", 10), ("P1", 1)]
    assert df.loc[df.track_id == "P1", "length"].isna().all()  # no size given is not a bad size
    (result,) = [ia.convert_job(j) for j in ia.with_out(ia.discover(tmp_path / "in").jobs, tmp_path / "o2")]
    assert result.first_dropped["position_out_of_range"] == f"{path} line 3"
    assert "dropped 3 row(s): bad_size (first at" in "\n".join(ia.result_warnings(result))


def test_v12_rows_beyond_the_bounds_are_dropped(tmp_path):
    lines = [f"1.0,{line}" for line in veh_lines(1, range(1, 4))]
    lines[1] = lines[1].replace(",10.0,0,", ",0,-200,")
    write(tmp_path / "in" / "DR_X_val.csv", V12, lines)
    _, totals = convert(tmp_path / "in", tmp_path / "out")
    assert dict(totals.dropped) == {"velocity_out_of_range": 1} and totals.rows_out == 2


def test_symlinked_folders_are_followed_and_maps_found_beside_the_links(tmp_path):
    elsewhere = recording(tmp_path / "elsewhere", location="DR_LINKED")  # the real folder
    (elsewhere.parent / "validation-set-list.txt").write_text("DR_LINKED\nvehicle_tracks_000\n")
    root = tmp_path / "root"
    (root / "maps").mkdir(parents=True)
    (root / "maps" / "DR_LINKED.osm").write_text("<osm/>")
    (root / "recorded_trackfiles").symlink_to(elsewhere.parent, target_is_directory=True)
    (elsewhere / "loop").symlink_to(elsewhere.parent, target_is_directory=True)  # a cycle: walked once
    plan = ia.discover(root)
    assert [job.scene for job in plan.jobs] == ["DR_LINKED_000"]
    assert plan.files == [root / "recorded_trackfiles" / "DR_LINKED" / "vehicle_tracks_000.csv"]
    assert plan.maps == {"DR_LINKED": str((root / "maps" / "DR_LINKED.osm").resolve())}
    assert plan.split_file is not None and plan.jobs[0].split == "val"
    assert not plan.warnings


def test_the_devkit_test_scenario_is_left_out_unless_asked(tmp_path):
    recording(tmp_path / "in")
    test_folder = recording(tmp_path / "in", location=ia.TEST_SCENARIO)
    plan = ia.discover(tmp_path / "in")
    assert [job.scene for job in plan.jobs] == ["DR_TEST_000"]
    assert any("left out 1 file(s) of .TestScenarioForScripts" in w for w in plan.warnings)
    plan = ia.discover(tmp_path / "in", include_test_scenario=True)
    assert sorted(job.location for job in plan.jobs) == [ia.TEST_SCENARIO, "DR_TEST"]
    plan = ia.discover(test_folder)  # named as ROOT: converted
    assert [job.location for job in plan.jobs] == [ia.TEST_SCENARIO]
    assert not any("left out" in w for w in plan.warnings)
    (tmp_path / "in" / "recorded_trackfiles" / "DR_TEST" / "vehicle_tracks_000.csv").unlink()
    with pytest.raises(DataError, match="besides the devkit's .TestScenarioForScripts .*--include-test"):
        ia.discover(tmp_path / "in")
    with pytest.raises(OptionError, match="include_test_scenario"):
        ia.ConvertOptions(include_test_scenario=1)  # type: ignore[arg-type]


def test_missing_map_warning_says_where_and_how_to_give_one(tmp_path):
    folder = recording(tmp_path / "in")
    (tmp_path / "in" / "maps").mkdir()
    (tmp_path / "in" / "maps" / "DR_TEST.osm").write_text("<osm/>")
    assert ia.discover(tmp_path / "in").maps["DR_TEST"] is not None  # the dataset's own layout
    plan = ia.discover(folder / "vehicle_tracks_000.csv")  # one file: its map is not beside it
    (warning,) = plan.warnings
    assert warning.startswith("no Lanelet2 map found for location 'DR_TEST'")
    assert f"up to {folder.parent}" in warning and "give a maps folder (--maps)" in warning
    (tmp_path / "other").mkdir()
    (warning,) = ia.discover(folder, maps_dir=tmp_path / "other").warnings
    assert f"{tmp_path / 'other' / 'DR_TEST.osm'} does not exist" in warning and "--maps" in warning


# ------------------------------------------------------------------------------- compressed, archives


def compress(src: Path, dest: Path, codec: str = "gzip") -> Path:
    """``src`` written to ``dest`` through pyarrow's codec (gzip, zstd)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    with pa.CompressedOutputStream(str(dest), codec) as out:
        out.write(src.read_bytes())
    return dest


def scene_bytes(out: Path) -> dict[str, bytes]:
    """Every scene file of a track folder: relative path -> bytes."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("part-0.parquet"))}


CODECS = ["gzip", pytest.param("zstd", marks=pytest.mark.skipif(
    not pa.Codec.is_available("zstd"), reason="this pyarrow has no zstd codec"))]  # fmt: skip


@pytest.mark.parametrize("codec", CODECS)
def test_compressed_files_convert_to_the_same_bytes_as_their_plain_twins(tmp_path, codec):
    peds = [f"P1,{f},{100 * f},pedestrian/bicycle,1010,{995 + 0.12 * f:.3f},0,1.2" for f in range(2, 7)]
    folder = recording(tmp_path / "plain", peds=peds)
    v12 = write(
        tmp_path / "plain" / "DR_X_val.csv", V12, [f"3.0,{line}" for line in veh_lines(1, range(1, 4))]
    )
    suffix = {"gzip": ".gz", "zstd": ".zst"}[codec]
    packed = tmp_path / "packed" / "recorded_trackfiles" / "DR_TEST"
    for src in [*folder.iterdir(), v12]:
        dest = packed / src.name if src.parent == folder else tmp_path / "packed" / src.name
        compress(src, dest.with_name(dest.name + suffix), codec)
    plan_a, totals_a = convert(tmp_path / "plain", tmp_path / "a")
    plan_b, totals_b = convert(tmp_path / "packed", tmp_path / "b")
    assert [j.scene for j in plan_b.jobs] == [j.scene for j in plan_a.jobs] == ["DR_TEST_000", "DR_X_val"]
    assert all(str(p).endswith(suffix) for p in plan_b.files) and len(plan_b.files) == 3
    assert (
        scene_bytes(tmp_path / "a") == scene_bytes(tmp_path / "b") and len(scene_bytes(tmp_path / "a")) == 2
    )
    assert totals_a.counts() == totals_b.counts()


@pytest.mark.parametrize(
    ("lines", "message", "key"),
    [
        (
            ["1,1,100,car,1,2,3,0,0,4,1", "1,2,200,car,abc,2,3,0,0,4,1"],
            "non-numeric value 'abc'",
            "line 3, column x",
        ),
        (["1,1,100,car,1,2,3,0,0,4,1", "1,2,200,car,1,2"], "row has 6 fields", "line 3"),
        (["1,1,100,car,1,2,3,0,0,4,1", "1,1,100,car,1,2.5,3,0,0,4,1"], "disagree in y", "line 3"),
    ],
)
def test_errors_in_a_gzip_file_name_it_and_the_line(tmp_path, lines, message, key):
    plain = write(tmp_path / "plain" / "vehicle_tracks_000.csv", VEH, lines)
    path = compress(plain, tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv.gz")
    with pytest.raises(DataError) as err:
        convert(tmp_path / "in", tmp_path / "out")
    assert message in err.value.message and err.value.key == key and err.value.path == str(path)


def test_damaged_gzip_is_one_data_error(tmp_path):
    plain = write(tmp_path / "plain" / "vehicle_tracks_000.csv", VEH, veh_lines(1, range(1, 200)))
    data = compress(plain, tmp_path / "x.gz").read_bytes()
    path = tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv.gz"
    path.parent.mkdir(parents=True)
    path.write_bytes(data[: len(data) // 2])  # the header reads, the rest is cut off
    with pytest.raises(DataError, match="unreadable file") as err:
        convert(tmp_path / "in", tmp_path / "out")
    assert err.value.path == str(path) and "\n" not in str(err.value)
    path.write_bytes(b"not gzip at all\n")
    with pytest.raises(DataError, match="unreadable file") as err:
        ia.discover(tmp_path / "in")
    assert err.value.path == str(path)


def zip_folder(root: Path, archive: Path) -> Path:
    """``root`` zipped as distributed (``root.name/`` inside), with macOS debris that must be ignored."""
    import zipfile

    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            zf.write(p, p.relative_to(root.parent).as_posix())
        zf.writestr(f"__MACOSX/{root.name}/recorded_trackfiles/DR_TEST/._vehicle_tracks_000.csv", b"\0junk")
    return archive


def dataset_zip(tmp_path: Path, top: str = "INTERACTION-Dataset-DR-v1_1") -> tuple[Path, Path]:
    """A tiny dataset as a folder and as the zip of it: two recordings, pedestrians, a map, the
    validation list."""
    root = tmp_path / "folder" / top
    peds = [f"P1,{f},{100 * f},pedestrian/bicycle,1010,{995 + 0.12 * f:.3f},0,1.2" for f in range(2, 7)]
    recording(root, number="000", peds=peds)
    recording(root, number="001")
    (root / "maps").mkdir()
    (root / "maps" / "DR_TEST.osm").write_text("<osm/>")
    (root / "recorded_trackfiles" / "validation-set-list.txt").write_text("DR_TEST\nvehicle_tracks_001\n")
    return root, zip_folder(root, tmp_path / f"{top}.zip")


def test_a_zip_archive_is_read_in_place_like_its_folder(tmp_path):
    root, archive = dataset_zip(tmp_path)
    cache = tmp_path / "cache"
    plan_a, totals_a = convert(root, tmp_path / "a")
    plan_b, totals_b = convert(archive, tmp_path / "b", cache=cache)
    inside = archive / root.name / "recorded_trackfiles" / "DR_TEST"
    assert plan_b.files == [inside / "vehicle_tracks_000.csv", inside / "pedestrian_tracks_000.csv",
                            inside / "vehicle_tracks_001.csv"]  # fmt: skip
    assert (
        scene_bytes(tmp_path / "a") == scene_bytes(tmp_path / "b") and totals_a.counts() == totals_b.counts()
    )
    scenes = read_scenes(tmp_path / "b").set_index("scene")
    assert scenes.split.to_dict() == {"DR_TEST_000": "train", "DR_TEST_001": "val"}
    (map_copy,) = [p for p in cache.rglob("*") if p.is_file()]  # the map, and nothing else
    assert map_copy.name == "DR_TEST.osm" and map_copy.read_text() == "<osm/>"
    assert scenes.map_path.tolist() == [str(map_copy.resolve())] * 2
    assert plan_b.map_members == {"DR_TEST": archive / root.name / "maps" / "DR_TEST.osm"}
    assert not any(p.suffix == ".csv" for p in tmp_path.rglob("*") if "folder" not in p.parts)


def test_a_v12_archive_finds_its_maps_beside_the_split_folders(tmp_path):
    root = tmp_path / "folder" / "INTERACTION-Dataset-DR-multi-v1_2"
    write(root / "train" / "DR_TEST_train.csv", V12, [f"1.0,{line}" for line in veh_lines(1, range(1, 4))])
    (root / "maps").mkdir()
    (root / "maps" / "DR_TEST.osm").write_text("<osm/>")
    archive = zip_folder(root, tmp_path / "multi.zip")
    plan = ia.discover(archive, cache=tmp_path / "cache")
    (job,) = plan.jobs
    assert (job.scene, job.location, job.split) == ("DR_TEST_train", "DR_TEST", "train")
    assert job.map_path is not None and Path(job.map_path).read_text() == "<osm/>" and not plan.warnings


def test_a_recording_both_plain_and_compressed_is_an_error(tmp_path):
    plain = write(tmp_path / "in" / "LOC" / "vehicle_tracks_000.csv", VEH, veh_lines(1, range(1, 4)))
    compress(plain, plain.with_name(plain.name + ".gz"))
    with pytest.raises(DataError, match="two vehicle files for one recording"):
        ia.discover(tmp_path / "in")


def test_archive_fingerprints_follow_the_members(tmp_path):
    root, archive = dataset_zip(tmp_path)
    first = ia.input_fingerprints(ia.discover(archive, cache=tmp_path / "cache"))
    assert set(first) == {"recordings", "maps", "split"}
    zip_folder(root, archive)  # a new archive file with the same members: the same inputs
    assert ia.input_fingerprints(ia.discover(archive, cache=tmp_path / "cache")) == first
    write(root / "recorded_trackfiles" / "DR_TEST" / "vehicle_tracks_001.csv", VEH, veh_lines(3, range(1, 4)))
    again = ia.input_fingerprints(ia.discover(zip_folder(root, archive), cache=tmp_path / "cache"))
    assert again["recordings"] != first["recordings"] and again["maps"] == first["maps"]


# ----------------------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def real(interaction_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("real") / "tracks"
    plan, totals = convert(interaction_root, out, include_test_scenario=True)
    return interaction_root, plan, totals, out


@pytest.mark.realdata
def test_every_real_row_is_converted(real):
    root, plan, totals, out = real
    csvs = sorted(root.rglob("*.csv"))
    assert sorted(plan.files) == csvs
    opts = pacsv.ConvertOptions(column_types={"track_id": pa.string(), "case_id": pa.float64()})
    want: dict[str, list[tuple]] = {}  # scene -> (track_id, frame) of every raw row
    raw_rows = 0
    for csv in csvs:
        raw = pacsv.read_csv(csv, convert_options=opts).to_pandas()
        raw_rows += len(raw)
        if "case_id" in raw:
            scenes = [f"{csv.stem}_case{int(c)}" for c in raw.case_id]
        else:
            scenes = [f"{csv.parent.name}_{csv.stem[-3:]}"] * len(raw)
        for scene, track, frame in zip(scenes, raw.track_id, raw.frame_id, strict=True):
            want.setdefault(scene, []).append((track, frame))
    got = read_tracks(out)
    assert len(got) == raw_rows == totals.rows_in == totals.rows_out
    assert sum(totals.dropped.values()) == 0
    assert set(got.scene) == set(want)
    for scene, part in got.groupby("scene"):
        assert sorted(zip(part.track_id, part.frame, strict=True)) == sorted(want[scene]), scene


@pytest.mark.realdata
def test_real_pedestrians_v12_maps_and_split(real):
    root, plan, totals, out = real
    scenes = read_scenes(out).set_index("scene")
    ep0 = read_scene(out, "interaction", "DR_USA_Intersection_EP0_000")
    ped = ep0[ep0.track_id.str.startswith("P")]
    assert len(ped) == 3958 and (ped.agent_type == "pedestrian_bicycle").all()
    assert ped.heading.between(-np.pi, np.pi, inclusive="right").all()
    cars = ep0[~ep0.track_id.str.startswith("P")]
    assert (cars.agent_type == "car").all() and cars.length.notna().all()
    v12 = scenes[scenes.index.str.startswith("01_tracks_case")]
    assert sorted(v12.index) == ["01_tracks_case1", "01_tracks_case2", "01_tracks_case35"]
    assert v12.rows.sum() == 280 and v12.split.isna().all()
    rec = scenes.drop(v12.index)
    assert (rec.split == "train").all()  # none of these recordings is on the official validation list
    assert rec.map_path.notna().all() and all(Path(p).is_file() for p in rec.map_path)
    per_loc = totals.counts()["per_location"]
    assert per_loc["DR_USA_Roundabout_FT"]["scenes"] == 2


@pytest.mark.realdata
def test_real_test_scenario_is_left_out_by_default(interaction_root):
    plan = ia.discover(interaction_root)
    assert ia.TEST_SCENARIO not in {job.location for job in plan.jobs} and len(plan.jobs) == 6
    assert ia.TEST_SCENARIO not in plan.maps
    assert sum("left out 1 file(s)" in w for w in plan.warnings) == 1


@pytest.mark.realdata
def test_real_gzip_recording_gives_the_rows_of_its_plain_twin(shared_data, tmp_path):
    name = "DR_USA_Intersection_EP0/vehicle_tracks_000.csv"
    packed = shared_data / "interaction-full" / "recorded_trackfiles" / f"{name}.gz"
    if not packed.is_file():
        pytest.skip(f"{packed} not available")
    plan_gz, totals_gz = convert(packed, tmp_path / "gz", split=None)
    _, totals_csv = convert(
        shared_data / "interaction" / "recorded_trackfiles" / name, tmp_path / "csv", split=None
    )
    assert [j.scene for j in plan_gz.jobs] == ["DR_USA_Intersection_EP0_000"]
    assert totals_gz.rows_out == totals_csv.rows_out == totals_gz.rows_in > 10_000
    assert scene_bytes(tmp_path / "gz") == scene_bytes(tmp_path / "csv")
