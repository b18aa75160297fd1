"""INTERACTION v1.2 multi-agent files: one CSV holding many cases, each a scene of its own.

The layout is ``case_id,track_id,frame_id,...`` (case_id written as a float, ``1.0``; track ids unique only
within a case). A file becomes one job; its cases are cut into scenes ``<file stem>_case<N>``. The file
name gives the split (``..._train/_val/_test/_obs``) and, when it names a known map, the location:
``DR_USA_Intersection_EP0_val.csv`` is location ``DR_USA_Intersection_EP0``, split ``val``.

The rows of a case are cleaned as a v1.x recording's are, with ``case_id`` as one more key before
``track_id`` (``GROUP_KEYS``): a row without a case is a missing id, sorting and duplicate checks group
by case first.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from sgpred.datasets.interaction_csv import Layout, TrackFile, csv_stem, read_source
from sgpred.errors import DataError
from sgpred.tracks import Split, safe_scene_id

CASE = "case_id"
GROUP_KEYS = (CASE,)

_V12_SUFFIX = re.compile(r"_(train|val|test|obs|tracks)$")
_V12_SPLIT = {"train": Split.TRAIN, "val": Split.VAL, "test": Split.TEST, "obs": Split.TEST}


@dataclass(frozen=True)
class V12Name:
    """What a v1.2 file's name says: its scene id prefix, location ("" when none) and split."""

    scene: str
    location: str
    split: Split | None
    warning: str | None  # set when the name names no location


def name_v12_file(path: Path, has_map: Callable[[str], bool]) -> V12Name:
    """Scene prefix, split and location of a v1.2 file; the stem less its split suffix is the location
    when a map of that name exists (``has_map``) or it looks like one (``DR_...``)."""
    stem = csv_stem(path)
    m = _V12_SUFFIX.search(stem)
    split = _V12_SPLIT.get(m.group(1)) if m else None
    guess = stem[: m.start()] if m else stem
    location = guess if has_map(guess) or guess.startswith("DR_") else ""
    warning = None
    if not location:
        warning = f"{path}: v1.2 file name names no location; its scenes get none (no map)"
    return V12Name(safe_scene_id(stem), location, split, warning)


def read_v12_cases(files: tuple[TrackFile, ...]) -> pa.Table:
    """The one v1.2 file of a job as a typed table, ``case_id`` included."""
    (tf,) = files
    if tf.layout is not Layout.MULTI_AGENT:
        raise ValueError(f"{tf.path} is not a v1.2 multi-agent file")
    return read_source(tf, 0)


def cut_cases(table: pa.Table, prefix: str, path: str) -> tuple[np.ndarray, list[str]]:
    """Row bounds (K+1,) of the K cases of a table sorted by case, and their scene ids.

    DataError naming the line of a case_id that is not a whole number.
    """
    case = table[CASE].to_numpy()
    if not np.all(case == np.round(case)):
        i = int(np.flatnonzero(case != np.round(case))[0])
        raise DataError(
            f"case_id {case[i]} is not a whole number", path=path, key=f"line {table['line'][i].as_py()}"
        )
    bounds: np.ndarray = np.flatnonzero(np.diff(case)) + 1
    cuts = np.concatenate([[0], bounds, [len(case)]])
    return cuts, [f"{prefix}_case{int(case[a])}" for a in cuts[:-1]]
