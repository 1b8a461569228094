"""The top-level API (``import fsms_design as fd``): its doctests, what its objects promise, its errors.

The docstring examples of :mod:`fsms_design.api` are the issue's snippet and one example
per entry point; they run here (short runs).  The other tests check what the examples do
not show: the linear models are python-control systems consistent with the design, the
reprs are one line, errors are exceptions (never an exit), progress is quiet off a
terminal and a compilation is announced once and can be switched off.
"""

from __future__ import annotations

import doctest
import itertools
import os
import re
import subprocess
import sys

import control as ct
import numpy as np
import pytest

import fsms_design as fd
from fsms_design import api
from fsms_design.api import models, simulation, studies
from fsms_design.errors import ConfigError, FsmsError, InputError
from fsms_design.sim import codegen


def test_api_doctests() -> None:
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    results = {module.__name__: doctest.testmod(module, optionflags=flags)
               for module in (api, models, simulation, studies, fd)}
    for name, res in results.items():  # a failure prints its example and output (pytest -s shows them)
        assert res.failed == 0, f"{name}: {res.failed} of {res.attempted} doctest examples failed"
    # Every entry point has an example: a docstring walk that found none would pass vacuously.
    assert sum(results[f"fsms_design.api{m}"].attempted for m in ("", ".models", ".simulation", ".studies")) > 40


@pytest.fixture(scope="module")
def design() -> api.Design:
    return fd.tune(fd.Model(fd.load_rig("unitau", link={"mass": 0.5}), modes=2), "lqr", zeta=0.05)


def test_design_poles_are_those_of_the_closed_loop_system(design: api.Design) -> None:
    sys_ = design.model.linearize("design")
    assert isinstance(sys_, ct.StateSpace) and sys_.input_labels == ["ddq_r"]
    # The same eigenvalues three ways: the design's record, A - B K of the StateSpace, closed_loop().
    # 1e-8 relative: eigenvalues of the same 6x6 matrix (|lambda| up to ~200 rad/s), rounding only.
    ab = sys_.A - sys_.B @ design.K[None, :]
    for poles in (np.linalg.eigvals(ab), ct.poles(design.closed_loop())):
        assert np.allclose(np.sort_complex(poles), np.sort_complex(design.poles), rtol=1e-8, atol=1e-8)
    # The damping ratios are those of the flexible poles: -Re/|lambda|, the target 0.05 reached
    # (the LQR weight search stops within 1e-3 of it; the test allows 2e-3 on top of that).
    assert design.damping_ratios.min() == pytest.approx(0.05, abs=2e-3)


@pytest.mark.parametrize("kind, n_inputs, n_states", [("design", 1, 6), ("locked", 1, 4), ("free", 2, 6)])
def test_linearize_kinds_are_statespace(kind: str, n_inputs: int, n_states: int) -> None:
    sys_ = fd.Model(modes=2).linearize(kind)
    assert isinstance(sys_, ct.StateSpace) and (sys_.ninputs, sys_.nstates) == (n_inputs, n_states)
    # The locked beam is damped: every pole in the open left half plane.
    if kind == "locked":
        assert max(ct.poles(sys_).real) < 0


def test_reprs_are_one_short_line(design: api.Design) -> None:
    sim = fd.simulate(fd.Model(modes=1), controller="none", duration=0.3, compile=False)
    results = (design.model.modal(), design.model.linear_model(), fd.predict(design), design.result)
    for obj in (design.model.rig, design.model, design, sim, *results):
        text = repr(obj)
        assert "\n" not in text and len(text) < 200, text
    # The model's repr names its modes (the dataclass repr of the CasADi model ran to ~9,000 characters).
    assert repr(design.model).startswith("Model('unitau', modes=2,")


def test_simulation_arrays_and_dataframe_agree() -> None:
    sim = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5, compile=False)
    df = sim.to_dataframe()
    assert np.array_equal(df.index.to_numpy(), sim.t)
    assert np.array_equal(df["tip_deflection_m"].to_numpy(), sim.tip_deflection)
    assert np.array_equal(df["q_r_rad"].to_numpy(), sim.joint_angle)
    # Sampled at the rig's 1 ms: 0.5 s is 501 samples including t = 0.
    assert sim.t.shape == (501,) and sim.t[1] - sim.t[0] == pytest.approx(1e-3)


@pytest.mark.parametrize("call, key", [
    (lambda: fd.load_rig("unitau", link={"mass": -1.0}), "link.mass"),
    (lambda: fd.Model(modes=0), "modes"),
    (lambda: fd.tune(fd.Model(modes=1), "pid", 0.05), "method"),
    (lambda: fd.tune(fd.Model(modes=1), "lqr", 1.5), "zeta"),
    (lambda: fd.simulate(fd.Model(modes=1), controller="pid"), "controller"),
    (lambda: fd.simulate(fd.Model(modes=1), controller="lqr", joint_limit=0.1), "joint_limit"),
    (lambda: fd.simulate(fd.Model(modes=1), duration=-1.0), "duration"),
    (lambda: fd.simulate(fd.Model(modes=1), estimator="magic", duration=0.2), "estimator"),
    (lambda: fd.predict(fd.Model(modes=1)), "gain"),
    (lambda: fd.tune(fd.Model(modes=1), "lqr", 0.05, realistic=True), "realistic"),
    (lambda: fd.tune(fd.Model(modes=1), "lqr", 0.05, sample_time=0.01), "sample_time"),
    (lambda: fd.tune(fd.Model(modes=1), "optimize", 0.05, robust="yes"), "robust"),
    (lambda: fd.run_study("no-such-study"), "no-such-study"),
])
def test_bad_input_raises_an_error_naming_the_key(call, key: str) -> None:
    # A library raises (a notebook keeps running); only the command line turns this into exit 2.
    with pytest.raises((InputError, ConfigError)) as info:
        call()
    assert isinstance(info.value, FsmsError) and key in str(info.value) and "\n" not in str(info.value)


