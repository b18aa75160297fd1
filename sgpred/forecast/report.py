"""The forecasting report (``sgpred eval --report forecast``): every predictor on the same cases.

Rows: each predictor (the baselines, every finished forecast run) on all scored cases, then per
location when there are several; per row K = 6 and K = 1: minADE_K, minFDE_K, MR_K (INTERPRET's miss),
minFDE_K's scene-bootstrap interval (:mod:`sgpred.evaluation.uncertainty`: whole scenes resampled, as
the other reports do), FDE_K at 1, 2 and 3 s, and the number of cases; Argoverse 2 adds MR_6 at 2 m and
brier-minFDE_6. The relation ablation: forecast runs that differ only in ``--relations`` /
``--no-edge-data`` (grouped as :mod:`sgpred.evaluation.ablation` groups them) make one table, each
variant's minFDE_6 with its difference to the run with every relation and the paired interval.

Formats: ``forecast`` (plain text, printed), ``forecast-markdown``, ``forecast-csv`` and
``forecast-json`` (written to --out or WORKSPACE/reports/forecast.<ext>).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import pandas as pd

from sgpred.evaluation.ablation import (
    REFERENCE_LABEL,
    _interval,
    factors_of,
    family_key,
    graph_params,
    variant_label,
)
from sgpred.evaluation.uncertainty import difference_interval, l1_interval, scene_sums

if TYPE_CHECKING:
    from sgpred.evaluation.uncertainty import SceneInterval, SceneSums
    from sgpred.forecast.scoring import Scored

KS = (6, 1)
HORIZONS = ("1s", "2s", "3s")
AV2_EXTRA = ("MR_6@2m", "brier-minFDE_6")
INTERVAL_METRICS = ("minADE_6", "minFDE_6", "minADE_1", "minFDE_1")
ALL_LOCATIONS = "all"


@dataclass(frozen=True)
class ForecastRow:
    """One predictor on one group of cases (all, or one location): each metric's mean over the cases,
    the intervals of INTERVAL_METRICS and the per-scene sums they come from (for paired differences)."""

    model: str
    run: str
    kind: str
    location: str
    cases: int
    scenes: int
    values: dict[str, float]
    intervals: dict[str, SceneInterval] = field(default_factory=dict)
    sums: dict[str, SceneSums] = field(default_factory=dict, repr=False)


def metric_sums(table: pd.DataFrame, column: str) -> SceneSums:
    """Per-scene sums of one metric column (the uncertainty module's L1 sums of |value - 0|)."""
    frame = pd.DataFrame(
        {"dataset": table["dataset"], "scene": table["scene"], "pred": table[column], "label": 0.0}
    )
    return scene_sums(frame)


def make_row(scored: Scored, table: pd.DataFrame, location: str, bootstrap: int, level: float) -> ForecastRow:
    metrics = [c for c in table.columns if c not in ("case_id", "dataset", "scene", "location")]
    values = {m: float(table[m].mean()) for m in metrics if table[m].notna().any()}
    sums = {m: metric_sums(table, m) for m in INTERVAL_METRICS if m in table}
    intervals = {m: l1_interval(s, n=bootstrap, level=level) for m, s in sums.items()} if bootstrap else {}
    e = scored.entry
    return ForecastRow(
        e.title, e.name, e.kind, location, len(table), table["scene"].nunique(), values, intervals, sums
    )


def build_rows(scored: Sequence[Scored], *, bootstrap: int = 1000, level: float = 0.95) -> list[ForecastRow]:
    """All cases per predictor, then per location (where the cases have several), predictors in order."""
    rows = [make_row(s, s.table, ALL_LOCATIONS, bootstrap, level) for s in scored]
    locations = sorted({loc for s in scored for loc in s.table["location"].unique()})
    if len(locations) > 1:
        for loc in locations:
            rows += [make_row(s, s.table[s.table["location"] == loc], loc, bootstrap, level) for s in scored]
    return rows


# -------------------------------------------------------------------------------------------- ablation


@dataclass(frozen=True)
class ForecastVariant:
    label: str
    row: ForecastRow
    reference: bool
    diff: float | None = None  # minFDE_6 - the reference's
    diff_ci: SceneInterval | None = None  # paired scene bootstrap of that difference


@dataclass(frozen=True)
class ForecastFamily:
    title: str
    variants: tuple[ForecastVariant, ...]


def build_ablation(rows: Sequence[ForecastRow], scored: Sequence[Scored]) -> list[ForecastFamily]:
    """The forecast runs' families (runs alike but for their relations / edge data, the ablation
    report's ``family_key``), each with at least two variants, the reference (every relation) first."""
    by_run = {s.entry.name: s.entry for s in scored if s.entry.kind == "model"}
    cache: dict[str, dict[str, Any] | None] = {}
    groups: dict[str, list[tuple[str, ForecastRow]]] = {}
    for row in rows:
        if row.location != ALL_LOCATIONS or row.run not in by_run:
            continue
        config = by_run[row.run].config
        graphs = config.get("graphs")
        params = graph_params(graphs.get("path") if isinstance(graphs, dict) else None, cache)
        # every row is scored on the same cases: the family is the run's options, not its test data
        key = family_key(SimpleNamespace(dataset="", tested_on=""), config, params)  # type: ignore[arg-type]
        groups.setdefault(key, []).append((variant_label(factors_of(config, params)), row))
    families = []
    for members in groups.values():
        if len(members) < 2:
            continue
        members.sort(key=lambda m: (m[0] != "", m[0], m[1].run))
        ref = members[0][1] if members[0][0] == "" else None
        variants = [_variant(label or REFERENCE_LABEL, row, ref) for label, row in members]
        families.append(
            ForecastFamily(f"{members[0][1].model.split(' (')[0]} relation ablation", tuple(variants))
        )
    return families


def _variant(label: str, row: ForecastRow, ref: ForecastRow | None) -> ForecastVariant:
    if ref is None or row is ref:
        return ForecastVariant(label, row, row is ref)
    diff = row.values["minFDE_6"] - ref.values["minFDE_6"]
    ci = None
    interval = ref.intervals.get("minFDE_6")
    if interval is not None and row.sums["minFDE_6"].keys == ref.sums["minFDE_6"].keys:
        ci = difference_interval(
            row.sums["minFDE_6"], ref.sums["minFDE_6"], n=interval.resamples, level=interval.level
        )
    return ForecastVariant(label, row, False, diff, ci)


# --------------------------------------------------------------------------------------------- tables


def _num(x: float | None, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _ci(ci: SceneInterval | None, signed: bool = False) -> str:
    """An interval as the ablation report writes it ("[lo, hi]", "1 scene"), "-" without one."""
    return _interval(ci, signed) or "-"


def header(rows: Sequence[ForecastRow], level: float) -> list[str]:
    cols = ["model", "location", "K", "minADE", "minFDE", "MR", f"minFDE {level:.0%} CI"]
    cols += [f"FDE@{h}" for h in HORIZONS if any(f"FDE_6@{h}" in r.values for r in rows)]
    cols += list(AV2_EXTRA) if any(AV2_EXTRA[0] in r.values for r in rows) else []
    return [*cols, "cases"]


def row_cells(row: ForecastRow, k: int, cols: Sequence[str]) -> list[str]:
    v = row.values
    cells = [row.model, row.location, str(k), _num(v.get(f"minADE_{k}")), _num(v.get(f"minFDE_{k}")),
             _num(v.get(f"MR_{k}")), _ci(row.intervals.get(f"minFDE_{k}"))]  # fmt: skip
    cells += [_num(v.get(f"FDE_{k}@{c[4:]}")) for c in cols if c.startswith("FDE@")]
    cells += [_num(v.get(c)) if k == 6 else "-" for c in cols if c in AV2_EXTRA]
    return [*cells, f"{row.cases:,}"]


def ablation_table(family: ForecastFamily) -> tuple[list[str], list[list[str]]]:
    cols = ["variant", "run", "minADE_6", "minFDE_6", "MR_6", "minFDE_6 CI", "Δ minFDE_6", "Δ CI (paired)"]
    body = []
    for v in family.variants:
        r = v.row
        body.append([v.label, r.run, _num(r.values.get("minADE_6")), _num(r.values.get("minFDE_6")),
                     _num(r.values.get("MR_6")), _ci(r.intervals.get("minFDE_6")),
                     "reference" if v.reference else ("-" if v.diff is None else f"{v.diff:+.3f}"),
                     _ci(v.diff_ci, signed=True)])  # fmt: skip
    return cols, body


@dataclass(frozen=True)
class ForecastReport:
    """What the formatters draw."""

    rows: list[ForecastRow]
    families: list[ForecastFamily]
    split: str
    cases: int
    scenes: int
    level: float = 0.95
    bootstrap: int = 1000
    notes: list[str] = field(default_factory=list)

    @property
    def title(self) -> str:
        return f"Forecasting on the {self.split} split: {self.cases:,} cases in {self.scenes} scene(s)"

    def tables(self) -> list[tuple[str, list[str], list[list[str]]]]:
        cols = header(self.rows, self.level)
        main = [r for r in self.rows if r.location == ALL_LOCATIONS]
        per_loc = [r for r in self.rows if r.location != ALL_LOCATIONS]
        out = [(self.title, cols, [row_cells(r, k, cols) for r in main for k in KS])]
        if per_loc:
            out.append(("Per location", cols, [row_cells(r, 6, cols) for r in per_loc]))
        out += [(f.title, *ablation_table(f)) for f in self.families]
        return out


def _line(cells: Sequence[str], widths: Sequence[int]) -> str:
    return "  ".join(
        c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


def format_text(report: ForecastReport) -> str:
    out = []
    for title, cols, body in report.tables():
        widths = [max(len(c), *(len(r[i]) for r in body)) if body else len(c) for i, c in enumerate(cols)]
        out += [title, _line(cols, widths), _line(["-" * w for w in widths], widths)]
        out += [_line(r, widths) for r in body] + [""]
    out += [f"note: {n}" for n in report.notes]
    return "\n".join(out).rstrip() + "\n"


def format_markdown(report: ForecastReport) -> str:
    out = []
    for title, cols, body in report.tables():
        out += [f"### {title}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        out += ["| " + " | ".join(r) + " |" for r in body] + [""]
    ci = f"Intervals: {report.level:.0%} scene bootstrap, {report.bootstrap} resamples of the scored scenes."
    out += [ci] + [f"- {n}" for n in report.notes]
    return "\n".join(out).rstrip() + "\n"


def row_dict(row: ForecastRow) -> dict[str, Any]:
    """A row as JSON values: the metrics by their published names, intervals as [lo, hi]."""
    out: dict[str, Any] = {"model": row.model, "run": row.run, "kind": row.kind, "location": row.location,
                           "cases": row.cases, "scenes": row.scenes}  # fmt: skip
    out.update({k: _plain(v) for k, v in row.values.items()})
    for name, ci in row.intervals.items():
        out[f"{name}_ci"] = None if ci.degenerate else [ci.lo, ci.hi]
    return out


def _plain(x: float) -> float | None:
    return x if math.isfinite(x) else None


def format_json(report: ForecastReport) -> str:
    ablation = [
        {"title": f.title, "variants": [{"label": v.label, "run": v.row.run, "reference": v.reference,
                                          "minFDE_6": _plain(v.row.values["minFDE_6"]),
                                          "diff_minFDE_6": v.diff,
                                          "diff_ci": None if v.diff_ci is None or v.diff_ci.degenerate
                                          else [v.diff_ci.lo, v.diff_ci.hi]} for v in f.variants]}
        for f in report.families
    ]  # fmt: skip
    body = {"report": "forecast", "split": report.split, "cases": report.cases, "scenes": report.scenes,
            "bootstrap": report.bootstrap, "ci": report.level, "rows": [row_dict(r) for r in report.rows],
            "ablation": ablation, "notes": report.notes}  # fmt: skip
    return json.dumps(body, indent=2, allow_nan=False) + "\n"


def format_csv(report: ForecastReport) -> str:
    """One line per row and K: the metrics, the minFDE interval's bounds, the cases."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    extra = [c for c in AV2_EXTRA if any(c in r.values for r in report.rows)]
    w.writerow(["model", "run", "kind", "location", "K", "minADE", "minFDE", "MR", "minFDE_lo", "minFDE_hi",
                *[f"FDE@{h}" for h in HORIZONS], *extra, "cases", "scenes"])  # fmt: skip
    for r in report.rows:
        for k in KS:
            ci = r.intervals.get(f"minFDE_{k}")
            lo, hi = ("", "") if ci is None or ci.degenerate else (f"{ci.lo:.6g}", f"{ci.hi:.6g}")
            vals = [r.values.get(f"minADE_{k}"), r.values.get(f"minFDE_{k}"), r.values.get(f"MR_{k}")]
            fde = [r.values.get(f"FDE_{k}@{h}") for h in HORIZONS]
            more = [r.values.get(c) if k == 6 else None for c in extra]
            w.writerow([r.model, r.run, r.kind, r.location, k, *map(_cell, vals), lo, hi, *map(_cell, fde),
                        *map(_cell, more), r.cases, r.scenes])  # fmt: skip
    return buf.getvalue()


def _cell(x: float | None) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.6g}"


FORMATTERS: dict[str, Callable[[ForecastReport], str]] = {
    "forecast": format_text,
    "forecast-markdown": format_markdown,
    "forecast-csv": format_csv,
    "forecast-json": format_json,
}
EXTENSIONS = {"forecast": "txt", "forecast-markdown": "md", "forecast-csv": "csv", "forecast-json": "json"}
REPORT_STEM = "forecast"
