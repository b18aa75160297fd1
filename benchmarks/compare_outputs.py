"""Bit-identity check for refactors: run every stage on real and generated data, then compare two runs.

    # with the code before the change (e.g. a worktree of the old commit on PYTHONPATH):
    PYTHONPATH=/tmp/old python benchmarks/compare_outputs.py run /tmp/golden-old
    # with the code after it:
    python benchmarks/compare_outputs.py run /tmp/golden-new
    python benchmarks/compare_outputs.py compare /tmp/golden-old /tmp/golden-new

``run`` drives ``python -m sgpred`` over: synth interaction / pandaset; convert, build-graphs, baselines,
train (Single Step, no edge data, Recurrent5, a few epochs), eval (json, csv, markdown) and render on the
real INTERACTION recordings in ../shared/data; convert, dedup and build-graphs on the real PandaSet frame;
and the same chain on the generated data. ``compare`` checks that every file is the same, byte for byte,
except for what records a clock: manifests' ``created`` / ``duration_s``, and timing columns or keys
(``*time*``, ``*_s`` such as ``elapsed_s`` or ``graphs_per_s``), which are dropped before comparing. Both sides
run at the same absolute path (``--scratch``, then moved to OUT) and generated inputs get a fixed mtime, so
that paths and input fingerprints recorded in the outputs repeat. Tensors are compared as
tensors (``torch.equal``), so a different pickle layout of equal data does not count as a change.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

SHARED = Path(os.environ.get("SGPRED_SHARED_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data")
CLOCK_KEYS = ("created", "duration_s", "seconds", "wall")
VOLATILE_CACHE_KEYS = ("key",)  # the eval cache keys entries by the run files' modification times


def _sg(ws: Path, *args: str) -> None:
    cmd = [sys.executable, "-m", "sgpred", "-q", "-w", str(ws), "--seed", "0", *args]
    print("$", " ".join(cmd[2:]), flush=True)
    env = {**os.environ, "SGPRED_NO_PROGRESS": "1", "SOURCE_DATE_EPOCH": "1000000000"}
    subprocess.run(cmd, check=True, env=env)


def _chain(ws: Path, epochs: str = "3") -> None:
    _sg(ws, "build-graphs")
    _sg(ws, "baselines")
    train = ["train", "--epochs", epochs, "--threads", "1"]
    _sg(ws, *train, "--model", "single")
    _sg(ws, *train, "--model", "single", "--no-edge-data")
    _sg(ws, *train, "--model", "recurrent", "--seq", "5", "--every", "5")
    runs = sorted(str(p) for p in (ws / "runs").iterdir())
    for fmt in ("json", "csv", "markdown"):
        _sg(ws, "eval", *runs, "--report", fmt, "--out", str(ws / "reports" / f"table.{fmt}"))


def _pin_mtimes(folder: Path) -> None:
    """Generated files get one fixed modification time, so that input fingerprints repeat across runs."""
    for path in folder.rglob("*"):
        os.utime(path, (1_000_000_000, 1_000_000_000))


def run(out: Path, scratch: Path) -> None:
    """Run the stages in ``scratch`` (the same absolute path for both sides), then move it to ``out``."""
    import shutil

    if scratch.exists():
        shutil.rmtree(scratch)
    _run_all(scratch)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(scratch), str(out))


def _run_all(out: Path) -> None:
    out.mkdir(parents=True)
    inter = out / "interaction"
    _sg(inter, "convert", "interaction", str(SHARED / "interaction"))
    _chain(inter)
    _sg(inter, "render", "DR_USA_Intersection_EP0_000", "50", "--out", str(inter / "renders" / "f50.png"))
    panda = out / "pandaset"
    _sg(panda, "convert", "pandaset", str(SHARED / "pandaset"))
    _sg(panda, "dedup")
    _sg(panda, "build-graphs")
    synth_i = out / "synth-interaction"
    _sg(synth_i, "synth", "interaction", str(synth_i / "raw"), "--recordings", "4")
    _pin_mtimes(synth_i / "raw")
    _sg(synth_i, "convert", "interaction", str(synth_i / "raw"))
    _chain(synth_i, epochs="2")
    synth_p = out / "synth-pandaset"
    _sg(synth_p, "synth", "pandaset", str(synth_p / "raw"), "--sequences", "4")
    _pin_mtimes(synth_p / "raw")
    _sg(synth_p, "convert", "pandaset", str(synth_p / "raw"))
    _sg(synth_p, "dedup")
    _sg(synth_p, "build-graphs")


def _is_clock(key: str) -> bool:
    k = str(key).lower()
    return k in CLOCK_KEYS or "time" in k or k.endswith("_s")


def _scrub(obj):
    if isinstance(obj, dict):
        return {k: _scrub(v) for k, v in obj.items() if not _is_clock(k)}
    if isinstance(obj, list):
        return [_scrub(v) for v in obj]
    return obj


def _normal(path: Path, root: Path):
    """A file's content with clock fields removed and the workspace root replaced by a placeholder."""
    data = path.read_bytes().replace(str(root).encode(), b"<ROOT>")
    if path.suffix == ".json":
        obj = _scrub(json.loads(data))
        if "cache" in path.relative_to(root).parts and isinstance(obj, dict):
            obj = {k: v for k, v in obj.items() if k not in VOLATILE_CACHE_KEYS}
        return obj
    if path.suffix == ".csv":
        rows = list(csv.reader(io.StringIO(data.decode())))
        if rows:
            keep = [i for i, name in enumerate(rows[0]) if not _is_clock(name)]
            rows = [[r[i] for i in keep if i < len(r)] for r in rows]
        return rows
    if path.suffix == ".pt":
        import torch

        return _scrub(torch.load(io.BytesIO(path.read_bytes()), weights_only=True))
    return data


def _equal(a, b) -> bool:
    import torch

    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (
            isinstance(a, torch.Tensor)
            and isinstance(b, torch.Tensor)
            and a.dtype == b.dtype
            and torch.equal(a, b)
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def compare(old: Path, new: Path) -> int:
    files_old = {p.relative_to(old) for p in old.rglob("*") if p.is_file()}
    files_new = {p.relative_to(new) for p in new.rglob("*") if p.is_file()}
    problems = [f"only in {old}: {p}" for p in sorted(files_old - files_new)]
    problems += [f"only in {new}: {p}" for p in sorted(files_new - files_old)]
    same = 0
    for rel in sorted(files_old & files_new):
        if _equal(_normal(old / rel, old), _normal(new / rel, new)):
            same += 1
        else:
            problems.append(f"differs: {rel}")
    for line in problems:
        print(line)
    print(f"{same} files identical, {len(problems)} problems")
    return 1 if problems else 0


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run_cmd = sub.add_parser("run")
    run_cmd.add_argument("out", type=Path)
    run_cmd.add_argument("--scratch", type=Path, default=Path("/tmp/sgpred-compare-work"))
    cmp = sub.add_parser("compare")
    cmp.add_argument("old", type=Path)
    cmp.add_argument("new", type=Path)
    args = parser.parse_args()
    if args.command == "run":
        run(args.out, args.scratch)
        return 0
    return compare(args.old, args.new)


if __name__ == "__main__":
    sys.exit(main())
