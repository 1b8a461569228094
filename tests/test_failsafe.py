"""Bounded, fail-safe runs: no hang, no traceback, no clobbered file, no "ok" that is not.

Each case of the issue is reproduced with the ``unitau`` preset plus one override and must
end in a finite result, or in exactly one stderr line and exit status 2, with nothing left
behind and nothing replaced that is not a regular file.  The work is bounded in the library
(samples, substeps per sample and in all, generated-code size), the compiler cannot outlive
the run, and a damping that was not measured well is never reported as a number.
"""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fsms_design import checks, io
from fsms_design.config import load_rig
from fsms_design.controller import law_from_design
from fsms_design.decay import MIN_SIGNAL_TO_NOISE, decay_damping
from fsms_design.design import tune
from fsms_design.errors import ConfigError
from fsms_design.model import FsmsModel
from fsms_design.sim import SimulationSpec, build_loop, cache, codegen, simulate
from fsms_design.status import Status

from .test_guards import _one_line_error, _run

#: The verdicts ``simulate --json`` may give (its module docstring and the README).
VERDICTS = {"ok", "target-missed", "spillover-unstable", "unstable", "saturated", "no-decay", "fit-poor", "diverged",
            "singular_M_rf", "failed"}


@pytest.fixture(autouse=True)
def _own_library_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """One compiled-library cache for this module (a fresh one where a test needs it empty)."""
    monkeypatch.setenv("FSMS_CACHE", str(_shared_cache(tmp_path_factory)))


def _shared_cache(factory: pytest.TempPathFactory, _folder: list[Path] = []) -> Path:  # noqa: B006
    if not _folder:
        _folder.append(factory.mktemp("fsms-cache"))
    return _folder[0]


