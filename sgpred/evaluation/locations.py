"""Where a scene was recorded (its *location*), for ``sgpred eval --by location``.

A location is the place whose traffic a scene shows, the unit that a leave-one-location-out experiment
holds out and that eval's note on other data counts:

- INTERACTION: the map (``DR_USA_Roundabout_FT``); recordings are the scenes ``<location>_<NNN>``
  (``convert`` names them so, sgpred.datasets.interaction), v1.2 multi-agent cases
  ``<location>_<split>_case<N>``.
- Argoverse 2: the city of the scenario (the track table's ``location``, e.g. ``PIT``); the scene ids
  (scenario uuids) do not name it, so it comes from the graphs' index (``location`` column, which
  build-graphs writes); graphs built before hold none and every scenario is its own location
  until they are rebuilt (``build-graphs --force``).
- PandaSet: the recordings carry no location (San Francisco and the El Camino Real, not told apart in
  the data): all its scenes are one location, ``pandaset``.

Order of sources: the graphs index's ``location`` (the track table's, when not empty), else the scene id
less its trailing number and v1.2 split suffix (``location_from_scene_id``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import pandas as pd

from sgpred.errors import SgpredError

LOCATION = "location"  # the column of a graphs index and of eval's prediction tables
_NUMBERED = re.compile(r"^(?P<stem>.+?)_(?:case)?\d+$")
_V12_SPLIT = re.compile(r"_(?:train|val|test|obs)$")


def location_from_scene_id(scene: str) -> str:
    """The location a scene id names: ``DR_USA_Roundabout_FT_012`` -> ``DR_USA_Roundabout_FT``,
    ``DR_CHN_Merging_ZS0_val_case7`` -> ``DR_CHN_Merging_ZS0``, ``pandaset_001`` -> ``pandaset``; an id
    without a trailing number (an Argoverse 2 uuid) is its own."""
    match = _NUMBERED.match(scene)
    stem = match["stem"] if match else scene
    return _V12_SPLIT.sub("", stem) or stem


def index_locations(index: pd.DataFrame) -> dict[str, str]:
    """scene -> location of a graphs index (its ``location`` column where not empty, else the id's)."""
    first = index.drop_duplicates("scene")
    scenes = first["scene"].astype(str).tolist()
    recorded = (
        first[LOCATION].fillna("").astype(str).tolist() if LOCATION in first.columns else [""] * len(scenes)
    )
    return {s: loc or location_from_scene_id(s) for s, loc in zip(scenes, recorded, strict=True)}


def graphs_locations(folders: Iterable[str | Path]) -> dict[str, str]:
    """scene -> location over the graphs folders given (those that cannot be read are left out: their
    scenes get the location their id names)."""
    from sgpred.scene.reader import open_graphs  # lazy: keeps torch out of this module's import

    out: dict[str, str] = {}
    for folder in dict.fromkeys(str(Path(f)) for f in folders):
        try:
            out.update(index_locations(open_graphs(folder).index))
        except (SgpredError, OSError):
            continue
    return out


def add_locations(preds: pd.DataFrame, known: Mapping[str, str]) -> None:
    """Give a prediction table its ``location`` column (in place): ``known``'s, else the scene id's."""
    scenes = preds["scene"].astype(str)
    unique = scenes.unique()
    lookup = {s: known.get(s) or location_from_scene_id(s) for s in unique}
    preds[LOCATION] = scenes.map(lookup).astype(str)


def locations_of(preds: pd.DataFrame) -> pd.Series:
    """The location of each row of a prediction table (its column, else from the scene ids)."""
    if LOCATION in preds.columns:
        return preds[LOCATION].astype(str)
    scenes = preds["scene"].astype(str)
    return scenes.map({s: location_from_scene_id(s) for s in scenes.unique()})
