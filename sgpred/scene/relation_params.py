"""The relation search parameters, apart from ``sgpred.scene.relations`` (numpy, the lane graph) so that
the ``build-graphs`` command reads their defaults cheaply: ``RelationParams.max_distance`` is the one place
the 50 m is written (the CLI's ``[default: ...]``, the API's keyword and ``BuildParams`` read it)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RelationParams:
    """Relation search parameters.

    - ``max_distance`` [50 m]: maximum along-road distance of a relation (see sgpred.scene.relations)
    - ``lat_change_only`` [False]: only neighbours into which a lane change is allowed are ``lat``
    - ``fork_tolerance`` [3 m]: a CROSSING between two lanes that leave the same lane (a fork) at less
      than this from both starts is the fork itself, not a crossing of routes (diverging centerlines of
      a Lanelet2 fork often touch just after their common start); such conflicts are ignored
    - ``slack`` [10 m]: extra room in the precomputed route search for projections that lie before a
      lane's start or past its end (matching extrapolates up to a few metres); it only costs precompute
    """

    max_distance: float = 50.0
    lat_change_only: bool = False
    fork_tolerance: float = 3.0
    slack: float = 10.0