def _rig(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- 1, 3, 4: outputs
def _targets(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Output paths that cannot be written, and the reason each error must give."""
    blocker = tmp_path / "a-file"
    blocker.write_text("keep")
    folder = tmp_path / "a-folder"
    folder.mkdir()
    return {"device": (Path("/dev/full"), "not a regular file"), "directory": (folder, "is a directory"),
            "under a file": (blocker / "sub", "Not a directory"), "proc": (Path("/proc/version"), "cannot create")}


@pytest.mark.parametrize("kind", ["device", "directory", "under a file", "proc"])
def test_tune_out_refuses_what_it_cannot_write(tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    """Once: ``--out /dev/full`` exited 0 renaming a file over the device; a folder or /proc gave tracebacks."""
    target, reason = _targets(tmp_path)[kind]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    _one_line_error(*_run(capsys, "tune", "--zeta", "0.05", "--method", "lqr", "--out", str(target)), str(target),
                    reason)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before and (tmp_path / "a-file").read_text() == "keep"
    assert Path("/dev/full").is_char_device()


@pytest.mark.parametrize(("kind", "reason"), [("device", "expected a directory"), ("under a file", "Not a directory"),
                                              ("proc", "No such file")])
def test_simulate_out_refuses_what_it_cannot_write(tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str,
                                                   reason: str) -> None:
    target = _targets(tmp_path)[kind][0]
    target = Path("/proc/sys/fsms") if kind == "proc" else target
    before = sorted(p.name for p in tmp_path.rglob("*"))
    _one_line_error(*_run(capsys, "simulate", "--duration", "0.05", "--out", str(target)), reason)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_simulate_out_refuses_a_folder_in_the_way_before_running(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "run" / "summary.json").mkdir(parents=True)
    _one_line_error(*_run(capsys, "simulate", "--duration", "0.05", "--out", str(tmp_path / "run")),
                    "summary.json", "is a directory")


def _disk_full_for(monkeypatch: pytest.MonkeyPatch, name_ends: str) -> None:
    """Every file whose name ends so fails from now on as on a full disk (the others fit)."""
    real = io._write_temp

    def full(path: Path, writer: object) -> Path:
        if path.name.endswith(name_ends):
            raise io.OutputError(f"output {str(path)!r}: {os.strerror(errno.ENOSPC)}")
        return real(path, writer)  # type: ignore[arg-type]

    monkeypatch.setattr(io, "_write_temp", full)


def test_a_second_run_that_fails_for_space_leaves_the_first_run_whole(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str],
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Once: the second ``simulate --out DIR`` left its new CSV beside the old NPZ and summary."""
    out = tmp_path / "run"
    status, _, err = _run(capsys, "simulate", "--duration", "0.2", "--out", str(out), "--json")
    assert status == 0, err
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(first) == ["simulation.csv", "simulation.npz", "summary.json"]
    _disk_full_for(monkeypatch, ".npz")  # the CSV, written first, fits
    _one_line_error(*_run(capsys, "simulate", "--duration", "0.3", "--seed", "4", "--out", str(out)),
                    "simulation.npz", "No space left on device")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first  # nothing new, nothing half-replaced, no temp


def test_the_report_and_the_bench_write_their_files_as_one_set(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench's results.json and index.html appear together, or an earlier pair stays whole."""
    from fsms_design.bench import write_report

    report = {"format": "fsms-bench", "version": 1, "benchmarks": [], "targets": [], "notes": [], "quick": True,
              "date": "", "wall_s": 0.0, "machine": {}, "packages": {}, "git": "", "command": "",
              "targets_met": 0, "targets_total": 0}
    paths = write_report(report, tmp_path)
    before = {n: Path(p).read_bytes() for n, p in paths.items()}
    _disk_full_for(monkeypatch, "index.html")
    with pytest.raises(io.OutputError):
        write_report({**report, "wall_s": 1.0}, tmp_path)
    assert {n: Path(p).read_bytes() for n, p in paths.items()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.html", "results.json"]


def test_a_sigterm_while_writing_leaves_no_temporary_and_the_earlier_file(tmp_path: Path) -> None:
    """SIGTERM inside a write ends it through the cleanups (exit 143); outside, the default handler is back."""
    target = tmp_path / "gains.json"
    target.write_text("earlier")

    def killed(fh: object) -> None:
        fh.write(b"half")  # type: ignore[attr-defined]
        os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit) as info:
        io.write_atomic(target, killed)
    assert info.value.code == 143 and signal.getsignal(signal.SIGTERM) is before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gains.json"] and target.read_text() == "earlier"


def test_deeply_nested_gains_are_refused_before_parsing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: a RecursionError in ``design.result.load_gains``."""
    deep = _rig(tmp_path, "[" * 100_000 + "]" * 100_000, "deep.json")
    _one_line_error(*_run(capsys, "simulate", "--controller", "lqr", "--gains", str(deep)), str(deep),
                    f"nested at most {checks.MAX_JSON_DEPTH} deep")
    _one_line_error(*_run(capsys, "loop", "--gains", str(deep)), "nested")
    # brackets inside a string do not nest: the file is read, and refused for what it is
    text = _rig(tmp_path, json.dumps({"format": "[" * 1000}), "text.json")
    _one_line_error(*_run(capsys, "simulate", "--controller", "lqr", "--gains", str(text)), "format")


def test_a_gains_file_that_is_not_one_is_refused_without_reading_it_all(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A variant: ``--gains /dev/zero`` was read until memory ran out."""
    _one_line_error(*_run(capsys, "simulate", "--controller", "lqr", "--gains", "/dev/zero"), "/dev/zero",
                    "a regular file")
    big = tmp_path / "big.json"
    with big.open("wb") as fh:
        fh.truncate(20_000_000)  # sparse: 20 MB of zeros
    _one_line_error(*_run(capsys, "loop", "--gains", str(big)), "at most 10 MB")


def test_a_study_refuses_a_reports_folder_it_cannot_write_before_running(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """A variant: the study ran, then gave one line per report and one for the index."""
    blocker = tmp_path / "a-file"
    blocker.write_text("keep")
    _one_line_error(*_run(capsys, "study", "modal-convergence", "--quick", "--no-cache", "--out",
                          str(blocker / "reports")), "a-file/reports", "Not a directory")


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_a_long_run_shows_its_progress_on_a_terminal(capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch, backend: str) -> None:
    """The bar goes to stderr and counts every sample; without a terminal (here) the command line shows none."""
    from fsms_design.sim import run as sim_run

    model = FsmsModel(load_rig())
    spec = SimulationSpec(model, None, duration=0.5, backend=backend)
    simulate(spec, progress=True)
    err = capsys.readouterr().err
    assert "simulate:" in err and "/501" in err
    counted: list[int] = []
    real = sim_run.progress_bar

    def counting(total: int, desc: str, unit: str, enabled: bool, leave: bool = False) -> object:
        bar = real(total, desc, unit, enabled, leave)
        counted.append(total)

        class Counting:
            def __enter__(self) -> object:
                inner = bar.__enter__()
                self.update = lambda k: (counted.append(k), inner.update(k))
                return self

            def __exit__(self, *exc: object) -> None:
                bar.__exit__(*exc)

        return Counting()

    monkeypatch.setattr(sim_run, "progress_bar", counting)
    monkeypatch.setattr(sim_run, "CHUNK_SUBSTEPS", 500)  # 100 samples of 5 substeps per chunk
    r = simulate(spec, progress=True)
    total, *steps = counted
    assert total == r.n_time == sum(steps) == 501 and len(steps) == 6  # 5 full chunks (100 samples) and 1
    capsys.readouterr()
    status, _, err = _run(capsys, "simulate", "--duration", "0.05")
    assert status == 0 and err == ""


# --------------------------------------------------------------------------- 2: unbounded work
@pytest.mark.parametrize("argv", [["--sample-time", "0.2"], ["--sample-time", "1", "--controller", "lqr"],
                                  ["--sample-time", "0.5", "--ideal", "--controller", "lqr"]])
def test_slow_sampling_runs_compiled_in_bounded_code(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    """Once: a 0.2 s sample was 16 MB of C gcc did not finish; the substeps are now one loop in the code."""
    status, out, err = _run(capsys, "simulate", "--duration", "4", "--json", *argv)
    assert status == 0 and err == "", err
    doc = json.loads(out)
    assert doc["backend"] == "compiled" and doc["run"]["substeps"] > 500
    assert doc["verdict"]["status"] in VERDICTS


def test_the_folded_substeps_are_the_written_out_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """A loop of substeps computes what the written-out ones did, bit for bit (the same operations in order)."""
    from fsms_design.sim import fold, loops

    model = FsmsModel(load_rig())
    law = law_from_design(tune(model, "lqr", 0.05), model=model)
    runs = {}
    for unroll in (fold.UNROLL_MAX, 10**6):  # 28 substeps per 10 ms sample: folded, then written out
        monkeypatch.setattr(loops, "UNROLL_MAX", unroll)
        monkeypatch.setattr(fold, "UNROLL_MAX", unroll)
        cache.clear_function_cache()
        for ideal in (False, True):
            r = simulate(SimulationSpec(model, law, duration=0.5, sample_time=0.01, ideal=ideal, backend="casadi"))
            runs[unroll, ideal] = r.data
    for ideal in (False, True):
        np.testing.assert_array_equal(runs[fold.UNROLL_MAX, ideal], runs[10**6, ideal])
    cache.clear_function_cache()


def test_source_size_estimate_and_the_vm_fallback(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """The estimate is within 30 % of the generated C; a function over the cap is never generated."""
    model = FsmsModel(load_rig())
    for ts in (1e-3, 1e-2):
        loop = build_loop(SimulationSpec(model, None, duration=ts, sample_time=ts))
        f = loop.full(loop.spec.law)
        size = len(codegen._generated_source(f))
        assert 0.7 < codegen.source_size_estimate(f) / size < 1.3, (ts, size)
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", 1000)

    def never(f: object) -> str:
        raise AssertionError("generated a source over the cap")

    monkeypatch.setattr(codegen, "_generated_source", never)
    cache.clear_function_cache()
    status, out, err = _run(capsys, "simulate", "--duration", "0.2", "--json")
    assert status == 0 and json.loads(out)["backend"] == "casadi"
    assert len(err.splitlines()) == 1 and "note: not compiled" in err and "MB" in err
    cache.clear_function_cache()


def test_substeps_per_sample_and_in_all_are_capped_in_the_library(monkeypatch: pytest.MonkeyPatch,
                                                                   tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    model = FsmsModel(load_rig())
    spec = SimulationSpec(model, None, duration=2.0, sample_time=1.0)
    monkeypatch.setattr(checks, "MAX_SUBSTEPS", 1000)  # the default rig needs 2 700 per 1 s sample
    with pytest.raises(ConfigError, match=r"^sample_time = 1.0: expected at most 1000 plant integration substeps "
                                          r"per sample: the 4-mode plant .* needs 2\d{3} per 1 s sample"):
        simulate(spec)
    _one_line_error(*_run(capsys, "simulate", "--sample-time", "1", "--duration", "2"), "--sample-time = 1.0",
                    "at most 1000")
    monkeypatch.undo()
    stiff = FsmsModel(load_rig(_rig(tmp_path, "[beam]\nlength = 0.3\nthickness = 0.01\n"), modes=12))
    with pytest.raises(ConfigError, match=r"^duration = 3600.0: expected at most 1e\+09 plant integration substeps"):
        simulate(SimulationSpec(stiff, None, duration=3600.0))


def _slow_compiler(folder: Path) -> Path:
    """A 'C compiler' that starts a child and sleeps: its whole group must be stopped."""
    cc = folder / "slowcc"
    cc.write_text(f"#!/bin/sh\necho $$ >> {folder}/pids\nsleep 300 &\necho $! >> {folder}/pids\nwait\n")
    cc.chmod(0o755)
    return cc


def _alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        stat = Path(f"/proc/{pid}/stat").read_text() if Path(f"/proc/{pid}/stat").exists() else ""
        if ") Z " not in stat:  # a zombie has ended
            out.append(pid)
    return out


def _pids(folder: Path) -> list[int]:
    text = (folder / "pids").read_text() if (folder / "pids").exists() else ""
    return [int(x) for x in text.split()]


def test_a_compiler_past_its_time_is_stopped_and_leaves_nothing(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    lib = tmp_path / "cache"
    monkeypatch.setenv("FSMS_CACHE", str(lib))
    monkeypatch.setenv("CC", str(_slow_compiler(tmp_path)))
    monkeypatch.setattr(codegen, "COMPILE_TIMEOUT_S", 1.0)
    cache.clear_function_cache()
    model = FsmsModel(load_rig())
    r = simulate(SimulationSpec(model, law_from_design(tune(model, "lqr", 0.05), model=model), duration=0.1))
    assert r.backend == "casadi" and "still running after 1 s" in r.info["compile_note"]
    pids = _pids(tmp_path)
    assert len(pids) == 2 and _alive(pids) == []  # the compiler and its child: the group was killed
    assert list(lib.iterdir()) == []  # no build folder, no C file, no library
    cache.clear_function_cache()


_KILLED_RUN = """
import sys
from fsms_design.config import load_rig
from fsms_design.model import FsmsModel
from fsms_design.sim import SimulationSpec, simulate
from fsms_design.design import tune
from fsms_design.controller import law_from_design
m = FsmsModel(load_rig())
simulate(SimulationSpec(m, law_from_design(tune(m, "lqr", 0.05), model=m), duration=0.1))
"""


def _wait_for(condition: object, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():  # type: ignore[operator]
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_a_killed_run_leaves_no_compiler_and_no_library(tmp_path: Path, how: str) -> None:
    """Once: a killed run left an empty ``.so`` in the user cache and gcc running as an orphan."""
    lib = tmp_path / "cache"
    env = {**os.environ, "FSMS_CACHE": str(lib), "CC": str(_slow_compiler(tmp_path))}
    if how == "SIGTERM":
        argv = [sys.executable, "-m", "fsms_design", "simulate", "--controller", "lqr", "--duration", "0.1"]
    else:
        argv = [sys.executable, "-c", _KILLED_RUN]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: len(_pids(tmp_path)) == 2), "the compiler did not start"
        proc.send_signal(getattr(signal, how))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == (143 if how == "SIGTERM" else -9), err
    assert "Traceback" not in err
    assert _wait_for(lambda: _alive(_pids(tmp_path)) == [], 10.0), "the compiler outlived the run"
    left = sorted(p.name for p in lib.iterdir())
    assert not [n for n in left if n.endswith(".so") or n.endswith(".c")]
    if how == "SIGKILL":  # nothing could clean up: the next compilation removes the dead run's build folder
        assert len(left) == 1 and left[0].startswith(".build-")
        codegen._remove_stale_builds(lib)
        assert list(lib.iterdir()) == []
    else:
        assert left == []


# --------------------------------------------------------------------------- 5: honest measurement
def test_noise_alone_is_no_decay() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(0, 20, 1e-3)
    noise = np.convolve(rng.standard_normal(t.size), np.ones(50) / 50, mode="same") * 1e-5  # band-limited
    est = decay_damping(t, noise)
    assert est.verdict.status is Status.NO_DECAY and math.isnan(est.zeta)
    assert est.to_json()["zeta_fit"] is None and "noise floor" in est.verdict.reason


def test_a_clean_decay_in_noise_is_measured() -> None:
    """A decay from 100 times the noise floor: the fit's ratio within 2 % (noise 1 % of the start)."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 20, 1e-3)
    zeta, omega = 0.02, 15.0
    y = 0.01 * np.exp(-zeta * omega * t) * np.cos(omega * math.sqrt(1 - zeta**2) * t) + 1e-5 * rng.standard_normal(
        t.size)
    est = decay_damping(t, y)
    assert est.verdict.ok and est.zeta == pytest.approx(zeta, rel=0.02)
    assert est.first_peak / est.noise_floor > MIN_SIGNAL_TO_NOISE


def test_a_growing_fit_of_a_passive_loop_and_a_poor_fit_are_not_numbers() -> None:
    t = np.arange(0, 10, 1e-3)
    growing = np.exp(0.05 * t) * np.cos(15.0 * t)
    assert decay_damping(t, growing).verdict.ok  # a controlled loop may grow: a measurement
    est = decay_damping(t, growing, passive=True)
    assert est.verdict.status is Status.FIT_POOR and math.isnan(est.zeta) and "passive" in est.verdict.reason
    # two modes beating (the envelope between 0.5 and 1.5 of the first): not one damped sinusoid
    beat = np.exp(-0.1 * t) * (np.cos(15.0 * t) + 0.5 * np.cos(17.0 * t))
    est = decay_damping(t, beat)
    assert est.verdict.status is Status.FIT_POOR and math.isnan(est.zeta) and "RMS residual" in est.verdict.reason
    # beating down to zero: the record after the first node is as large as the decay before it
    est = decay_damping(t, np.exp(-0.1 * t) * (np.cos(15.0 * t) + np.cos(17.0 * t)))
    assert est.verdict.status is Status.NO_DECAY and math.isnan(est.zeta)


@pytest.mark.parametrize(("argv", "rig", "verdict"), [
    (["--amplitude", "0"], "", "no-decay"),  # once: a damping of 0.0766 fitted to sensor noise
    ([], "[beam]\ndamping_ratio = 0.99\n", "fit-poor"),  # once: -0.209 on an open-loop rig (noise fitted)
    (["--controller", "lqr"], "[motor]\nvoltage_limit = 0.1\n", "saturated"),  # once: "ok"
])
def test_what_was_not_measured_is_not_reported_as_measured(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                           argv: list[str], rig: str, verdict: str) -> None:
    config = ["--config", str(_rig(tmp_path, rig))] if rig else []
    status, out, err = _run(capsys, "simulate", "--duration", "10", "--json", *config, *argv)
    assert status == 0 and err == "", err
    doc = json.loads(out)
    assert doc["verdict"]["status"] == verdict, doc["verdict"]
    if verdict == "saturated":
        assert doc["measurement"]["numbers"]["voltage_share"] > 0.5 and doc["verdict"]["reason"]
    else:
        assert doc["estimated_damping_ratio"] is None and doc["damping_fit"] is None
        assert doc["realised"]["zeta"] is None and doc["realised"]["status"] == verdict
        assert doc["realised"]["reason"]


def test_simulate_json_puts_the_prediction_beside_the_measurement(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(capsys, "simulate", "--controller", "lqr", "--duration", "10", "--json")
    assert status == 0
    doc = json.loads(out)
    assert doc["plant_modes"] == doc["plant_order"]["modes"] == len(doc["predicted"]["modes"]) == 5
    assert doc["plant_order_line"].startswith("truth plant: 5 modes")
    first = doc["predicted"]["modes"][0]
    assert first["designed"] and first["frequency_rad_s"] == pytest.approx(15.16, rel=0.01)
    # the measured decay agrees with the exact prediction of the loop (the truth-plant tests: within 5 %)
    assert doc["realised"]["zeta"] == pytest.approx(first["damping_ratio"], rel=0.05)
    assert doc["predicted"]["stable"] and doc["predicted"]["least_damped_zeta"] < first["damping_ratio"]
    # prediction and measurement both fall short of 0.05: the run's verdict says so, with both reasons
    assert doc["verdict"]["status"] == "target-missed"
    assert "realised zeta" in doc["verdict"]["reason"] and "predicted" in doc["verdict"]["reason"]
    for key in ("status", "estimated_damping_ratio", "decay", "saturation", "run"):  # the existing keys stay
        assert key in doc


def test_an_mpc_is_predicted_through_its_lqr_and_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(capsys, "simulate", "--controller", "mpc", "--duration", "2", "--json")
    assert status == 0
    doc = json.loads(out)
    assert doc["predicted"] is not None and "unconstrained LQR" in doc["prediction_note"]
    assert doc["verdict"]["status"] in VERDICTS


def test_tune_shows_the_gains_on_the_rig(capsys: pytest.CaptureFixture[str]) -> None:
    """The loop prediction at design time equals ``loop --json`` for the same gains."""
    status, out, _ = _run(capsys, "tune", "--method", "lqr", "--zeta", "0.05", "--json")
    assert status == 0
    pred = json.loads(out)["loop_prediction"]
    status, out, _ = _run(capsys, "loop", "--method", "lqr", "--zeta", "0.05", "--json")
    loop = json.loads(out)
    assert pred["available"] and pred["modes"] == loop["modes"] and pred["verdict"] == loop["verdict"]
    status, out, _ = _run(capsys, "tune", "--method", "lqr", "--zeta", "0.05")
    rows = [line for line in out.splitlines() if line.split()[:2] in (["1", "design"], ["2", "unmodelled"])]
    assert len(rows) == 2 and "on the rig: stable" in out


def test_tune_of_twelve_modes_ends_in_a_result(capsys: pytest.CaptureFixture[str]) -> None:
    """Once: python-control's margin polynomials overflowed (LinAlgError traceback)."""
    status, out, err = _run(capsys, "tune", "--method", "lqr", "--zeta", "0.05", "--modes", "12", "--json")
    assert status == 0, err
    doc = json.loads(out)
    assert doc["phase_margin_deg"] is None or math.isfinite(doc["phase_margin_deg"])


def test_an_lmi_design_is_bounded_by_the_solver_time_limit(monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """A variant: ``tune --method lmi --modes 12`` spent over 5 min in one solver call, deaf to signals."""
    from fsms_design.design import lmi

    monkeypatch.setattr(lmi, "LMI_TIME_LIMIT_S", 1e-4)  # stops after its first iteration
    _one_line_error(*_run(capsys, "tune", "--method", "lmi", "--zeta", "0.05"), "time limit of 0.0001 s",
                    "1 mode(s)")
