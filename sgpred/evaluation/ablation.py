"""The ablation report (``sgpred eval --report ablation``): per model, what each ablated factor costs.

The runs of one *family* (the same display model, e.g. Single Step or Recurrent5, and the same options
apart from the ablated factors, on the same data) make one table. Its rows are the *variants*: the
reference (every relation type, edge data, graphs built with the default parameters) and each run
that differs from it, labelled by what differs:

- the relations it was trained with (``train --relations``): "no lon", "lat only", "no edges", ...
- ``--no-edge-data``: "no edge data" (every edge kept, its attributes zero: another ablation)
- the build parameters of the graphs it was trained on (their manifest.json): "k = 1",
  "max distance 25 m", "+heading", "+lane_position", "lat change only"

The rows come from the Table 1 rows eval builds (``sgpred.evaluation.report.build_rows``): runs that
differ only in their seed are one row there (``seed_siblings`` / ``group_seeds``), mean ± std over the
seeds, so a variant is such a row; its L1 interval is the row's scene bootstrap
(``sgpred.evaluation.uncertainty``), and the difference to the reference gets the paired interval over
the same scene draws. Zero and Mean appear once per dataset, below the tables, as reference lines.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sgpred.errors import UsageError
from sgpred.scene.relation_types import relation_names
from sgpred.training.config import train_config_of
from sgpred.training.relations import kept_types, parse_relations

if TYPE_CHECKING:
    from sgpred.evaluation.report import Row
    from sgpred.evaluation.run_results import RunResult
    from sgpred.evaluation.uncertainty import SceneInterval

TRAIN_FACTORS = ("relations", "edge_data")  # ablated training options
GRAPH_FACTORS = ("k_nearest", "max_distance", "node_features", "lat_change_only")  # ablated build params
REFERENCE_LABEL = "all relations (reference)"


@dataclass(frozen=True)
class Variant:
    """One row of a family's table: a Table 1 row (a run, or seed siblings) and what it ablates."""

    label: str
    row: Row
    factors: dict[str, Any]
    runs: tuple[str, ...]
    reference: bool = False
    l1_diff: float | None = None  # L1 - the reference's L1 (positive: worse than the reference)
    diff_ci: SceneInterval | None = None  # paired scene bootstrap of that difference


@dataclass
class Family:
    """The variants of one model on one dataset, the reference first."""

    model: str
    dataset: str
    tested_on: str = ""
    variants: list[Variant] = field(default_factory=list)
    group: str = "all"  # eval --by: the nodes of one type, location or scene (run_results.group_labels)

    @property
    def title(self) -> str:
        where = "" if self.group == "all" else f" [{self.group}]"
        return f"{self.model}, {self.dataset}{where}" + (
            f" (tested on {self.tested_on})" if self.tested_on else ""
        )

    @property
    def reference(self) -> Variant | None:
        return next((v for v in self.variants if v.reference), None)


# -------------------------------------------------------------------------------------------- factors


def graph_params(graphs_path: str | None, cache: dict[str, dict[str, Any] | None]) -> dict[str, Any] | None:
    """The build parameters recorded in a graphs folder's manifest.json (info.params, else params);
    None when it cannot be read (then the defaults are assumed, with a note)."""
    if graphs_path is None:
        return None
    if graphs_path not in cache:
        try:
            manifest = json.loads((Path(graphs_path) / "manifest.json").read_text())
            info = manifest.get("info") or {}
            params = info.get("params") if isinstance(info.get("params"), dict) else manifest.get("params")
            cache[graphs_path] = (
                {**params, "_inputs": manifest.get("inputs")} if isinstance(params, dict) else None
            )
        except (OSError, ValueError):
            cache[graphs_path] = None
    return cache[graphs_path]


def default_graph_params() -> dict[str, Any]:
    from sgpred.scene.build import BuildParams  # lazy: keeps pandas, pyarrow off sgpred --help

    return {"k_nearest": None, **BuildParams().to_dict()}


def factors_of(config: Mapping[str, Any], params: Mapping[str, Any] | None) -> dict[str, Any]:
    """The ablated factors of a run: its relations (canonical) and edge data, its graphs' parameters."""
    train = train_config_of(config)
    defaults = default_graph_params()
    params = params or {}
    out: dict[str, Any] = {
        "relations": parse_relations(train.relations),
        "edge_data": train.edge_data is not False,
    }
    for key in GRAPH_FACTORS:
        value = params.get(key, defaults.get(key))
        out[key] = list(value) if isinstance(value, list | tuple) else value
    return out


