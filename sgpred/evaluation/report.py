"""Rows of the paper's Table 1 from prediction tables, and their text / Markdown / CSV / JSON forms.

A prediction table has the columns of ``sgpred.training.predict.PREDICTION_COLUMNS`` (one row per predicted
node). Each row of the report is one (model, dataset, group): L1, MSE, FDE_3 and the node count, plus the
improvement in percent over the *better baseline*:

    improvement = (baseline - model) / baseline * 100      (positive: the model is better)

where "baseline" is, per metric, the lower error of Zero and Mean (train) computed *on the model's own
nodes* (so a run that predicts a subset of the baselines' nodes is still compared like with like). Mean
(the test labels' mean, as in the paper) is shown, flagged, but never used as the reference because it
peeks at the answers. ``reference`` can force one baseline instead.

Seeds: model runs that differ only in their seed (config.json equal but for ``seed`` and the fields that
do not change what is learned: name, threads, device, ...; same graphs) form one row, their mean ± the
standard deviation over the seeds (``ddof=1``) of every metric and improvement, with the seeds counted;
the per-seed rows stay available (``per_seed``; JSON always holds both). Runs without seed siblings keep
their rows exactly as before.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import pandas as pd

from sgpred.datasets import display_name, specs
from sgpred.evaluation.ablation import ABLATION_EXTENSIONS, ABLATION_FORMATTERS
from sgpred.evaluation.baselines import apply_constant
from sgpred.evaluation.metrics import (
    ALL,
    Metrics,
    Sums,
)
from sgpred.evaluation.run_results import (
    PEEK_NOTE,
    RunResult,
    Sibling,
    group_by,
    group_labels,
    seed_siblings,
)
from sgpred.evaluation.targets import format_horizons, format_lateral
from sgpred.evaluation.uncertainty import (
    FEW_SCENES,
    SceneInterval,
    SceneSums,
    few_mark,
    few_scenes_note,
    few_scenes_warning,
    grouped_scene_sums,
    l1_interval,
)
from sgpred.models import model_specs
from sgpred.training.baseline_kinds import BY_KEY

REFERENCES = ("auto", "zero", "mean-train", "mean")
AUTO_REFERENCE = ("zero", "mean-train")


@dataclass(frozen=True)
class Row:
    model: str
    dataset: str
    group: str
    n: int
    l1: float
    mse: float
    fde3: float
    l1_improvement_pct: float | None
    mse_improvement_pct: float | None
    l1_reference: str
    mse_reference: str
    run: str
    peeks: bool
    # a row of seed siblings (``group_seeds``): the means above, the spread below, the per-seed rows
    seeds: tuple[int, ...] = ()
    std: Mapping[str, float | None] | None = None  # per SPREAD_FIELDS: the standard deviation over seeds
    seed_rows: tuple[Row, ...] = ()
    # with ``build_rows(bootstrap=B)``: the row's L1 interval over test scenes, and the per-scene sums it
    # comes from (one per run the row stands for; a seed group's row holds its seeds')
    l1_ci: SceneInterval | None = None
    scene_sums: tuple[SceneSums, ...] = field(default=(), compare=False, repr=False)
    trained_on: str = ""  # eval on other data: which data trained and which tested the row ("" else)
    tested_on: str = ""

    @property
    def aggregated(self) -> bool:
        return bool(self.seeds)


def metrics_by_group(preds: pd.DataFrame, by: bool | Sequence[str]) -> dict[tuple[str, str], Metrics]:
    """(dataset, group) -> Metrics; the groups of ``group_indices`` (``by`` True: by type, as before)."""
    out: dict[tuple[str, str], Metrics] = {}
    for dataset, part in preds.groupby("dataset", sort=True):
        err = part["pred"].to_numpy(np.float64) - part["label"].to_numpy(np.float64)
        out[(str(dataset), ALL)] = Sums(
            int(err.size), float(np.abs(err).sum()), float(np.square(err).sum())
        ).metrics()
        for labels in group_labels(part, by):
            names, codes = np.unique(labels, return_inverse=True)
            count = np.bincount(codes, minlength=len(names))
            abs_sum = np.bincount(codes, weights=np.abs(err), minlength=len(names))
            sq_sum = np.bincount(codes, weights=np.square(err), minlength=len(names))
            for k, name in enumerate(names):
                out[(str(dataset), str(name))] = Sums(
                    int(count[k]), float(abs_sum[k]), float(sq_sum[k])
                ).metrics()
    return out


def scene_sums_by_group(preds: pd.DataFrame, by: bool | Sequence[str]) -> dict[tuple[str, str], SceneSums]:
    """(dataset, group) -> the group's per-scene sums: the groups of ``metrics_by_group``."""
    out: dict[tuple[str, str], SceneSums] = {}
    for dataset, part in preds.groupby("dataset", sort=True):
        out[(str(dataset), ALL)] = grouped_scene_sums(part, {ALL: None})[ALL]
        for labels in group_labels(part, by):
            for group, sums in grouped_scene_sums(part, labels=labels).items():
                out[(str(dataset), group)] = sums
    return out


