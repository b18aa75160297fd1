"""Reliability battery: broken inputs, damaged workspaces, odd paths, bad options, concurrent runs, kill -9
and Ctrl-C, across every stage, through the real entry point (``sgpred.cli.main``).

One table of cases (``CASES``). Each case damages copies of small prepared inputs (built once per session
with ``sgpred.api``: a synthetic INTERACTION recording set with its tracks, graphs, a 1-epoch run and the
baselines; a synthetic PandaSet folder), runs one command line, and the common checks assert for every
case: the exit code (0 done, 1 data, 2 usage, 130 interrupted); on a failure exactly one line on stderr,
``error: ...`` or ``interrupted...``, that says what is wrong and names the file or key (click's own
usage errors keep their Usage / Try / Error block); on a success only warning lines there, one of them the
expected one; no traceback anywhere; no leftover temporary folder, lock file or probe; and nothing else
changed: a failure leaves every file as it was, a success changes only the stage's own output.

A copied workspace still points at the prepared one where sgpred records absolute paths (the tracks'
map files, the graphs a run was trained on); those are only read.

Commands run in-process (fast), Ctrl-C included (a real SIGINT to this process, raised in the middle of
the stage's work); only kill -9 and the second writer holding a lock run as subprocesses.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

SCENE = "SYN_Merge_Crossing_000"
SCENE_FILE = f"dataset=interaction/scene={SCENE}/part-0.parquet"
MAP = "SYN_Merge_Crossing.osm"
VEHICLES = "recorded_trackfiles/SYN_Merge_Crossing/vehicle_tracks_000.csv"
RUN = "single-bs16"  # the prepared run (--epochs 1 --threads 1 --batch-size 16)
FAST = ("--threads", "1", "--batch-size", "16")
LEFTOVER = (".*.tmp-*", ".*.lock", ".*.old-*", ".sgpred-probe-*")


# --- prepared inputs (once per session) and the in-process command line ----------------------------------


@dataclass(frozen=True)
class Prepared:
    interaction: Path  # raw INTERACTION files: a Lanelet2 map and three recordings
    workspace: Path  # tracks/, cache/lanes/, graphs/, runs/single-bs16/ and runs/baseline-*/
    pandaset: Path  # one raw PandaSet sequence, 001/


@pytest.fixture(scope="session")
def prepared(tmp_path_factory) -> Prepared:
    from sgpred import api

    root = tmp_path_factory.mktemp("reliability")
    raw, ws, ps = root / "interaction", root / "ws", root / "pandaset"
    api.synth("interaction", raw, duration=8.0, vehicles=5, pedestrians=1, recordings=3)
    api.convert("interaction", raw, workspace=ws)
    api.build_graphs(workspace=ws)
    api.train(workspace=ws, epochs=1, threads=1, batch_size=16)
    api.baselines(workspace=ws)
    api.synth("pandaset", ps, frames=20, sequences=1)
    assert (ws / "runs" / RUN / "manifest.json").exists()
    return Prepared(raw, ws, ps)


@pytest.fixture
def cli(monkeypatch, capsys) -> Iterator[Callable[..., tuple[int, str, str]]]:
    """``cli(*args)`` runs ``sgpred ARGS`` in-process -> (exit code, stdout, stderr)."""
    from sgpred.cli import main
    from sgpred.workspace import set_lock_wait

    def run(*args: Any) -> tuple[int, str, str]:
        capsys.readouterr()
        monkeypatch.setattr(sys, "argv", ["sgpred", *map(str, args)])
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code or 0
        except KeyboardInterrupt:  # a Ctrl-C case that sgpred did not catch: fail it, not the session
            pytest.fail(f"KeyboardInterrupt escaped sgpred {' '.join(map(str, args))}")
        captured = capsys.readouterr()
        return int(code), captured.out, captured.err

    yield run
    set_lock_wait(True)  # --no-wait is process-wide: later tests of this process wait again


@dataclass
class Env:
    """What a case's setup works with: copies under ``tmp`` of the prepared inputs, made on demand."""

    tmp: Path
    base: Prepared
    monkeypatch: pytest.MonkeyPatch
    cli: Callable[..., tuple[int, str, str]]
    after_run: list[Callable[[], None]] = field(default_factory=list)  # run after the command, before checks

    @property
    def ws(self) -> Path:
        return self.tmp / "ws"

    @property
    def raw(self) -> Path:
        return self.tmp / "raw"

    @property
    def ps(self) -> Path:
        return self.tmp / "ps"

    def workspace(self, without: Sequence[str] = ()) -> Path:
        """A copy of the prepared workspace (less the top-level folders ``without``) at ``ws``."""
        if not self.ws.exists():
            shutil.copytree(self.base.workspace, self.ws)
        for name in without:
            shutil.rmtree(self.ws / name)
        return self.ws

    def interaction(self) -> Path:
        if not self.raw.exists():
            shutil.copytree(self.base.interaction, self.raw)
        return self.raw

    def pandaset(self) -> Path:
        if not self.ps.exists():
            shutil.copytree(self.base.pandaset, self.ps)
        return self.ps

    def converted(self, edit_map: Callable[[str], str]) -> Path:
        """A workspace whose tracks were converted from a copy of the raw files with an edited map."""
        map_file = self.interaction() / "maps" / MAP
        map_file.write_text(edit_map(map_file.read_text()))
        from sgpred import api

        api.convert("interaction", self.raw, workspace=self.ws)
        return self.ws

    def names(self, template: str) -> str:
        return template.format(ws=self.ws, raw=self.raw, ps=self.ps, tmp=self.tmp)