def family_key(row: Row, config: Mapping[str, Any], params: Mapping[str, Any] | None) -> str:
    """What the runs of one table share: the display model, dataset and test data, every training
    option but the seed, runtime fields and the ablated ones, and the graphs' other parameters and
    inputs (the same recordings)."""
    body = train_config_of(config).learned("seed", *TRAIN_FACTORS)
    defaults = default_graph_params()  # a parameter at its default counts as absent (older manifests)
    others = {
        k: v
        for k, v in (params or {}).items()
        if k not in GRAPH_FACTORS and not (k in defaults and _same(v) == _same(defaults[k]))
    }
    return json.dumps(
        [family_model(config), row.dataset, row.tested_on, body, others],
        sort_keys=True,
        default=str,
    )


def family_model(config: Mapping[str, Any]) -> str:
    """The display model without the ablations ("Single Step", not "Single Step (no edge data)")."""
    from sgpred.evaluation.run_results import display_model_name  # lazy: keeps pandas off sgpred --help

    return display_model_name(replace(train_config_of(config), edge_data=True))


def relations_label(relations: str | None) -> str:
    """ "no lon", "lat only", "no edges" for a canonical relations value; "" for all types."""
    kept = kept_types(relations)
    if not kept:
        return "no edges"
    if len(kept) == 1:
        return f"{kept[0]} only"
    return ", ".join(f"no {t}" for t in relation_names() if t not in kept)


def relation_order() -> tuple[str, ...]:
    """The relation variants' labels in table order: "no lon", "no lat", ..., "lon only", ..., "no edges"."""
    names = relation_names()
    return (*(f"no {t}" for t in names), *(f"{t} only" for t in names), "no edges")


def _graph_changed(factors: Mapping[str, Any]) -> bool:
    defaults = default_graph_params()
    return any(_same(factors[k]) != _same(defaults.get(k)) for k in GRAPH_FACTORS)


def _same(value: Any) -> Any:
    return list(value) if isinstance(value, list | tuple) else value


def variant_label(factors: Mapping[str, Any]) -> str:
    """What a variant changes, in words ("" for the reference)."""
    defaults = default_graph_params()
    relations = relations_label(factors["relations"])
    parts = [relations] if relations else []
    if not factors["edge_data"]:
        parts.append("no edge data")
    if factors["k_nearest"] is not None:
        parts.append(f"k = {factors['k_nearest']}")
    if factors["max_distance"] != defaults["max_distance"]:
        parts.append(f"max distance {float(factors['max_distance']):g} m")
    groups, default_groups = list(factors["node_features"]), list(defaults["node_features"])
    parts += [f"+{g}" for g in groups if g not in default_groups]
    parts += [f"-{g}" for g in default_groups if g not in groups]
    if factors["lat_change_only"] and not defaults["lat_change_only"]:
        parts.append("lat change only")
    return ", ".join(parts)


def _sort_key(v: Variant) -> tuple:
    """The reference, the relation variants (in ``relation_order``), no edge data, then the graph variants
    (k descending, max distance descending)."""
    f = v.factors
    relations = relations_label(f["relations"])
    order = relation_order()
    relation = order.index(relations) if relations in order else -1
    k = f["k_nearest"] if f["k_nearest"] is not None else math.inf
    graph = (-k, -float(f["max_distance"]), v.label)
    return (not v.reference, _graph_changed(f), not f["edge_data"], relation, graph, -len(v.runs))


# ------------------------------------------------------------------------------------------- families


@dataclass
class Ablation:
    """The report's content: the families' tables, the baseline rows (per dataset), notes."""

    families: list[Family]
    baselines: list[Row]
    notes: list[str]
    interval: SceneInterval | None = None  # a row's L1 interval: the level and B of them all


def _row_runs(row: Row) -> tuple[str, ...]:
    return tuple(s.run for s in row.seed_rows) if row.aggregated and row.seed_rows else (row.run,)


