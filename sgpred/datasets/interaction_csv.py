"""INTERACTION track CSVs as typed Arrow tables: the layouts, told apart by the header, and the reader.

A track file is ``*.csv``, ``*.csv.gz`` or ``*.csv.zst`` (read as its decompressed twin), on disk or in a
zip archive (``sgpred.datasets.sources``). Every reading error is a ``DataError`` naming the file and,
where it can be found, the line and column (lines of the decompressed text).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from sgpred.datasets import sources
from sgpred.errors import DataError


class Layout(StrEnum):
    VEHICLE = "vehicle"
    PEDESTRIAN = "pedestrian"
    MULTI_AGENT = "multi_agent"  # v1.2


PEDESTRIAN_COLUMNS = ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy")
VEHICLE_COLUMNS = (*PEDESTRIAN_COLUMNS, "psi_rad", "length", "width")
MULTI_AGENT_COLUMNS = ("case_id", *VEHICLE_COLUMNS)
LAYOUT_COLUMNS = {
    Layout.VEHICLE: VEHICLE_COLUMNS,
    Layout.PEDESTRIAN: PEDESTRIAN_COLUMNS,
    Layout.MULTI_AGENT: MULTI_AGENT_COLUMNS,
}
COLUMN_TYPES: dict[str, pa.DataType] = {
    "case_id": pa.float64(),
    "track_id": pa.string(),
    "frame_id": pa.int64(),
    "timestamp_ms": pa.int64(),
    "agent_type": pa.string(),
    **{c: pa.float64() for c in ("x", "y", "vx", "vy", "psi_rad", "length", "width")},
}
# Text that means "no value" in a numeric column (pyarrow turns these into nulls).
NULL_VALUES = ["", "NaN", "nan", "NAN", "NA", "N/A", "null", "NULL", "None"]
# Vehicle-only columns; a pedestrian table gets them as nulls so that both layouts stack.
BOX_COLUMNS = ("psi_rad", "length", "width")


# The names of track files: plain or compressed CSV.
CSV_SUFFIXES = (".csv", *(f".csv{suffix}" for suffix in sources.CODECS))


@dataclass(frozen=True)
class TrackFile:
    path: Path
    layout: Layout


def is_csv_name(name: str) -> bool:
    return name.endswith(CSV_SUFFIXES)


def csv_stem(path: Path) -> str:
    """The name less ``.csv`` and a compression suffix: ``vehicle_tracks_000`` for ``….csv.gz``."""
    return sources.strip_suffixes(path, ".csv")


def read_header(path: Path) -> list[str]:
    """The column names of a CSV (first line); DataError for an empty file."""
    names = sources.first_line(path).decode("utf-8-sig", errors="replace").strip()
    if not names:
        raise DataError("empty file (no header line)", path=path, key="line 1")
    return [n.strip() for n in names.split(",")]


def detect_layout(header: Sequence[str], path: Path) -> Layout:
    """The layout a header belongs to; DataError naming the missing columns when it fits none fully."""
    cols = set(header)
    if "case_id" in cols:
        layout = Layout.MULTI_AGENT
    elif cols & {"psi_rad", "length", "width"}:
        layout = Layout.VEHICLE
    elif "track_id" in cols or "frame_id" in cols:
        layout = Layout.PEDESTRIAN
    else:
        raise DataError(
            f"not an INTERACTION track file: header {','.join(header)!r} has no track_id/frame_id",
            path=path,
            key="line 1",
        )
    missing = [c for c in LAYOUT_COLUMNS[layout] if c not in cols]
    if missing:
        raise DataError(f"missing column(s) {', '.join(missing)} ({layout} layout)", path=path, key="header")
    return layout


def _find_line(path: Path, column: str, value: str) -> int | None:
    """The file line (1 = header) where ``column`` first holds ``value``; only run after an error."""
    opts = pacsv.ConvertOptions(
        include_columns=[column], column_types={column: pa.string()}, strings_can_be_null=False
    )
    with sources.open_input(path) as stream:
        col = pacsv.read_csv(stream, convert_options=opts)[column]
    hits = np.flatnonzero(pc.equal(pc.utf8_trim_whitespace(col), value).to_numpy(zero_copy_only=False))
    return int(hits[0]) + 2 if len(hits) else None


def _find_text_line(path: Path, text: str) -> int | None:
    for n, line in enumerate(sources.read_bytes(path).split(b"\n"), start=1):
        if line.rstrip(b"\r").decode("utf-8", errors="replace") == text.rstrip("\r\n"):
            return n
    return None


_CONVERSION = re.compile(r"In CSV column #(\d+): CSV conversion error to (\w+): invalid value '(.*)'")
_PARSE = re.compile(r"Expected (\d+) columns, got (\d+): (.*)$", re.S)


def _csv_error(exc: pa.ArrowInvalid, path: Path, header: Sequence[str]) -> DataError:
    """pyarrow's parse error as a DataError naming the line and column it is about."""
    msg = str(exc)
    m = _CONVERSION.search(msg)
    if m:
        column = header[int(m.group(1))] if int(m.group(1)) < len(header) else f"#{m.group(1)}"
        line = _find_line(path, column, m.group(3))
        where = f"line {line}, column {column}" if line else f"column {column}"
        kind = "integer" if m.group(2).startswith("int") else "numeric"
        return DataError(f"non-{kind} value {m.group(3)!r} in column {column!r}", path=path, key=where)
    m = _PARSE.search(msg)
    if m:
        text_line = _find_text_line(path, m.group(3))
        return DataError(
            f"row has {m.group(2)} fields, the header has {m.group(1)}",
            path=path,
            key=f"line {text_line}" if text_line else None,
        )
    return DataError(f"unreadable CSV: {msg.splitlines()[0]}", path=path)


def read_track_csv(path: Path, layout: Layout) -> pa.Table:
    """One track file as an Arrow table with the layout's columns typed per COLUMN_TYPES.

    Adds ``line`` (int64, the file line of each row, 1 = header) so that later checks can name rows.
    """
    wanted = list(LAYOUT_COLUMNS[layout])
    opts = pacsv.ConvertOptions(
        column_types={c: COLUMN_TYPES[c] for c in wanted},
        include_columns=wanted,
        null_values=NULL_VALUES,
        strings_can_be_null=False,
    )
    try:
        with sources.open_input(path) as stream:
            table = pacsv.read_csv(stream, convert_options=opts)
    except pa.ArrowInvalid as exc:
        raise _csv_error(exc, path, read_header(path)) from None
    except OSError as exc:  # damaged compressed data
        raise DataError(f"unreadable file: {exc}", path=path) from None
    if table.num_rows == 0:
        raise DataError("empty file (a header but no rows)", path=path, key="line 2")
    return table.append_column("line", pa.array(np.arange(2, table.num_rows + 2, dtype=np.int64)))


def read_source(tf: TrackFile, src: int) -> pa.Table:
    """``read_track_csv`` with the vehicle-only columns (nulls where absent) and ``src`` (int8), the
    index of the file within its job, so that rows of several files stack and still name their file."""
    t = read_track_csv(tf.path, tf.layout)
    for name in BOX_COLUMNS:
        if name not in t.column_names:
            t = t.append_column(name, pa.nulls(t.num_rows, pa.float64()))
    return t.append_column("src", pa.array(np.full(t.num_rows, src, dtype=np.int8)))
