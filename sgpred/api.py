"""The Python API: one function per stage, named as the CLI stages, for notebooks, scripts and engines.

Each function takes a workspace (a path, a ``Workspace`` or None for ``$SGPRED_WORKSPACE`` /
``./sgpred-work``) and typed keyword options, runs the stage (or skips it when its inputs, parameters and
outputs are unchanged, unless ``force``), and returns a ``StageResult``. Progress goes to the optional
``progress`` callback (``sgpred.results.ProgressCallback``), never to the terminal; bad input raises a
``sgpred.errors.SgpredError`` subclass naming the file, row or key.

    from sgpred import api

    api.synth("interaction", "work/raw", recordings=4)
    api.convert("interaction", "work/raw", workspace="work")
    api.build_graphs(workspace="work")
    run = api.train(workspace="work", model="single", epochs=5)
    report = api.evaluate(workspace="work", report="markdown")
    print(report.info["text"])

The stage code lives in the stage libraries (``sgpred.datasets``, ``sgpred.dedup``, ``sgpred.scene``,
``sgpred.training``, ``sgpred.evaluation``, ``sgpred.render``, ``sgpred.synth``); this module only names
the entry points and imports each library when its stage is called, so importing it is cheap.
"""

from __future__ import annotations

from pathlib import Path

from sgpred.results import ProgressCallback, StageResult
from sgpred.workspace import Workspace

__all__ = [
    "ProgressCallback",
    "StageResult",
    "Workspace",
    "baselines",
    "build_graphs",
    "convert",
    "dedup",
    "evaluate",
    "render",
    "synth",
    "train",
]

WorkspaceLike = str | Path | Workspace | None
