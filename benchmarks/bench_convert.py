"""Benchmark `sgpred convert interaction` against a plain pyarrow read + write of the same files, each a whole
process.

    .venv/bin/python benchmarks/bench_convert.py [DATA] [--repeat 3] [--workers 1] [--other CHECKOUT]

DATA defaults to ../shared/data/interaction-full next to the repository (76 recordings, gzip-compressed
CSV); every INTERACTION track file under it (``*.csv``, ``*.csv.gz``, ``*.csv.zst``) is read, and DATA may
also be a zip archive of the dataset. Both sides run as fresh Python processes, so the times include
interpreter start, imports, reading (with decompression) and writing:

- baseline: ``pyarrow.csv.read_csv`` (type inference, decompression by suffix) then
  ``pyarrow.parquet.write_table`` for each file;
- sgpred: ``python -m sgpred convert interaction DATA --out TMP`` (discover, convert every recording,
  scenes.parquet, the manifest; ``-j WORKERS``);
- with ``--other CHECKOUT``, the same command run from another sgpred source tree (e.g. a copy from before
  a change), so that before and after are measured side by side.

Reported: the machine's load (``os.getloadavg``, as ``uptime`` shows it), then per side the median wall
time over the repeats (the two sides alternate, so both see the same machine), rows/s and the peak resident
memory of the process, and its CPU time (user + system, all threads: steadier than wall time on a
loaded machine). Goal (issue 15): sgpred's convert takes at most 2x the time of the raw read-and-write.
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
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SUFFIXES = (".csv", ".csv.gz", ".csv.zst")

RAW = """
import sys
from pathlib import Path
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
out = Path(sys.argv[1])
rows = 0
for i, name in enumerate(sys.argv[2:]):
    table = pacsv.read_csv(name)
    pq.write_table(table, out / f"{i}.parquet")
    rows += table.num_rows
print(rows)
"""

RAW_ZIP = """
import sys, zipfile
from pathlib import Path
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
out = Path(sys.argv[1])
rows = 0
with zipfile.ZipFile(sys.argv[2]) as zf:
    for i, name in enumerate(sys.argv[3:]):
        table = pacsv.read_csv(pa.BufferReader(zf.read(name)))
        pq.write_table(table, out / f"{i}.parquet")
        rows += table.num_rows
print(rows)
"""


def track_files(data: Path) -> tuple[list[str], int]:
    """The track files under DATA (member names for an archive) and their stored size in bytes."""
    if data.suffix == ".zip":
        with zipfile.ZipFile(data) as zf:
            infos = [
                i for i in zf.infolist() if i.filename.endswith(SUFFIXES) and "__MACOSX" not in i.filename
            ]
        return [i.filename for i in infos], sum(i.compress_size for i in infos)
    files = sorted(p for p in data.rglob("*") if p.name.endswith(SUFFIXES))
    return [str(p) for p in files], sum(p.stat().st_size for p in files)


def run_measured(cmd: list[str], cwd: Path = REPO) -> tuple[float, float, int, str]:
    """Wall time (s), CPU time (s), peak resident memory (bytes; of exactly this child: ``os.wait4``)
    and standard output of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
    out = proc.stdout.read() if proc.stdout else b""
    err = proc.stderr.read() if proc.stderr else b""
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd[:5])} ... failed ({proc.returncode}):\n{err.decode()[-2000:]}")
    return elapsed, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024, out.decode()


def raw_cmd(data: Path, files: list[str], out: Path) -> list[str]:
    if data.suffix == ".zip":
        return [sys.executable, "-c", RAW_ZIP, str(out), str(data), *files]
    return [sys.executable, "-c", RAW, str(out), *files]


def sgpred_cmd(data: Path, out: Path, workers: int) -> list[str]:
    return [sys.executable, "-m", "sgpred", "-q", "-j", str(workers), "-w", str(out / "ws"),
            "convert", "interaction", str(data), "--out", str(out / "tracks")]  # fmt: skip


@dataclass
class Side:
    """One command timed: how to build it for an output folder, where it runs, and what it measured."""

    name: str
    cmd: Callable[[Path], list[str]]
    cwd: Path = REPO
    times: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    peak: int = 0


def measure(side: Side, rows: int) -> int:
    """Run ``side`` once into a fresh folder; the rows it read (raw) or checks it wrote (sgpred)."""
    out = Path(tempfile.mkdtemp(prefix="sgpred-bench-"))
    try:
        elapsed, cpu, peak, stdout = run_measured(side.cmd(out), side.cwd)
        side.times.append(elapsed)
        side.cpu.append(cpu)
        side.peak = max(side.peak, peak)
        manifest = out / "tracks" / "manifest.json"
        if not manifest.exists():
            return int(stdout.split()[-1])
        written = json.loads(manifest.read_text())["counts"]["rows_out"]
        if written != rows:
            raise SystemExit(f"{side.name} wrote {written} rows, the raw read {rows}")
        return rows
    finally:
        shutil.rmtree(out, ignore_errors=True)


def report(sides: list[Side], rows: int) -> None:
    base = statistics.median(sides[0].times)
    print(
        f"{'':38s} {'rows':>9s} {'time s':>7s} {'cpu s':>6s} {'rows/s':>10s} {'peak MB':>8s} {'x raw':>6s}  runs"
    )
    for side in sides:
        t, cpu = statistics.median(side.times), statistics.median(side.cpu)
        runs = " ".join(f"{x:.2f}" for x in side.times)
        print(f"{side.name:38s} {rows:9,d} {t:7.2f} {cpu:6.2f} {rows / t:10,.0f} {side.peak / 1e6:8.1f} "
              f"{t / base:6.2f}  {runs}")  # fmt: skip


def load_average() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "data", nargs="?", type=Path, default=REPO.parent / "shared" / "data" / "interaction-full"
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--other", type=Path, help="another sgpred source tree to time alongside")
    args = parser.parse_args()
    data = args.data.resolve()
    files, size = track_files(data)
    if not files:
        raise SystemExit(f"no INTERACTION track files under {data}")
    print(f"{len(files)} files, {size / 1e6:.1f} MB stored, under {data}; median of {args.repeat} runs")
    print(f"load average (1, 5, 15 min) before: {load_average()} on {os.cpu_count()} cores")
    sides = [
        Side("pyarrow read_csv + write_table", lambda out: raw_cmd(data, files, out)),
        Side(f"sgpred convert (-j {args.workers})", lambda out: sgpred_cmd(data, out, args.workers)),
    ]
    if args.other is not None:
        other = args.other.resolve()
        sides.append(
            Side(f"{other.name}: sgpred convert", lambda out: sgpred_cmd(data, out, args.workers), other)
        )
    rows = 0
    for _ in range(args.repeat):  # alternate, so that every side sees the same machine
        for side in sides:
            rows = measure(side, rows)
    print(f"load average after: {load_average()}")
    report(sides, rows)


if __name__ == "__main__":
    main()