def build_ablation(rows: Sequence[Row], results: Sequence[RunResult] | None) -> Ablation:
    """The families of the Table 1 ``rows`` of ``results`` (one per group: all, and with eval --by each
    type, location or scene), and the baseline rows."""
    if results is None:
        raise UsageError("the ablation report needs the evaluated runs (results=...)")
    models = {r.run: r for r in results if r.kind == "model"}
    cache: dict[str, dict[str, Any] | None] = {}
    families: dict[str, Family] = {}
    baselines: list[Row] = []
    unread: list[str] = []
    for row in rows:
        runs = _row_runs(row)
        if not all(run in models for run in runs):
            baselines += [row]
            continue
        config = models[runs[0]].config
        graphs = config.get("graphs")
        params = graph_params(graphs.get("path") if isinstance(graphs, dict) else None, cache)
        unread += [] if params is not None else [runs[0]]
        family = families.setdefault(
            json.dumps([family_key(row, config, params), row.group]),
            Family(family_model(config), row.dataset, row.tested_on, group=row.group),
        )
        factors = factors_of(config, params)
        label = variant_label(factors)
        family.variants.append(Variant(label or REFERENCE_LABEL, row, factors, runs, reference=not label))
    notes = (
        [f"graphs manifest unreadable, default build parameters assumed: {', '.join(unread)}"]
        if unread
        else []
    )
    interval = next((r.l1_ci for r in rows if r.l1_ci is not None), None)
    return Ablation([_finish(f) for f in families.values()], _once(baselines), notes, interval)


def _once(baselines: Sequence[Row]) -> list[Row]:
    """Each baseline once per dataset: the sets of the variants' graphs (fit on each one's training
    split) score the same nodes and labels, so where all of a baseline's rows agree, one stands for
    them, named without its set; where they differ, every one stays."""
    import re

    groups: dict[tuple[str, str, str], list[Row]] = {}
    for row in baselines:
        groups.setdefault((row.dataset, row.group, re.sub(r" \[.*\]$", "", row.model)), []).append(row)
    out: list[Row] = []
    for (_, _, name), members in groups.items():
        same = len({(r.n, r.l1, r.mse, r.fde3) for r in members}) == 1
        out += [replace(members[0], model=name)] if same else members
    return out


def _finish(family: Family) -> Family:
    """The variants sorted (reference first), told apart where labels repeat, with their difference to
    the reference (the first reference variant: the one with most seeds)."""
    variants = sorted(family.variants, key=_sort_key)
    seen: dict[str, int] = {}
    for v in variants:
        seen[v.label] = seen.get(v.label, 0) + 1
    ref = next((v for v in variants if v.reference), None)
    out = []
    for v in variants:
        label = f"{v.label} [{v.row.run}]" if seen[v.label] > 1 else v.label
        diff = None if ref is None else v.row.l1 - ref.row.l1
        ci = None if ref is None or v is ref else _diff_interval(v.row, ref.row)
        out.append(Variant(label, v.row, v.factors, v.runs, v is ref, diff, ci))
    family.variants = out
    return family


def _diff_interval(row: Row, ref: Row) -> SceneInterval | None:
    """The paired scene bootstrap of L1(row) - L1(ref), with the B and level of the rows' intervals;
    None without intervals or where the two were tested on different scenes."""
    from sgpred.evaluation.uncertainty import difference_interval  # lazy: keeps pandas off sgpred --help

    if ref.l1_ci is None or not row.scene_sums or not ref.scene_sums:
        return None
    try:
        return difference_interval(
            row.scene_sums, ref.scene_sums, n=ref.l1_ci.resamples, level=ref.l1_ci.level
        )
    except ValueError:
        return None


# -------------------------------------------------------------------------------------------- formats

HEADER = ("variant", "runs", "L1", "MSE", "FDE_3", "ΔL1", "L1 CI", "ΔL1 CI", "nodes")


def _header(report: Ablation) -> list[str]:
    """HEADER with the intervals' level ("L1 95% CI")."""
    ci = report.interval
    level = "" if ci is None else f"{ci.level * 100:g}% "
    return [h.replace(" CI", f" {level}CI") if h.endswith(" CI") else h for h in HEADER]


