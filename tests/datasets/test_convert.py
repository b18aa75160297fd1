"""sgpred.api.convert and the dataset registry: both adapters through the one convert stage."""

from __future__ import annotations

import math
import pickle

import pytest
import typer
from typer.main import get_command

from sgpred import api
from sgpred.datasets import DATASETS, dataset_names, get_adapter
from sgpred.errors import OptionError, UsageError
from sgpred.io import read_json
from sgpred.synth.interaction import generate_interaction
from sgpred.synth.pandaset import SynthConfig, generate_sequences
from sgpred.tracks import read_scenes, read_tracks


@pytest.fixture(scope="module")
def interaction_raw(tmp_path_factory):
    return generate_interaction(
        tmp_path_factory.mktemp("ia") / "raw", seed=1, duration_s=15, vehicles=6, pedestrians=1, recordings=2
    )


@pytest.fixture(scope="module")
def pandaset_raw(tmp_path_factory):
    root = tmp_path_factory.mktemp("ps") / "raw"
    generate_sequences(root, SynthConfig(seed=3, n_frames=20), n_sequences=2)
    return root


def test_registry_lists_every_dataset_and_names_the_known_ones():
    assert dataset_names() == ("interaction", "pandaset", "argoverse2") == tuple(DATASETS)
    for name in dataset_names():
        adapter = get_adapter(name)
        assert adapter.name == name and callable(adapter.convert_unit)
        assert adapter.convert_unit.__module__ == f"sgpred.datasets.{name}"  # top-level: picklable
    with pytest.raises(
        UsageError, match="unknown dataset 'argoverse'; known: argoverse2, interaction, pandaset"
    ):
        get_adapter("argoverse")
    with pytest.raises(UsageError, match="known: argoverse2, interaction, pandaset"):
        api.convert("nope", "anywhere")


def test_the_cli_builds_one_sub_command_per_registered_dataset(monkeypatch):
    from sgpred.cli import app
    from sgpred.cli import convert as cli_convert

    group = get_command(app).commands["convert"]
    assert sorted(group.commands) == sorted(dataset_names())
    monkeypatch.setattr("sgpred.datasets.DATASETS", {"pandaset": DATASETS["pandaset"]})
    fresh = typer.Typer()
    fresh.command("noop")(lambda: None)
    cli_convert.register(fresh, "convert")
    assert sorted(get_command(fresh).commands["convert"].commands) == ["pandaset"]


def test_convert_interaction_then_skip_then_force(interaction_raw, tmp_path):
    events = []
    ws = tmp_path / "ws"
    result = api.convert(
        "interaction", interaction_raw.root, workspace=ws, progress=lambda *a: events.append(a)
    )
    assert result.status == "done" and result.output == ws / "tracks" and result.stage == "convert"
    rows = interaction_raw.vehicle_rows + interaction_raw.pedestrian_rows
    assert result.counts["rows_out"] == result.counts["rows_in"] >= rows
    assert result.counts["scenes"] == 2 and result.counts["maps_found"] == 1
    assert result.warnings == () and result.elapsed_s > 0
    assert events[0] == ("convert interaction", 0, 2) and events[-1] == ("convert interaction", 2, 2)
    assert len(read_tracks(ws / "tracks")) == result.counts["rows_out"]
    assert read_json(ws / "tracks" / "manifest.json")["params"]["split"] == "auto"
    again = api.convert("interaction", str(interaction_raw.root), workspace=ws)
    assert again.skipped and again.counts == result.counts and again.warnings == ()
    forced = api.convert("interaction", interaction_raw.root, workspace=ws, force=True, no_split=True)
    assert forced.status == "done" and read_scenes(ws / "tracks").split.isna().all()


def test_convert_pandaset_with_options_and_warnings(pandaset_raw, tmp_path):
    out = tmp_path / "tracks-ps"
    result = api.convert("pandaset", pandaset_raw, out=out, keep_static=True, max_range=math.inf, cutoff_hz=2)
    assert result.status == "done" and result.output == out
    assert result.counts["scenes"] == 2 and result.counts["frames"] == 40
    assert result.counts["dropped_static"] == 0 and result.counts["dropped_range"] == 0
    assert sorted(read_scenes(out).scene) == ["pandaset_001", "pandaset_002"]
    params = read_json(out / "manifest.json")["params"]
    assert params["cutoff_hz"] == 2.0 and isinstance(params["cutoff_hz"], float) and params["keep_static"]
    assert result.info["sources"] == [str(pandaset_raw / "001"), str(pandaset_raw / "002")]
    assert all("track run(s) too short" in w or "unknown label" in w for w in result.warnings)


def test_options_are_typed_and_checked_by_key(interaction_raw, pandaset_raw, tmp_path):
    with pytest.raises(OptionError, match="not an option of pandaset convert; known: max_range") as err:
        api.convert("pandaset", pandaset_raw, out=tmp_path / "a", max_rnage=10)
    assert err.value.key == "max_rnage"
    with pytest.raises(OptionError, match="at least 1, got 0") as err:
        api.convert("pandaset", pandaset_raw, out=tmp_path / "a", filter_order=0)
    assert err.value.key == "filter_order"
    with pytest.raises(OptionError, match="use inf to keep all"):
        api.convert("pandaset", pandaset_raw, out=tmp_path / "a", max_range=True)
    with pytest.raises(OptionError, match="cannot be combined with a split file"):
        api.convert("interaction", interaction_raw.root, out=tmp_path / "a", split="x.txt", no_split=True)
    with pytest.raises(OptionError, match="must be a path"):
        api.convert("interaction", interaction_raw.root, out=tmp_path / "a", maps=3)
    with pytest.raises(OptionError) as err:
        api.convert("interaction", interaction_raw.root, out=tmp_path / "a", workers=0)
    assert err.value.key == "workers"
    assert not (tmp_path / "a").exists()


def test_refuses_another_datasets_tracks_and_a_foreign_folder(interaction_raw, pandaset_raw, tmp_path):
    ws = tmp_path / "ws"
    api.convert("pandaset", pandaset_raw, workspace=ws)
    with pytest.raises(OptionError, match="holds pandaset tracks; converting interaction") as err:
        api.convert("interaction", interaction_raw.root, workspace=ws)
    assert err.value.key == "out"
    assert api.convert("interaction", interaction_raw.root, workspace=ws, force=True).status == "done"
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    for force in (False, True):
        with pytest.raises(UsageError, match="not an sgpred stage output"):
            api.convert("pandaset", pandaset_raw, out=mine, force=force)
    assert (mine / "notes.txt").read_text() == "keep"


def test_an_option_error_survives_the_trip_from_a_worker_process():
    err = pickle.loads(pickle.dumps(OptionError("cutoff_hz", "6.0 is not below half the frame rate")))
    assert isinstance(err, OptionError) and err.key == "cutoff_hz" and err.path is None
    assert str(err) == "cutoff_hz: 6.0 is not below half the frame rate"