def _order_key(r: RunResult) -> tuple:
    if r.kind == "baseline":
        return (2, r.set_label, ["mean", "mean-train", "zero"].index(str(r.baseline)))
    name = r.model
    for rank, spec in enumerate(s for s in model_specs() if not s.forecast):  # registry order
        stem = spec.display_name.split("{")[0]
        if not name.startswith(stem):
            continue
        if spec.sequence:  # RecurrentT by T
            digits = "".join(ch for ch in name[len(stem) :].split(" ")[0] if ch.isdigit())
            return (0, rank, int(digits or 0), name, r.run)
        return (0, rank, name != spec.display(), name, r.run)
    return (1, 0, name, r.run)


def _improvement(model: float, ref: float) -> float | None:
    if not (math.isfinite(model) and math.isfinite(ref)) or ref == 0:
        return None
    return (ref - model) / ref * 100.0


def build_rows(
    results: Sequence[RunResult],
    *,
    by_type: bool = False,
    by: Sequence[str] = (),
    reference: str = "auto",
    seeds: bool = True,
    bootstrap: int = 0,
    level: float = 0.95,
) -> list[Row]:
    """Report rows in Table 1 order (per dataset: models, then Mean, Mean (train), Zero).

    A model's improvement is computed against its ``refs`` (the constants of the baselines matched to
    it) applied to the model's own nodes, per metric and group (``by``: type, location, scene; see
    ``group_masks``; ``by_type``: by type too). With ``seeds``, the rows of runs that
    differ only in their seed become one row of their mean and spread (``seed_plan``). ``bootstrap`` B
    > 0: every row (and per-seed row) gets ``l1_ci``, the ``level`` interval of its L1 from B
    resamples of the test scenes (``sgpred.evaluation.uncertainty``); 0: none, the rows as before.
    """
    groups = group_by([*by, *(["type"] if by_type else [])])
    rows = _score_rows(results, groups, reference, sums=bootstrap > 0)
    named = _tell_apart(rows)
    siblings = seed_siblings(results) if seeds else {}
    if siblings:
        named = _tell_apart(group_seeds(rows, named, seed_plan(rows, results, siblings)))
    if bootstrap > 0:
        named = with_intervals(named, n=bootstrap, level=level)
    return _by_dataset(named)


def with_intervals(rows: Sequence[Row], *, n: int = 1000, level: float = 0.95) -> list[Row]:
    """``rows`` (and their ``seed_rows``) with ``l1_ci`` from their ``scene_sums`` (seed 0: every row
    resampled with the same draw of its scenes); a row without sums keeps ``l1_ci`` None."""

    def one(row: Row) -> Row:
        ci = l1_interval(row.scene_sums, n=n, level=level) if row.scene_sums else None
        return replace(row, l1_ci=ci, seed_rows=tuple(one(s) for s in row.seed_rows))

    return [one(row) for row in rows]


