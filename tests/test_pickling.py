"""Results cross process boundaries (the study runner's pool, the case cache): they must pickle.

Also the shared read-only containers of :mod:`fsms_design.frozen` they are built from.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from fsms_design.controller import law_from_design
from fsms_design.design import DesignResult, tune
from fsms_design.frozen import FrozenMap, freeze, readonly
from fsms_design.plant import DisturbanceSpec
from fsms_design.sim import SimulationResult, SimulationSpec, simulate

from .conftest import make_model


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Compiled sample functions go to a per-module folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSMS_CACHE", str(tmp_path_factory.mktemp("fsms-cache")))
        yield


def _round_trip(x: Any) -> Any:
    return pickle.loads(pickle.dumps(x, protocol=pickle.HIGHEST_PROTOCOL))


def _assert_same_fields(a: Any, b: Any) -> None:
    """Every dataclass field equal (arrays exactly, and still read-only after the round trip)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(vb, va)
            assert vb.dtype == va.dtype and not vb.flags.writeable, f.name
        else:
            assert vb == va, f.name


@pytest.fixture(scope="module")
def design() -> DesignResult:
    # "heavy" is a rig outside the presets; lqr fills ``info`` with nested mappings and lists.
    return tune(make_model("heavy", 2), "lqr", 0.05)


def test_design_result_round_trip(design: DesignResult) -> None:
    back = _round_trip(design)
    _assert_same_fields(design, back)
    assert back.to_json() == design.to_json()
    assert isinstance(back.info, FrozenMap) and len(back.info) > 0
    nested = [v for v in back.info.values() if isinstance(v, FrozenMap)]
    assert nested, "expected nested info mappings to exercise the deep freeze"
    with pytest.raises(TypeError):
        back.info["method"] = "x"  # type: ignore[index]


def test_simulation_result_round_trip(design: DesignResult) -> None:
    """A short realistic run (servo, converters, nested ``info``) survives pickling and still works."""
    model = make_model("heavy", 2)
    res = simulate(SimulationSpec(model, law_from_design(design), disturbance=DisturbanceSpec("pluck", 1e-3),
                                  duration=0.2, seed=3))
    assert isinstance(res, SimulationResult) and res.ok
    back = _round_trip(res)
    _assert_same_fields(res, back)
    assert back.to_csv() == res.to_csv()
    np.testing.assert_array_equal(back.column("q_r"), res.column("q_r"))
    assert dict(back.saturation) == dict(res.saturation)


# --------------------------------------------------------------------------- containers
def test_frozen_map_is_a_hashable_immutable_mapping() -> None:
    m = FrozenMap({"b": "2", "a": "1"})
    assert m == {"a": "1", "b": "2"} and m != {"a": "1"} and m != [("a", "1"), ("b", "2")]
    assert hash(m) == hash(FrozenMap({"a": "1", "b": "2"}))  # insertion order does not matter
    assert {m: 1}[FrozenMap({"a": "1", "b": "2"})] == 1
    assert "a" in m and "c" not in m and list(m) == ["b", "a"] and len(m) == 2
    with pytest.raises(TypeError):
        m["c"] = "3"  # type: ignore[index]
    with pytest.raises(AttributeError):
        m._d = {}  # type: ignore[misc]
    assert _round_trip(m) == m and hash(_round_trip(m)) == hash(m)
    assert copy.deepcopy(m) == m and type(copy.copy(m)) is FrozenMap


def test_frozen_map_hashable_only_when_its_values_are() -> None:
    m = FrozenMap({"x": [1, 2]})
    assert m == {"x": [1, 2]}
    with pytest.raises(TypeError):
        hash(m)
    assert hash(freeze({"x": [1, {"y": [2]}]})) == hash(FrozenMap({"x": (1, FrozenMap({"y": (2,)}))}))


def test_readonly_copies_and_locks() -> None:
    src = [1, 2, 3]
    a = readonly(src)
    assert a.dtype == float and not a.flags.writeable
    with pytest.raises(ValueError):
        a[0] = 5.0
    base = np.zeros(2)
    b = readonly(base, complex)
    base[0] = 1.0
    assert b.dtype == complex and b[0] == 0 and base.flags.writeable  # a copy; the source is untouched