@dataclass(frozen=True)
class Case:
    """``setup(env)`` damages copies under env.tmp and returns the command line (after ``sgpred``).

    ``says``: a substring of the error line (code != 0: the only line on stderr) or of one warning line
    (code 0: stderr holds warnings only); ``names``: paths (templates over env's ws, raw, ps, tmp) that
    line must name. ``changes``: glob patterns (relative to env.tmp) of the paths the command may add,
    change or remove; for a failure none by default. ``click``: a usage error click itself reports (its
    three-line Usage / Try / Error block). ``check(env, out, err)``: further assertions.
    """

    id: str
    setup: Callable[[Env], Sequence[Any]]
    code: int
    says: str
    names: tuple[str, ...] = ()
    changes: tuple[str, ...] = ()
    check: Callable[[Env, str, str], None] | None = None
    click: bool = False
    marks: tuple[Any, ...] = ()


# --- helpers for the setups --------------------------------------------------------------------------------


def _write(path: Path, text: str) -> None:
    path.write_text(text)


def _edit(path: Path, edit: Callable[[str], str]) -> None:
    path.write_text(edit(path.read_text()))


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _csv_field(text: str, line: int, column: str, value: str) -> str:
    """``text`` with the field ``column`` of 1-based ``line`` set to ``value``."""
    lines = text.splitlines()
    col = lines[0].split(",").index(column)
    cells = lines[line - 1].split(",")
    cells[col] = value
    lines[line - 1] = ",".join(cells)
    return "\n".join(lines) + "\n"


def _drop_column(text: str, column: str) -> str:
    rows = [line.split(",") for line in text.splitlines()]
    col = rows[0].index(column)
    return "\n".join(",".join(r[:col] + r[col + 1 :]) for r in rows) + "\n"


def _without_way(text: str, way: int) -> str:
    return re.sub(rf'\s*<way id="{way}".*?</way>', "", text, flags=re.S)


def _frame_pickle(seq: Path, frame: int = 3) -> Path:
    return seq / "annotations" / "cuboids" / f"{frame:02d}.pkl.gz"


def _nan_cuboid(seq: Path) -> None:
    import numpy as np
    import pandas as pd

    frame = _frame_pickle(seq)
    df = pd.read_pickle(frame)
    df.loc[3, "position.x"] = np.nan
    df.to_pickle(frame)


def _manifest(folder: Path) -> dict[str, Any]:
    return json.loads((folder / "manifest.json").read_text())


class _Payload:
    """A class instance pickled into a shard: torch's safe loader refuses it."""


def _class_shards(env: Env, every: bool = False) -> Path:
    import torch

    shards = sorted((env.workspace() / "graphs" / "shards").glob("*.pt"))
    for shard in shards if every else shards[:1]:
        torch.save({"format_version": 1, "x": _Payload()}, shard)
    return shards[0]


def _config(text: str) -> Callable[[Env], list]:
    """train with a TOML config file holding ``text``."""
    return _run(
        "train", "--name", "cfg", "--config", TOML, damage=lambda e: _write(e.tmp / "train.toml", text)
    )


def _a_file(env: Env) -> Path:
    path = env.tmp / "afile"
    path.write_text("not a folder")
    return path


def _deny_temp_folders(env: Env) -> None:
    """A workspace folder without write permission, simulated: the tests run as root here, for whom
    chmod denies nothing, so every temporary folder or probe under the workspace raises PermissionError
    as the file system would."""
    import tempfile

    real = tempfile.mkdtemp

    def mkdtemp(*args: Any, dir: Any = None, **kwargs: Any) -> str:
        if dir is not None and Path(dir).is_relative_to(env.ws):
            raise PermissionError(13, "Permission denied", str(dir))
        return real(*args, dir=dir, **kwargs)

    env.monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)


