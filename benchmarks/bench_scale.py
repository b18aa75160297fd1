"""Every stage at full scale: wall time, peak memory and throughput of each stage as a whole process, on
1, 10 and 76 real INTERACTION recordings, against the targets of issue 15.

    .venv/bin/python benchmarks/bench_scale.py                         # everything, about 10-15 min
    .venv/bin/python benchmarks/bench_scale.py --write-doc docs/performance.md   # ... and update the doc
    .venv/bin/python benchmarks/bench_scale.py --recordings 10 --stages convert,build-graphs

DATA (``--data``) defaults to ../shared/data/interaction-full next to the repository: 76 gzip-compressed
recordings of three locations, their Lanelet2 maps and the official validation list. For each count N of
``--recordings`` a subset is made under ``--scratch`` as folders of symbolic links (recorded_trackfiles/
<location>/..., maps/, the validation list): N recordings shared out over the locations in proportion to
their numbers of recordings (largest remainder), evenly spaced within each location. Every stage then runs
in a fresh workspace ``SCRATCH/ws-N`` as ``python -m sgpred`` (a whole process: interpreter start,
imports, reading and writing), the stages in pipeline order:

- ``convert``: ``convert interaction`` of the subset, alternated ``--repeat`` times with a plain pyarrow
  read + write of the same files (``bench_convert.py``'s baseline); target: at most 2x that.
- ``build-graphs``: with ``-j 1`` and ``-j 2`` (the lanes cache is warmed first, untimed, so both read
  the same cached maps); graphs/s per core = graphs / (wall x workers); target: at least 3,000 over the
  whole set, and peak memory flat in the number of recordings.
- ``baselines`` (``--every 10``), beside ``load (baselines)``: a process that only opens the graphs
  folder and reads the shards of the split parts the baselines read (train and test, from their
  split.json); target: the stage at most 2x that.
- ``train``: Single Step and Recurrent5, 2 epochs, ``--every 10``, ``--batch-size 128`` (the default at
  full scale; fixed, so the step is the same at every N); throughput: the run summary's
  ``train_graphs_per_s`` (epoch 2 alone also shown: epoch 1 holds the warm-up); target: on the whole set
  within 10% of one recording (at least 0.9x).
- ``eval`` (``--no-cache``, every run and baseline), beside ``load (eval)``: the test split read the same
  way; target: at most 2x that.

With one recording (no official test recording, one scene) baselines and training use
``--split-by time``; from 10 on the official split (validation recordings as the test split).

Measured per process: wall time; CPU time (user + system, its children included); peak resident memory
of the largest process (``os.wait4``'s ``ru_maxrss``: the stage's process or its largest worker) and, for
``-j 2``, the sampled sum over the process tree (``/proc`` every 0.1 s); the load average (1 min) when it
started. The machine is shared: quote the load with every figure. Prints a markdown table (the one in
docs/performance.md; ``--write-doc`` replaces it there between its markers) and which targets are met;
``--json OUT`` keeps every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_convert import raw_cmd  # noqa: E402  (the same pyarrow baseline as bench_convert.py)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "interaction-full"
STAGES = ("convert", "build-graphs", "baselines", "train", "eval")
MODELS = (("single", ("--model", "single")), ("recurrent5", ("--model", "recurrent", "--seq", "5")))
TRACK_SUFFIXES = (".csv", ".csv.gz", ".csv.zst")
MARK_BEGIN, MARK_END = "<!-- bench_scale:begin -->", "<!-- bench_scale:end -->"
ENV = {**os.environ, "SGPRED_NO_PROGRESS": "1", "PYTHONUNBUFFERED": "1"}

LOADER = """
import json, sys
from pathlib import Path
from sgpred.scene.reader import open_graphs
folder = open_graphs(sys.argv[1])
entries = []
for run in sys.argv[3:]:
    split = json.loads((Path(run) / "split.json").read_text())
    split = split.get("scenes", split)
    for part in sys.argv[2].split(","):
        entries += [e for e in split.get(part, []) if e not in entries]
graphs = nodes = 0
for entry in entries:
    shard = folder.part(entry)
    graphs += shard.num_graphs
    nodes += int(shard.node_ptr[-1])
print(json.dumps({"entries": len(entries), "graphs": graphs, "nodes": nodes}))
"""
"""Reads what a stage reads, and nothing more: the graphs folder (manifest, index) and the shards of the
given split parts of the given runs (each entry once), through sgpred's one reader of graphs folders."""

