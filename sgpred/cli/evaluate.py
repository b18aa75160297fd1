"""`sgpred eval`: every run and baseline on the test split, as the paper's Table 1."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sgpred.cli.config_options import command_signature, config_values, keyword
from sgpred.evaluation.options import EvalOptions

if TYPE_CHECKING:
    from sgpred.cli._common import AppState
    from sgpred.results import ProgressCallback, StageResult

HELP = """Score the runs and baselines on the test split and print the paper's Table 1.

Examples:

  sgpred eval --report table

  sgpred eval single recurrent15 --by type

  sgpred eval --by location --by scene   (rows per location and per scene, each with its L1 interval)

  sgpred eval --report markdown --out table1.md

  sgpred eval --report ablation   (per model: all relations, each relation dropped / alone, no edges, no edge data)

L1 and MSE (m/s², m²/s⁴) over the predicted nodes, FDE_3 = |a - a_label| * 3² / 2 (m), node counts, and the improvement over the better of Zero and Mean (train), computed on each model's own nodes. Mean (the test labels' mean, as the paper) is shown, flagged, and never the reference.

markdown / csv / json are written to --out or WORKSPACE/reports/table1.<ext> (ablation-markdown / -csv / -json to reports/ablation.<ext>; ablation, the plain ablation tables, is printed); --out - writes the report (any format) to standard output and nothing else there.

Unfinished (interrupted) runs are left out, with a note, unless --include-unfinished (their rows are then marked).

--graphs OTHER/graphs of another workspace (none of a run's scenes there) scores the runs on other data: all its scenes (--split all, the default there) or its own test split (--split test: the run's split rule applied to OTHER, e.g. its official validation list); Zero and Mean (train) are fit on each run's own training split, and the rows say which data trained and tested them.
"""

RunNames = Annotated[
    list[str] | None, typer.Argument(help="Run names or folders  [default: every run in WORKSPACE/runs]")
]
GraphsOpt = Annotated[
    Path | None,
    typer.Option(
        "--graphs",
        help="Graphs folder  [default: the graphs each run used]; another workspace's: score the runs there",
    ),
]
RunsOpt = Annotated[Path | None, typer.Option("--runs", help="Runs folder  [default: WORKSPACE/runs]")]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="Write the report here (table: also printed); - = standard output."),
]
CasesOpt = Annotated[
    Path | None, typer.Option("--cases", help="--report forecast: cases folder  [default: WORKSPACE/cases]")
]
SubmissionOpt = Annotated[
    Path | None,
    typer.Option("--submission", help="--report forecast: also write the INTERPRET submission zip here."),
]
SubmissionOfOpt = Annotated[
    str | None,
    typer.Option(
        "--submission-of",
        help="The predictor of --submission (a run, or baseline-cv-lane ...)  [default: best minFDE_6]",
    ),
]
# what eval scores and where it writes (not EvalOptions: the runs, the folders, the files)
LEADING = (
    keyword("run", RunNames),
    keyword("graphs", GraphsOpt),
    keyword("runs", RunsOpt),
)
EXTRA = (
    keyword("out", OutOpt),
    keyword("cases", CasesOpt),
    keyword("submission", SubmissionOpt),
    keyword("submission_of", SubmissionOfOpt),
)


def register(app: typer.Typer, name: str) -> None:
    app.command(name, help=HELP, no_args_is_help=False)(eval_command)


def eval_command(ctx: typer.Context, **given: Any) -> None:
    """Its options are EvalOptions' declared ones (sgpred.cli.config_options), LEADING and EXTRA."""
    from sgpred import api
    from sgpred.cli._common import reserve_stdout, state

    st = state(ctx)
    out = given["out"]
    if out is not None and str(out) == "-":
        reserve_stdout("--out -")  # the report alone on stdout; refused beside --json
    with _spinner(st) as progress:
        result = api.evaluate(
            given["run"] or (),
            workspace=st.ws,
            runs_dir=given["runs"],
            graphs=given["graphs"],
            out=out,
            cases=given["cases"],
            submission=given["submission"],
            submission_of=given["submission_of"],
            workers=st.workers,
            progress=progress,
            **config_values(EvalOptions, given),  # --split, --report, --by, ...: declared in EvalOptions
        )
    _print(result)


eval_command.__signature__ = command_signature(EvalOptions, *EXTRA, leading=LEADING)  # type: ignore[attr-defined]


def _print(result: StageResult) -> None:
    """The report (alone on stdout with --out -, its notes on stderr), else the table and the summary."""
    from sgpred.cli._common import record_result, warn

    if result.info["stdout"]:  # --out -: standard output holds the report alone; notes go to stderr
        typer.echo(result.info["text"], nl=False)
        for message in result.warnings:
            warn(message)
        record_result(result)
        return
    typer.echo(result.info["table"], nl=False)
    if "evaluation" not in result.info:  # the forecasting report
        _show_forecast(result)
        return
    _show(result, result.info["evaluation"].split)  # auto resolved


@contextlib.contextmanager
def _spinner(st: AppState) -> Iterator[ProgressCallback]:
    """A spinner naming the run being predicted; transient and terminal-only, so that an error leaves
    exactly one line on stderr."""
    import os

    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from sgpred.cli._common import error_console

    quiet = st.quiet or bool(os.environ.get("SGPRED_NO_PROGRESS")) or not error_console.is_terminal
    columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=error_console, transient=True, disable=quiet) as bar:
        spinner = bar.add_task("eval", total=None)

        def report(task: str, done: int, total: int | None, status: str = "") -> None:
            if status:
                bar.update(spinner, description=f"eval: {status}")

        yield report


def _show(result: StageResult, split: str) -> None:
    """eval's warnings (its notes) and its summary."""
    from sgpred.cli._common import show_result

    c = result.counts
    path = result.info["report_path"]
    rows = {
        "runs (models + baselines)": f"{c['models']} + {c['baselines']}",
        f"{split} graphs scored (models)": c["graphs"],
        "prediction time (s)": c["prediction_s"],
        "runs taken from the cache": c["cached"],
        "evaluation graphs/s (model)": c["graphs_per_s"],
        "evaluation graphs/s (incl. loading)": c["graphs_per_s_wall"],
        "report": str(path) if path is not None else "(stdout)",
    }
    show_result(result, "eval", rows)


def _show_forecast(result: StageResult) -> None:
    """The forecasting report's warnings and summary (predictors, cases, files written)."""
    from sgpred.cli._common import show_result

    c, info = result.counts, result.info
    rows: dict[str, object] = {
        "predictors (models + baselines)": f"{c['models']} + {c['baselines']}",
        f"{info['split']} cases (scenes)": f"{c['cases']:,} ({c['scenes']})",
        "report": str(info["report_path"]) if info["report_path"] is not None else "(printed)",
    }
    if c.get("model_cases_per_s") is not None:
        rows["model cases / s"] = c["model_cases_per_s"]
    if "submission" in info:
        sub = info["submission"]
        rows["submission"] = f"{sub['path']} ({sub['predictor']}, {sum(sub['rows'].values()):,} rows)"
    show_result(result, "eval", rows)