def _deny_manifest_write(env: Env) -> None:
    """PermissionError in the middle of a write (shards written, then the manifest refused)."""
    import sgpred.workspace

    real = sgpred.workspace.write_json

    def write_json(path: Any, obj: Any) -> None:
        if Path(path).name == "manifest.json":
            raise PermissionError(13, "Permission denied", str(path))
        real(path, obj)

    env.monkeypatch.setattr(sgpred.workspace, "write_json", write_json)


# --- subprocesses: a second writer, kill -9, Ctrl-C ---------------------------------------------------------

HOLD = """
import sys, time
from pathlib import Path
from sgpred.workspace import output_lock
out, ready, release = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
with output_lock(out):
    ready.write_text("held")
    deadline = time.monotonic() + 60
    while not release.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
"""

KILLED = """
import sys, time
from pathlib import Path
import sgpred.scene.stage

ready = Path(sys.argv[1])

def pause(*args, **kwargs):  # the real build-graphs, paused after its shards are written (to be killed)
    ready.write_text("ready")
    time.sleep(120)

sgpred.scene.stage.write_index = pause
from sgpred.cli import main

sys.argv = ["sgpred", *sys.argv[2:]]
main()
"""


def _wait_for(path: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the subprocess never got ready"
        time.sleep(0.02)


def _killed_build(env: Env, *extra: str) -> list[Any]:
    """A build-graphs killed with SIGKILL after it wrote its shards: its temporary folder and lock stay."""
    ws = env.workspace() if extra else env.workspace(without=("graphs",))
    ready = env.tmp / "ready"
    args = [sys.executable, "-c", KILLED, str(ready), "-w", str(ws), "build-graphs", *extra]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(ready, proc)
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    ready.unlink()
    left = sorted(p.name for p in ws.iterdir() if p.name.startswith(".graphs"))
    assert len(left) == 2 and left[0] == ".graphs.lock" and left[1].startswith(".graphs.tmp-"), left
    assert any((ws / left[1] / "graphs" / "shards").iterdir())  # it was killed mid-write
    return ["-w", ws, "build-graphs"]


def _ctrl_c_at(env: Env, module: Any, name: str, when: Callable[[], bool] = lambda: True) -> None:
    """The first call of ``module.name`` (where ``when()``) gets a real SIGINT, as Ctrl-C in a terminal
    sends: Python's handler raises KeyboardInterrupt in the middle of the stage's work (in-process, so
    no interpreter start; the exit code of a real process is tests/cli/test_main.py's)."""
    real, done = getattr(module, name), []

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        if not done and when():
            done.append(True)
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(30)  # KeyboardInterrupt arrives here
        return real(*args, **kwargs)

    env.monkeypatch.setattr(module, name, interrupted)


def _ctrl_c_in(stage: str) -> Callable[[Env], None]:
    """A damage: Ctrl-C while ``stage`` writes (after its shards, scenes, or inside epoch 2)."""

    def damage(env: Env) -> None:
        import sgpred.dedup
        import sgpred.scene.stage
        import sgpred.tracks
        import sgpred.training.loop

        if stage == "train":
            last = env.ws / "runs" / "cut" / "last.pt"
            _ctrl_c_at(env, sgpred.training.loop, "train_step", when=last.exists)
        else:
            module, name = {
                "build-graphs": (sgpred.scene.stage, "write_index"),
                "convert": (sgpred.tracks, "write_scenes_table"),
                "dedup": (sgpred.dedup, "report"),
            }[stage]
            _ctrl_c_at(env, module, name)

    return damage


def _hold_lock(env: Env, out: Path) -> int:
    """Another process holds the lock of ``out`` until the command has run; returns its pid."""
    ready, release = env.tmp / "held", env.tmp / "release"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(ready), str(release)])

    def let_go() -> None:
        release.write_text("go")
        try:
            holder.wait(timeout=30)
        finally:
            holder.kill()
            release.unlink()

    env.after_run.append(let_go)
    _wait_for(ready, holder)
    ready.unlink()
    return holder.pid


TRAIN_CUT = ("train", "--name", "cut", "--epochs", "2", *FAST)


def _interrupted_train(env: Env) -> list[Any]:
    """``train --epochs 2`` interrupted by Ctrl-C inside epoch 2 (the "ctrl-c-train" case checks how), then
    the same command with --resume."""
    _ctrl_c_in("train")(env)
    code, _, err = env.cli("-w", env.workspace(), *TRAIN_CUT)
    assert code == 130 and "last.pt holds epoch 1" in err, err
    return ["-w", env.ws, *TRAIN_CUT, "--resume"]


