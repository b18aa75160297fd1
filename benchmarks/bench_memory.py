"""Training bigger than memory: Single Step on the memory-mapped flat store, uncapped and in a memory cgroup.

    .venv/bin/sgpred -w /tmp/a-ws convert interaction ../shared/data/interaction-full
    .venv/bin/sgpred -w /tmp/a-ws -j 2 build-graphs
    .venv/bin/python benchmarks/bench_memory.py --workspace /tmp/a-ws        # as root, for the cgroup

Every frame a target (``--every 1``, the largest data). The flat stores of the train and validation
splits are written first (uncapped, timed); then ``sgpred train`` runs as a subprocess:

- ``store``: the default path (mapped store), uncapped;
- ``capped``: the same in a cgroup v1 memory group capped at the store path's anonymous peak (the
  runtime and the small index arrays, which do not shrink under pressure) plus ``--fraction`` of the
  stores' bytes, so that at most that share of the mapped data can be resident; the stores' pages are
  dropped from the page cache first (posix_fadvise), so the capped run reads them from disk;
- ``ram``: the in-RAM path (``SGPRED_FLAT_STORE=off``), uncapped, for its peak;
- ``ram-capped`` (``--ram-capped``): the in-RAM path under the same cap (expected to be killed).

Each capped run has an uncapped one beside it, for every ``--chunks`` value (``--batch-chunk``: 1 is the
default sample order, 16 keeps a batch on neighbouring pages); ``--pairs`` alternates uncapped store and
in-RAM runs for their ratio. First, ``--load-reps`` rounds time loading train + val in child processes:
in RAM, writing a fresh store, reusing it.

``--orders random,block`` repeats the pairs for each ``train --order`` (block: windows of shuffled blocks
of consecutive samples, sgpred.training.sampler).

A store larger than the cap (the issue's "a fraction of the data's size"; interaction-full's 375 MB of
stores are smaller than the ~350 MB runtime plus its index arrays, so there the cap cannot be below
them): ``--synth`` first builds ``--workspace`` from ``sgpred synth interaction`` (SYNTH: 120 recordings
of 2 minutes of dense traffic, 143,570 graphs of ~37 nodes and ~355 edges, 1.74 GB of train + val
stores; ~5 CPU minutes, 2.2 GB of graphs, ~4 GB of disk in all), and ``--cap-share 0.45`` caps at that
share of the stores' bytes::

    python benchmarks/bench_memory.py --synth --workspace /tmp/e-big/ws --epochs 1 --cap-share 0.45 \
        --orders random,block --chunks 1 --cold --skip-ram --ram-capped --load-reps 0 --threads 1

(``--cold``: the stores' pages are dropped before the uncapped runs too, so that every run reads them.)

Per run: peak RSS (VmHWM), peak anonymous and file-backed RSS (RssAnon / RssFile polled every 20 ms),
the cgroup's max_usage_in_bytes, major page faults (the child's rusage) and bytes read from storage
(/proc/PID/io), training graphs/s (metrics.json: forward and backward, per epoch) and the seconds of it
spent building batches (where the page faults happen), wall time and the load average before and after.
Where a memory cgroup cannot be made (not root, no cgroup v1 memory controller), the capped runs are
skipped with a message.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CGROUP_ROOT = Path("/sys/fs/cgroup/memory")


def store_files(workspace: Path, every: int) -> tuple[list[Path], float]:
    """Write (or reuse) the train and val stores in a child process; (their folders, seconds)."""
    code = (
        "import sys, json, time; from pathlib import Path\n"
        "from sgpred.training.config import build_config\n"
        "from sgpred.training.loop import prepare\n"
        "from sgpred.training.flatstore import open_store, store_key, store_root\n"
        f"folder, split, _, _ = prepare(build_config(every={every}, device='cpu'), Path({str(workspace / 'graphs')!r}))\n"
        "root = store_root(folder, force=True); t = time.perf_counter(); out = []\n"
        "for part in ('train', 'val'):\n"
        "    open_store(folder, split[part], root)\n"
        "    out.append(str(root / store_key(folder, split[part])[0]))\n"
        "print(json.dumps({'stores': out, 'seconds': time.perf_counter() - t}))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=REPO)
    data = json.loads(res.stdout.strip().splitlines()[-1])
    return [Path(p) for p in data["stores"]], data["seconds"]


LOAD_CODE = """
import json, os, sys, time
from pathlib import Path
from sgpred.training.config import build_config
from sgpred.training.data import load_flat
from sgpred.training.loop import prepare
folder, split, _, _ = prepare(build_config(every=1, device="cpu"), Path(sys.argv[1]))
t = time.perf_counter()
flats = [load_flat(folder, split[part], store=sys.argv[2] != "ram") for part in ("train", "val")]
seconds = time.perf_counter() - t
status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
print(json.dumps({"seconds": seconds, "RssAnon": int(status["RssAnon"].split()[0]) * 1024}))
"""


def load_times(workspace: Path, reps: int) -> list[dict]:
    """Loading the train and val splits: in RAM, writing a fresh store, reusing it (child processes)."""
    rows = []
    scratch = workspace / "cache" / f"flat-bench-{os.getpid()}"
    try:
        for _ in range(reps):
            shutil.rmtree(scratch, ignore_errors=True)
            for mode in ("ram", "write", "reuse"):
                env = dict(os.environ, SGPRED_FLAT_STORE="off" if mode == "ram" else str(scratch))
                res = subprocess.run(
                    [sys.executable, "-c", LOAD_CODE, str(workspace / "graphs"), mode],
                    check=True, capture_output=True, text=True, cwd=REPO, env=env,
                )  # fmt: skip
                rows.append({"mode": mode, **json.loads(res.stdout.strip().splitlines()[-1])})
                print(f"  load {mode}: {rows[-1]['seconds']:.2f} s", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return rows


def store_bytes(stores: list[Path]) -> int:
    return sum(json.loads((s / "manifest.json").read_text())["counts"]["bytes"] for s in stores)


def drop_pages(stores: list[Path]) -> None:
    """Evict the stores' clean pages from the page cache (only these files; needs no root)."""
    for store in stores:
        for f in store.iterdir():
            fd = os.open(f, os.O_RDONLY)
            try:
                os.fsync(fd)
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            finally:
                os.close(fd)


