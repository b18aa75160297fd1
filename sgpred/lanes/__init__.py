"""Lane graphs: from Lanelet2 maps (lanelet2_map.py), Argoverse 2 vector maps (argoverse2_map.py), or
inferred from trajectories (inferred.py). ``load_map(path)`` picks the builder by the map's file type."""

from __future__ import annotations

from pathlib import Path

from sgpred.lanes.argoverse2_map import is_argoverse2_map, load_argoverse2_map
from sgpred.lanes.graph import ConflictKind, LaneGraph
from sgpred.lanes.lanelet2_map import load_lanelet2_map

__all__ = ["ConflictKind", "LaneGraph", "load_map"]


def load_map(path: str | Path, cache_dir: str | Path | None = None) -> LaneGraph:
    """The lane graph of a map file: an AV2 vector map (``*.json``) or a Lanelet2 map (``*.osm``), cached
    in ``cache_dir`` when given. The builders are imported only when asked (lanelet2 is heavy)."""
    cache = None if cache_dir is None else Path(cache_dir)
    if is_argoverse2_map(path):
        return load_argoverse2_map(path, cache)

    return load_lanelet2_map(path, cache_dir=cache)