def _score_rows(
    results: Sequence[RunResult], by: Sequence[str], reference: str, sums: bool = False
) -> list[Row]:
    """One row per run, dataset and group, in Table 1 order (within a dataset)."""
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}")
    candidates = AUTO_REFERENCE if reference == "auto" else (reference,)
    rows: list[Row] = []
    for r in sorted(results, key=_order_key):
        ours = metrics_by_group(r.preds, by)
        scenes = scene_sums_by_group(r.preds, by) if sums else {}
        refs = {
            k: metrics_by_group(apply_constant(r.preds, r.refs[k]), by)
            for k in candidates
            if r.kind == "model" and k in r.refs
        }
        for (dataset, group), m in ours.items():
            best: dict[str, tuple[float, str]] = {}
            for metric in ("l1", "mse"):
                options = [(getattr(refs[k][(dataset, group)], metric), BY_KEY[k].name) for k in refs]
                options = [o for o in options if math.isfinite(o[0])]
                best[metric] = min(options) if options else (float("nan"), "")
            rows.append(
                Row(
                    model=r.model,
                    dataset=display_name(dataset),
                    group=group,
                    n=m.n,
                    l1=m.l1,
                    mse=m.mse,
                    fde3=m.fde3,
                    l1_improvement_pct=_improvement(m.l1, best["l1"][0]) if refs else None,
                    mse_improvement_pct=_improvement(m.mse, best["mse"][0]) if refs else None,
                    l1_reference=best["l1"][1],
                    mse_reference=best["mse"][1],
                    run=r.run if r.kind == "model" or not r.set_label else r.set_label,
                    peeks=r.kind == "baseline" and BY_KEY[str(r.baseline)].peeks,
                    scene_sums=(scenes[(dataset, group)],) if (dataset, group) in scenes else (),
                    trained_on=r.trained_on,
                    tested_on=r.tested_on,
                )
            )
    return rows


def _tell_apart(rows: Sequence[Row]) -> list[Row]:
    """Rows that would share a model name (per dataset and group) get their run in brackets."""
    seen: dict[tuple[str, str, str], int] = {}
    for row in rows:
        seen[(row.model, row.dataset, row.group)] = seen.get((row.model, row.dataset, row.group), 0) + 1
    return [
        replace(row, model=f"{row.model} [{row.run}]")
        if seen[(row.model, row.dataset, row.group)] > 1
        else row
        for row in rows
    ]


def _by_dataset(rows: list[Row]) -> list[Row]:
    """The rows per dataset (in registry order: INTERACTION, PandaSet, Argoverse 2, then others), keeping
    their order."""
    rank = {spec.display_name: i for i, spec in enumerate(specs())}
    return sorted(rows, key=lambda row: (rank.get(row.dataset, len(rank)), row.dataset))


# ------------------------------------------------------------------------------------------------ seeds

SPREAD_FIELDS = ("l1", "mse", "fde3", "l1_improvement_pct", "mse_improvement_pct")
Contribution = tuple[tuple, str, int]  # (the aggregate row it goes into, that row's name, the seed)