def _same_weights_as_uninterrupted(env: Env, out: str, err: str) -> None:
    import torch

    code, _, err = env.cli("-w", env.ws, *TRAIN_CUT[:2], "whole", *TRAIN_CUT[3:])
    assert code == 0, err
    for name in ("best.pt", "last.pt"):
        cut = torch.load(env.ws / "runs" / "cut" / name, weights_only=True)["model"]
        whole = torch.load(env.ws / "runs" / "whole" / name, weights_only=True)["model"]
        assert cut.keys() == whole.keys()
        assert all(torch.equal(cut[k], whole[k]) for k in cut), name
    cut_m = json.loads((env.ws / "runs" / "cut" / "metrics.json").read_text())
    whole_m = json.loads((env.ws / "runs" / "whole" / "metrics.json").read_text())
    assert [e["train_l1"] for e in cut_m["epochs"]] == [e["train_l1"] for e in whole_m["epochs"]]
    assert cut_m["summary"]["finished"] and [e["epoch"] for e in cut_m["epochs"]] == [1, 2]


# --- the case table ----------------------------------------------------------------------------------------

GRAPHS_OUT = ("ws/graphs", "ws/graphs/*", "ws/cache*")  # what a build-graphs that ran may change
NEW_WS = ("ws", "ws/*")  # a stage that ran into a fresh workspace


def _run(*args: Any, ws: str = "copy", damage: Callable[[Env], Any] | None = None) -> Callable[[Env], list]:
    """A setup: the workspace (``ws``: "copy" of the prepared one, "fresh" (none yet) or "file" (a file
    instead of a folder)), then ``damage(env)``, then ``sgpred -w WS ARGS`` (templates in ARGS filled)."""

    def setup(env: Env) -> list[Any]:
        workspace = {"copy": env.workspace, "fresh": lambda: env.ws, "file": lambda: _a_file(env)}[ws]()
        if damage is not None:
            damage(env)
        return ["-w", workspace, *(env.names(a) if isinstance(a, str) else a for a in args)]

    return setup


def _convert(edit: Callable[[str], str]) -> Callable[[Env], list]:
    """convert interaction of a copy of the raw files whose first vehicle CSV was edited."""
    return _run(
        "convert",
        "interaction",
        "{raw}",
        ws="fresh",
        damage=lambda e: _edit(e.interaction() / VEHICLES, edit),
    )


def _truncated(rel: str, keep: float = 0.5) -> Callable[[Env], None]:
    """A damage: the workspace's file ``rel`` cut to ``keep`` of its length."""
    return lambda env: _truncate(env.ws / rel, keep)


def _no_maps(env: Env) -> None:
    shutil.rmtree(env.raw / "maps")


def _deleted(rel: str) -> Callable[[Env], None]:
    return lambda env: (env.ws / rel).unlink()


def _raw_and(damage: Callable[[Env], Any]) -> Callable[[Env], None]:
    """A damage after copying the raw INTERACTION files."""
    return lambda env: (env.interaction(), damage(env))[1]


def _convert_pandaset(damage: Callable[[Path], Any]) -> Callable[[Env], list]:
    """convert pandaset of a copy of the raw sequence, damaged."""
    return _run("convert", "pandaset", "{ps}", ws="fresh", damage=lambda e: damage(e.pandaset() / "001"))


def _broken_map(edit: Callable[[str], str], *args: str) -> Callable[[Env], list]:
    """build-graphs of tracks converted from raw files whose map was edited."""
    return _run("build-graphs", *args, ws="fresh", damage=lambda e: e.converted(edit))


def _counted(reason: str, n: int = 1) -> Callable[[Env, str, str], None]:
    def check(env: Env, out: str, err: str) -> None:
        counts = _manifest(env.ws / "tracks")["counts"]
        assert counts["rows_dropped_by_reason"] == {reason: n} and counts["rows_dropped"] == n
        assert counts["rows_out"] == counts["rows_in"] - n

    return check


def _one_invalid_box(env: Env, out: str, err: str) -> None:
    counts = _manifest(env.ws / "tracks")["counts"]
    assert counts["dropped_invalid"] == 1 and counts["dropped_by_reason"] == {"nan_position": 1}


def _rebuilt_same_as_prepared(env: Env, out: str, err: str) -> None:
    prepared = env.base.workspace / "graphs"
    for shard in sorted((prepared / "shards").glob("*.pt")):
        assert (env.ws / "graphs" / "shards" / shard.name).read_bytes() == shard.read_bytes()
    assert _manifest(env.ws / "graphs")["stage"] == "build-graphs"


def _no_torch_text(env: Env, out: str, err: str) -> None:
    assert "weights_only" not in err