def make_cgroup(limit: int) -> Path | None:
    """A fresh cgroup v1 memory group with ``limit`` bytes, or None (with a message) where not allowed."""
    group = CGROUP_ROOT / f"sgpred-bench-{os.getpid()}"
    try:
        group.mkdir()
        (group / "memory.limit_in_bytes").write_text(str(limit))
        swap = group / "memory.memsw.limit_in_bytes"
        if swap.exists():
            swap.write_text(str(limit))  # no swapping around the cap either
        return group
    except OSError as exc:
        print(f"capped runs skipped: cannot make a memory cgroup at {group} ({exc.strerror or exc})")
        remove_cgroup(group)
        return None


def remove_cgroup(group: Path | None) -> None:
    if group is not None and group.exists():
        try:
            group.rmdir()
        except OSError as exc:
            print(f"note: could not remove {group} ({exc.strerror or exc})")


def _status(pid: int) -> dict[str, int]:
    out = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmHWM", "RssAnon", "RssFile"):
                out[key] = int(value.split()[0]) * 1024
    except OSError:
        pass
    return out


def _io_read(pid: int) -> int:
    """Bytes the process has read from storage so far (/proc/PID/io read_bytes; 0 where unreadable)."""
    try:
        for line in Path(f"/proc/{pid}/io").read_text().splitlines():
            if line.startswith("read_bytes:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def train_run(
    args, name: str, *, ram: bool, group: Path | None, chunk: int = 1, order: str = "random"
) -> dict:
    """One ``sgpred train`` subprocess: its peaks, graphs/s, major faults, bytes read, wall time and the
    load around it."""
    cmd = [str(REPO / ".venv/bin/sgpred"), "-w", str(args.workspace), "train", "--model", "single"]
    cmd += ["--every", str(args.every), "--epochs", str(args.epochs), "--patience", str(args.epochs)]
    cmd += ["--threads", str(args.threads), "--name", f"bench-memory-{name}", "--force", "--device", "cpu"]
    cmd += ["--batch-chunk", str(chunk)]
    if order != "random":  # (the option is newer than the runs of the default order)
        cmd += ["--order", order]
    env = dict(os.environ, SGPRED_NO_PROGRESS="1")
    env["SGPRED_FLAT_STORE"] = "off" if ram else ""
    if group is not None:
        (group / "memory.max_usage_in_bytes").write_text("0")

    def enter() -> None:  # in the child, before exec: the whole training runs in the group
        if group is not None:
            (group / "cgroup.procs").write_text(str(os.getpid()))

    load0 = os.getloadavg()
    faults0 = resource.getrusage(resource.RUSAGE_CHILDREN).ru_majflt
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, preexec_fn=enter, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    peaks = {"VmHWM": 0, "RssAnon": 0, "RssFile": 0}
    read = 0
    out: list[bytes] = []
    reader = threading.Thread(target=lambda: out.append(proc.stdout.read()), daemon=True)
    reader.start()
    while proc.poll() is None:
        for key, value in _status(proc.pid).items():
            peaks[key] = max(peaks[key], value)
        read = max(read, _io_read(proc.pid))
        time.sleep(0.02)
    reader.join()
    wall = time.perf_counter() - t0
    row: dict = {
        "run": name,
        "chunk": chunk,
        "order": order,
        "rc": proc.returncode,
        "wall_s": wall,
        "load": (load0, os.getloadavg()),
        "majflt": resource.getrusage(resource.RUSAGE_CHILDREN).ru_majflt - faults0,  # the child's (waited)
        "read_bytes": read,
        **peaks,
    }
    if group is not None:
        row["cgroup_max"] = int((group / "memory.max_usage_in_bytes").read_text())
        row["cgroup_failcnt"] = int((group / "memory.failcnt").read_text())
    metrics = args.workspace / "runs" / f"bench-memory-{name}" / "metrics.json"
    if proc.returncode == 0 and metrics.exists():
        epochs = json.loads(metrics.read_text())["epochs"]
        row["graphs_per_s"] = [e["graphs_per_s"] for e in epochs]
        row["batch_s"] = [e["load_s"] for e in epochs]  # of each epoch: building batches (the page faults)
        row["val_l1"] = epochs[-1]["val_l1"]
    else:
        row["tail"] = b"".join(out).decode(errors="replace")[-400:]
    print(
        f"  {name} ({order}, chunk {chunk}): rc {proc.returncode}, {wall:.0f} s, peak anon "
        f"{_mb(peaks['RssAnon'])}, {row['majflt']:,} major faults, load {load0[0]:.2f}",
        flush=True,
    )
    return row


