"""Generated data in the real dataset formats, for tests and the demo (users' data cannot be shipped).

- ``sgpred.synth.interaction``: a Lanelet2 map written with lanelet2 and IDM traffic on it, as
  INTERACTION ``vehicle_tracks_000.csv`` / ``pedestrian_tracks_000.csv``.
- ``sgpred.synth.pandaset``: PandaSet-format cuboid annotations.
- ``sgpred.synth.argoverse2``: Argoverse 2 scenarios (Parquet) with their vector maps (JSON).
- ``sgpred.synth.graphs``: graph shards and graphs folders for tests of the models and training.
- ``sgpred.synth.stage``: the ``synth`` stage (``sgpred.api.synth``) over the dataset generators.

Which dataset has which generator (and command, ``sgpred.cli.synth_<name>``) is the dataset registry's
``DatasetSpec.synth`` / ``synth_cli`` (sgpred.datasets); ``sgpred.datasets.synth_names()`` lists them.
"""