def _says_try_again(env: Env, out: str, err: str) -> None:
    assert "is writing this folder; try again when it ends" in err


def _json_error(code: int) -> Callable[[Env, str, str], None]:
    """Under --json, stdout is one JSON object saying the same as the error line."""

    def check(env: Env, out: str, err: str) -> None:
        assert len(out.splitlines()) == 1
        obj = json.loads(out)
        assert obj["status"] == "error" and obj["exit_code"] == code
        assert obj["error"] == err.strip().removeprefix("error: ")

    return check


CSV = f"{{raw}}/{VEHICLES}"
SHARD = f"{{ws}}/graphs/shards/{SCENE}.pt"
OSM = f"{{raw}}/maps/{MAP}"
BEST = f"{{ws}}/runs/{RUN}/best.pt"
RUN_DIR = f"runs/{RUN}"
TOML = "{tmp}/train.toml"
AFILE = "{tmp}/afile"
INTERRUPTED = "interrupted; no partial output was kept"
STALE = "removed stale temporary folder {ws}/.graphs.tmp-"
MANIFEST = "graphs/manifest.json"
SCENES = "tracks/scenes.parquet"

CASES: list[Case] = [
    # CSV faults (convert interaction)
    Case("csv-missing-column", _convert(lambda t: _drop_column(t, "psi_rad")), 1,
         "[header]: missing column(s) psi_rad", (CSV,)),
    Case("csv-non-numeric-value", _convert(lambda t: _csv_field(t, 7, "y", "x1")), 1,
         "[line 7, column y]: non-numeric value 'x1'", (CSV,)),
    Case("csv-empty-file", _convert(lambda t: ""), 1, "[line 1]: empty file", (CSV,)),
    Case("csv-header-only", _convert(lambda t: t.splitlines()[0] + "\n"), 1,
         "[line 2]: empty file (a header but no rows)", (CSV,)),
    Case("csv-conflicting-duplicate-rows",
         _convert(lambda t: t + _csv_field(t, 2, "x", "123.5").splitlines()[1] + "\n"), 1,
         "duplicate rows for track '1' frame 36", (CSV,)),
    Case("csv-exact-duplicate-row-dropped", _convert(lambda t: t + t.splitlines()[1] + "\n"), 0,
         "dropped 1 row(s): duplicate_row", (CSV,), changes=NEW_WS, check=_counted("duplicate_row")),
    Case("csv-1e308-coordinate-dropped", _convert(lambda t: _csv_field(t, 6, "x", "1e308")), 0,
         "dropped 1 row(s): position_out_of_range", (f"{CSV} line 6",), changes=NEW_WS,
         check=_counted("position_out_of_range")),
    Case("csv-inf-speed-dropped", _convert(lambda t: _csv_field(t, 4, "vx", "inf")), 0,
         "dropped 1 row(s)", (f"{CSV} line 4",), changes=NEW_WS),
    Case("csv-without-a-map",
         _run("convert", "interaction", "{raw}", ws="fresh", damage=_raw_and(_no_maps)), 0,
         "no Lanelet2 map found for location 'SYN_Merge_Crossing'", ("give a maps folder (--maps)",),
         changes=NEW_WS),
    # map faults (build-graphs)
    Case("map-deleted-bound-way", _broken_map(lambda t: _without_way(t, 20)), 1,
         "lanelet 31: its left bound, way 20, is not in the map", (OSM,), changes=("ws/cache*",)),
    Case("map-deleted-bound-way-allow-missing-maps",
         _broken_map(lambda t: _without_way(t, 20), "--allow-missing-maps"), 0,
         "lanelet 31: its left bound, way 20, is not in the map; lanes inferred from the tracks instead",
         (OSM,), changes=GRAPHS_OUT),
    Case("map-not-xml", _broken_map(lambda t: "this is not xml"), 1,
         "not a readable lanelet2 map: not well-formed XML", (OSM,), changes=("ws/cache*",)),
    Case("map-truncated", _broken_map(lambda t: t[: len(t) // 2]), 1, "not a readable lanelet2 map", (OSM,),
         changes=("ws/cache*",)),
    # PandaSet faults (convert pandaset)
    Case("pandaset-truncated-pickle", _convert_pandaset(lambda s: _truncate(_frame_pickle(s))), 1,
         "not a readable pickle", ("{ps}/001/annotations/cuboids/03.pkl.gz",)),
    Case("pandaset-sequence-without-annotations",
         _convert_pandaset(lambda s: (s.parent / "002" / "lidar").mkdir(parents=True)), 0,
         "skipped 1 folder(s) in {ps} without annotations/cuboids/ (no labels to convert): 002", (),
         changes=NEW_WS),
    Case("pandaset-nan-cuboid-dropped", _convert_pandaset(_nan_cuboid), 0,
         "pandaset_001: dropped 1 row(s): nan_position", ("{ps}/001/annotations/cuboids/03.pkl.gz row 3",),
         changes=NEW_WS, check=_one_invalid_box),
    Case("pandaset-no-poses", _convert_pandaset(lambda s: (s / "lidar" / "poses.json").unlink()), 1,
         "no ego poses", ("{ps}/001/lidar/poses.json",)),
    # damaged workspaces
    Case("ws-truncated-manifest", _run("build-graphs", damage=_truncated(MANIFEST, 0.1)), 1,
         "unreadable manifest", ("{ws}/graphs/manifest.json", "--force")),
    Case("ws-truncated-manifest-json", _run("--json", "build-graphs", damage=_truncated(MANIFEST, 0.1)), 1,
         "unreadable manifest", ("{ws}/graphs/manifest.json",), check=_json_error(1)),
    Case("ws-truncated-manifest-force", _run("build-graphs", "--force", damage=_truncated(MANIFEST, 0.1)), 0,
         "", changes=GRAPHS_OUT, check=_rebuilt_same_as_prepared),
    Case("ws-truncated-shard", _run("build-graphs", damage=_truncated(f"graphs/shards/{SCENE}.pt")), 0,
         "changed since it was written; rebuilding", (SHARD,), changes=GRAPHS_OUT,
         check=_rebuilt_same_as_prepared),
    Case("ws-deleted-index", _run("build-graphs", damage=_deleted("graphs/index.parquet")), 0,
         "is missing; rebuilding", ("{ws}/graphs/index.parquet",), changes=GRAPHS_OUT,
         check=_rebuilt_same_as_prepared),
    Case("ws-shard-holding-a-class-train",
         _run("train", "--name", "new", "--epochs", "1", *FAST, damage=_class_shards), 1,
         "not a sgpred shard", (SHARD, "rebuild with `sgpred build-graphs --force`"), check=_no_torch_text),
    Case("ws-shard-holding-a-class-render", _run("render", SCENE, "40", damage=_class_shards), 1,
         "not a sgpred shard", (SHARD,), check=_no_torch_text),
    Case("ws-shards-holding-a-class-eval",  # a run is scored on the graphs it was trained on: give the copy's
         _run("eval", "--graphs", "{ws}/graphs", damage=lambda e: _class_shards(e, every=True)), 1,
         "not a sgpred shard", ("{ws}/graphs/shards/",)),
    Case("ws-truncated-scene-table", _run("build-graphs", "--force", damage=_truncated(SCENES)), 1, "unreadable track file",
         ("{ws}/tracks/scenes.parquet",)),
    Case("ws-truncated-scene-table-dedup", _run("dedup", damage=_truncated(SCENES)), 1, "unreadable track file",
         ("{ws}/tracks/scenes.parquet",)),
    Case("ws-truncated-scene-file",
         _run("build-graphs", "--force", damage=_truncated(f"tracks/{SCENE_FILE}")), 1, "unreadable track file",
         (f"{{ws}}/tracks/{SCENE_FILE}",)),
    Case("run-truncated-best-pt-eval", _run("eval", damage=_truncated(f"runs/{RUN}/best.pt", 0.01)), 1,
         "not a sgpred checkpoint", (BEST,)),
    Case("run-truncated-best-pt-train-retrains",
         _run("train", "--epochs", "1", *FAST, damage=_truncated(f"runs/{RUN}/best.pt")), 0,
         "changed since it was written; rebuilding", (BEST,), changes=(f"ws/runs/{RUN}/*",)),
    # bad options and configs (nothing is written: no runs/<name>/ is left behind to refuse a later run)
    Case("opt-train-lr-nan", _run("train", "--name", "o", "--lr", "nan"), 2, "--lr"),
    Case("opt-train-threads-negative", _run("train", "--name", "o", "--threads", "-1"), 2, "--threads"),
    Case("config-batch-size-true", _config("batch_size = true\n"), 2, "[batch_size]", (TOML,)),
    Case("config-epochs-a-string", _config('epochs = "ten"\n'), 2, "[epochs]", (TOML,)),
    Case("config-unknown-key", _config("bogus_key = 3\n"), 2, "[bogus_key]: unknown option(s)", (TOML,)),
    Case("config-not-toml", _config("epochs = = 3\n"), 1, "unreadable config file", (TOML,)),
    Case("opt-baselines-fractions-empty-test", _run("baselines", "--fractions", "0.5,0.5,0"), 2,
         "--fractions [0.5, 0.5, 0.0] leave the test split empty"),
    Case("opt-train-fractions-two", _run("train", "--name", "o", "--fractions", "0.7,0.3"), 2, "--fractions"),
    Case("opt-build-graphs-node-features", _run("build-graphs", "--node-features", "bogus"), 2,
         "--node-features has an unknown group 'bogus'"),
    Case("opt-build-graphs-max-distance", _run("build-graphs", "--max-distance", "-5"), 2,
         "--max-distance must be positive, got -5"),
    Case("opt-train-epochs-not-a-number", _run("train", "--epochs", "ten"), 2,
         "Invalid value for '--epochs'", click=True),
    Case("opt-unknown-option", _run("build-graphs", "--bogus"), 2, "No such option: --bogus", click=True),
    Case("opt-render-edges", _run("render", SCENE, "40", "--edges", "bogus"), 2,
         "--edges unknown relation type 'bogus'"),
    Case("opt-eval-report", _run("eval", "--report", "bogus"), 2, "--report"),
    Case("opt-dedup-iou", _run("dedup", "--iou", "0"), 2, "--iou"),
    Case("render-missing-frame", _run("render", SCENE, "9999"), 1, "has no graph for frame 9999",
         ("{ws}/graphs [frame 9999]",)),
    Case("opt-render-around-unknown-track", _run("render", SCENE, "40", "--around", "nobody"), 2,
         "--around track 'nobody' is not in frame 40"),
    Case("opt-view-run-unknown", _run("view", SCENE, "--run", "nope"), 2, "--run 'nope' is no training run"),
    Case("view-missing-frames", _run("view", SCENE, "--frames", "9000:9999"), 1,
         "has no graph in frames 9000..9999", ("{ws}/graphs [frames 9000:9999]",)),
    Case("ws-shard-holding-a-class-view", _run("view", SCENE, damage=_class_shards), 1,
         "not a sgpred shard", (SHARD,), check=_no_torch_text),
    # unwritable and odd paths
    *[
        Case(f"path-workspace-is-a-file-{args[0]}", _run(*args, ws="file", damage=Env.interaction), 1, "",
             (AFILE,))
        for args in [
            ("convert", "interaction", "{raw}"), ("build-graphs",), ("train", "--epochs", "1"),
            ("baselines",), ("eval",), ("render", SCENE, "40"), ("dedup",), ("export", SCENE, "40"),
            ("view", SCENE),
        ]
    ],
    Case("path-out-is-a-file-build-graphs", _run("build-graphs", "--out", AFILE, damage=_a_file), 1,
         "is a file, not a folder", (AFILE,)),
    Case("path-out-is-a-file-convert",
         _run("convert", "interaction", "{raw}", "--out", AFILE, ws="fresh", damage=_raw_and(_a_file)), 1,
         "is a file, not a folder", (AFILE,)),
    Case("path-out-under-a-file-render",
         _run("render", SCENE, "40", "--out", f"{AFILE}/x.png", damage=_a_file), 1,
         "is a file, not a folder", (f"{AFILE}/x.png",)),
    Case("path-out-under-a-file-view",
         _run("view", SCENE, "--out", f"{AFILE}/x.html", damage=_a_file), 1,
         "is a file, not a folder", (f"{AFILE}/x.html",)),
    Case("path-runs-is-a-file-train", _run("train", "--epochs", "1", "--runs", AFILE, damage=_a_file), 1, "",
         (AFILE,)),
    Case("path-permission-denied-build-graphs", _run("build-graphs", "--force", damage=_deny_temp_folders), 1,
         "cannot be written: Permission denied", ("{ws}/graphs",)),
    Case("path-permission-denied-convert",
         _run("convert", "interaction", "{raw}", "--force", damage=_raw_and(_deny_temp_folders)), 1,
         "Permission denied", ("{ws}",)),
    Case("path-permission-denied-train",
         _run("train", "--name", "p", "--epochs", "1", *FAST, damage=_deny_temp_folders), 1,
         "Permission denied", ("{ws}/runs",)),
    Case("path-permission-denied-mid-write", _run("build-graphs", "--force", damage=_deny_manifest_write), 1,
         "Permission denied", ("manifest.json",)),
    # concurrent runs
    Case("lock-build-graphs-no-wait",
         _run("--no-wait", "build-graphs", "--force", damage=lambda e: _hold_lock(e, e.ws / "graphs")), 1,
         "another sgpred (pid ", ("{ws}/graphs",), changes=("ws/.graphs.lock",), check=_says_try_again),
    Case("lock-train-no-wait",
         _run("--no-wait", "train", "--epochs", "1", *FAST, damage=lambda e: _hold_lock(e, e.ws / RUN_DIR)),
         1, "another sgpred (pid ", (f"{{ws}}/runs/{RUN}",), changes=(f"ws/runs/.{RUN}.lock",),
         check=_says_try_again),
    # kill -9 and Ctrl-C
    Case("kill-9-build-graphs-then-rerun", _killed_build, 0, STALE, ("(process ",),
         changes=(*GRAPHS_OUT, "ws/.graphs*")),
    Case("kill-9-forced-build-graphs-then-skip", lambda e: _killed_build(e, "--force"), 0, STALE,
         ("(process ",), changes=("ws/.graphs*",)),
    Case("ctrl-c-convert",
         _run("convert", "interaction", "{raw}", ws="fresh", damage=_raw_and(_ctrl_c_in("convert"))), 130,
         INTERRUPTED),
    Case("ctrl-c-dedup", _run("dedup", damage=_ctrl_c_in("dedup")), 130, INTERRUPTED),
    Case("ctrl-c-build-graphs", _run("build-graphs", "--force", damage=_ctrl_c_in("build-graphs")), 130,
         INTERRUPTED),
    Case("ctrl-c-train", _run(*TRAIN_CUT, damage=_ctrl_c_in("train")), 130,
         "interrupted; last.pt holds epoch 1: continue with the same command and --resume",
         changes=("ws/runs/cut", "ws/runs/cut/*")),
    Case("ctrl-c-train-then-resume", _interrupted_train, 0, "", changes=("ws/runs/cut/*",),
         check=_same_weights_as_uninterrupted),
]  # fmt: skip


# --- the common checks -------------------------------------------------------------------------------------


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` -> a hash of its content ("dir" for folders)."""
    out = {}
    for path in root.rglob("*"):
        rel = path.relative_to(root).as_posix()
        out[rel] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _check_files(root: Path, before: dict[str, str], allowed: Sequence[str]) -> None:
    """No leftover temporary folder, lock or probe; no path changed but those matching ``allowed`` (an
    empty new folder aside)."""
    after = _snapshot(root)
    leftovers = [p for p in after if any(fnmatch.fnmatch(Path(p).name, pat) for pat in LEFTOVER)]
    assert not leftovers, f"left behind: {leftovers}"
    changed = sorted(p for p in before.keys() | after.keys() if before.get(p) != after.get(p))
    # a new folder left empty is a parent made for the lock file (WORKSPACE/ itself), not an output
    changed = [
        p for p in changed if not (p not in before and after[p] == "dir" and not any((root / p).iterdir()))
    ]
    # the training flat store is a cache, written whole and atomically: a copied workspace (another
    # graphs path) rewrites the store of a split that loaded before the faulty one failed
    allowed = (*allowed, "*/cache/flat/*")
    unexpected = [p for p in changed if not any(fnmatch.fnmatch(p, pat) for pat in allowed)]
    assert not unexpected, f"changed: {unexpected}"


def _error_line(code: int, out: str, err: str, expected: int, *, click: bool = False) -> str:
    """The one error line of a failed command (asserting the exit code and that nothing else was said).
    ``click``: click's own usage block, "Usage: ..." and "Try '... -h' for help." before "Error: ..."."""
    assert code == expected, err
    assert "Traceback" not in out + err, err
    lines = [line for line in err.splitlines() if line.strip()]
    if click:
        assert lines[0].startswith("Usage: sgpred ") and lines[1].startswith("Try 'sgpred "), err
        assert len(lines) == 3 and lines[2].startswith("Error: "), err
        return lines[2]
    assert len(lines) == 1 and lines[0].startswith(("error: ", "interrupted")), err
    return lines[0]


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=c.marks) for c in CASES])
def test_reliability(case: Case, prepared: Prepared, tmp_path: Path, monkeypatch, cli) -> None:
    env = Env(tmp_path, prepared, monkeypatch, cli)
    try:
        args = case.setup(env)
        before = _snapshot(tmp_path)
        code, out, err = cli(*args)
        while env.after_run:
            env.after_run.pop()()
    finally:
        for undo in env.after_run:
            undo()
    names = [env.names(n) for n in case.names]
    says = env.names(case.says)
    if case.code != 0:
        line = _error_line(code, out, err, case.code, click=case.click)
    else:
        assert code == 0, err
        assert "Traceback" not in out + err, err
        lines = [line for line in err.splitlines() if line.strip()]
        assert all(line.startswith("warning: ") for line in lines), err
        line = next((line for line in lines if says in line), "") if says else ""
        assert line or not says, err
    assert says in line and all(n in line for n in names), (line, names)
    _check_files(tmp_path, before, case.changes)
    if case.check is not None:
        case.check(env, out, err)