def _num(x: float | None, sd: float | None = None, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return ""
    return f"{x:.{digits}f}" + ("" if sd is None or not math.isfinite(sd) else f" ± {sd:.{digits}f}")


def _interval(ci: SceneInterval | None, signed: bool = False) -> str:
    if ci is None:
        return ""
    if ci.degenerate:
        return f"{ci.scenes} scene{'' if ci.scenes == 1 else 's'}"
    from sgpred.evaluation.uncertainty import few_mark  # lazy: keeps pandas off sgpred --help

    fmt = "+.3f" if signed else ".3f"
    return f"[{ci.lo:{fmt}}, {ci.hi:{fmt}}]{few_mark(ci)}"


def _cells(label: str, row: Row, runs: str, diff: float | None, diff_ci: SceneInterval | None) -> list[str]:
    sd = row.std or {}
    return [
        label,
        runs,
        _num(row.l1, sd.get("l1")),
        _num(row.mse, sd.get("mse")),
        _num(row.fde3, sd.get("fde3")),
        "" if diff is None else f"{diff:+.3f}",
        _interval(row.l1_ci),
        _interval(diff_ci, signed=True),
        str(row.n),
    ]


def _tables(report: Ablation) -> list[tuple[str, list[list[str]]]]:
    """(title, body cells) per family, then one "Baselines" table per dataset."""
    out = []
    for f in report.families:
        body = [_cells(v.label, v.row, str(len(v.runs)), v.l1_diff, v.diff_ci) for v in f.variants]
        out.append((f.title, body))
    for dataset, group in dict.fromkeys((b.dataset, b.group) for b in report.baselines):
        rows = [b for b in report.baselines if (b.dataset, b.group) == (dataset, group)]
        title = f"Baselines, {dataset}" + ("" if group == "all" else f" [{group}]")
        out.append((title, [_cells(b.model + "*" * b.peeks, b, "", None, None) for b in rows]))
    return out


def _all_intervals(report: Ablation) -> list[SceneInterval]:
    """Every interval the report shows: the variants' and their differences', the baselines'."""
    rows = [v.row for f in report.families for v in f.variants] + list(report.baselines)
    diffs = [v.diff_ci for f in report.families for v in f.variants]
    return [ci for ci in [*(r.l1_ci for r in rows), *diffs] if ci is not None]


def _notes(report: Ablation) -> list[str]:
    from sgpred.evaluation.run_results import PEEK_NOTE  # lazy: keeps pandas off sgpred --help
    from sgpred.evaluation.uncertainty import few_scenes_note  # lazy: keeps pandas off sgpred --help

    out = [
        "L1, MSE, FDE_3: mean ± std over seeds (runs: how many); ΔL1: L1 - the reference's L1 "
        "(positive: the variant is worse)."
    ]
    ci = report.interval
    if ci is not None:
        out.append(
            f"L1 CI: {ci.level * 100:g}% scene bootstrap (B = {ci.resamples}); ΔL1 CI: paired, the same "
            "scene draws for variant and reference (excluding 0: a difference beyond the scenes' noise)."
        )
    out += few_scenes_note(_all_intervals(report))
    if not any(f.reference for f in report.families):
        out.append(
            f"no family has a reference run ({REFERENCE_LABEL}: every relation, edge data, default graphs)."
        )
    out += [f"* {PEEK_NOTE}"] if any(b.peeks for b in report.baselines) else []
    return out + report.notes


def format_text(rows: Sequence[Row], *, split: str = "test", results=None, **_: object) -> str:
    """The ablation tables in fixed-width columns (text left, numbers right)."""
    report = build_ablation(rows, results)
    text = [f"Ablation ({split} split)"]
    header = _header(report)
    for title, body in _tables(report):
        widths = [max(len(c[i]) for c in [header, *body]) for i in range(len(header))]
        text += ["", title, *(_line(c, widths) for c in [header, ["-" * w for w in widths], *body])]
    return "\n".join([*text, "", *_notes(report)]) + "\n"


def _line(cells: Sequence[str], widths: Sequence[int]) -> str:
    out = [c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))]
    return "  ".join(out).rstrip()


def format_markdown(rows: Sequence[Row], *, split: str = "test", results=None, **_: object) -> str:
    """The ablation tables in Markdown, one per family and the baselines'."""
    report = build_ablation(rows, results)
    text = [f"**Ablation ({split} split)**"]
    for title, body in _tables(report):
        text += ["", f"*{title}*", "", "| " + " | ".join(_header(report)) + " |"]
        text.append("| " + " | ".join(["---"] + ["---:"] * (len(HEADER) - 1)) + " |")
        text += ["| " + " | ".join(c.replace("*", "\\*") for c in cells) + " |" for cells in body]
    return "\n".join([*text, "", *(n.replace("*", "\\*") for n in _notes(report))]) + "\n"


