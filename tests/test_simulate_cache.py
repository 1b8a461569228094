"""The in-memory cache of built sample functions and the on-disk library cache.

Every comparison here is exact (``assert_array_equal``): a cache hit runs the very function
a fresh build would produce, with the gains, amplitude and noise as inputs, so not one bit
may differ.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from fsms_design.controller import Eq28Law, LinearLaw, PythonLaw, law_from_design
from fsms_design.design import tune
from fsms_design.model import FsmsModel
from fsms_design.plant import DisturbanceSpec
from fsms_design.sim import LruCache, SimulationResult, SimulationSpec, cache, codegen, simulate

from .conftest import make_model


@pytest.fixture(scope="module")
def _library_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fsms-cache")


@pytest.fixture(autouse=True)
def _fresh(_library_folder: Path) -> Iterator[None]:
    """A module-wide library folder; every test starts with an empty in-memory cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSMS_CACHE", str(_library_folder))
        cache.clear_function_cache()
        yield
        cache.clear_function_cache()


def _fresh_run(spec: SimulationSpec) -> SimulationResult:
    """``spec`` simulated with nothing built before (the reference for a cache hit)."""
    cache.clear_function_cache()
    res = simulate(spec)
    assert res.info["function_cache"] == "miss"
    return res


def _linear(model: FsmsModel, scale: float = 1.0) -> LinearLaw:
    design = tune(model, "imsc", 0.05)
    return LinearLaw(scale * np.asarray(design.K), name="imsc")


# --------------------------------------------------------------------------- bit-identical hits
@pytest.mark.parametrize("backend", ["compiled", "casadi"])
def test_realistic_hit_with_other_gains_amplitude_and_seed_is_bit_identical(backend: str) -> None:
    """Gains, disturbance amplitude and seed are inputs: one build serves them all, exactly."""
    model = make_model("stiff", 1)
    base = {"duration": 0.25, "backend": backend}
    first = SimulationSpec(model, _linear(model), disturbance=DisturbanceSpec("tip-doublet", 0.5, 0.04, 0.01),
                           seed=1, **base)
    other = SimulationSpec(model, _linear(model, 0.6), disturbance=DisturbanceSpec("tip-doublet", -0.8, 0.04, 0.01),
                           seed=2, **base)
    a = simulate(first)
    assert a.info["function_cache"] == "miss" and a.ok
    hit = simulate(other)
    assert hit.info["function_cache"] == "hit" and hit.ok
    fresh = _fresh_run(other)
    np.testing.assert_array_equal(hit.data, fresh.data)
    assert hit.channels == fresh.channels and dict(hit.saturation) == dict(fresh.saturation)
    assert not np.array_equal(hit.data, a.data)  # the inputs did change the run


def test_ideal_continuous_eq28_hit_is_bit_identical() -> None:
    """Eq. 28 with joint regulation in the continuous loop: same structure, new gains and amplitude."""
    model = make_model("heavy", 2)
    design = tune(model, "imsc", 0.04)
    law = law_from_design(design, "eq28", model=model, joint_regulation=True)
    # Other regulation gains and rest state, the same G_P, G_D: the closed loop's fastest
    # eigenvalue (hence the RK4 substeps, part of the key) stays the same.
    other = Eq28Law(model, law.G_P, law.G_D, 1.1 * law.regulation, np.r_[0.01, np.zeros(5)])
    specs = [SimulationSpec(model, lw, disturbance=DisturbanceSpec("pluck", amp), duration=0.4, ideal=True)
             for lw, amp in ((law, 0.004), (other, -0.002))]
    simulate(specs[0])
    hit = simulate(specs[1])
    assert hit.info["function_cache"] == "hit"
    assert hit.info["substeps"] == simulate(specs[0]).info["substeps"]
    np.testing.assert_array_equal(hit.data, _fresh_run(specs[1]).data)


def test_substeps_depend_on_the_gain_and_are_part_of_the_key() -> None:
    """A gain fast enough to need more RK4 substeps builds its own function."""
    model = make_model("stiff", 1)
    slow, fast = _linear(model), _linear(model, 60.0)
    # On the design-sized plant the closed loop's eigenvalue, not an unmodelled mode, sets the substep.
    runs = [simulate(SimulationSpec(model, lw, disturbance=DisturbanceSpec("pluck", 1e-4), duration=0.1,
                                    ideal=True, backend="casadi", plant_modes=1)) for lw in (slow, fast)]
    assert runs[1].info["substeps"] > runs[0].info["substeps"]
    assert [r.info["function_cache"] for r in runs] == ["miss", "miss"]


