"""The relation-type registry: the built-in layout, a plug-in type's entry checked when made, and its
finder's edges checked (one DataError naming the type) before they go into a shard."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

import sgpred.scene.relation_types as registry
from sgpred.errors import DataError, OptionError, UsageError
from sgpred.scene.relation_types import (
    BUILTIN_FEATURES,
    RelationType,
    SceneRows,
    TypeEdges,
    edge_features,
    found_edges,
    register,
    shard_types,
)


def test_the_built_in_types_give_the_shards_columns():
    assert registry.relation_names() == ("lon", "lat", "int")
    assert edge_features() == BUILTIN_FEATURES == ("lon", "lat", "int", "prob", "dist")
    assert shard_types(["lon", "lat", "int", "near", "prob", "dist", "dx"]) == ("lon", "lat", "int", "near")
    assert registry.colour("int") == "#d62728" and registry.colour("unknown") == registry.NEUTRAL_COLOUR


@pytest.mark.parametrize(
    "fields, key",
    [
        pytest.param({"name": "prob"}, "name", id="name-taken-by-an-attribute"),
        pytest.param({"name": "a b"}, "name", id="name-not-a-word"),
        pytest.param({"finder": "mod.func"}, "finder", id="finder-not-module-function"),
        pytest.param({"attributes": ("dist",)}, "attributes", id="attribute-taken"),
    ],
)
def test_an_entry_is_checked_when_made(fields, key):
    with pytest.raises(OptionError) as err:
        RelationType(**({"name": "near", "colour": "#000", "finder": "m:f"} | fields))
    assert err.value.key == key


def test_register_refuses_a_taken_name_and_a_type_without_finder(monkeypatch):
    monkeypatch.setattr(registry, "RELATION_TYPES", dict(registry.RELATION_TYPES))
    with pytest.raises(UsageError, match="already registered"):
        register(RelationType("lon", "#000", "m:f"))
    with pytest.raises(UsageError, match="needs a finder"):
        register(RelationType("near", "#000", registry.LANE_INDEX))


def _rows(frames: list[int]) -> SceneRows:
    n = len(frames)
    return SceneRows(np.asarray(frames), np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.array(["car"] * n),
                     None, None, 50.0)  # type: ignore[arg-type]  # fmt: skip


@pytest.mark.parametrize(
    "src, dst, message",
    [
        pytest.param([0], [2], "joins two frames", id="two-frames"),
        pytest.param([1], [1], "a row to itself", id="loop"),
        pytest.param([0, 0], [1, 1], "a pair twice", id="repeated-pair"),
        pytest.param([0], [9], "outside the scene", id="outside"),
    ],
)
def test_a_finders_bad_edges_are_one_data_error(monkeypatch, src, dst, message):
    module = types.ModuleType("bad_finder")
    module.find = lambda rows: TypeEdges(np.array(src), np.array(dst), np.ones(len(src)))  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "bad_finder", module)
    with pytest.raises(DataError, match=f"relation type near: .*{message}"):
        found_edges(RelationType("near", "#000", "bad_finder:find"), _rows([0, 0, 1]))


def test_a_finders_edges_come_back_sorted_with_defaults(monkeypatch):
    module = types.ModuleType("good_finder")
    module.find = lambda rows: TypeEdges(  # type: ignore[attr-defined]
        np.array([1, 0]), np.array([0, 1]), np.array([2.0, 3.0]), attributes={"dx": np.array([-1.0, 1.0])}
    )
    monkeypatch.setitem(sys.modules, "good_finder", module)
    edges = found_edges(RelationType("near", "#000", "good_finder:find", attributes=("dx",)), _rows([0, 0]))
    assert edges["src"].tolist() == [0, 1] and edges["dist"].tolist() == [3.0, 2.0]
    assert edges["dx"].tolist() == [1.0, -1.0] and edges["prob"].tolist() == [1.0, 1.0]
    assert edges["side"].tolist() == [0, 0]
