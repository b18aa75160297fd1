"""Graph density: keep, per node and relation type, only the k nearest relations (``build-graphs --k-nearest``).

The relations of :mod:`sgpred.scene.relations` are every participant ahead on the route within the
search distance (``lon``), every one on a neighbouring lane (``lat``) and every one whose route meets
(``int``): dense frames have dozens of edges per node. With ``k`` set, the tail i of each edge keeps
only its k nearest edges in each group:

- ``lon``: one group, the participants ahead (a lon edge always points forward, d > 0: the follower
  hears its leader); nearest = smallest along-road distance d, so k = 1 keeps the leader. Across a
  merge d is d(i, p) + d(p, j), as in the edge.
- ``lat``: one group per side, j on a lane to i's left and j on a lane to i's right (``Edges.side``);
  nearest = smallest |d|, the along-lane distance of j's projection (ahead or behind). k = 1 keeps the
  nearest neighbour on each side, so at most two lat edges.
- ``int``: one group; nearest = smallest d_i, i's own distance to the conflict point (what e_ij
  carries), so k = 1 keeps the conflict i meets first. Participants at the same conflict point tie on
  d_i; among them the one nearer the point (d_j, carried by the reverse edge e_ji) wins.
- a plug-in type (sgpred.scene.relation_types): one group per ``side`` its finder gives; nearest =
  smallest |d|.

Remaining ties: the more probable edge, then the lower node index (track order). Edges are dropped,
not re-weighted: the kept ones are unchanged, in the same (src, dst, type) order; the filter is per
tail, so e_ij may stay while e_ji goes.
"""

from __future__ import annotations

import numpy as np

from sgpred.scene.matching import key_runs
from sgpred.scene.relation_types import relation_types


def symmetric_codes() -> list[int]:
    """The codes of the symmetric relation types (int; sgpred.scene.relation_types)."""
    return [code for code, relation in enumerate(relation_types()) if relation.symmetric]


def reverse_distance(src: np.ndarray, dst: np.ndarray, etype: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(M,) for each edge e_ij of a symmetric type (int) the distance of the edge e_ji of that type (inf
    when there is none), 0 for the other types: for int j's own distance to the conflict point, the
    tie-break of ``nearest_mask``."""
    out = np.zeros(len(src))
    rows = np.flatnonzero(np.isin(etype, symmetric_codes()))
    if len(rows) == 0:
        return out
    n = int(max(src.max(), dst.max())) + 1
    kinds = int(etype.max()) + 1
    key = (src[rows] * n + dst[rows]) * kinds + etype[rows]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    want = (dst[rows] * n + src[rows]) * kinds + etype[rows]
    pos = np.minimum(np.searchsorted(skey, want), len(skey) - 1)
    found = skey[pos] == want
    out[rows] = np.where(found, dist[rows][order[pos]], np.inf)
    return out


def nearest_mask(
    src: np.ndarray,
    dst: np.ndarray,
    etype: np.ndarray,
    side: np.ndarray,
    dist: np.ndarray,
    prob: np.ndarray,
    k: int,
) -> np.ndarray:
    """(M,) bool: the edges that are among the k nearest of their tail's group (module docstring).

    Node indices ``src``, ``dst`` must be unique across frames (a scene's row numbers are)."""
    m = len(src)
    keep = np.zeros(m, dtype=bool)
    if m == 0:
        return keep
    kinds = int(np.max(etype)) + 1
    group = (np.asarray(src, np.int64) * kinds + etype) * 3 + (np.asarray(side, np.int64) + 1)
    tie = reverse_distance(src, dst, etype, dist)
    order = np.lexsort((dst, -prob, tie, np.abs(dist), group))
    start, size = key_runs(group[order])
    rank = np.arange(m) - np.repeat(start, size)
    keep[order[rank < k]] = True
    return keep