def test_tune_optimize_is_the_loop_design_and_simulates_its_loop() -> None:
    """``fd.tune(model, "optimize", ...)``: the gains meet the target in the loop they were optimised on,
    as predicted independently by ``fd.predict`` (its own loop assembly and eigen-decomposition), carry
    the ``tune --method optimize`` record, and ``fd.simulate`` runs that loop (Ts = 10 ms) by default."""
    model = fd.Model(modes=1)
    design = fd.tune(model, "optimize", zeta=0.05, sample_time=0.01)
    assert design.method == "optimize" and design.optimized is not None
    pred = fd.predict(design, sample_time=0.01)
    # The optimiser accepts a design within TARGET_TOL (2e-3 relative) of the target; the two
    # predictions are the same map built twice: agreement to rounding (1e-9).
    assert abs(design.optimized.predicted_zeta - 0.05) <= 2e-3 * 0.05
    assert abs(pred.design_zeta - design.optimized.predicted_zeta) <= 1e-9
    obj = design.to_json()
    assert obj["method"] == "optimize" and obj["history"] and obj["loop_prediction"]["sample_time_s"] == 0.01
    assert abs(obj["predicted_zeta"] - design.optimized.predicted_zeta) <= 1e-12
    sim = fd.simulate(design, duration=0.3)
    assert sim.spec.sample_time == 0.01 and sim.spec.estimator == "kalman"


def test_progress_quiet_off_a_terminal_and_callback(capsys: pytest.CaptureFixture[str]) -> None:
    model = fd.Model(modes=1)
    fd.simulate(model, controller="none", duration=0.3, compile=False)  # pytest's stderr is not a terminal
    assert capsys.readouterr().err == ""
    seen: list[tuple[int, int]] = []
    fd.simulate(model, controller="none", duration=0.3, compile=False, progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1] == (301, 301) and all(a[0] <= b[0] for a, b in itertools.pairwise(seen))


def test_compile_switch_off() -> None:
    # Switched off after a compiled library was loaded in this process: the VM runs, not that library.
    model = fd.Model(modes=1)
    fd.simulate(model, controller="none", duration=0.2)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSMS_DESIGN_COMPILE", "0")
        assert fd.simulate(model, controller="none", duration=0.2).summary["backend"] == "casadi"
        if codegen._compiler() is not None:  # an explicit compile=True outranks the environment's switch
            assert fd.simulate(model, controller="none", duration=0.2, compile=True).summary["backend"] == "compiled"
    assert fd.simulate(model, controller="none", duration=0.2, compile=False).summary["backend"] == "casadi"


#: Two loops compiled into an empty library cache in a fresh process, then the first run again in the VM.
COMPILE_SCRIPT = """
import numpy as np, fsms_design as fd
m = fd.Model(modes=1)
a = fd.simulate(m, controller="none", duration=0.2, compile=True)
b = fd.simulate(fd.Model(modes=2), controller="none", duration=0.2, compile=True)
c = fd.simulate(m, controller="none", duration=0.2, compile=False)
print(*(s.summary["backend"] for s in (a, b, c)), np.abs(a.tip_deflection - c.tip_deflection).max())
"""


def test_compilation_is_announced_once_on_stderr(tmp_path) -> None:
    if codegen._compiler() is None:
        pytest.skip("no C compiler on this machine")
    env = {**os.environ, "FSMS_CACHE": str(tmp_path)}
    env.pop("FSMS_DESIGN_COMPILE", None)
    proc = subprocess.run([sys.executable, "-c", COMPILE_SCRIPT], env=env, capture_output=True, text=True,
                          timeout=600, check=True)
    *backends, diff = proc.stdout.split()
    assert backends == ["compiled", "compiled", "casadi"]
    assert proc.stderr.count("compiling the C fast path") == 1 and "FSMS_DESIGN_COMPILE=0" in proc.stderr
    assert len(list(tmp_path.glob("*.so"))) == 2
    # The compiled and the VM loop are the same computation (codegen.py: -ffp-contract=off);
    # 1e-9 m against a pluck of millimetres allows rounding of the two evaluation orders over 200 samples.
    assert float(diff) < 1e-9


def test_import_is_light() -> None:
    # `import fsms_design` (and the CLI's start) loads neither python-control nor matplotlib nor the simulator.
    code = ("import sys, fsms_design as fd; fd.Rig; "
            "print(sorted(m for m in ('control', 'matplotlib', 'fsms_design.sim', 'fsms_design.api') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_run_study_shipped_definition(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert set(fd.list_studies()) >= {"modal-convergence", "paper-reproduction"}
    res = fd.run_study("modal-convergence", quick=True, out=tmp_path, pdf=False)
    assert res.ok and res.report == tmp_path / "modal-convergence" / "index.html" and res.report.is_file()
    assert (tmp_path / "index.html").is_file() and "\n" not in repr(res)
    # The quick study's claim: 8 assumed modes give the first three cantilever frequencies within 1 %
    # (Rayleigh-Ritz over the shapes of Eq. 2; the third mode, the worst, is at ~0.4 %).
    assert res.summary.startswith("n = 8: frequency errors") and res.findings
    errors = [float(x) for x in re.findall(r"([0-9.e-]+) %", res.summary.split("(modes")[0])]
    assert len(errors) == 3 and max(errors) < 1.0
    assert capsys.readouterr().err == ""  # no progress bar off a terminal
