"""The demo pipeline on the generated scenarios: relations drive the synthetic accelerations."""

import json
from pathlib import Path

import pytest

from sgpred.cli.demo import pipeline


@pytest.fixture
def run_cli(sgpred_cli):
    """``run_cli(args)``: ``sgpred ARGS``, which must succeed."""

    def run(args) -> None:
        code, _, err = sgpred_cli(*args)
        assert not code, f"sgpred {' '.join(map(str, args))} exited with {code}: {err}"

    return run


def test_pipeline_steps_cover_every_stage(tmp_path: Path):
    steps = pipeline(tmp_path, seed=0, epochs=3, recordings=3, sequences=3)
    commands = [argv[4] for _, argv in steps]
    for stage in ("synth", "convert", "dedup", "build-graphs", "baselines", "train"):
        assert stage in commands
    trains = [" ".join(argv[5:]) for _, argv in steps if argv[4] == "train"]
    assert sum("--no-edge-data" in t for t in trains) == 2  # INTERACTION and PandaSet only
    assert sum("--seq 5" in t for t in trains) == 3
    assert all(argv[:2] == ["--workspace", str(tmp_path / argv[1].rsplit("/", 1)[-1])] for _, argv in steps)


def test_the_argoverse2_part_is_small(tmp_path: Path):
    """A third workspace: synth (8 scenarios by default), convert, build-graphs, baselines, Single Step
    and Recurrent5 with the demo's epochs."""
    steps = pipeline(tmp_path, seed=0, epochs=3, recordings=3, sequences=3)
    av2 = [argv[4:] for title, argv in steps if argv[1] == str(tmp_path / "argoverse2")]
    assert [a[0] for a in av2] == ["synth", "convert", "build-graphs", "baselines", "train", "train"]
    assert av2[0][:2] == ["synth", "argoverse2"] and av2[0][-2:] == ["--scenarios", "8"]
    assert av2[-2][-2:] == av2[-1][-2:] == ["--epochs", "3"] and "--seq" in av2[-1]
    assert all(title.startswith("Argoverse 2: ") for title, argv in steps if argv[1].endswith("argoverse2"))
    other = pipeline(tmp_path, seed=0, epochs=3, recordings=3, sequences=3, scenarios=5)
    assert [a for _, a in other if a[4] == "synth"][-1][-1] == "5"


@pytest.mark.slow
def test_the_argoverse2_steps_end_in_an_argoverse2_block(tmp_path: Path, run_cli):
    """The demo's Argoverse 2 commands (1 epoch, 4 scenarios) and its eval: the report names the dataset."""
    steps = pipeline(tmp_path, seed=0, epochs=1, recordings=3, sequences=3, scenarios=4)
    for _, argv in steps:
        if argv[1] == str(tmp_path / "argoverse2"):
            run_cli(["-q", *argv])
    out = tmp_path / "table.json"
    runs = sorted(str(p) for p in (tmp_path / "argoverse2" / "runs").iterdir() if not p.name.startswith("."))
    run_cli(["-q", "--workspace", tmp_path, "eval", *runs, "--report", "json", "--out", out])
    rows = json.loads(out.read_text())["rows"]
    models = {r["model"] for r in rows if r["dataset"] == "Argoverse 2"}
    assert {"Single Step", "Recurrent5", "Zero", "Mean (train)"} <= models and len(models) == len(
        {r["model"] for r in rows}
    )


@pytest.mark.slow
def test_single_step_beats_its_no_edge_ablation_on_synthetic_traffic(tmp_path: Path, run_cli):
    """IDM accelerations depend on the leader, which only the edges carry: edge data must help."""
    ws = tmp_path / "ws"
    g = ["-q", "--workspace", ws, "--seed", 0]
    run_cli([*g, "synth", "interaction", tmp_path / "raw", "--recordings", 4, "--duration", 50])
    run_cli([*g, "convert", "interaction", tmp_path / "raw"])
    run_cli([*g, "build-graphs"])
    run_cli([*g, "baselines"])
    for extra in ([], ["--no-edge-data"]):
        run_cli([*g, "train", "--model", "single", "--epochs", 25, "--patience", 25, *extra])
    out = tmp_path / "table.json"
    run_cli([*g, "eval", "--report", "json", "--out", out])
    rows = {r["model"]: r for r in json.loads(out.read_text())["rows"] if r["group"] == "all"}
    with_edges, without = rows["Single Step"], rows["Single Step (no edge data)"]
    assert with_edges["n"] == without["n"] > 1000
    assert with_edges["l1"] < 0.95 * without["l1"], (with_edges, without)
    assert with_edges["l1"] < rows["Zero"]["l1"]


def test_a_workspace_that_is_a_file_is_one_line_and_exit_1(sgpred_cli, tmp_path: Path):
    (tmp_path / "afile").write_text("keep")
    code, out, err = sgpred_cli("-w", tmp_path / "afile", "demo", "--epochs", 1)
    assert (
        code == 1
        and err.strip()
        == f"error: {tmp_path / 'afile'}: is a file, not a folder; give a folder for this output"
    )
    assert "Traceback" not in err and "generate" not in out  # refused before the first stage
    assert (
        sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and (tmp_path / "afile").read_text() == "keep"
    )


def test_the_forecast_part_trains_the_forecaster_briefly_on_interaction(tmp_path: Path):
    steps = pipeline(tmp_path, seed=0, epochs=30, recordings=3, sequences=3)
    forecast = [argv for _, argv in steps if "forecast" in argv]
    assert len(forecast) == 1 and forecast[0][1] == str(tmp_path / "interaction")
    assert forecast[0][4:] == ["train", "--model", "forecast", "--epochs", "5"]
