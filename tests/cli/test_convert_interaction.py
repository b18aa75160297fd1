"""`sgpred convert interaction` and `sgpred synth interaction` through the real entry point (sgpred.cli.main)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sgpred.tracks import read_scenes, read_tracks

VEH = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
GOOD = [f"1,{f},{100 * f},car,{1000 + f},1000,10,0,0,4.5,1.8" for f in range(1, 6)]


def csv(root: Path, lines: list[str], header: str = VEH, name: str = "vehicle_tracks_000.csv") -> Path:
    path = root / "recorded_trackfiles" / "DR_TEST" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join([header, *lines]) + "\n")
    return path


@pytest.mark.parametrize(
    ("header", "lines", "expect"),
    [
        (VEH.replace(",psi_rad", ""), [], "missing column(s) psi_rad"),
        (VEH, [*GOOD, "2,1,100,car,1000,x1,1,0,0,4,2"], "[line 7, column y]: non-numeric value 'x1'"),
        (VEH, [], "[line 2]: empty file"),
        (VEH, [*GOOD, GOOD[0].replace(",1000,10", ",1001,10")], "duplicate rows for track '1' frame 1"),
    ],
)
def test_bad_input_is_one_line_exit_1_and_no_output(tmp_path, sgpred_cli, header, lines, expect):
    path = csv(tmp_path / "in", lines, header)
    out = tmp_path / "out" / "tracks"
    code, _, err = sgpred_cli("convert", "interaction", str(tmp_path / "in"), "--out", str(out))
    assert code == 1
    lines_err = [line for line in err.splitlines() if line.strip()]
    assert len(lines_err) <= 2, err  # the error (and at most the missing-map warning)
    assert lines_err[-1].startswith("error: ") and str(path) in lines_err[-1] and expect in lines_err[-1]
    assert "Traceback" not in err
    assert not out.exists()
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_error_in_a_worker_process_is_reported_the_same_way(tmp_path, sgpred_cli):
    csv(tmp_path / "in", GOOD, name="vehicle_tracks_000.csv")
    bad = csv(tmp_path / "in", [*GOOD, GOOD[1]], name="vehicle_tracks_001.csv")
    bad.write_text(bad.read_text().replace("1,3,300,car,1003", "1,3,300,car,abc"))
    out = tmp_path / "out" / "tracks"
    code, _, err = sgpred_cli("-j", "2", "convert", "interaction", str(tmp_path / "in"), "-o", str(out))
    assert code == 1 and f"error: {bad} [line 4, column x]: non-numeric value 'abc'" in err
    assert not out.exists() and not list((tmp_path / "out").iterdir())


def test_folder_without_recordings_and_usage_errors(tmp_path, sgpred_cli):
    (tmp_path / "empty").mkdir()
    code, _, err = sgpred_cli("convert", "interaction", str(tmp_path / "empty"))
    assert code == 1 and "no INTERACTION recordings" in err and str(tmp_path / "empty") in err
    code, _, err = sgpred_cli("convert", "interaction", str(tmp_path), "--split", "x.txt", "--no-split")
    assert code == 2 and "--no-split cannot be combined with a split file" in err
    code, _, err = sgpred_cli("convert", "interaction", str(tmp_path), "--bogus")
    assert code == 2 and "No such option" in err and "Traceback" not in err


def test_recoverable_faults_are_counted_in_summary_and_manifest(tmp_path, sgpred_cli):
    lines = [*GOOD, GOOD[2], "1,9,900,car,,1000,10,0,0,4.5,1.8"]
    csv(tmp_path / "in", lines)
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", str(ws), "convert", "interaction", str(tmp_path / "in"))
    assert code == 0, err
    assert "dropped 1 row(s): duplicate_row" in err and "dropped 1 row(s): nan_position" in err
    assert "no Lanelet2 map found for location 'DR_TEST'" in err
    assert "rows dropped" in out
    manifest = json.loads((ws / "tracks" / "manifest.json").read_text())
    counts = manifest["counts"]
    assert counts["rows_in"] == 7 and counts["rows_out"] == 5 and counts["rows_dropped"] == 2
    assert counts["rows_dropped_by_reason"] == {"duplicate_row": 1, "nan_position": 1}
    assert counts["maps_missing"] == 1 and manifest["info"]["maps_missing"] == ["DR_TEST"]
    assert len(read_tracks(ws / "tracks")) == 5


def test_devkit_test_scenario_is_left_out_unless_asked_and_missing_maps_hint(tmp_path, sgpred_cli):
    csv(tmp_path / "in", GOOD)
    test_csv = csv(tmp_path / "in", GOOD).parent.parent / ".TestScenarioForScripts" / "vehicle_tracks_000.csv"
    test_csv.parent.mkdir()
    test_csv.write_text(
        (tmp_path / "in" / "recorded_trackfiles" / "DR_TEST" / "vehicle_tracks_000.csv").read_text()
    )
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", str(ws), "convert", "interaction", str(tmp_path / "in"))
    assert code == 0, err
    assert (
        "warning: left out 1 file(s) of .TestScenarioForScripts" in err and "--include-test-scenario" in err
    )
    assert "give a maps folder (--maps)" in err
    assert read_scenes(ws / "tracks").scene.tolist() == ["DR_TEST_000"]
    code, out, err = sgpred_cli("-w", str(ws), "convert", "interaction", str(tmp_path / "in"),
                                "--include-test-scenario")  # fmt: skip
    assert code == 0 and "left out" not in err
    assert sorted(read_scenes(ws / "tracks").scene) == [".TestScenarioForScripts_000", "DR_TEST_000"]
    params = json.loads((ws / "tracks" / "manifest.json").read_text())["params"]
    assert params["include_test_scenario"] is True


def test_synth_then_convert_skip_and_force(tmp_path, sgpred_cli):
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", str(ws), "synth", "interaction", "--duration", "20", "--vehicles", "8")
    assert code == 0, err
    data = ws / "synth" / "interaction"
    assert (data / "maps" / "SYN_Merge_Crossing.osm").is_file()
    code, out, err = sgpred_cli("-w", str(ws), "convert", "interaction", str(data))
    assert code == 0, err
    manifest = json.loads((ws / "tracks" / "manifest.json").read_text())
    assert manifest["stage"] == "convert" and manifest["counts"]["maps_found"] == 1
    # the raw data lies inside the workspace: recorded relative to the track folder (a movable workspace)
    assert manifest["inputs"]["recordings"] and manifest["params"]["root"] == "../synth/interaction"
    scenes = read_scenes(ws / "tracks")
    assert scenes.scene.tolist() == ["SYN_Merge_Crossing_000"]
    assert Path(scenes.map_path[0]) == (data / "maps" / "SYN_Merge_Crossing.osm").resolve()
    code, out, _ = sgpred_cli("-w", str(ws), "convert", "interaction", str(data))
    assert code == 0 and "skipped" in out
    code, out, _ = sgpred_cli("-w", str(ws), "convert", "interaction", str(data), "--force")
    assert code == 0 and "skipped" not in out and "rows out" in out


def test_refuses_to_replace_a_folder_that_is_not_a_stage_output(tmp_path, sgpred_cli):
    keep = tmp_path / "mine" / "notes.txt"
    keep.parent.mkdir()
    keep.write_text("precious")
    code, _, err = sgpred_cli("synth", "interaction", str(keep.parent))
    assert code == 2 and "not an sgpred stage output" in err
    csv(tmp_path / "in", GOOD)
    code, _, err = sgpred_cli("convert", "interaction", str(tmp_path / "in"), "-o", str(keep.parent))
    assert code == 2 and keep.read_text() == "precious"


def test_help_does_not_import_heavy_libraries():
    code = (
        "import sys\n"
        "from sgpred.cli import main\n"
        "for argv in (['sgpred', '--help'], ['sgpred', 'convert', 'interaction', '--help'],"
        " ['sgpred', 'synth', 'interaction', '--help']):\n"
        "    sys.argv = argv\n"
        "    try:\n"
        "        main()\n"
        "    except SystemExit:\n"
        "        pass\n"
        "heavy = [m for m in ('torch', 'pandas', 'lanelet2', 'pyarrow', 'torch_geometric') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "HEAVY []" in res.stdout, res.stdout[-500:]
    assert "sgpred convert interaction" in res.stdout  # the examples are shown


def test_a_zip_archive_and_gzip_files_convert_in_place(tmp_path, sgpred_cli):
    import gzip
    import zipfile

    archive = tmp_path / "INTERACTION-Dataset-DR-v1_1.zip"
    top = "INTERACTION-Dataset-DR-v1_1"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(
            f"{top}/recorded_trackfiles/DR_TEST/vehicle_tracks_000.csv", "\n".join([VEH, *GOOD]) + "\n"
        )
        zf.writestr(f"{top}/maps/DR_TEST.osm", "<osm/>")
    ws = tmp_path / "ws"
    code, out, err = sgpred_cli("-w", str(ws), "convert", "interaction", str(archive))
    assert code == 0, err
    assert "no Lanelet2 map" not in err and "maps found / missing" in out
    scenes = read_scenes(ws / "tracks")
    (map_copy,) = (ws / "cache" / "maps").rglob("DR_TEST.osm")
    assert scenes.map_path.tolist() == [str(map_copy.resolve())]
    assert scenes.source[0] == str(
        archive / top / "recorded_trackfiles" / "DR_TEST" / "vehicle_tracks_000.csv"
    )
    assert len(read_tracks(ws / "tracks")) == len(GOOD)
    code, out, _ = sgpred_cli("-w", str(ws), "convert", "interaction", str(archive))
    assert code == 0 and "skipped" in out

    gz = tmp_path / "in" / "DR_TEST" / "vehicle_tracks_000.csv.gz"
    gz.parent.mkdir(parents=True)
    gz.write_bytes(gzip.compress("\n".join([VEH, *GOOD, "2,1,100,car,1000,x1,1,0,0,4,2"]).encode()))
    code, _, err = sgpred_cli(
        "-w", str(ws), "convert", "interaction", str(tmp_path / "in"), "-o", str(tmp_path / "o")
    )
    assert code == 1 and f"error: {gz} [line 7, column y]: non-numeric value 'x1'" in err