def seed_plan(
    rows: Sequence[Row], results: Sequence[RunResult], siblings: Mapping[str, Sibling]
) -> list[tuple[bool, list[Contribution]]]:
    """Per row of ``rows``: whether it stays, and the seed-group rows it goes into.

    A seed group's model rows go into its row (and stay no more). Where the runs of a group were scored
    against different baseline sets (a seeded split: each seed's own), each baseline of those sets goes
    into one row per baseline, over the group's seeds ("Zero [seeds of single]"; groups with the same
    sets share them); a set stays in the table too while a run outside such groups uses it."""
    models = {r.run: r for r in results if r.kind == "model"}
    shown_sets = {r.set_label or r.run for r in results if r.kind == "baseline"}
    groups: dict[int, list[RunResult]] = {}
    for run, sibling in siblings.items():
        groups.setdefault(sibling.group, []).append(models[run])
    spread: dict[tuple[str, ...], tuple[str, list[int]]] = {}  # baseline sets per seed -> (name, seeds)
    for members in groups.values():
        members.sort(key=lambda r: siblings[r.run].seed)
        sets = tuple(r.set_label for r in members)
        if len(set(sets)) > 1 and all(sets):
            name = f"seeds of {siblings[members[0].run].label}"
            spread.setdefault(sets, (name, [siblings[r.run].seed for r in members]))
    grouped = {r.run for sets in spread for r in models.values() if r.run in siblings and r.set_label in sets}
    still_used = {r.set_label for r in models.values() if r.run not in grouped}
    plan: list[tuple[bool, list[Contribution]]] = []
    for row in rows:
        seed_of = siblings.get(row.run) if row.run in models and not row.peeks else None
        if seed_of is not None:
            plan.append(
                (False, [(("model", seed_of.group, row.dataset, row.group), seed_of.label, seed_of.seed)])
            )
            continue
        into: list[Contribution] = []
        if row.run in shown_sets:
            for sets, (name, seeds) in spread.items():
                key = ("baseline", sets, row.model, row.dataset, row.group)
                into += [
                    (key, name, seed) for label, seed in zip(sets, seeds, strict=True) if label == row.run
                ]
        plan.append((not into or row.run in still_used, into))
    return plan


def group_seeds(
    rows: Sequence[Row], named: Sequence[Row], plan: Sequence[tuple[bool, list[Contribution]]]
) -> list[Row]:
    """``rows`` as ``seed_plan`` says: each seed group's rows replaced by one row of their mean and
    spread, where the first of them stood; ``named`` are the same rows as the report names them (kept
    as the aggregate's ``seed_rows``, when they do not stay themselves)."""
    members: dict[tuple, tuple[str, list[tuple[int, Row, Row | None]]]] = {}
    out: list[Row | tuple] = []
    for row, shown, (stays, into) in zip(rows, named, plan, strict=True):
        if stays:
            out.append(row)
        for key, name, seed in into:
            if key not in members:
                members[key] = (name, [])
                out.append(key)
            members[key][1].append((seed, row, None if stays else shown))
    return [_seed_mean(*members[x]) if isinstance(x, tuple) else x for x in out]


def _seed_mean(name: str, entries: list[tuple[int, Row, Row | None]]) -> Row:
    """One row for a group's rows (by seed): each metric's mean, its standard deviation over the seeds
    in ``std``; ``seed_rows`` the rows it stands for (each once)."""
    entries = sorted(entries, key=lambda e: e[0])
    rows = [row for _, row, _ in entries]
    means: dict[str, float | None] = {}
    spread: dict[str, float | None] = {}
    for field_name in SPREAD_FIELDS:
        values = [getattr(row, field_name) for row in rows]
        if any(v is None or not math.isfinite(v) for v in values):
            means[field_name] = float("nan") if field_name in ("l1", "mse", "fde3") else None
            spread[field_name] = None
            continue
        means[field_name] = float(np.mean(values))
        spread[field_name] = float(np.std(values, ddof=1))
    shown = {id(s): s for _, _, s in entries if s is not None}
    return replace(
        rows[0],
        l1=float(means["l1"] if means["l1"] is not None else math.nan),
        mse=float(means["mse"] if means["mse"] is not None else math.nan),
        fde3=float(means["fde3"] if means["fde3"] is not None else math.nan),
        l1_improvement_pct=means["l1_improvement_pct"],
        mse_improvement_pct=means["mse_improvement_pct"],
        n=int(round(float(np.mean([row.n for row in rows])))),
        l1_reference=", ".join(dict.fromkeys(row.l1_reference for row in rows)),
        mse_reference=", ".join(dict.fromkeys(row.mse_reference for row in rows)),
        run=name,
        seeds=tuple(seed for seed, _, _ in entries),
        std=spread,
        seed_rows=tuple(shown.values()),
        scene_sums=tuple(s for row in rows for s in row.scene_sums),
    )