WARM_LANES = """
import sys
from sgpred.lanes import load_map
for path in sys.argv[2:]:
    load_map(path, cache_dir=sys.argv[1])
"""


# ------------------------------------------------------------------------------------------- measuring


@dataclass
class Run:
    """One process measured."""

    wall_s: float
    cpu_s: float
    peak_mb: float  # largest process (ru_maxrss of the child, its reaped children included)
    tree_mb: float  # sampled sum of RSS over the process tree
    load: float  # 1-minute load average when it started
    stdout: str


def load1() -> float:
    return os.getloadavg()[0]


def load_text() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _tree_rss(pid: int) -> int:
    """Resident bytes of ``pid`` and its descendants (0 once it is gone)."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
                        break
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo += [int(c) for c in fh.read().split()]
        except (OSError, ValueError):
            continue
    return total


def measure(cmd: list[str], cwd: Path = REPO) -> Run:
    """Run ``cmd`` to its end; wall, CPU, peak memory (``os.wait4``) and tree memory (sampled)."""
    load = load1()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, cwd=cwd, env=ENV)
        peak_tree, done = [0], threading.Event()

        def sample() -> None:
            while not done.wait(0.1):
                peak_tree[0] = max(peak_tree[0], _tree_rss(proc.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        done.set()
        sampler.join()
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    if proc.returncode:
        raise SystemExit(f"$ {' '.join(cmd)}\nfailed ({proc.returncode}):\n{stderr[-3000:]}{stdout[-2000:]}")
    peak = usage.ru_maxrss * 1024
    return Run(wall, usage.ru_utime + usage.ru_stime, peak / 1e6, max(peak_tree[0], peak) / 1e6, load, stdout)


def sgpred(ws: Path, *args: str, workers: int = 1) -> list[str]:
    """The command line of one stage, its summary as JSON on stdout."""
    return [sys.executable, "-m", "sgpred", "-q", "--json", "-w", str(ws), "-j", str(workers), *args]


def result_json(run: Run) -> dict[str, Any]:
    """The stage's StageResult (``--json``: the last line of stdout that is a JSON object)."""
    for line in reversed(run.stdout.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise SystemExit(f"no JSON summary in:\n{run.stdout[-2000:]}")


# ------------------------------------------------------------------------------------------ the subsets


def recordings_by_location(data: Path) -> dict[str, list[Path]]:
    """location -> its track files (sorted), from DATA/recorded_trackfiles/<location>/."""
    root = data / "recorded_trackfiles"
    out: dict[str, list[Path]] = {}
    for loc in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted(p for p in loc.iterdir() if p.name.endswith(TRACK_SUFFIXES))
        if files:
            out[loc.name] = files
    if not out:
        raise SystemExit(f"no recordings under {root}")
    return out


def pick(by_loc: dict[str, list[Path]], n: int) -> list[Path]:
    """n recordings shared out over the locations in proportion to their counts (largest remainder),
    evenly spaced within each location (deterministic)."""
    total = sum(len(v) for v in by_loc.values())
    n = min(n, total)
    quota = {loc: n * len(files) / total for loc, files in by_loc.items()}
    take = {loc: int(q) for loc, q in quota.items()}
    by_rest = sorted(by_loc, key=lambda loc: (take[loc] - quota[loc], -len(by_loc[loc]), loc))
    for loc in by_rest[: n - sum(take.values())]:
        take[loc] += 1
    chosen = []
    for loc, files in by_loc.items():
        k = take[loc]
        chosen += [files[int((i + 0.5) * len(files) / k)] for i in range(k)]
    return chosen


def make_subset(data: Path, files: list[Path], dest: Path) -> None:
    """DEST/recorded_trackfiles/<location>/<file>, DEST/maps/<map> and the validation list, as links."""
    if dest.exists():
        shutil.rmtree(dest)
    for f in files:
        (dest / "recorded_trackfiles" / f.parent.name).mkdir(parents=True, exist_ok=True)
        (dest / "recorded_trackfiles" / f.parent.name / f.name).symlink_to(f)
    for lst in (data / "recorded_trackfiles").glob("validation-set-list*.txt"):
        (dest / "recorded_trackfiles" / lst.name).symlink_to(lst)
    (dest / "maps").mkdir()
    for osm in sorted((data / "maps").glob("*.osm")):
        if (dest / "recorded_trackfiles" / osm.stem).is_dir():
            (dest / "maps" / osm.name).symlink_to(osm)


# ------------------------------------------------------------------------------------------- the stages


@dataclass
class Row:
    """One stage at one N: what the table shows (and the JSON keeps, with ``extra``)."""

    stage: str
    recordings: int
    wall_s: float
    cpu_s: float
    peak_mb: float
    tree_mb: float
    load: float
    throughput: float
    unit: str
    extra: dict[str, Any] = field(default_factory=dict)


def row(
    stage: str,
    n: int,
    runs: list[Run],
    unit: str,
    *,
    count: float = 0,
    per: int = 1,
    rate: float | None = None,
    **extra: Any,
) -> Row:
    """A Row from repeated runs of one command: the median wall and CPU time, the largest memory, and
    the throughput ``rate``, else ``count / (wall x per)``."""
    wall = statistics.median(r.wall_s for r in runs)
    return Row(
        stage, n, wall, statistics.median(r.cpu_s for r in runs), max(r.peak_mb for r in runs),
        max(r.tree_mb for r in runs), statistics.median(r.load for r in runs),
        rate if rate is not None else count / (wall * per), unit,
        {"runs_wall_s": [round(r.wall_s, 3) for r in runs], **extra},
    )  # fmt: skip


class Bench:
    """The stages of one N in one workspace."""

    def __init__(self, n: int, subset: Path, ws: Path, repeat: int, files: list[Path], threads: int = 0):
        self.n, self.subset, self.ws, self.repeat, self.files = n, subset, ws, repeat, files
        self.threads = threads
        self.split_by = ["--split-by", "time"] if n == 1 else []
        self.rows: list[Row] = []

    def say(self, r: Row) -> None:
        self.rows.append(r)
        print(f"  {r.stage:<22} N={r.recordings:<3} {r.wall_s:7.2f} s wall {r.cpu_s:7.2f} s CPU "
              f"{r.peak_mb:7.0f} MB ({r.tree_mb:.0f} tree) {r.throughput:10,.0f} {r.unit}  load {r.load:.2f}",
              flush=True)  # fmt: skip

    def convert(self) -> None:
        tracks = [str(f) for f in self.files]
        raw_runs, runs = [], []
        for _ in range(self.repeat):  # alternate, so both see the same machine
            with tempfile.TemporaryDirectory(prefix="bench-scale-raw-") as tmp:
                raw_runs.append(measure(raw_cmd(self.subset, tracks, Path(tmp))))
            shutil.rmtree(self.ws / "tracks", ignore_errors=True)
            runs.append(measure(sgpred(self.ws, "convert", "interaction", str(self.subset))))
        rows_out = result_json(runs[-1])["counts"]["rows_out"]
        rows_raw = int(raw_runs[-1].stdout.split()[-1])
        if rows_out != rows_raw:
            raise SystemExit(f"convert wrote {rows_out} rows, the raw read {rows_raw}")
        raw = row("pyarrow read + write", self.n, raw_runs, "rows/s", count=rows_raw)
        conv = row("convert", self.n, runs, "rows/s", count=rows_out, rows=rows_out)
        conv.extra["x_raw"] = conv.wall_s / raw.wall_s
        self.say(raw)
        self.say(conv)

    def build_graphs(self) -> None:
        maps = sorted(str(p) for p in (self.subset / "maps").glob("*.osm"))
        subprocess.run([sys.executable, "-c", WARM_LANES, str(self.ws / "cache" / "lanes"), *maps],
                       check=True, cwd=REPO, env=ENV)  # fmt: skip
        for workers, out in ((1, self.ws / "graphs"), (2, self.ws / "graphs-j2")):
            run = measure(sgpred(self.ws, "build-graphs", "--out", str(out), "--force", workers=workers))
            counts = result_json(run)["counts"]
            graphs = counts["graphs"]
            r = row(f"build-graphs -j {workers}", self.n, [run], "graphs/s/core", count=graphs, per=workers,
                    graphs=graphs, workers=workers)  # fmt: skip
            r.extra["graphs_per_cpu_s"] = graphs / run.cpu_s
            self.say(r)
        shutil.rmtree(self.ws / "graphs-j2", ignore_errors=True)  # the same graphs (tested), only disk

    def load_row(self, name: str, parts: str, runs: list[Path]) -> tuple[Row, dict]:
        cmd = [sys.executable, "-c", LOADER, str(self.ws / "graphs"), parts, *map(str, runs)]
        measured = [measure(cmd) for _ in range(self.repeat)]
        got = json.loads(measured[-1].stdout.strip().splitlines()[-1])
        return row(name, self.n, measured, "graphs/s", count=got["graphs"], **got), got

    def baselines(self) -> None:
        cmd = sgpred(self.ws, "baselines", "--every", "10", "--force", *self.split_by)
        runs = []
        for _ in range(self.repeat):
            runs.append(measure(cmd))
        folder = sorted((self.ws / "runs").glob("baseline-zero-*"))[0]
        load, got = self.load_row("load (baselines)", "train,test", [folder])
        r = row("baselines", self.n, runs, "graphs/s", count=got["graphs"], graphs=got["graphs"])
        r.extra["x_load"] = r.wall_s / load.wall_s
        self.say(load)
        self.say(r)

    def train(self) -> None:
        for name, model in MODELS:
            cmd = sgpred(self.ws, "train", *model, "--epochs", "2", "--every", "10", "--batch-size", "128",
                         "--name", name, "--force", "--threads", str(self.threads), *self.split_by)  # fmt: skip
            run = measure(cmd)
            counts = result_json(run)["counts"]
            last = json.loads((self.ws / "runs" / name / "metrics.json").read_text())
            epoch2 = _last_epoch_rate(self.ws / "runs" / name, last)
            r = row(f"train {name}", self.n, [run], "graphs/s", rate=counts["train_graphs_per_s"],
                    epoch2_graphs_per_s=epoch2, train_samples=counts.get("train_samples"),
                    load_s=counts.get("load_s"), train_time_s=counts.get("train_time_s"))  # fmt: skip
            self.say(r)

    def eval(self) -> None:
        runs_dir = self.ws / "runs"
        runs = sorted(p for p in runs_dir.iterdir() if (p / "split.json").exists())
        out = self.ws / "reports" / "table1.json"
        cmd = sgpred(self.ws, "eval", "--no-cache", "--report", "json", "--out", str(out))
        measured = [measure(cmd) for _ in range(self.repeat)]
        counts = result_json(measured[-1])["counts"]
        load, got = self.load_row("load (eval)", "test", runs)
        r = row("eval", self.n, measured, "graphs/s", count=got["graphs"], graphs=got["graphs"],
                prediction_graphs_per_s=counts.get("graphs_per_s"), scored_graphs=counts.get("graphs"))  # fmt: skip
        r.extra["x_load"] = r.wall_s / load.wall_s
        self.say(load)
        self.say(r)


def _last_epoch_rate(run_dir: Path, metrics: Any) -> float | None:
    """graphs/s of the run's last epoch (metrics.csv), warm-up excluded."""
    path = run_dir / "metrics.csv"
    if not path.exists():
        return None
    lines = path.read_text().strip().splitlines()
    head, last = lines[0].split(","), lines[-1].split(",")
    return float(last[head.index("graphs_per_s")]) if "graphs_per_s" in head else None


# ----------------------------------------------------------------------------------- table and targets


def fmt_rate(r: Row) -> str:
    """The throughput cell: the rate, and what the targets compare it with."""
    if r.stage.startswith("train"):
        e2 = r.extra.get("epoch2_graphs_per_s")
        return f"{r.throughput:,.0f} graphs/s" + (f" (epoch 2: {e2:,.0f})" if e2 else "")
    if r.stage == "convert":
        return f"{r.throughput:,.0f} rows/s, {r.extra['x_raw']:.2f}x raw"
    if r.stage.startswith("build-graphs"):
        return f"{r.throughput:,.0f} graphs/s/core ({r.extra['graphs_per_cpu_s']:,.0f} per CPU-s)"
    if "x_load" in r.extra:
        return f"{r.throughput:,.0f} graphs/s, {r.extra['x_load']:.2f}x load"
    return f"{r.throughput:,.0f} {r.unit}"


def markdown(rows: list[Row]) -> str:
    """One line per stage and N: wall and CPU time, peak memory, throughput, load."""
    lines = [
        "| stage | recordings | wall s | CPU s | peak RSS MB | throughput | load |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    for stage in dict.fromkeys(r.stage for r in rows):
        for r in sorted((r for r in rows if r.stage == stage), key=lambda r: r.recordings):
            mem = f"{r.peak_mb:,.0f}" + (f" ({r.tree_mb:,.0f} all)" if r.tree_mb > 1.05 * r.peak_mb else "")
            lines.append(f"| {stage} | {r.recordings} | {r.wall_s:.1f} | {r.cpu_s:.1f} | {mem} | {fmt_rate(r)} "
                         f"| {r.load:.1f} |")  # fmt: skip
    return "\n".join(lines)


def memory_table(rows: list[Row]) -> str:
    """Peak RSS (MB, largest process) of each stage against N, and its growth to the largest N from the
    smallest and from the one before it."""
    ns = sorted({r.recordings for r in rows})
    get = {(r.stage, r.recordings): r for r in rows}
    ratios = ([(ns[0], ns[-1])] if len(ns) > 1 else []) + ([(ns[-2], ns[-1])] if len(ns) > 2 else [])
    lines = ["| stage | " + " | ".join(f"{n} rec." for n in ns) + "".join(f" | {b} / {a}" for a, b in ratios) + " |",
             "|---|" + "---:|" * (len(ns) + len(ratios))]  # fmt: skip
    for stage in dict.fromkeys(r.stage for r in rows):
        cells = [f"{get[(stage, n)].peak_mb:,.0f}" if (stage, n) in get else "" for n in ns]
        for a, b in ratios:
            ra, rb = get.get((stage, a)), get.get((stage, b))
            cells.append(f"{rb.peak_mb / ra.peak_mb:.2f}x" if ra and rb else "")
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets(rows: list[Row]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for each target of issue 15 that these rows can check."""
    get = {(r.stage, r.recordings): r for r in rows}
    ns = sorted({r.recordings for r in rows})
    top, one = ns[-1], ns[0]
    out: list[tuple[str, str, bool]] = []
    if (r := get.get(("convert", top))) is not None:
        x = r.extra["x_raw"]
        out.append(("convert <= 2x pyarrow read + write", f"{x:.2f}x at {top}", x <= 2))
    for w in (1, 2):
        if (r := get.get((f"build-graphs -j {w}", top))) is not None:
            cpu = r.extra["graphs_per_cpu_s"]
            out.append((f"build-graphs -j {w} >= 3,000 graphs/s per core (wall)",
                        f"{r.throughput:,.0f} at {top} ({cpu:,.0f} per CPU-s)", r.throughput >= 3000))  # fmt: skip
    mids = [n for n in ns if n >= 10]
    if len(mids) >= 2 and all(("build-graphs -j 1", n) in get for n in mids):
        a, b = get[("build-graphs -j 1", mids[0])], get[("build-graphs -j 1", top)]
        out.append((f"build-graphs memory flat (peak at {top} <= 1.25x at {mids[0]})",
                    f"{a.peak_mb:,.0f} -> {b.peak_mb:,.0f} MB ({b.peak_mb / a.peak_mb:.2f}x)",
                    b.peak_mb <= 1.25 * a.peak_mb))  # fmt: skip
    for stage in ("baselines", "eval"):
        if (r := get.get((stage, top))) is not None:
            x = r.extra["x_load"]
            out.append((f"{stage} <= 2x loading its graphs", f"{x:.2f}x at {top}", x <= 2))
    for model, _ in MODELS:
        a, b = get.get((f"train {model}", one)), get.get((f"train {model}", top))
        if a is not None and b is not None and one != top:
            ratio = b.throughput / a.throughput if a.throughput else float("nan")
            out.append((f"train {model}: graphs/s at {top} >= 0.9x at {one}",
                        f"{b.throughput:,.0f} vs {a.throughput:,.0f} ({ratio:.2f}x)", ratio >= 0.9))  # fmt: skip
    return out


def report(rows: list[Row], meta: dict[str, Any]) -> str:
    """The measured section of docs/performance.md; ``meta``: when, cores, load before / after, minutes."""
    lines = [
        f"Measured {meta['measured_at']} by `benchmarks/bench_scale.py` on {meta['cores']} cores, load "
        f"average (1, 5, 15 min) {meta['load_before']} before and {meta['load_after']} after, "
        f"{meta['elapsed_s'] / 60:.1f} min "
        "in all. Peak RSS: the largest process (and the sum over all processes where the workers add "
        "to it); load: the 1-minute load average when the stage started.",
        "",
        markdown(rows),
        "",
        "Peak RSS (MB) against the number of recordings:",
        "",
        memory_table(rows),
        "",
        "| target | measured | met |",
        "|---|---|---|",
    ]
    lines += [f"| {name} | {got} | {'met' if met else 'not met'} |" for name, got, met in targets(rows)]
    return "\n".join(lines)


def write_doc(path: Path, text: str) -> None:
    """Replace the part of ``path`` between the bench_scale markers with ``text``."""
    doc = path.read_text()
    if MARK_BEGIN not in doc or MARK_END not in doc:
        raise SystemExit(f"{path} has no {MARK_BEGIN} ... {MARK_END} section")
    head, rest = doc.split(MARK_BEGIN, 1)
    _, tail = rest.split(MARK_END, 1)
    path.write_text(f"{head}{MARK_BEGIN}\n{text}\n{MARK_END}{tail}")


# ------------------------------------------------------------------------------------------------ main


def run_n(n: int, args: argparse.Namespace, by_loc: dict[str, list[Path]]) -> list[Row]:
    files = pick(by_loc, n)
    subset, ws = args.scratch / f"data-{n}", args.scratch / f"ws-{n}"
    make_subset(args.data, files, subset)
    if "convert" in args.stages:  # a fresh workspace; without convert, the stages reuse the last one's
        shutil.rmtree(ws, ignore_errors=True)
    ws.mkdir(parents=True, exist_ok=True)
    print(f"{n} recordings ({', '.join(f.parent.name[7:] + '/' + f.name[15:18] for f in files[:12])}"
          f"{' ...' if len(files) > 12 else ''}) in {ws}; load {load_text()}", flush=True)  # fmt: skip
    bench = Bench(n, subset, ws, args.repeat, files, args.train_threads)
    steps = {"convert": bench.convert, "build-graphs": bench.build_graphs, "baselines": bench.baselines,
             "train": bench.train, "eval": bench.eval}  # fmt: skip
    for stage in STAGES:
        if stage in args.stages:
            steps[stage]()
    return bench.rows


def measure_all(args: argparse.Namespace) -> tuple[list[Row], dict[str, Any]]:
    """Every N of ``--recordings`` in turn: the rows, and when, where and under which load."""
    args.data, args.scratch = args.data.resolve(), args.scratch.resolve()
    by_loc = recordings_by_location(args.data)
    started, t0 = load_text(), time.perf_counter()
    rows: list[Row] = []
    for n in sorted({int(x) for x in args.recordings.split(",")}):
        rows += run_n(n, args, by_loc)
    meta = {"measured_at": time.strftime("%Y-%m-%d %H:%M"), "cores": os.cpu_count(), "load_before": started,
            "load_after": load_text(), "elapsed_s": time.perf_counter() - t0}  # fmt: skip
    return rows, meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--recordings", default="1,10,76", help="Comma-separated subset sizes")
    ap.add_argument("--stages", default=",".join(STAGES), help=f"Comma-separated, of {', '.join(STAGES)} "
                    "(a stage needs the earlier ones' outputs in its workspace)")  # fmt: skip
    ap.add_argument("--scratch", type=Path, default=Path(tempfile.gettempdir()) / "sgpred-bench-scale")
    ap.add_argument("--repeat", type=int, default=1, help="Runs of convert, baselines, eval and the "
                    "loads (alternated, median); build-graphs and train run once")  # fmt: skip
    ap.add_argument("--json", type=Path, help="Write every figure here")
    ap.add_argument("--write-doc", type=Path, help="Replace the measured section of this markdown file")
    ap.add_argument(
        "--render", type=Path, metavar="JSON", help="Measure nothing: the report of an earlier --json"
    )
    ap.add_argument("--train-threads", type=int, default=0, help="train --threads (0: its default)")
    args = ap.parse_args()
    args.stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    unknown = [s for s in args.stages if s not in STAGES]
    if unknown:
        raise SystemExit(f"unknown stage {unknown[0]!r}; known: {', '.join(STAGES)}")
    if args.render is not None:  # the table again from an earlier --json, nothing measured
        saved = json.loads(args.render.read_text())
        rows = [Row(**r) for r in saved["rows"]]
        meta = saved["meta"]
    else:
        rows, meta = measure_all(args)
    text = report(rows, meta)
    print("\n" + text)
    if args.json:
        args.json.write_text(json.dumps({"meta": meta, "rows": [asdict(r) for r in rows]}, indent=1))
    if args.write_doc:
        write_doc(args.write_doc, text)


if __name__ == "__main__":
    main()
