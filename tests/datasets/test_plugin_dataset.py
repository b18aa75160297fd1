"""A third party's dataset: a throw-away adapter in a temporary package, registered through
``SGPRED_DATASETS`` with no file of sgpred touched, runs convert (CLI) -> build-graphs -> train -> eval;
and a throw-away relation type beside it (``near``: every participant within 20 m, its own edge
attribute ``dx``) that build-graphs finds, stores, counts and draws, and train / eval use.

Its recordings are 25 Hz, so the label horizon (1 s) is 25 frames there, not 10 (0.4 s)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import sgpred.datasets as registry
import sgpred.scene.relation_types as relation_registry
from sgpred import api
from sgpred.datasets import DatasetSpec, dataset_names, display_name, register
from sgpred.errors import OptionError, UsageError
from sgpred.scene.build import BuildParams, resolve_label_horizon
from sgpred.scene.reader import load_graphs, open_graphs

TOY_MODULE = '''
"""Toy recordings: one CSV per scene (t_s,id,x,y,vx,vy) at 25 Hz; the file name's prefix is the split."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sgpred.datasets import DatasetSpec, register
from sgpred.datasets.base import ConvertSummary, UnitPlan, walk_files


@dataclass(frozen=True)
class Options:
    agent_type: str = "car"


@dataclass(frozen=True)
class Job:
    path: Path
    out: Path
    options: Options


def convert_unit(job):
    import numpy as np
    import pandas as pd

    from sgpred.tracks import to_table, write_scene

    raw = pd.read_csv(job.path)
    frame = (raw["t_s"] * 25).round().astype("int64")
    df = pd.DataFrame({
        "dataset": "toy", "scene": job.path.stem, "location": "", "track_id": raw["id"].astype(str),
        "frame": frame, "timestamp_ms": frame * 40, "agent_type": job.options.agent_type,
        "x": raw["x"], "y": raw["y"], "heading": np.arctan2(raw["vy"], raw["vx"]),
        "vx": raw["vx"], "vy": raw["vy"], "speed": np.hypot(raw["vx"], raw["vy"]),
        "length": 4.5, "width": 1.8, "is_ego": False,
    })
    write_scene(to_table(df, source=job.path), job.out)
    return {"dataset": "toy", "scene": job.path.stem, "location": "", "map_path": None,
            "source": str(job.path), "split": job.path.stem.split("_")[0], "tracks": int(raw["id"].nunique()),
            "rows": len(df), "frames": int(frame.nunique())}


class ToyAdapter:
    name = "toy"
    map_hint = "toy recordings have no maps"
    options_type = Options
    convert_unit = staticmethod(convert_unit)

    def params(self, root, options):
        return {"dataset": "toy", "root": str(Path(root).resolve()), "agent_type": options.agent_type}

    def discover(self, root, options):
        files = tuple(walk_files(Path(root), lambda name: name.endswith(".csv")))
        return UnitPlan(Path(root), files, files)

    def input_fingerprints(self, plan):
        from sgpred.workspace import files_fingerprint

        return {"csv": files_fingerprint(list(plan.sources))}

    def jobs(self, plan, out, options):
        return [Job(path, Path(out), options) for path in plan.units]

    def scene_rows(self, result):
        return [result]

    def summarize(self, plan, options, results):
        return ConvertSummary({"scenes": len(results), "rows": sum(r["rows"] for r in results)})


ADAPTER = ToyAdapter()
register(DatasetSpec("toy", "Toy 25 Hz", 0.04, f"{__name__}:ADAPTER"))
'''

STEP_AT_S = 4.0  # every toy vehicle drives 10 m/s, then 12 m/s from this time on


def write_toy_recordings(root: Path) -> None:
    """Six 10 s scenes of four vehicles on a straight road (two lanes), 25 Hz; their speed steps up by
    2 m/s at STEP_AT_S, so the 1 s label just before the step is 2 m/s^2 and the 0.4 s label there 0."""
    root.mkdir(parents=True)
    t = np.arange(250) / 25.0
    speed = np.where(t >= STEP_AT_S - 1e-9, 12.0, 10.0)
    x = np.concatenate([[0.0], np.cumsum(speed[:-1] / 25.0)])
    for k, name in enumerate(["train_a", "train_b", "train_c", "train_d", "val_a", "val_b"]):
        lines = ["t_s,id,x,y,vx,vy"]
        for vehicle in range(4):
            start, lane = 15.0 * vehicle + k, 3.5 * (vehicle % 2)
            lines += [
                f"{ti:.2f},v{vehicle},{start + xi:.3f},{lane},{v},0"
                for ti, xi, v in zip(t, x, speed, strict=True)
            ]
        (root / f"{name}.csv").write_text("\n".join(lines) + "\n")


NEAR_MODULE = '''
"""A relation type of its own: j within NEAR_M of i in the same frame (Euclidean), with i's x-offset."""