def with_seed_rows(rows: Sequence[Row]) -> list[Row]:
    """``rows`` with each seed group's per-seed rows right after its row."""
    return [out for row in rows for out in (row, *row.seed_rows)]


def per_seed_rows(rows: Sequence[Row]) -> list[Row]:
    """The rows without grouping: each seed group's row replaced by the per-seed rows it stands for."""
    return [out for row in rows for out in (row.seed_rows or (row,))]


# ---------------------------------------------------------------------------------------------- formats


def _num(x: float | None, digits: int = 3, sd: float | None = None) -> str:
    if x is None or not math.isfinite(x):
        return ""
    return f"{x:.{digits}f}" + ("" if sd is None else f" ± {sd:.{digits}f}")


def _pct(x: float | None, sd: float | None = None) -> str:
    return "" if x is None else f"{x:+.1f}%" + ("" if sd is None else f" ± {sd:.1f}")


def _ci(interval: SceneInterval | None) -> str:
    """An L1 interval as "[lo, hi]"; "1 scene" where there is nothing to resample."""
    if interval is None:
        return ""
    if interval.degenerate:
        return f"{interval.scenes} scene{'' if interval.scenes == 1 else 's'}"
    return f"[{interval.lo:.3f}, {interval.hi:.3f}]{few_mark(interval)}"


def _intervals(rows: Sequence[Row]) -> list[SceneInterval]:
    """The L1 intervals of ``rows`` and their per-seed rows (none: the table has no interval column)."""
    return [r.l1_ci for row in rows for r in (row, *row.seed_rows) if r.l1_ci is not None]


def _level_pct(level: float) -> str:
    return f"{level * 100:g}%"


def _ref(row: Row) -> str:
    if not row.l1_reference and not row.mse_reference:
        return ""
    if row.l1_reference == row.mse_reference:
        return row.l1_reference
    return f"{row.l1_reference} / {row.mse_reference}"


LEFT_COLUMNS = ("Model", "Dataset", "Group", "vs", "trained on", "tested on")  # text columns: left-aligned


def _display_cells(rows: Sequence[Row], by_type: bool, star: str = "*") -> tuple[list[str], list[list[str]]]:
    """The table's header and cells; a "seeds" column (the seeds a row averages) when a row does."""
    header = ["Model", "Dataset"] + (["Group"] if by_type else [])
    intervals = _intervals(rows)
    header += ["L1"] + ([f"L1 {_level_pct(intervals[0].level)} CI"] if intervals else [])
    header += ["MSE", "FDE_3", "L1 impr.", "MSE impr.", "vs", "nodes"]
    seeds = any(row.aggregated for row in rows)
    header += ["seeds"] if seeds else []
    data = any(row.trained_on or row.tested_on for row in rows)  # eval on other data
    header += ["trained on", "tested on"] if data else []
    body = []
    for row in rows:
        sd = row.std or {}
        cells = [row.model + (star if row.peeks else ""), row.dataset] + ([row.group] if by_type else [])
        cells += [_num(row.l1, sd=sd.get("l1"))] + ([_ci(row.l1_ci)] if intervals else [])
        cells += [
            _num(row.mse, sd=sd.get("mse")),
            _num(row.fde3, sd=sd.get("fde3")),
        ]
        cells += [_pct(row.l1_improvement_pct, sd.get("l1_improvement_pct"))]
        cells += [_pct(row.mse_improvement_pct, sd.get("mse_improvement_pct")), _ref(row), str(row.n)]
        cells += [str(len(row.seeds)) if row.seeds else ""] if seeds else []
        cells += [row.trained_on, row.tested_on] if data else []
        body.append(cells)
    return header, body