def test_python_loop_and_cvodes_reuse_their_functions() -> None:
    """The Python loop's split functions and the CVODES problem are cached the same way."""
    model = make_model("stiff", 1)
    law = _linear(model)
    py = [SimulationSpec(model, PythonLaw(_linear(model, s)), duration=0.1, seed=s_) for s, s_ in ((1.0, 0), (0.5, 3))]
    assert simulate(py[0]).info["function_cache"] == "miss"
    hit = simulate(py[1])
    assert hit.info["function_cache"] == "hit" and hit.backend == "python"
    np.testing.assert_array_equal(hit.data, _fresh_run(py[1]).data)
    cv = [SimulationSpec(model, lw, disturbance=DisturbanceSpec("pluck", amp), duration=0.2, ideal=True,
                         ideal_integrator="cvodes") for lw, amp in ((law, 1e-3), (_linear(model, 0.5), 2e-3))]
    assert simulate(cv[0]).info["function_cache"] == "miss"
    hit = simulate(cv[1])
    assert hit.info["function_cache"] == "hit" and hit.backend == "cvodes"
    np.testing.assert_array_equal(hit.data, _fresh_run(cv[1]).data)


# --------------------------------------------------------------------------- what re-builds
def test_changing_the_rig_rebuilds_and_an_equal_rig_does_not() -> None:
    """The rig is part of the key by value: another link mass builds anew, a re-made equal rig does not."""
    model = make_model("stiff", 1)
    law = _linear(model)
    spec = {"disturbance": DisturbanceSpec("pluck", 1e-3), "duration": 0.2, "ideal": True}
    base = simulate(SimulationSpec(model, law, **spec))
    heavier = FsmsModel(model.rig.with_values(link={"mass": 1.5 * model.rig.link.mass}), 1)
    changed = simulate(SimulationSpec(heavier, law, **spec))
    assert changed.info["function_cache"] == "miss"
    assert not np.array_equal(changed.data, base.data)
    np.testing.assert_array_equal(changed.data, _fresh_run(SimulationSpec(heavier, law, **spec)).data)
    same = FsmsModel(model.rig.with_values(link={"mass": model.rig.link.mass}), 1)
    assert same.rig == model.rig and same is not model
    simulate(SimulationSpec(model, law, **spec))
    again = simulate(SimulationSpec(same, law, **spec))
    assert again.info["function_cache"] == "hit"
    np.testing.assert_array_equal(again.data, base.data)


def test_disturbance_shape_estimator_and_sample_time_are_in_the_key() -> None:
    """Values built into the graph (not inputs) each give a miss."""
    model = make_model("stiff", 1)
    law = _linear(model)
    common = {"duration": 0.1, "backend": "casadi"}
    variants = [
        SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.01, 0.05, 0.0), **common),
        SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.01, 0.03, 0.0), **common),
        SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.01, 0.03, 0.02), **common),
        SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.01, 0.03, 0.02), estimator="static",
                       **common),
        SimulationSpec(model, law, disturbance=DisturbanceSpec("doublet", 0.01, 0.03, 0.02), estimator="static",
                       sample_time=0.001, **common),
    ]
    assert [simulate(s).info["function_cache"] for s in variants] == ["miss"] * len(variants)


def test_unknown_law_structures_are_not_cached() -> None:
    """A law class the simulator does not know builds every time, unless it declares its structure."""

    class Scaled(LinearLaw):  # a subclass may change the graph: not trusted
        pass

    class Keyed(LinearLaw):
        def structure_key(self) -> tuple[str, int]:
            return ("keyed", self.n_states)

    model = make_model("stiff", 1)
    k = np.asarray(_linear(model).K)
    spec = {"duration": 0.1, "ideal": True, "backend": "casadi"}
    assert cache.law_structure_key(Scaled(k)) is None
    assert [simulate(SimulationSpec(model, Scaled(k), **spec)).info["function_cache"] for _ in range(2)] == ["off"] * 2
    runs = [simulate(SimulationSpec(model, Keyed(s * k), **spec)) for s in (1.0, 0.5)]
    assert [r.info["function_cache"] for r in runs] == ["miss", "hit"]
    np.testing.assert_array_equal(runs[1].data, _fresh_run(SimulationSpec(model, Keyed(0.5 * k), **spec)).data)


# --------------------------------------------------------------------------- bounds
def test_lru_cache_is_bounded_and_keeps_the_recently_used() -> None:
    c = LruCache(2)
    c.put("a", 1)
    c.put("b", 2)
    assert c.get("a") == 1  # "a" is now the most recent
    c.put("c", 3)  # drops "b"
    assert len(c) == 2 and "b" not in c and c.get("a") == 1 and c.get("c") == 3
    assert c.get("b") is None
    assert c.info() == {"size": 2, "maxsize": 2, "hits": 3, "misses": 1}
    with pytest.raises(ValueError, match="maxsize"):
        LruCache(0)
    assert cache.function_cache_info()["maxsize"] == cache.FUNCTION_CACHE_SIZE >= 1
    assert cache.LIBRARIES.maxsize == cache.LIBRARY_CACHE_SIZE >= 1