def _plain(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x.item() if hasattr(x, "item") else x


def _ci_list(ci: SceneInterval | None) -> list[float | None] | None:
    return None if ci is None else [_plain(ci.lo), _plain(ci.hi)]


def variant_dicts(report: Ablation) -> list[dict[str, Any]]:
    """One plain dict per variant and per baseline line (full precision; None where missing)."""
    out: list[dict[str, Any]] = []
    for f in report.families:
        for v in f.variants:
            head: dict[str, Any] = {
                "family": f.model,
                "dataset": f.dataset,
                "group": f.group,
                "tested_on": f.tested_on,
                "variant": v.label,
            }
            head |= {"reference": v.reference, "runs": list(v.runs), "seeds": list(v.row.seeds)}
            diff = {"l1_diff": _plain(v.l1_diff), "l1_diff_ci": _ci_list(v.diff_ci)}
            out.append(head | _metric_dict(v.row) | diff | v.factors)
    for b in report.baselines:
        head = {"family": "baselines", "dataset": b.dataset, "group": b.group, "tested_on": b.tested_on}
        head["variant"] = b.model
        out.append(head | {"runs": [b.run], "peeks": b.peeks} | _metric_dict(b))
    return out


def _metric_dict(row: Row) -> dict[str, Any]:
    sd = row.std or {}
    ci = row.l1_ci
    return {
        "n": row.n,
        **{k: _plain(getattr(row, k)) for k in ("l1", "mse", "fde3")},
        **{f"{k}_std": _plain(sd.get(k)) for k in ("l1", "mse", "fde3")},
        "l1_ci": _ci_list(ci),
        "ci_level": None if ci is None else ci.level,
        "ci_resamples": None if ci is None else ci.resamples,
        "ci_scenes": None if ci is None else ci.scenes,
        "ci_few_scenes": None if ci is None else ci.few_scenes,
    }


def format_json(rows: Sequence[Row], *, split: str = "test", results=None, meta=None, **_: object) -> str:
    """``families``: each family's variants (factors, metrics, intervals); ``baselines``; ``report_notes``."""
    report = build_ablation(rows, results)
    entries = variant_dicts(report)
    families: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for e in entries:
        if e["family"] != "baselines":
            families.setdefault((e["family"], e["dataset"], e["group"], e["tested_on"]), []).append(e)
    body: dict[str, Any] = {"report": "ablation", "split": split, **(meta or {})}
    body["families"] = [
        {"model": m, "dataset": d, "group": g, "tested_on": t, "variants": v}
        for (m, d, g, t), v in families.items()
    ]
    body["baselines"] = [e for e in entries if e["family"] == "baselines"]
    body["report_notes"] = _notes(report)
    return json.dumps(body, indent=2, default=str) + "\n"


CSV_COLUMNS = (
    "family", "dataset", "tested_on", "variant", "reference", "runs", "seeds", "n", "l1", "l1_std", "mse",
    "mse_std", "fde3", "fde3_std", "l1_diff", "l1_ci", "l1_diff_ci", "ci_level", "ci_resamples",
    "ci_scenes", "ci_few_scenes", "group",
    *TRAIN_FACTORS, *GRAPH_FACTORS,
)  # fmt: skip


def format_csv(rows: Sequence[Row], *, results=None, **_: object) -> str:
    """One line per variant and baseline; lists (runs, seeds, intervals, node features) space-separated."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for e in variant_dicts(build_ablation(rows, results)):
        flat = {
            k: " ".join("" if x is None else str(x) for x in v) if isinstance(v, list) else v
            for k, v in e.items()
        }
        writer.writerow({k: "" if flat.get(k) is None else flat[k] for k in CSV_COLUMNS})
    return buf.getvalue()


Formatter = Callable[..., str]
ABLATION_FORMATTERS: dict[str, Formatter] = {
    "ablation": format_text,
    "ablation-markdown": format_markdown,
    "ablation-csv": format_csv,
    "ablation-json": format_json,
}
ABLATION_EXTENSIONS = {
    "ablation": "txt",
    "ablation-markdown": "md",
    "ablation-csv": "csv",
    "ablation-json": "json",
}
REPORT_STEM = "ablation"  # WORKSPACE/reports/ablation.<ext>


def printed_table(report: str, text: str, rows: Sequence[Row], *, split: str, results: Any) -> str | None:
    """What eval prints for an ablation ``report``: its plain-text tables (``text`` itself for
    ``ablation``); None for the other reports (eval prints Table 1)."""
    if report not in ABLATION_FORMATTERS:
        return None
    return text if report == "ablation" else format_text(rows, split=split, results=results)


def report_stem(report: str) -> str:
    """The name of the report file in WORKSPACE/reports: ablation.<ext>, or Table 1's table1.<ext>."""
    return REPORT_STEM if report in ABLATION_FORMATTERS else "table1"