from sgpred.scene.relation_types import RelationType, TypeEdges, register

NEAR_M = 20.0


def find_near(rows):
    import numpy as np

    src, dst = [], []
    for frame in np.unique(rows.frame):
        at = np.flatnonzero(rows.frame == frame)
        i, j = np.meshgrid(at, at, indexing="ij")
        close = (i != j) & (np.linalg.norm(rows.xy[i] - rows.xy[j], axis=2) <= NEAR_M)
        src.append(i[close])
        dst.append(j[close])
    src, dst = np.concatenate(src), np.concatenate(dst)
    gap = rows.xy[dst] - rows.xy[src]
    return TypeEdges(src, dst, np.linalg.norm(gap, axis=1), attributes={"dx": gap[:, 0]})


register(RelationType("near", "#9467bd", f"{__name__}:find_near", attributes=("dx",)))
'''


@pytest.fixture
def toy_package(tmp_path, monkeypatch):
    """The package ``toyds`` in tmp_path, on sys.path and in SGPRED_DATASETS; the registry as it was after."""
    package = tmp_path / "plugins" / "toyds"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(textwrap.dedent(TOY_MODULE))
    monkeypatch.syspath_prepend(str(package.parent))
    monkeypatch.setenv(registry.PLUGINS_ENV, "toyds")
    monkeypatch.setattr(registry, "DATASETS", dict(registry.DATASETS))
    monkeypatch.setattr(registry, "_loaded_plugins", set())
    yield package.parent
    sys.modules.pop("toyds", None)


@pytest.fixture
def toy_relation(toy_package, monkeypatch):
    """``toy_package`` plus the module ``toyrel`` (the relation type ``near``), both in SGPRED_DATASETS;
    the relation registry as it was after."""
    (toy_package / "toyrel.py").write_text(textwrap.dedent(NEAR_MODULE))
    monkeypatch.setenv(registry.PLUGINS_ENV, "toyds,toyrel")
    monkeypatch.setattr(relation_registry, "RELATION_TYPES", dict(relation_registry.RELATION_TYPES))
    yield toy_package
    sys.modules.pop("toyrel", None)


def run_cli(plugins: Path, *args: str) -> subprocess.CompletedProcess[str]:
    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), str(plugins)]), "SGPRED_NO_PROGRESS": "1"}
    return subprocess.run([sys.executable, "-m", "sgpred", *args], env=env, capture_output=True, text=True)


def test_a_third_party_dataset_runs_convert_build_train_eval_with_1_s_labels(toy_package, tmp_path):
    raw, ws = tmp_path / "raw", tmp_path / "ws"
    write_toy_recordings(raw)
    assert "toy" in dataset_names() and display_name("toy") == "Toy 25 Hz"

    done = run_cli(toy_package, "-q", "-w", str(ws), "convert", "toy", str(raw), "--opt", "agent_type=car")
    assert done.returncode == 0, done.stderr
    assert "toy" in run_cli(toy_package, "convert", "--help").stdout
    bad = run_cli(toy_package, "-w", str(ws), "convert", "toy", str(raw), "--opt", "speed=3")
    assert (
        bad.returncode == 2
        and "--opt speed: is not an option of toy convert; known: agent_type" in bad.stderr
    )

    built = api.build_graphs(workspace=ws, allow_missing_maps=True, horizons="1,2")
    assert built.counts["scenes"] == 6 and built.counts["labelled"] > 0
    manifest = json.loads((ws / "graphs" / "manifest.json").read_text())
    assert manifest["params"]["delta_frames"] == 25 and open_graphs(ws / "graphs").label_horizon == 25
    index, shards = load_graphs(ws / "graphs", ["train_a"])
    shard = shards["train_a"]
    frames = np.repeat(shard.frame.numpy(), np.diff(shard.node_ptr.numpy()))
    y, mask = shard.y.numpy(), shard.y_mask.numpy()
    for second, label in ((STEP_AT_S - 1.0, 2.0), (STEP_AT_S - 0.5, 2.0), (STEP_AT_S - 1.04, 0.0)):
        rows = frames == round(second * 25)
        assert mask[rows].all() and np.allclose(y[rows], label, atol=1e-4), (second, y[rows])
    assert not mask[frames >= 250 - 25].any()  # the last second has no label 1 s later
    assert shard.targets == ["a@1s", "a@2s"] and manifest["info"]["targets"]["frame_period_ms"] == 40
    assert shard.y_targets is not None and shard.y_targets_mask is not None
    assert np.array_equal(shard.y_targets_mask[:, 0].numpy(), mask)  # --horizons 1: 25 frames too
    assert np.allclose(shard.y_targets[:, 0].numpy()[mask], y[mask])
    assert not shard.y_targets_mask[:, 1].numpy()[frames >= 250 - 50].any()  # 2 s: 50 frames

    run = api.train(workspace=ws, model="single", epochs=1, hidden=8, edge_hidden=8, phi_hidden=8, threads=1)
    assert run.status == "done" and math.isfinite(run.counts["best_val_l1"])
    out = tmp_path / "table.json"
    api.evaluate([run.output], workspace=ws, report="json", out=out, device="cpu")
    rows = [r for r in json.loads(out.read_text())["rows"] if r["group"] == "all"]
    assert {r["dataset"] for r in rows} == {"Toy 25 Hz"} and all(r["n"] > 0 for r in rows)

    del registry.DATASETS["toy"]  # a track table of an unregistered dataset: its period measured, 40 ms
    assert resolve_label_horizon(BuildParams(), ws / "tracks").to_dict()["delta_frames"] == 25


def test_label_horizon_is_seconds_converted_per_dataset(toy_package):
    registry.load_plugins()
    both = BuildParams().for_datasets(["toy", "interaction"])
    assert both.label_frames("toy") == 25 and both.label_frames("interaction") == 10
    assert both.to_dict()["delta_frames"] == {"interaction": 10, "toy": 25}
    assert BuildParams(label_horizon=2.0).for_datasets(["toy"]).to_dict()["delta_frames"] == 50
    assert BuildParams(delta_frames=10).for_datasets(["toy"]).to_dict()["delta_frames"] == 10
    with pytest.raises(OptionError, match="2.5 frames") as err:
        BuildParams(label_horizon=0.1).for_datasets(["toy"])
    assert err.value.key == "label_horizon"


@pytest.mark.parametrize(
    ("seq", "stride", "scenes"),
    [
        pytest.param("1.5s", 1, 38, id="1.5s-37.5-up"),
        pytest.param("1s", 1, 25, id="1s"),
        pytest.param("1.5s", 2, 19, id="1.5s-stride2"),  # 18.75 windows of 0.08 s
    ],
)
def test_seq_in_seconds_is_scenes_at_25_hz(toy_package, tmp_path, seq, stride, scenes):
    from sgpred.synth.graphs import make_graphs_folder
    from sgpred.training.config import build_config

    registry.load_plugins()
    graphs = make_graphs_folder(tmp_path / "graphs", scenes=2, frames=10, dataset="toy")
    cfg = build_config(None, graphs=graphs, model="recurrent", seq=seq, stride=stride)
    assert (cfg.seq, cfg.seq_seconds) == (scenes, float(seq[:-1]))
    assert build_config(None, graphs=graphs, model="recurrent", seq=15).seq == 15  # scenes stay scenes


@pytest.mark.parametrize(
    "spec, message",
    [
        pytest.param(dict(name="a b"), "must be letters", id="bad-name"),
        pytest.param(dict(frame_period_s=0), "positive seconds", id="zero-period"),
        pytest.param(dict(adapter="toyds.ADAPTER"), "module:attribute", id="bad-adapter"),
    ],
)
def test_a_spec_is_checked_when_made(spec, message):
    fields = dict(name="x", display_name="X", frame_period_s=0.1, adapter="m:A") | spec
    with pytest.raises(OptionError, match=message):
        DatasetSpec(**fields)


def test_register_refuses_a_name_taken_unless_replace(monkeypatch):
    monkeypatch.setattr(registry, "DATASETS", dict(registry.DATASETS))
    other = DatasetSpec("interaction", "Other", 0.04, "m:A")
    with pytest.raises(UsageError, match="already registered"):
        register(other)
    assert register(other, replace=True) is registry.get_spec("interaction")


def test_an_unimportable_plugin_is_one_usage_error(monkeypatch):
    monkeypatch.setenv(registry.PLUGINS_ENV, "no_such_sgpred_plugin")
    monkeypatch.setattr(registry, "_loaded_plugins", set())
    with pytest.raises(
        UsageError, match="SGPRED_DATASETS: cannot import dataset module 'no_such_sgpred_plugin'"
    ):
        dataset_names()


def test_an_unimportable_plugin_is_one_warning_line_in_the_cli(monkeypatch, tmp_path):
    monkeypatch.setenv(registry.PLUGINS_ENV, "no_such_sgpred_plugin")
    listed = run_cli(tmp_path, "convert", "--help")
    assert listed.returncode == 0 and "interaction" in listed.stdout and "Traceback" not in listed.stderr
    assert listed.stderr.count("cannot import dataset module 'no_such_sgpred_plugin'") == 1
    stage = run_cli(tmp_path, "-w", str(tmp_path / "ws"), "convert", "interaction", str(tmp_path))
    assert stage.returncode == 2 and "error: SGPRED_DATASETS: cannot import" in stage.stderr


def test_a_third_party_relation_type_is_built_counted_drawn_trained_and_ablated(toy_relation, tmp_path):
    raw, ws = tmp_path / "raw", tmp_path / "ws"
    write_toy_recordings(raw)
    assert api.convert("toy", raw, workspace=ws).status == "done"

    built = run_cli(toy_relation, "-w", str(ws), "build-graphs", "--allow-missing-maps")  # a fresh process
    assert built.returncode == 0, built.stderr
    assert "lon / lat / int / near share" in built.stdout
    manifest = json.loads((ws / "graphs" / "manifest.json").read_text())
    features = ["lon", "lat", "int", "near", "prob", "dist", "dx"]
    assert manifest["info"]["edge_features"] == features and manifest["params"]["relations"][-1] == "near"
    assert manifest["counts"]["edges_near"] > 0 and manifest["counts"]["edges_lon"] > 0
    index, shards = load_graphs(ws / "graphs", ["train_a"])
    shard = shards["train_a"]
    attr, (i, j) = shard.edge_attr.numpy(), shard.edge_index.numpy()
    near = attr[:, features.index("near")] == 1
    assert near.any() and (attr[near, :3] == 0).all()  # one type per edge
    g = 0  # the first frame's near edges: every other vehicle within 20 m
    edges = slice(int(shard.edge_ptr[g]), int(shard.edge_ptr[g + 1]))
    pos = shard.pos.numpy()[int(shard.node_ptr[g]) : int(shard.node_ptr[g + 1])]
    mine = near[edges]
    gap = pos[j[edges][mine]] - pos[i[edges][mine]]
    assert np.allclose(attr[edges][mine, features.index("dist")], np.linalg.norm(gap, axis=1), atol=1e-4)
    assert np.allclose(attr[edges][mine, features.index("dx")], gap[:, 0], atol=1e-4)
    within = np.linalg.norm(pos[:, None] - pos[None], axis=2) <= 20.0
    assert mine.sum() == within.sum() - len(pos) and (attr[~near, features.index("dx")] == 0).all()

    png = tmp_path / "near.png"
    assert api.render("train_a", 0, workspace=ws, edges="near", out=png).status == "done"
    assert png.stat().st_size > 0

    runs = []
    for relations in (None, "near"):  # every type, and the ablation keeping only the new one
        run = api.train(
            workspace=ws, model="single", epochs=1, hidden=8, edge_hidden=8, phi_hidden=8, threads=1,
            relations=relations,
        )  # fmt: skip
        assert run.status == "done" and math.isfinite(run.counts["best_val_l1"])
        runs.append(run.output)
    assert json.loads((runs[0] / "config.json").read_text())["model_config"]["edge_dim"] == len(features)
    out = tmp_path / "ablation.md"
    api.evaluate(runs, workspace=ws, report="ablation", out=out, device="cpu")
    table = out.read_text()
    assert "all relations (reference)" in table and "near only" in table