def test_simulate_never_holds_more_than_the_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """With a bound of 2, three structures leave two; the first is built again, exactly as before."""
    monkeypatch.setattr(cache, "FUNCTIONS", LruCache(2))
    model = make_model("stiff", 1)
    law = _linear(model)
    shapes = (("pluck", 1e-3), ("doublet", 0.01), ("tip-doublet", 0.2))
    specs = [SimulationSpec(model, law, disturbance=DisturbanceSpec(kind, amp), duration=0.1, ideal=True,
                            backend="casadi") for kind, amp in shapes]
    runs = [simulate(s) for s in specs]
    assert cache.function_cache_info()["size"] == 2
    again = simulate(specs[0])
    assert again.info["function_cache"] == "miss"
    np.testing.assert_array_equal(again.data, runs[0].data)


# --------------------------------------------------------------------------- the library on disk
def _tiny_function() -> ca.Function:
    c, inp, p = ca.SX.sym("c", 2), ca.SX.sym("in", 1), ca.SX.sym("p", 1)
    c_next = ca.vertcat(c[0] + p[0] * c[1], c[1] - p[0] * c[0] + inp[0])
    return ca.Function("fsms_sample", [c, inp, p], [c_next, ca.vertcat(c[0] * c[1])], ["c", "in", "p"],
                       ["c_next", "out"])


def _tiny_reference(n: int) -> np.ndarray:
    c, out = np.array([1.0, 0.0]), []
    for k in range(n):
        out.append(c[0] * c[1])
        c = np.array([c[0] + 0.01 * c[1], c[1] - 0.01 * c[0] + 1e-3 * k])
    return np.array(out)


def test_the_compiler_never_writes_the_final_library_name(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """gcc writes into a private build folder in the cache; ``<name>.so`` appears only complete (rename)."""
    monkeypatch.setenv("FSMS_CACHE", str(tmp_path))
    seen: list[tuple[str, bool]] = []
    real_run = codegen._run_compiler

    def spy(cmd: list[str], timeout: float) -> tuple[int, str]:
        target = cmd[cmd.index("-o") + 1]
        seen.append((target, any(tmp_path.glob("fsms_*.so"))))
        return real_run(cmd, timeout)

    monkeypatch.setattr(codegen, "_run_compiler", spy)
    runner = codegen.compile_function(_tiny_function())
    assert runner.backend == "compiled" and runner.note.startswith("compiled")
    [(target, existed)] = seen
    assert Path(target).parent.parent == tmp_path and Path(target).parent.name.startswith(".build-") and not existed
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # the build folder is gone
    libs = sorted(p.name for p in tmp_path.iterdir())
    assert len(libs) == 1 and libs[0].endswith(".so")  # only the library: no C file, no temporary
    n = 50
    out = runner.run(np.array([1.0, 0.0]), 1e-3 * np.arange(n)[:, None], np.array([0.01]))
    np.testing.assert_allclose(out[:, 0], _tiny_reference(n), rtol=1e-14, atol=1e-15)  # same arithmetic in C


def _compile_in_a_worker(folder: str) -> tuple[str, str, list[float]]:
    os.environ["FSMS_CACHE"] = folder
    runner = codegen.compile_function(_tiny_function())
    out = runner.run(np.array([1.0, 0.0]), 1e-3 * np.arange(50)[:, None], np.array([0.01]))
    return runner.backend, runner.note, out[:, 0].tolist()


def test_two_processes_compiling_the_same_library(tmp_path: Path) -> None:
    """Two fresh processes compile one library into an empty folder at once: both load a whole one."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        results = pool.map(_compile_in_a_worker, [str(tmp_path)] * 2)
    for backend, note, out in results:
        assert backend == "compiled", note
        np.testing.assert_allclose(out, _tiny_reference(50), rtol=1e-14, atol=1e-15)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left
    assert len(list(tmp_path.glob("fsms_*.so"))) == 1


def test_a_compilation_fallback_is_not_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a compiler the run falls back to the VM; once one is back, the next call compiles."""
    model = make_model("stiff", 1)
    spec = SimulationSpec(model, _linear(model), disturbance=DisturbanceSpec("pluck", 1e-3), duration=0.1,
                          ideal=True)
    with monkeypatch.context() as mp:
        mp.setattr(codegen, "_compiler", lambda: None)
        vm = simulate(spec)
    assert vm.backend == "casadi" and vm.info["function_cache"] == "miss"
    compiled = simulate(spec)
    assert compiled.backend == "compiled" and compiled.info["function_cache"] == "miss"
    assert simulate(spec).info["function_cache"] == "hit"