def _caption(split: str, reference: str) -> str:
    ref = "the better of Zero and Mean (train)" if reference == "auto" else BY_KEY[reference].name
    return f"Table 1 ({split} split): improvement over {ref}, per metric, on each model's nodes"


SEEDS_NOTE = (
    "Runs that differ only in their seed: mean ± standard deviation over the seeds (seeds: how many)."
)


def ci_note(interval: SceneInterval) -> str:
    """What the L1 interval column is: its level, B, and that scenes (not nodes) are resampled."""
    return (
        f"L1 {_level_pct(interval.level)} CI: percentile bootstrap over the test scenes ((dataset, scene) "
        f"drawn with replacement, B = {interval.resamples}); a seeds row averages its seeds' L1 on each "
        "draw. Intervals that do not overlap differ beyond the scenes' noise."
    )


def _notes(rows: Sequence[Row], star: str) -> list[str]:
    notes = [f"{star} {PEEK_NOTE}"] if any(r.peeks for r in rows) else []
    notes += [SEEDS_NOTE] if any(r.aggregated for r in rows) else []
    intervals = _intervals(rows)
    return notes + ([ci_note(intervals[0]), *few_scenes_note(intervals)] if intervals else [])


def interval_warning(rows: Sequence[Row]) -> str | None:
    """eval's warning when an interval of ``rows`` rests on too few test scenes (marked in the report)."""
    return few_scenes_warning(_intervals(rows))