def _mb(n: float) -> str:
    return f"{n / 2**20:,.0f} MB"


def report(rows: list[dict], total: int, cap: int | None) -> None:
    print(
        f"\nstores (train + val): {_mb(total)}"
        + (f"; cap {_mb(cap)} = {cap / total:.2f} x the stores" if cap else "")
    )
    head = (
        f"{'run':<11} {'order':<6} {'chunk':>5} {'rc':>4} {'VmHWM':>9} {'RssAnon':>9} {'RssFile':>9} "
        f"{'cgroup':>9} {'major flt':>10} {'read':>9} {'graphs/s (epochs)':<22} {'batching':>9} {'wall':>7}"
        "  load before / after"
    )
    print(head)
    for r in rows:
        rates = " ".join(f"{g:,.0f}" for g in r.get("graphs_per_s", [])) or "-"
        cg = _mb(r["cgroup_max"]) if "cgroup_max" in r else "-"
        load = " / ".join(f"{a[0]:.2f}" for a in r["load"])
        batching = f"{sum(r['batch_s']):.1f}s" if "batch_s" in r else "-"
        print(
            f"{r['run']:<11} {r.get('order', 'random'):<6} {r['chunk']:>5} {r['rc']:>4} {_mb(r['VmHWM']):>9} "
            f"{_mb(r['RssAnon']):>9} {_mb(r['RssFile']):>9} {cg:>9} {r.get('majflt', 0):>10,} "
            f"{_mb(r.get('read_bytes', 0)):>9} {rates:<22} {batching:>9} {r['wall_s']:>6.1f}s  {load}"
        )
        if "tail" in r:
            print("    " + r["tail"].strip().replace("\n", "\n    "))

    def mean(r: dict) -> float:
        return sum(r["graphs_per_s"]) / len(r["graphs_per_s"])

    ok = [r for r in rows if "graphs_per_s" in r]
    for a, b in zip(ok, ok[1:], strict=False):
        same = a["chunk"] == b["chunk"] and a.get("order") == b.get("order")
        if (a["run"], b["run"]) == ("store", "capped") and same:
            print(
                f"order {a.get('order', 'random')}, --batch-chunk {a['chunk']}: capped / uncapped graphs/s "
                f"(mean over epochs, adjacent runs): {mean(b) / mean(a):.2f}"
            )
    base = {(r["run"], r["chunk"]): r for r in ok if r.get("order", "random") == "random"}
    for r in ok:
        if r.get("order", "random") != "random" and (r["run"], r["chunk"]) in base:
            ref = base[(r["run"], r["chunk"])]
            print(
                f"{r['run']}, --batch-chunk {r['chunk']}: order {r['order']} / random graphs/s: {mean(r) / mean(ref):.2f}"
            )
    for a, b in zip(ok, ok[1:], strict=False):
        if (a["run"], b["run"]) == ("store", "ram") and a["chunk"] == 1:
            print(f"store / in-RAM graphs/s (mean over epochs, adjacent runs): {mean(a) / mean(b):.2f}")


def report_loads(loads: list[dict]) -> None:
    if not loads:
        return
    print("\nloading train + val (child processes; seconds of load_flat, anonymous memory after):")
    for mode in ("ram", "write", "reuse"):
        these = [r for r in loads if r["mode"] == mode]
        times = ", ".join(f"{r['seconds']:.2f}" for r in these)
        print(f"  {mode:<6} {times} s   RssAnon {_mb(max(r['RssAnon'] for r in these))}")


