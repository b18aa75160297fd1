"""The workspace: where stages find each other's outputs, and the manifests that let a stage skip itself.

Every stage output folder holds ``manifest.json``: stage name, sgpred version, parameters, the fingerprints
of its inputs, counts, timing, and its own fingerprint (which the next stage records as its input). A
stage whose inputs and parameters are unchanged skips itself; ``--force`` reruns it. Outputs are built in
a temporary folder and renamed into place, so an interrupted stage leaves nothing half-written.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sgpred import __version__
from sgpred.errors import DataError
from sgpred.io import atomic_path, read_json, write_json

DEFAULT_WORKSPACE = "sgpred-work"
ENV_WORKSPACE = "SGPRED_WORKSPACE"
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class Workspace:
    """Named locations inside a workspace folder; each stage's default input is the previous output."""

    root: Path

    @classmethod
    def resolve(cls, path: str | Path | None = None) -> Workspace:
        return cls(Path(path or os.environ.get(ENV_WORKSPACE) or DEFAULT_WORKSPACE).expanduser())

    @classmethod
    def of(cls, workspace: str | Path | Workspace | None) -> Workspace:
        """A ``Workspace`` from a path, an existing ``Workspace``, or None (the default location)."""
        return workspace if isinstance(workspace, Workspace) else cls.resolve(workspace)

    @property
    def synth(self) -> Path:
        return self.root / "synth"

    @property
    def tracks(self) -> Path:
        return self.root / "tracks"

    @property
    def tracks_dedup(self) -> Path:
        return self.root / "tracks-dedup"

    @property
    def lanes_cache(self) -> Path:
        return self.root / "cache" / "lanes"

    @property
    def graphs(self) -> Path:
        return self.root / "graphs"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def reports(self) -> Path:
        return self.root / "reports"

    @property
    def renders(self) -> Path:
        return self.root / "renders"

    def latest_tracks(self) -> Path:
        """Deduplicated tracks when present, else the converted ones (build-graphs' default input)."""
        return self.tracks_dedup if (self.tracks_dedup / MANIFEST).exists() else self.tracks


@dataclass
class Manifest:
    stage: str
    version: str
    params: dict[str, Any]
    inputs: dict[str, str]
    counts: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    duration_s: float = 0.0
    fingerprint: str = ""

    @classmethod
    def load(cls, folder: str | Path) -> Manifest | None:
        path = Path(folder) / MANIFEST
        if not path.exists():
            return None
        try:
            data = read_json(path)
            return cls(**data)
        except (json.JSONDecodeError, TypeError) as exc:
            raise DataError(f"unreadable manifest: {exc}", path=path) from exc

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


def fingerprint(path: str | Path) -> str:
    """A short, cheap fingerprint of a file or folder.

    A folder with a manifest is fingerprinted by the manifest's own fingerprint (so a chain of stages
    never rehashes data); other files by name, size and modification time.
    """
    path = Path(path)
    if not path.exists():
        raise DataError("input not found", path=path)
    manifest = Manifest.load(path) if path.is_dir() else None
    if manifest is not None and manifest.fingerprint:
        return manifest.fingerprint
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        st = f.stat()
        rel = f.name if f == path else f.relative_to(path).as_posix()
        h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


@dataclass
class StageRun:
    """Handed to the body of a stage: write outputs under ``path``; fill ``counts`` and ``info``."""

    path: Path
    counts: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)


class Stage:
    """One run of a stage writing one output folder.

    Usage::

        stage = Stage(out_dir, "convert", params, inputs={"root": fingerprint(root)})
        if not force and stage.up_to_date():
            ...  # say it was skipped
        else:
            with stage.writing() as run:
                ...  # write into run.path, set run.counts
        stage.manifest  # the manifest now on disk
    """

    def __init__(self, out_dir: str | Path, name: str, params: Mapping[str, Any], inputs: Mapping[str, str]):
        self.out_dir = Path(out_dir)
        self.name = name
        self.params = json.loads(_canonical(dict(params)))
        self.inputs = dict(inputs)
        self.manifest: Manifest | None = Manifest.load(self.out_dir)

    def up_to_date(self) -> bool:
        m = self.manifest
        return (
            m is not None
            and m.stage == self.name
            and m.version == __version__
            and _canonical(m.params) == _canonical(self.params)
            and _canonical(m.inputs) == _canonical(self.inputs)
        )

    @contextlib.contextmanager
    def writing(self) -> Iterator[StageRun]:
        start = time.time()
        with atomic_path(self.out_dir) as tmp:
            tmp.mkdir(parents=True)
            run = StageRun(tmp)
            yield run
            body = {"stage": self.name, "params": self.params, "inputs": self.inputs, "counts": run.counts}
            manifest = Manifest(
                stage=self.name,
                version=__version__,
                params=self.params,
                inputs=self.inputs,
                counts=json.loads(_canonical(run.counts)),
                info=json.loads(_canonical(run.info)),
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                duration_s=round(time.time() - start, 3),
                fingerprint=hashlib.sha256(_canonical(body).encode()).hexdigest()[:16],
            )
            write_json(tmp / MANIFEST, manifest.to_dict())
        self.manifest = manifest


def require_stage_output(folder: str | Path, stage: str | tuple[str, ...], hint: str) -> Manifest:
    """The manifest of a previous stage's output, or a DataError that says which command makes it."""
    folder = Path(folder)
    manifest = Manifest.load(folder)
    stages = (stage,) if isinstance(stage, str) else stage
    if manifest is None:
        raise DataError(f"no {'/'.join(stages)} output here; run `{hint}` first", path=folder)
    if manifest.stage not in stages:
        raise DataError(f"expected output of {'/'.join(stages)}, found {manifest.stage}", path=folder)
    return manifest


def refuse_foreign_folder(out_dir: str | Path, *, dataset: str | None = None, force: bool = False) -> None:
    """A stage replaces its whole output folder: refuse one that holds anything but a stage output.

    With ``dataset``, also refuse (unless ``force``) a track folder converted from another dataset, so
    that converting a second dataset into the default workspace does not silently replace the first.
    """
    from sgpred.errors import OptionError, UsageError

    out_dir = Path(out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / MANIFEST).exists():
        raise UsageError(
            "output folder exists and is not an sgpred stage output; choose a new one", path=out_dir
        )
    if dataset is None or force:
        return
    existing = Manifest.load(out_dir)
    other = None if existing is None else existing.params.get("dataset")
    if other not in (None, dataset):
        raise OptionError(
            "out",
            f"{out_dir} holds {other} tracks; converting {dataset} would replace them. Choose another "
            f"out folder (e.g. WORKSPACE/tracks-{dataset}) or workspace, or force to replace them",
        )
