"""The options of build-graphs, declared once (``sgpred.options.option``): the command's flags, the API's
keywords, their checks and the graphs manifest's params come from these fields. ``BuildParams``
(``sgpred.scene.build``) is these options plus what the stage works out (the label horizon in frames of
each dataset). Kept apart from ``sgpred.scene.build`` (pandas, pyarrow) so that ``sgpred --help`` reads
them cheaply.

The field order is the manifest's params order (``BuildParams.to_dict``), which graphs built before keep:
a new option goes last, and the command lists them in its own order (``sgpred.cli.graphs``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sgpred.options import OPTIONS_PANEL, option
from sgpred.scene.relation_params import RelationParams


def _check_node_features(value: Any, path: str | Path | None) -> None:
    from sgpred.scene.build import node_feature_groups  # lazy: keeps pandas, pyarrow off sgpred --help

    node_feature_groups(value)


def _check_horizons(value: Any, path: str | Path | None) -> None:
    from sgpred.scene.targets import parse_horizons  # lazy: keeps pandas off sgpred --help

    parse_horizons(value)


@dataclass(frozen=True)
class GraphOptions:
    """Options of graph building; made and checked as ``sgpred.scene.build.BuildParams``.

    ``node_features`` may be a comma-separated string and ``horizons`` text ("0.5,1,2,3") or numbers;
    ``BuildParams`` keeps them as tuples (group names; seconds, increasing).
    """

    max_distance: float = option(
        RelationParams.max_distance,
        "Maximum along-road distance of a relation (m).",
        panel=OPTIONS_PANEL,
        positive=True,
    )
    lat_change_only: bool = option(
        RelationParams.lat_change_only,
        "lat only between lanes with an allowed lane change.",
        panel=OPTIONS_PANEL,
    )
    # the label horizon in frames at every dataset; None: ``label_horizon`` seconds, in frames of each
    # scene's dataset (its registered frame period: 10 at 10 Hz, 25 at 25 Hz)
    delta_frames: int | None = option(
        None,
        "Label horizon in frames instead, the same at every dataset.",
        panel=OPTIONS_PANEL,
        minimum=1,
    )
    node_features: tuple[str, ...] = option(
        ("type", "speed"),
        "Comma-separated node feature groups, in order.",
        panel=OPTIONS_PANEL,
        check=_check_node_features,
    )
    allow_missing_maps: bool = option(
        False,
        "Infer lanes from the tracks where a map is missing or broken.",
        panel=OPTIONS_PANEL,
    )
    k_nearest: int | None = option(
        None,
        "Keep per node and relation type only the K nearest relations (lon: the leader first; "
        "lat: per side; int: the nearest conflict). Default: all.",
        panel=OPTIONS_PANEL,
        minimum=1,
    )
    horizons: tuple[float, ...] = option(
        (),
        "Extra label columns a@h: the speed change over each horizon, in seconds (e.g. 0.5,1,2,3; "
        "each a whole number of frames). Default: none (y stays the 1-s label).",
        panel=OPTIONS_PANEL,
        check=_check_horizons,
    )
    lateral: bool = option(
        False,
        "Also the 2-D acceleration in the participant's frame (a_lon@h, a_lat@h per horizon; "
        "1 s without --horizons) and the recorded future displacement, for ADE / FDE.",
        panel=OPTIONS_PANEL,
    )
    label_horizon: float = option(
        1.0,
        "Label horizon (s): a = dv over this time, in frames of each scene's dataset "
        "(10 at 10 Hz, 25 at 25 Hz).",
        panel=OPTIONS_PANEL,
        positive=True,
    )
