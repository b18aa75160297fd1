"""Rows of the paper's Table 1 from prediction tables, and their text / Markdown / CSV / JSON forms.

A prediction table has the columns of ``sgpred.training.predict.PREDICTION_COLUMNS`` (one row per predicted
node). Each row of the report is one (model, dataset, group): L1, MSE, FDE_3 and the node count, plus the
improvement in percent over the *better baseline*:

    improvement = (baseline - model) / baseline * 100      (positive: the model is better)

where "baseline" is, per metric, the lower error of Zero and Mean (train) computed *on the model's own
nodes* (so a run that predicts a subset of the baselines' nodes is still compared like with like). Mean
(the test labels' mean, as in the paper) is shown, flagged, but never used as the reference because it
peeks at the answers. ``reference`` can force one baseline instead.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np
import pandas as pd

from sgpred.evaluation.baselines import BY_KEY, apply_constant
from sgpred.evaluation.metrics import ALL, MetricAccumulator, Metrics

DATASET_NAMES = {"interaction": "INTERACTION", "pandaset": "PandaSet", "argoverse2": "Argoverse 2"}
REFERENCES = ("auto", "zero", "mean-train", "mean")
AUTO_REFERENCE = ("zero", "mean-train")
PEEK_NOTE = (
    "Mean uses the test labels' mean (as the paper does): it peeks at the answers and is never the reference."
)


@dataclass
class RunResult:
    """One evaluated run: its predictions on the split and how long predicting took."""

    run: str  # folder name
    model: str  # display name
    kind: str  # "model" or "baseline"
    preds: pd.DataFrame
    seconds: float = 0.0
    baseline: str | None = None  # baseline key for kind == "baseline"
    constant: dict[str, float] = field(default_factory=dict)  # baseline constant per dataset
    refs: dict[str, dict[str, float]] = field(default_factory=dict)  # model: matching baselines' constants
    wall_seconds: float = 0.0  # including reading graphs and checkpoint
    set_label: str = ""  # baseline: which baseline set (folder suffix, or "fit for <run>")
    cached: bool = False  # predictions (and their timing) came from eval's cache

    @property
    def graphs(self) -> int:
        return int(self.preds[["dataset", "scene", "frame"]].drop_duplicates().shape[0])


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


def display_model_name(config: Mapping) -> str:
    """The paper's name for a model run's config: Single Step, Single Step (no edge data), RecurrentT.

    Options beyond the paper's (another layer, more message-passing steps) are appended in brackets.
    """
    model = str(config.get("model", "?"))
    if model == "single":
        name = "Single Step"
    elif model == "recurrent":
        name = f"Recurrent{config.get('seq', '?')}"
    else:
        name = model
    extra = []
    if config.get("no_edge_data") or config.get("edge_data") is False:
        extra.append("no edge data")
    conv = config.get("conv")
    if conv and conv != "nnconv":
        extra.append(str(conv))
    steps = config.get("steps")
    if steps not in (None, 1):
        extra.append(f"{steps} steps")
    stride = config.get("stride")
    if model == "recurrent" and stride not in (None, 1):
        extra.append(f"stride {stride}")
    return f"{name} ({', '.join(extra)})" if extra else name


def metrics_by_group(preds: pd.DataFrame, by_type: bool) -> dict[tuple[str, str], Metrics]:
    """(dataset, group) -> Metrics; groups are ``all`` and, with ``by_type``, types and ego/others."""
    out: dict[tuple[str, str], Metrics] = {}
    for dataset, part in preds.groupby("dataset", sort=True):
        acc = MetricAccumulator()
        acc.update(
            part["pred"].to_numpy(),
            part["label"].to_numpy(),
            agent_type=part["agent_type"].to_numpy() if by_type else None,
            is_ego=part["is_ego"].to_numpy() if by_type else None,
        )
        for group, m in acc.results().items():
            out[(str(dataset), group)] = m
    return out


def _order_key(r: RunResult) -> tuple:
    if r.kind == "baseline":
        return (2, r.set_label, ["mean", "mean-train", "zero"].index(r.baseline))
    name = r.model
    if name.startswith("Single Step"):
        return (0, 0, name != "Single Step", name, r.run)
    if name.startswith("Recurrent"):
        digits = "".join(ch for ch in name[len("Recurrent") :].split(" ")[0] if ch.isdigit())
        return (0, 1, int(digits or 0), name, r.run)
    return (1, 0, name, r.run)


def _improvement(model: float, ref: float) -> float | None:
    if not (math.isfinite(model) and math.isfinite(ref)) or ref == 0:
        return None
    return (ref - model) / ref * 100.0


def build_rows(results: Sequence[RunResult], *, by_type: bool = False, reference: str = "auto") -> list[Row]:
    """Report rows in Table 1 order (per dataset: models, then Mean, Mean (train), Zero).

    A model's improvement is computed against its ``refs`` (the constants of the baselines matched to
    it) applied to the model's own nodes, per metric and group.
    """
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}")
    candidates = AUTO_REFERENCE if reference == "auto" else (reference,)
    rows: list[Row] = []
    for r in sorted(results, key=_order_key):
        ours = metrics_by_group(r.preds, by_type)
        refs = {
            k: metrics_by_group(apply_constant(r.preds, r.refs[k]), by_type)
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
                    dataset=DATASET_NAMES.get(dataset, dataset),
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
                    peeks=r.kind == "baseline" and BY_KEY[r.baseline].peeks,
                )
            )
    seen: dict[tuple[str, str, str], int] = {}
    for row in rows:
        seen[(row.model, row.dataset, row.group)] = seen.get((row.model, row.dataset, row.group), 0) + 1
    rows = [
        replace(row, model=f"{row.model} [{row.run}]")
        if seen[(row.model, row.dataset, row.group)] > 1
        else row
        for row in rows
    ]
    dataset_rank = {name: i for i, name in enumerate(DATASET_NAMES.values())}
    rows.sort(key=lambda row: (dataset_rank.get(row.dataset, len(dataset_rank)), row.dataset))  # stable
    return rows


# ---------------------------------------------------------------------------------------------- formats


def _num(x: float | None, digits: int = 3) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(x: float | None) -> str:
    return "" if x is None else f"{x:+.1f}%"


def _ref(row: Row) -> str:
    if not row.l1_reference and not row.mse_reference:
        return ""
    if row.l1_reference == row.mse_reference:
        return row.l1_reference
    return f"{row.l1_reference} / {row.mse_reference}"


def _display_cells(rows: Sequence[Row], by_type: bool, star: str = "*") -> tuple[list[str], list[list[str]]]:
    header = ["Model", "Dataset"] + (["Group"] if by_type else [])
    header += ["L1", "MSE", "FDE_3", "L1 impr.", "MSE impr.", "vs", "nodes"]
    body = []
    for row in rows:
        cells = [row.model + (star if row.peeks else ""), row.dataset] + ([row.group] if by_type else [])
        cells += [_num(row.l1), _num(row.mse), _num(row.fde3)]
        cells += [_pct(row.l1_improvement_pct), _pct(row.mse_improvement_pct), _ref(row), str(row.n)]
        body.append(cells)
    return header, body


def _caption(split: str, reference: str) -> str:
    ref = "the better of Zero and Mean (train)" if reference == "auto" else BY_KEY[reference].name
    return f"Table 1 ({split} split): improvement over {ref}, per metric, on each model's nodes"


def format_table(
    rows: Sequence[Row],
    *,
    split: str = "test",
    reference: str = "auto",
    by_type: bool | None = None,
    **_: object,
) -> str:
    """Plain-text Table 1 (fixed-width columns; text left-aligned, numbers right-aligned)."""
    by_type = any(r.group != ALL for r in rows) if by_type is None else by_type
    header, body = _display_cells(rows, by_type)
    left = {0, 1} | ({2} if by_type else set()) | {len(header) - 2}
    widths = [max(len(c[i]) for c in [header, *body]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        out = [
            c.ljust(w) if i in left else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(out).rstrip()

    text = [_caption(split, reference), line(header), line(["-" * w for w in widths])]
    text += [line(cells) for cells in body]
    if any(r.peeks for r in rows):
        text.append("* " + PEEK_NOTE)
    return "\n".join(text) + "\n"


def format_markdown(rows: Sequence[Row], *, split: str = "test", reference: str = "auto", **_: object) -> str:
    """Markdown Table 1 with the same cells as the text table (a Group column always)."""
    header, body = _display_cells(rows, True, star="\\*")
    align = ["---" if i in (0, 1, 2, 8) else "---:" for i in range(len(header))]
    text = [f"**{_caption(split, reference)}**", "", "| " + " | ".join(header) + " |"]
    text.append("| " + " | ".join(align) + " |")
    text += ["| " + " | ".join(cells) + " |" for cells in body]
    if any(r.peeks for r in rows):
        text += ["", "\\* " + PEEK_NOTE]
    return "\n".join(text) + "\n"


def rows_as_dicts(rows: Sequence[Row]) -> list[dict]:
    """Rows as plain dicts with full-precision numbers (None for a missing value)."""
    out = []
    for row in rows:
        d = asdict(row)
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
            elif isinstance(v, np.generic):
                d[k] = v.item()
        out.append(d)
    return out


def format_csv(rows: Sequence[Row], **_: object) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=[f.name for f in fields(Row)], lineterminator="\n")
    writer.writeheader()
    for d in rows_as_dicts(rows):
        writer.writerow({k: "" if v is None else v for k, v in d.items()})
    return buf.getvalue()


def format_json(rows: Sequence[Row], *, split: str = "test", reference: str = "auto", meta=None, **_) -> str:
    body = {"split": split, "reference": reference, "note": PEEK_NOTE, **(meta or {})}
    body["rows"] = rows_as_dicts(rows)
    return json.dumps(body, indent=2) + "\n"


FORMATTERS = {"table": format_table, "markdown": format_markdown, "csv": format_csv, "json": format_json}
EXTENSIONS = {"table": "txt", "markdown": "md", "csv": "csv", "json": "json"}
