"""A split's flat tensors on disk, memory-mapped: training and evaluation without every graph in RAM.

``load_flat`` (sgpred.training.data) concatenates the shards of a split into one ``FlatGraphs``. With the
store (the default), that concatenation is written once to a folder of ``.npy`` files, one per tensor,
streamed shard by shard (only one shard and the per-graph offsets are ever in memory), and every later
load maps the files instead of reading the shards: a batch's ``index_select`` touches only the pages of
its own graphs, and the kernel may drop those pages again under memory pressure (they are file-backed,
not anonymous memory). The tensors are exactly ``FlatGraphs.concat``'s (dtypes, shapes, edge order), so
training and predictions are bit-identical to the in-RAM path (tested).

A store is a folder ``<cache>/<graphs folder name>-<digest>/``::

    manifest.json   format, key, the graphs folder (path, fingerprint), counts, per file: size, content hash
    lists.json      scenes, datasets, track_names (the FlatGraphs lists)
    <tensor>.npy    x, edge_index, edge_attr, y, y_mask, track, agent_type, is_ego, target_role (mapped;
                    y_targets, y_targets_mask too where the graphs have label columns, with their
                    names as ``targets`` in lists.json: build-graphs --horizons / --lateral);
                    frame, graph_scene, node_ptr, edge_ptr (read into RAM: 32 bytes per graph)

``<cache>`` is ``cache/flat`` beside the graphs folder (WORKSPACE/cache/flat for WORKSPACE/graphs), not
inside it: the graphs folder stays exactly what build-graphs wrote (its recorded outputs, byte
comparisons, a read-only graphs folder), and the cache can be deleted at any time. The environment
variable ``SGPRED_FLAT_STORE`` chooses another cache folder, or with ``off`` the in-RAM path.

The folder's name digests what the store holds: the store format, the sgpred version, the graphs'
stage fingerprint and the scene list. Its key (in the manifest) adds the graphs folder's path, its
manifest.json and index.parquet and each shard read (size, modification time); a store whose key
differs is rewritten, and stores of another build of the same graphs folder are removed. Writing is
atomic (a temporary folder renamed into place) and under the workspace's output lock, so two
trainings of one split write it once and then share its pages. A store whose files are missing or
changed (size, head and tail hash, as the stage manifests check) is rebuilt, saying so in one line.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import mmap
import os
import resource
import shutil
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch

from sgpred import __version__
from sgpred.errors import DataError, DiskFullError
from sgpred.io import atomic_path, read_json, write_json
from sgpred.scene.reader import GraphsFolder, parse_part
from sgpred.scene.tensors import GraphShard
from sgpred.training.flat_graphs import FlatGraphs, edges_by_hearer
from sgpred.workspace import content_hash, output_lock

log = logging.getLogger("sgpred")

STORE_FORMAT = 1
ENV_STORE = "SGPRED_FLAT_STORE"
OFF_VALUES = ("off", "0", "no", "false", "ram")
# Per node / per edge, mapped: name -> the dtype FlatGraphs.concat gives it
MAPPED: dict[str, np.dtype] = {
    "x": np.dtype(np.float32),
    "edge_index": np.dtype(np.int64),
    "edge_attr": np.dtype(np.float32),
    "y": np.dtype(np.float32),
    "y_mask": np.dtype(np.bool_),
    "track": np.dtype(np.int64),
    "agent_type": np.dtype(np.int64),
    "is_ego": np.dtype(np.bool_),
    "target_role": np.dtype(np.int8),
}
# Mapped too where the graphs have label columns (build-graphs --horizons / --lateral); a store of
# graphs without them has none of these files, and its lists.json no ``targets`` (unchanged)
OPTIONAL_MAPPED: dict[str, np.dtype] = {
    "y_targets": np.dtype(np.float32),
    "y_targets_mask": np.dtype(np.bool_),
}
PER_GRAPH = ("frame", "graph_scene", "node_ptr", "edge_ptr")  # small: read into RAM
STALE = "written for an older state of the graphs"
HEADER_BYTES = 128  # a fixed .npy header (version 1.0), written once the row count is known
_writing = threading.Lock()  # the output lock is per process (reentrant): threads take turns here


def store_root(folder: GraphsFolder, *, force: bool = False) -> Path | None:
    """The cache folder of the stores of ``folder``, or None for the in-RAM path (``SGPRED_FLAT_STORE=off``,
    unless ``force``)."""
    value = os.environ.get(ENV_STORE, "").strip()
    if value.lower() in OFF_VALUES:
        return Path(folder.root).parent / "cache" / "flat" if force else None
    return Path(value).expanduser() if value else Path(folder.root).parent / "cache" / "flat"


def _stat(path: Path) -> str:
    try:
        st = path.stat()
    except OSError:
        return "missing"  # the writer's read says what is wrong
    return f"{st.st_size}:{st.st_mtime_ns}"


def store_key(folder: GraphsFolder, scenes: list[str]) -> tuple[str, str]:
    """(the store's folder name, the key of its inputs): see the module docstring.

    The name depends only on what the store holds (the graphs' stage fingerprint, the scene list), so
    that the same pipeline run twice (another workspace, a forced rebuild) writes the same names; the
    key adds the graphs folder's path and its files' sizes and modification times, and a store whose
    key differs is rewritten in place."""
    root = Path(folder.root)
    what = {
        "format": STORE_FORMAT,
        "version": __version__,
        "graphs": folder.fingerprint,
        "scenes": list(scenes),
    }
    name = f"{root.name}-{hashlib.sha256(json.dumps(what).encode()).hexdigest()[:20]}"
    shards = sorted({parse_part(entry, folder.shard_names)[0] for entry in scenes})
    body = {
        "name": name,
        "graphs": str(root.resolve()),
        "files": [_stat(root / file) for file in ("manifest.json", "index.parquet")],
        "shards": {scene: _stat(folder.shard_path(scene)) for scene in shards},
    }
    return name, hashlib.sha256(json.dumps(body).encode()).hexdigest()[:20]


def open_store(folder: GraphsFolder, scenes: list[str], root: Path) -> FlatGraphs:
    """The FlatGraphs of ``scenes`` mapped from their store under ``root``, written first when absent,
    stale or damaged. Falls back to the in-RAM path (with a warning) where ``root`` cannot be written."""
    if not scenes:
        raise DataError("no graphs to load")
    name, key = store_key(folder, scenes)
    path = root / name
    flat, problem = _open(path, key)
    if flat is not None:
        return flat
    if not _writable(root):
        _warn_unwritable(root)
        return FlatGraphs.concat([folder.part(scene) for scene in scenes])
    with _writing, output_lock(path):
        flat, problem = _open(path, key)  # another process may have written it meanwhile
        if flat is not None:
            return flat
        if problem == STALE:
            log.info(f"flat store {path}: {problem}; rewriting it")
        elif problem:
            log.warning(f"flat store {path}: {problem}; rebuilding")
        try:
            _write(folder, scenes, path, key)
        except PermissionError:  # as an unwritable cache above: the store is an optimisation
            _warn_unwritable(root)
            return FlatGraphs.concat([folder.part(scene) for scene in scenes])
        except DiskFullError as exc:  # the store is a cache: it may go elsewhere, or be left out
            raise DiskFullError(
                f"{exc.message}; or set {ENV_STORE} to another folder, or {ENV_STORE}=off to load the "
                "graphs into memory",
                path=exc.path,
            ) from exc
        except OSError as exc:
            raise DataError(
                f"cannot write the flat store ({exc.strerror or exc}); free space, set {ENV_STORE} "
                f"to another folder, or {ENV_STORE}=off to load the graphs into memory",
                path=path,
            ) from exc
    _prune(root, folder)
    flat, problem = _open(path, key)
    if flat is None:
        raise DataError(f"the flat store just written cannot be read ({problem})", path=path)
    return flat


_warned_unwritable: set[Path] = set()


def _warn_unwritable(root: Path) -> None:
    """Say once per folder and process (train and val splits would each say it) that the store is off."""
    if root not in _warned_unwritable:
        _warned_unwritable.add(root)
        log.warning(f"cannot write the flat store in {root}; loading the graphs into memory")


def _writable(root: Path) -> bool:
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(root, os.W_OK | os.X_OK)


# --- reading ----------------------------------------------------------------------------------------------


def _open(path: Path, key: str) -> tuple[FlatGraphs | None, str | None]:
    """(the mapped FlatGraphs, None), or (None, why it cannot be used; None when there is no store)."""
    if not (path / "manifest.json").is_file():
        return None, None
    try:
        manifest = read_json(path / "manifest.json")
        if manifest.get("format") != STORE_FORMAT or manifest.get("key") != key:
            return None, STALE
        for name, rec in manifest["files"].items():
            file = path / name
            size = file.stat().st_size
            if size != rec["size"] or content_hash(file, size) != rec["hash"]:
                return None, f"{name} changed since it was written"
        lists = read_json(path / "lists.json")
        names = [*MAPPED, *(n for n in OPTIONAL_MAPPED if f"{n}.npy" in manifest["files"])]
        advice = _advice(sum(manifest["files"][f"{name}.npy"]["size"] for name in names))
        mapped = {name: _map_file(path / f"{name}.npy", advice) for name in names}
        tensors = {name: _map(path / f"{name}.npy", mapped=False) for name in PER_GRAPH}
        flat = FlatGraphs(
            scenes=list(lists["scenes"]),
            datasets=list(lists["datasets"]),
            track_names=list(lists["track_names"]),
            **({"targets": list(lists["targets"])} if "targets" in lists else {}),
            **{name: tensor for name, (tensor, _, _) in mapped.items()},
            **tensors,
            prefetch=PagePrefetch(mapped, advice),
        )
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    problem = _inconsistent(flat)
    return (None, problem) if problem else (flat, None)


def _map(file: Path, *, mapped: bool, advice: int | None = None) -> torch.Tensor:
    """A .npy file as a tensor: mapped (see _map_pages), or read into memory."""
    if not mapped:
        return torch.from_numpy(np.load(file, allow_pickle=False))
    return _map_file(file, advice)[0]


def _map_file(file: Path, advice: int | None) -> tuple[torch.Tensor, mmap.mmap | None, int]:
    """(the tensor of a .npy file, mapped; its mapping, None when empty; the data's offset in it)."""
    with open(file, "rb") as f:
        if np.lib.format.read_magic(f) != (1, 0):
            raise ValueError("not a version 1.0 .npy file")
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        if fortran or dtype.hasobject:
            raise ValueError("not a C-ordered array of plain values")
        count = int(np.prod(shape, dtype=np.int64))
        if count == 0:
            return torch.from_numpy(np.zeros(shape, dtype=dtype)), None, 0
        pages, offset = _map_pages(f.fileno(), advice), f.tell()
        array = np.frombuffer(pages, dtype=dtype, count=count, offset=offset).reshape(shape)
        return torch.from_numpy(array), pages, offset


class PagePrefetch:
    """``FlatGraphs.prefetch``: madvise(MADV_WILLNEED) over the pages a batch's graphs occupy in each
    mapped file, so that the kernel reads them all at once instead of one page fault at a time.

    Under memory pressure that doubled batching speed (14,000 against 7,000 samples/s, a cap leaving 37%
    of the store resident); with the pages in memory it costs about 2 ms a batch of 128 for nothing. So
    it runs only while batches fault pages in from disk: after a batch interval with more than
    FAULTS major page faults it stays on for PERIOD batches, then one interval without it tells again."""

    FAULTS = 16
    PERIOD = 100

    def __init__(
        self, mapped: dict[str, tuple[torch.Tensor, mmap.mmap | None, int]], advice: int | None = None
    ):
        self.regions: list[tuple[mmap.mmap, int, int, bool]] = []  # pages, offset, bytes per row, per edge
        for name, (tensor, pages, offset) in mapped.items():
            if pages is None:
                continue
            if name == "edge_index":  # (2, M): two rows of 8 bytes per edge
                m = tensor.shape[1]
                self.regions += [(pages, offset, 8, True), (pages, offset + 8 * m, 8, True)]
            else:
                row = tensor.element_size() * (tensor.numel() // max(tensor.shape[0], 1))
                self.regions.append((pages, offset, row, name == "edge_attr"))
        self.faults = _major_faults()
        self.left = 0  # batches to prefetch before looking at the faults again
        self.calls = 0  # batches prefetched (for tests and benchmarks)
        self.advice = advice  # the mappings' madvise (_advice), restored after sequential_reads

    def __call__(self, node_start, node_end, edge_start, edge_end) -> None:
        faults = _major_faults()
        recent, self.faults = faults - self.faults, faults
        if self.left > 0:
            self.left -= 1
        elif recent > self.FAULTS:
            self.left = self.PERIOD
        else:
            return
        self.calls += 1
        nodes = (node_start.numpy(), node_end.numpy())
        edges = (edge_start.numpy(), edge_end.numpy())
        for pages, offset, row, per_edge in self.regions:
            start, end = edges if per_edge else nodes
            _willneed(pages, offset + start * row, offset + end * row)


@contextlib.contextmanager
def sequential_reads(flat: FlatGraphs) -> Iterator[None]:
    """Read-ahead for a pass over whole mapped tensors (the normalisation's fit over x and edge_attr):
    MADV_SEQUENTIAL on the store's mappings, then their own advice again. A store advised MADV_RANDOM
    (larger than the memory it may use) otherwise faults such a pass in page by page: under a cap of
    45% of a 1.7 GB store, the fit's three passes took 3 minutes before the first epoch (1.4 million
    major faults). The values read are the same; only how the kernel reads them changes."""
    prefetch = flat.prefetch
    sequential = getattr(mmap, "MADV_SEQUENTIAL", None)
    if not isinstance(prefetch, PagePrefetch) or prefetch.advice is None or sequential is None:
        yield
        return
    pages = list({id(region[0]): region[0] for region in prefetch.regions}.values())
    for p in pages:
        p.madvise(sequential)
    try:
        yield
    finally:
        for p in pages:
            p.madvise(prefetch.advice)


def _major_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_majflt


def _willneed(pages: mmap.mmap, start: np.ndarray, end: np.ndarray) -> None:
    """madvise(MADV_WILLNEED) over the byte ranges [start, end) of ``pages``, merged into page runs."""
    keep = end > start
    if not keep.any():
        return
    first, last = start[keep] // mmap.PAGESIZE, (end[keep] - 1) // mmap.PAGESIZE
    order = np.argsort(first, kind="stable")
    first, reach = first[order], np.maximum.accumulate(last[order])
    new: np.ndarray = np.ones(len(first), dtype=bool)
    new[1:] = first[1:] > reach[:-1] + 1
    heads = np.flatnonzero(new)
    tails: np.ndarray = np.append(heads[1:] - 1, len(first) - 1)
    size = len(pages)
    for a, b in zip(first[heads].tolist(), reach[tails].tolist(), strict=True):
        at = a * mmap.PAGESIZE
        pages.madvise(mmap.MADV_WILLNEED, at, min((b - a + 1) * mmap.PAGESIZE, size - at))


def _map_pages(fileno: int, advice: int | None) -> mmap.mmap:
    """The file mapped copy-on-write: its pages are read on first touch (a write, which nothing here
    does, would copy its page instead of changing the file); ``advice`` for madvise (see _advice)."""
    pages = mmap.mmap(fileno, 0, access=mmap.ACCESS_COPY)
    if advice is not None:
        pages.madvise(advice)
    return pages


def _advice(mapped_bytes: int) -> int | None:
    """MADV_RANDOM where the store does not fit in half the memory this process has room for, else
    None (the kernel's read-ahead).

    A batch touches a few pages of each of its random graphs. When the store fits, read-ahead (on this
    disk 4 MiB around each miss) fills the page cache in big sequential reads: the first epoch on a cold
    cache batches about 4x faster than page by page. When it does not fit, those megabytes evict the
    pages other graphs need: measured under a memory cap of 37% of the store, batching ran 20x slower
    with read-ahead than without."""
    random = getattr(mmap, "MADV_RANDOM", None)
    return random if mapped_bytes > memory_room() // 2 else None


def memory_room() -> int:
    """Bytes this process may still fill: the system's MemAvailable, or less under a cgroup memory
    limit (v1 or v2) less this process's anonymous memory."""
    room = _meminfo("MemAvailable", 1 << 62)
    limit = _cgroup_limit()
    if limit is not None:
        room = min(room, limit - _status_kib("RssAnon") * 1024)
    return max(room, 0)


def _meminfo(key: str, default: int) -> int:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return default


def _status_kib(key: str) -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def _cgroup_limit() -> int | None:
    """This process's cgroup memory limit in bytes (v1 memory.limit_in_bytes, v2 memory.max), or None."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        _, controllers, group = line.split(":", 2)
        if controllers == "memory":
            file = Path("/sys/fs/cgroup/memory") / group.lstrip("/") / "memory.limit_in_bytes"
        elif controllers == "":
            file = Path("/sys/fs/cgroup") / group.lstrip("/") / "memory.max"
        else:
            continue
        try:
            value = file.read_text().strip()
        except OSError:
            continue
        if value.isdigit() and int(value) < 1 << 60:
            return int(value)
    return None


def _inconsistent(flat: FlatGraphs) -> str | None:
    """Why the tensors do not fit together (cheap shape checks), or None."""
    g, n, m = flat.num_graphs, int(flat.node_ptr[-1]), int(flat.edge_ptr[-1])
    if len(flat.node_ptr) != g + 1 or len(flat.edge_ptr) != g + 1 or len(flat.graph_scene) != g:
        return "per-graph tensors of different lengths"
    per_node = ("x", "y", "y_mask", "track", "agent_type", "is_ego", "target_role")
    if any(getattr(flat, name).shape[0] != n for name in per_node):
        return f"node tensors without node_ptr[-1] = {n} rows"
    if (flat.y_targets is None) != (flat.targets is None):
        return "label columns without their names (or names without columns)"
    if flat.y_targets is not None and flat.y_targets_mask is not None:
        shape = (n, len(flat.targets or []))
        if flat.y_targets.shape != shape or flat.y_targets_mask.shape != shape:
            return f"label columns that are not {shape}"
    if flat.edge_index.shape != (2, m) or flat.edge_attr.shape[0] != m:
        return f"edge tensors without edge_ptr[-1] = {m} columns"
    return None


# --- writing ----------------------------------------------------------------------------------------------


def _npy_header(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    """A version 1.0 .npy header of exactly HEADER_BYTES bytes (the dict padded with spaces)."""
    body = repr({"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape})
    size = HEADER_BYTES - 10
    text = body.encode("latin1")
    if len(text) + 1 > size:
        raise DataError(f"tensor shape {shape} does not fit the store's header")
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", size) + text + b" " * (size - len(text) - 1) + b"\n"


class _TensorFile:
    """A .npy file written by appending rows; the header is written when the file is closed.

    ``parts`` > 1 (edge_index, shape (2, M)): each of the leading rows grows separately (the first in
    the file, the others in side files appended on close), so the result is C-ordered as concat's."""

    def __init__(self, path: Path, dtype: np.dtype, parts: int = 1):
        self.path, self.dtype, self.parts = path, dtype, parts
        self.files: list[IO[bytes]] = [open(path, "wb")]
        self.files += [open(path.with_suffix(f".part{k}"), "wb") for k in range(1, parts)]
        self.files[0].write(b"\0" * HEADER_BYTES)
        self.rows = 0
        self.tail: tuple[int, ...] | None = None

    def append(self, values: torch.Tensor) -> None:
        array = np.ascontiguousarray(values.numpy(), dtype=self.dtype)
        rows = array if self.parts == 1 else array.T  # (M, 2) view only to read its shape
        tail = tuple(rows.shape[1:]) if self.parts == 1 else ()
        if self.tail is not None and tail != self.tail:
            raise DataError(f"shards of different {self.path.stem} widths ({self.tail} and {tail})")
        self.tail = tail
        if self.parts == 1:
            self.files[0].write(array.data)
        else:
            for k in range(self.parts):
                self.files[k].write(np.ascontiguousarray(array[k]).data)
        self.rows += rows.shape[0]

    def close(self) -> None:
        for k in range(1, self.parts):
            side = self.files[k]
            side.close()
            with open(side.name, "rb") as src:
                shutil.copyfileobj(src, self.files[0], 1 << 20)
            os.unlink(side.name)
        shape = (self.parts, self.rows) if self.parts > 1 else (self.rows, *(self.tail or ()))
        self.files[0].seek(0)
        self.files[0].write(_npy_header(self.dtype, shape))
        self.files[0].close()

    def abort(self) -> None:
        for f in self.files:
            with contextlib.suppress(OSError):
                f.close()


def _shard_rows(shard: GraphShard, track_offset: int) -> dict[str, torch.Tensor]:
    """One shard's node and edge tensors as FlatGraphs.concat converts them (edges sorted by hearer)."""
    edge_index, edge_attr = shard.edge_index.long(), shard.edge_attr.float()
    order = edges_by_hearer(shard.edge_ptr - shard.edge_ptr[0], edge_index)
    if order is not None:
        edge_index, edge_attr = edge_index[:, order], edge_attr[order]
    optional = {}
    if shard.y_targets is not None and shard.y_targets_mask is not None:
        optional = {"y_targets": shard.y_targets.float(), "y_targets_mask": shard.y_targets_mask.bool()}
    return {
        **optional,
        "x": shard.x.float(),
        "edge_index": edge_index,
        "edge_attr": edge_attr,
        "y": shard.y.float(),
        "y_mask": shard.y_mask.bool(),
        "track": (shard.track + track_offset).long(),
        "agent_type": shard.agent_type.long(),
        "is_ego": shard.is_ego.bool(),
        "target_role": shard.roles().to(torch.int8),
    }


def _write(folder: GraphsFolder, scenes: list[str], path: Path, key: str) -> None:
    """Stream the shards of ``scenes`` into a new store at ``path`` (atomically)."""
    with atomic_path(path) as tmp:
        tmp.mkdir(parents=True)
        kinds = {**MAPPED, **(OPTIONAL_MAPPED if folder.target_names else {})}
        files = {
            name: _TensorFile(tmp / f"{name}.npy", dtype, 2 if name == "edge_index" else 1)
            for name, dtype in kinds.items()
        }
        try:
            per_graph, lists = _stream(folder, scenes, files)
        finally:
            for f in files.values():
                f.abort()
        for name, values in per_graph.items():
            np.save(tmp / f"{name}.npy", values.numpy(), allow_pickle=False)
        write_json(tmp / "lists.json", lists)
        records: dict[str, dict[str, Any]] = {}
        sizes = 0
        for p in sorted(tmp.iterdir()):
            size = p.stat().st_size
            records[p.name] = {"size": size, "hash": content_hash(p, size)}
            sizes += size
        manifest = {
            "format": STORE_FORMAT,
            "key": key,
            "sgpred_version": __version__,
            "graphs": {"path": str(Path(folder.root).resolve()), "fingerprint": folder.fingerprint},
            "counts": {
                "scenes": len(scenes),
                "graphs": int(len(per_graph["frame"])),
                "nodes": int(per_graph["node_ptr"][-1]),
                "edges": int(per_graph["edge_ptr"][-1]),
                "bytes": sizes,
            },
            "files": records,
        }
        write_json(tmp / "manifest.json", manifest)


def _stream(
    folder: GraphsFolder, scenes: list[str], files: dict[str, _TensorFile]
) -> tuple[dict[str, torch.Tensor], dict[str, list]]:
    """Append each scene's rows to ``files``; return the per-graph tensors and the lists, as concat builds them."""
    n_off, e_off, t_off = 0, 0, 0
    node_ptr, edge_ptr = [torch.zeros(1, dtype=torch.int64)], [torch.zeros(1, dtype=torch.int64)]
    frames, graph_scene = [], []
    lists: dict[str, list] = {"scenes": [], "datasets": [], "track_names": []}
    if "y_targets" in files:
        lists["targets"] = folder.target_names
    for k, scene in enumerate(scenes):
        s = folder.part(scene)
        rows = _shard_rows(s, t_off)
        names = folder.target_names if "y_targets" in files else []
        if ("y_targets" in rows) != ("y_targets" in files) or (s.targets or []) != names:
            raise DataError(f"shard of {s.scene} has other label columns than its graphs' manifest says")
        for name, values in rows.items():
            files[name].append(values)
        node_ptr.append(s.node_ptr[1:] + n_off)
        edge_ptr.append(s.edge_ptr[1:] + e_off)
        frames.append(s.frame)
        graph_scene.append(torch.full((s.num_graphs,), k, dtype=torch.int64))
        lists["scenes"].append(s.scene)
        lists["datasets"].append(s.dataset)
        lists["track_names"].extend(s.track_ids)
        n_off += int(s.node_ptr[-1])
        e_off += int(s.edge_ptr[-1])
        t_off += len(s.track_ids)
    for f in files.values():
        f.close()
    per_graph = {
        "frame": torch.cat(frames),
        "graph_scene": torch.cat(graph_scene),
        "node_ptr": torch.cat(node_ptr),
        "edge_ptr": torch.cat(edge_ptr),
    }
    return per_graph, lists


def _prune(root: Path, folder: GraphsFolder) -> None:
    """Remove the stores of the same graphs folder written for another build of it (never read again)."""
    graphs = str(Path(folder.root).resolve())
    prefix = f"{Path(folder.root).name}-"
    for entry in root.iterdir():
        if not entry.name.startswith(prefix) or not entry.is_dir():
            continue
        try:
            info: Any = read_json(entry / "manifest.json")["graphs"]
            stale = info["path"] == graphs and info["fingerprint"] != folder.fingerprint
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if stale:
            shutil.rmtree(entry, ignore_errors=True)
            log.info(f"removed the flat store {entry} of another build of {graphs}")
