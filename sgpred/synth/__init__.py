"""Generated data in the real dataset formats, for tests and the demo (users' data cannot be shipped).

- ``sgpred.synth.interaction``: a Lanelet2 map written with lanelet2 and IDM traffic on it, as
  INTERACTION ``vehicle_tracks_000.csv`` / ``pedestrian_tracks_000.csv``.
- ``sgpred.synth.pandaset``: PandaSet-format cuboid annotations.
- ``sgpred.synth.argoverse2``: Argoverse 2 scenarios (Parquet) with their vector maps (JSON).
- ``sgpred.synth.graphs``: graph shards and graphs folders for tests of the models and training.
- ``sgpred.synth.stage``: the ``synth`` stage (``sgpred.api.synth``) over the dataset generators.

This module imports nothing heavy: the CLI reads ``DATASETS`` from it at start-up.
"""

DATASETS: tuple[str, ...] = ("interaction", "pandaset", "argoverse2")
"""The datasets ``synth`` generates: each ``sgpred.synth.<name>`` has ``StageOptions`` and ``synth_stage``,
and ``sgpred.cli.synth_<name>`` its command."""