def format_table(
    rows: Sequence[Row],
    *,
    split: str = "test",
    reference: str = "auto",
    by_type: bool | None = None,
    per_seed: bool = False,
    **_: object,
) -> str:
    """Plain-text Table 1 (fixed-width columns; text left-aligned, numbers right-aligned); with
    ``per_seed`` each seed group's per-seed rows follow its row."""
    by_type = any(r.group != ALL for r in rows) if by_type is None else by_type
    shown = with_seed_rows(rows) if per_seed else list(rows)
    header, body = _display_cells(shown, by_type)
    left = {i for i, name in enumerate(header) if name in LEFT_COLUMNS}
    widths = [max(len(c[i]) for c in [header, *body]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        out = [
            c.ljust(w) if i in left else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(out).rstrip()

    text = [_caption(split, reference), line(header), line(["-" * w for w in widths])]
    text += [line(cells) for cells in body]
    text += _notes(rows, "*")
    return "\n".join(text) + "\n"


def format_markdown(
    rows: Sequence[Row], *, split: str = "test", reference: str = "auto", per_seed: bool = False, **_: object
) -> str:
    """Markdown Table 1 with the same cells as the text table (a Group column always)."""
    header, body = _display_cells(with_seed_rows(rows) if per_seed else rows, True, star="\\*")
    align = ["---" if name in LEFT_COLUMNS else "---:" for name in header]
    text = [f"**{_caption(split, reference)}**", "", "| " + " | ".join(header) + " |"]
    text.append("| " + " | ".join(align) + " |")
    text += ["| " + " | ".join(cells) + " |" for cells in body]
    notes = _notes(rows, "\\*")
    if notes:
        text += ["", *notes]
    return "\n".join(text) + "\n"


DATA_COLUMNS = ("trained_on", "tested_on")  # eval on other data only
EXTRA_FIELDS = ("seeds", "std", "seed_rows", "l1_ci", "scene_sums", *DATA_COLUMNS)  # not plain columns
BASE_FIELDS = tuple(f.name for f in fields(Row) if f.name not in EXTRA_FIELDS)
SPREAD_COLUMNS = ("seeds", *(f"{name}_std" for name in SPREAD_FIELDS), "seed_runs")
CI_COLUMNS = ("l1_ci_lo", "l1_ci_hi", "ci_level", "ci_resamples", "ci_scenes", "ci_few_scenes")


def _plain(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v.item() if isinstance(v, np.generic) else v


def rows_as_dicts(rows: Sequence[Row]) -> list[dict]:
    """Rows as plain dicts with full-precision numbers (None for a missing value). A seed group's row
    adds ``seeds``, ``<metric>_std`` and ``seed_runs`` (its runs); a row with an L1 interval adds
    ``CI_COLUMNS`` (lo, hi: None when there was a single scene)."""
    out = []
    for row in rows:
        d = {k: _plain(getattr(row, k)) for k in BASE_FIELDS}
        if row.trained_on or row.tested_on:
            d.update({k: getattr(row, k) for k in DATA_COLUMNS})
        if row.l1_ci is not None:
            ci = row.l1_ci
            values = (ci.lo, ci.hi, ci.level, ci.resamples, ci.scenes, ci.few_scenes)
            d.update({k: _plain(v) for k, v in zip(CI_COLUMNS, values, strict=True)})
        if row.aggregated:
            d["seeds"] = list(row.seeds)
            d.update({f"{k}_std": _plain((row.std or {}).get(k)) for k in SPREAD_FIELDS})
            d["seed_runs"] = [r.run for r in row.seed_rows]
        out.append(d)
    return out


def format_csv(rows: Sequence[Row], *, per_seed: bool = False, **_: object) -> str:
    """One line per row; a seed group's row has its seeds and spread in extra columns (only when there
    is one), its per-seed rows follow it with ``per_seed``."""
    spread = any(row.aggregated for row in rows)
    buf = io.StringIO()
    columns = [*BASE_FIELDS, *(CI_COLUMNS if _intervals(rows) else ()), *(SPREAD_COLUMNS if spread else ())]
    columns += DATA_COLUMNS if any(row.trained_on or row.tested_on for row in rows) else ()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for d in rows_as_dicts(with_seed_rows(rows) if per_seed else rows):
        d = {k: " ".join(map(str, v)) if isinstance(v, list) else v for k, v in d.items()}
        writer.writerow({k: "" if d.get(k) is None else d[k] for k in columns})
    return buf.getvalue()


def format_json(rows: Sequence[Row], *, split: str = "test", reference: str = "auto", meta=None, **_) -> str:
    """The rows (a seed group's as one row with its spread) and, when there is a group, ``per_seed_rows``:
    the rows as they are without grouping."""
    body = {"split": split, "reference": reference, "note": PEEK_NOTE, **(meta or {})}
    intervals = _intervals(rows)
    if intervals:
        body["interval"] = {"level": intervals[0].level, "resamples": intervals[0].resamples}
        body["interval"]["note"] = ci_note(intervals[0])
        body["interval"]["few_scenes"] = FEW_SCENES  # rows with ci_few_scenes: fewer test scenes than this
        body["interval"]["few_scenes_note"] = " ".join(few_scenes_note(intervals)) or None
    body["rows"] = rows_as_dicts(rows)
    if any(row.aggregated for row in rows):
        body["per_seed_rows"] = rows_as_dicts(per_seed_rows(rows))
    return json.dumps(body, indent=2) + "\n"


FORMATTERS = {"table": format_table, "markdown": format_markdown, "csv": format_csv, "json": format_json}
EXTENSIONS = {"table": "txt", "markdown": "md", "csv": "csv", "json": "json"}
FORMATTERS |= {"horizons": format_horizons, "lateral": format_lateral}  # sgpred.evaluation.targets
EXTENSIONS |= {"horizons": "md", "lateral": "md"}
FORMATTERS |= ABLATION_FORMATTERS  # sgpred.evaluation.ablation: ablation, ablation-markdown, -csv, -json
EXTENSIONS |= ABLATION_EXTENSIONS