SYNTH = {"recordings": 120, "duration": 120, "vehicles": 300}  # --synth: ~1.8 GB of train + val stores


def make_synth(workspace: Path) -> None:
    """A workspace whose stores are several times the runtime: ``sgpred synth interaction`` (dense IDM
    traffic, ~37 vehicles a frame, ~15 KB a graph in the store), convert, build-graphs. Reused when there."""
    if (workspace / "graphs" / "manifest.json").exists():
        return
    sg = [str(REPO / ".venv/bin/sgpred"), "-w", str(workspace)]
    data = workspace / "synth-data"
    t = time.perf_counter()
    synth = [f"--{k}={v}" for k, v in SYNTH.items()]
    subprocess.run([*sg, "synth", "interaction", str(data), *synth, "--pedestrians=0"], check=True)
    subprocess.run([*sg, "convert", "interaction", str(data)], check=True)
    subprocess.run([*sg, "build-graphs"], check=True)
    shutil.rmtree(data)  # the tracks hold it now
    print(f"synthetic workspace {workspace} built in {time.perf_counter() - t:.0f} s", flush=True)


def capped_runs(args, rows: list[dict], stores: list[Path], group: Path | None) -> None:
    """Per order and chunk: an uncapped run (unless the previous row is one), then the capped one."""
    orders = args.orders.split(",")
    for order in orders if group is not None else []:
        for chunk in [int(c) for c in args.chunks.split(",")]:
            for _ in range(args.repeat):
                last = rows[-1]
                if (last["run"], last["chunk"], last["order"]) != ("store", chunk, order):
                    if args.cold:
                        drop_pages(stores)
                    rows.append(train_run(args, "store", ram=False, group=None, chunk=chunk, order=order))
                drop_pages(stores)
                rows.append(train_run(args, "capped", ram=False, group=group, chunk=chunk, order=order))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path, default=Path("/tmp/a-ws"))
    ap.add_argument(
        "--synth", action="store_true", help="build --workspace from synthetic data first (SYNTH)"
    )
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fraction", type=float, default=0.4, help="share of the stores' bytes the cap leaves")
    ap.add_argument(
        "--cap-share", type=float, help="cap at this share of the stores' bytes instead (e.g. 0.45)"
    )
    ap.add_argument("--repeat", type=int, default=1, help="uncapped / capped pairs per chunk, alternating")
    ap.add_argument(
        "--chunks",
        default="1,16",
        help="--batch-chunk values: 1 is the default order, 16 keeps batches local",
    )
    ap.add_argument("--orders", default="random", help="train's --order values, e.g. random,block")
    ap.add_argument("--cold", action="store_true", help="drop the stores' pages before uncapped runs too")
    ap.add_argument("--pairs", type=int, default=2, help="uncapped store / in-RAM pairs, alternating")
    ap.add_argument("--load-reps", type=int, default=2, help="rounds of load timings (0: none)")
    ap.add_argument("--ram-capped", action="store_true", help="also run the in-RAM path under the cap")
    ap.add_argument("--skip-ram", action="store_true", help="leave out the uncapped in-RAM run")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args()
    if args.synth:
        make_synth(args.workspace)
    if not (args.workspace / "graphs" / "manifest.json").exists():
        sys.exit(f"no graphs at {args.workspace / 'graphs'}; run convert and build-graphs first (see --help)")
    stores, seconds = store_files(args.workspace, args.every)
    total = store_bytes(stores)
    print(
        f"flat stores ready in {seconds:.1f} s: {', '.join(s.name for s in stores)} ({_mb(total)})",
        flush=True,
    )
    loads = load_times(args.workspace, args.load_reps) if args.load_reps else []
    first = dict(chunk=int(args.chunks.split(",")[0]), order=args.orders.split(",")[0])
    if args.cold:
        drop_pages(stores)
    rows = [train_run(args, "store", ram=False, group=None, **first)]
    cap = int(args.cap_share * total if args.cap_share else rows[0]["RssAnon"] + args.fraction * total)
    group = make_cgroup(cap)
    try:
        capped_runs(args, rows, stores, group)
        for _ in range(0 if args.skip_ram else args.pairs):  # both paths side by side, for their ratio
            if rows[-1]["run"] != "store" or rows[-1]["chunk"] != 1 or rows[-1]["order"] != "random":
                rows.append(train_run(args, "store", ram=False, group=None))
            rows.append(train_run(args, "ram", ram=True, group=None))
        if group is not None and args.ram_capped:
            rows.append(train_run(args, "ram-capped", ram=True, group=group))
    finally:
        remove_cgroup(group)
    report(rows, total, cap if group is not None else None)
    report_loads(loads)
    if args.json:
        args.json.write_text(
            json.dumps(
                {"stores_bytes": total, "cap": cap, "rows": rows, "loads": loads}, indent=2, default=str
            )
        )


if __name__ == "__main__":
    main()
