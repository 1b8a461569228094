"""Bounded, fail-safe runs: numeric guards at the config boundary and one-line errors.

Every case here once ended in a traceback, thousands of stderr lines or an error that blamed
the wrong key.  Each must now exit with status 2, exactly one stderr line naming the key or
flag the user gave, no traceback and no output file.  A seeded fuzz of extreme rigs checks
that no command ends any other way.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsms_design.checks import (
    MAX_STEPS,
    MAX_TOML_DEPTH,
    SAMPLE_TIME,
    Check,
    Choice,
    Items,
    Pair,
    check_setting,
    check_value,
    read_toml,
)
from fsms_design.cli import main
from fsms_design.config import MAX_TIP_MASS_RATIO, SECTIONS, Mpc, first_mode_estimate, load_rig
from fsms_design.design import DesignOptions
from fsms_design.errors import ConfigError, InputError, one_line
from fsms_design.model import FsmsModel
from fsms_design.modes import cantilever_tip_mass_frequencies
from fsms_design.mpc import MpcDescription
from fsms_design.numerics import substep_count


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Run the CLI in-process with numeric warnings as errors (a warning line is not a clean exit)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            status = main(list(argv))
        except SystemExit as exc:  # argparse errors
            status = int(exc.code or 0)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _one_line_error(status: int, out: str, err: str, *needles: str) -> str:
    assert status == 2, err
    assert out == ""
    assert len(err.splitlines()) == 1 and err.endswith("\n"), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _rig_file(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- the mechanism
def test_checks_convert_and_name_the_part_that_fails() -> None:
    assert check_value("k", 2.0, Check(low=1, high=12, integer=True)) == 2  # a whole float is a count
    assert check_value("k", [0.1, 0.2], Items(Check(0.0, 1.0))) == (0.1, 0.2)
    assert check_value("k", 0.3, Items(Check(0.0, 1.0), scalar=True)) == (0.3,)
    assert check_value("k", [1, 2.5], Pair(Check())) == (1.0, 2.5)
    with pytest.raises(ConfigError) as info:
        check_value("beam.damping_ratio", [0.01, 1.5], Items(Check(0.0, 1.0, high_open=True)), "1")
    assert str(info.value) == "beam.damping_ratio[1] = 1.5: expected a finite number in [0, 1) [1]"
    with pytest.raises(InputError, match=r"^k = \(2, 1\): expected a pair \(low, high\) with low <= high"):
        check_value("k", (2, 1), Pair(Check()), error=InputError)
    with pytest.raises(ConfigError, match=r"^k = 1: expected true or false$"):
        check_value("k", 1, Choice((True, False)))  # 1 is not True
    with pytest.raises(ConfigError, match=r"each one of 'a', 'b'"):
        check_value("k", ["a", "a"], Items(Choice(("a", "b")), distinct=True))
    with pytest.raises(ConfigError):
        check_value("k", 10**400, Check())  # beyond the float range: refused, not OverflowError
    assert check_setting(Mpc, "horizon", 30, "--horizon") == 30
    with pytest.raises(InputError, match=r"^--horizon = 0: expected an integer in \[1, 2000\] \[1\]$"):
        check_setting(Mpc, "horizon", 0, "--horizon")


def test_design_options_use_the_field_metadata() -> None:
    opts = DesignOptions(mass_range=[0.4, 0.5], target_frequencies=[10, 20], grid_points=5.0)
    assert opts.mass_range == (0.4, 0.5) and opts.target_frequencies == (10.0, 20.0) and opts.grid_points == 5
    for kwargs, message in [
        ({"grid_points": 1}, "options.grid_points = 1: expected an integer in [2, 201] [1]"),
        ({"lqr_modes": "some"}, "options.lqr_modes = 'some': expected one of 'least', 'all'"),
        ({"joint_compensation": 1}, "options.joint_compensation = 1: expected true or false"),
        ({"target_frequencies": (5.0, -1.0)}, "options.target_frequencies[1] = -1.0: expected a finite number > 0"),
        ({"angle_range": (0.5, 0.2)}, "options.angle_range = (0.5, 0.2): expected a pair (low, high) with low <= high"),
    ]:
        with pytest.raises(InputError) as info:
            DesignOptions(**kwargs)
        assert str(info.value).startswith(message), str(info.value)


def test_errors_escape_control_characters() -> None:
    assert one_line("a\nb\x1b[31m\tc") == "a\\nb\\x1b[31m\\tc"
    assert one_line("± ρ ok") == "± ρ ok"  # printable non-ASCII stays
    err = ConfigError("beam.len\x1bgth", "x\ny", "something")
    assert str(err) == "beam.len\\x1bgth = 'x\\ny': expected something"


# --------------------------------------------------------------------------- overflowing rigs
@pytest.mark.parametrize(("text", "key", "bound"), [
    ("[beam]\nlength = 1e308\n", "beam.length = 1e+308", "in [0.01, 100] [m]"),
    ("[link]\nmass = 1e308\n", "link.mass = 1e+308", "in [1e-06, 100000] [kg]"),
    ("[beam]\nlength = 1e-320\n", "beam.length = 1e-320", "in [0.01, 100] [m]"),
])
@pytest.mark.parametrize("command", ["check-params", "modal"])
def test_values_whose_derived_quantities_overflow_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                              text: str, key: str, bound: str, command: str) -> None:
    """Once: OverflowError (mu = inf) in check-params, "array must not contain infs or NaNs" in modal."""
    path = _rig_file(tmp_path, text)
    _one_line_error(*_run(capsys, command, "--config", str(path), "--json"), key, bound)


def test_tip_mass_ratio_and_first_mode_are_checked_on_the_whole_rig(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Each key in range, their combination not: the error names a key and the range that fits."""
    rig = load_rig()
    beam_mass = rig.beam.mass_per_length * rig.beam.length
    heavy = _rig_file(tmp_path, f"[link]\nmass = {2 * MAX_TIP_MASS_RATIO * beam_mass}\n")
    _one_line_error(*_run(capsys, "modal", "--config", str(heavy)), "link.mass", "tip-mass ratio")
    slow = _rig_file(tmp_path, "[beam]\nlength = 80.0\n")
    err = _one_line_error(*_run(capsys, "modal", "--config", str(slow)), "beam.youngs_modulus = 71000000000.0",
                          "first locked mode")
    low = float(re.search(r"in \[([0-9.e+-]+), ", err).group(1))
    # the range it gives is the range that works: the low end builds, 2 % below does not
    load_rig(_rig_file(tmp_path, f"[beam]\nlength = 80.0\nyoungs_modulus = {low * 1.001}\n"))
    with pytest.raises(ConfigError, match="first locked mode"):
        load_rig(_rig_file(tmp_path, f"[beam]\nlength = 80.0\nyoungs_modulus = {low * 0.98}\n"))


@pytest.mark.parametrize("name", ["unitau", "paper-table1"])
def test_first_mode_estimate_is_within_its_stated_accuracy(name: str) -> None:
    """Rayleigh's estimate is within 1.5 % of the exact first mode for tip-mass ratios 0..1e4."""
    rig = load_rig(name)
    for mu in (0.0, 0.1, 1.0, 10.0, 1e4):
        tip = mu * rig.beam.mass_per_length * rig.beam.length
        exact = cantilever_tip_mass_frequencies(rig.beam, tip, 1)[0]
        assert abs(first_mode_estimate(rig.beam, tip) / exact - 1.0) < 0.015


def test_damping_ratios_must_cover_the_modes_in_every_command(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = _rig_file(tmp_path, "[beam]\ndamping_ratio = [0.01, 0.02]\n")
    for command in ("check-params", "modal", "tune --zeta 0.1 --method place"):
        _one_line_error(*_run(capsys, *command.split(), "--config", str(path), "--modes", "3"),
                        "beam.damping_ratio = [0.01, 0.02]", "at least 3 values")


# --------------------------------------------------------------------------- files
def test_deeply_nested_toml_is_refused_before_parsing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: a RecursionError and 3000 lines of stderr."""
    path = _rig_file(tmp_path, "x = " + "[" * 5000 + "]" * 5000 + "\n")
    _one_line_error(*_run(capsys, "modal", "--config", str(path)), str(path), f"nested at most {MAX_TOML_DEPTH} deep")
    study = _rig_file(tmp_path, "[study]\nname = 'x'\nkind = 'modal-convergence'\nmax_modes = " + "[" * 3000 +
                      "]" * 3000 + "\n", "deep.toml")
    out = tmp_path / "reports"
    _one_line_error(*_run(capsys, "study", str(study), "--out", str(out), "--no-cache"), str(study), "nested")
    assert not out.exists()


def test_nesting_counts_only_brackets_outside_strings_and_comments() -> None:
    deep = "[" * MAX_TOML_DEPTH + "]" * MAX_TOML_DEPTH
    text = f'a = "{"[" * 100}"\nb = \'{"{" * 100}\'\nc = """\n{"[" * 100}\n"""\n# {"[" * 100}\nd = {deep}\n'
    doc = read_toml(text, "t.toml")
    assert doc["a"] == "[" * 100 and len(doc["c"]) == 101
    with pytest.raises(ConfigError, match=r"line 2 nests deeper"):
        read_toml(f"a = 1\nd = [{deep}]\n", "t.toml")


@pytest.mark.parametrize("rigs", ['[rigs]\nfoo = 3\n', 'rigs = ["foo"]\n[rigs]\nfoo = 3\n'])
def test_study_inline_rig_must_be_a_table(tmp_path: Path, capsys: pytest.CaptureFixture[str], rigs: str) -> None:
    """Once: TypeError: 'int' object is not iterable (or a study run that ignored the entry)."""
    head, _, tail = rigs.rpartition("[rigs]\n")
    study = _rig_file(tmp_path, f"[study]\nname = 'x'\nkind = 'modal-convergence'\n{head}[rigs]\n{tail}", "s.toml")
    out = tmp_path / "reports"
    _one_line_error(*_run(capsys, "study", str(study), "--out", str(out), "--no-cache"), "rigs.foo = 3", "a table")
    assert not out.exists()


def test_control_characters_are_escaped_in_every_error_line(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = _rig_file(tmp_path, '[beam]\n"len\\u001bgth" = 1\n')
    err = _one_line_error(*_run(capsys, "modal", "--config", str(path)), "beam.len\\x1bgth = 1")
    assert "\x1b" not in err
    err = _one_line_error(*_run(capsys, "modal", "--config", "no\nsuch\x07rig"), "no\\nsuch\\x07rig")
    assert "\x07" not in err
    err = _one_line_error(*_run(capsys, "modal", "--joint", "lo\x1bcked"))  # argparse's own error line
    assert "\x1b" not in err and "\\x1b" in err


# --------------------------------------------------------------------------- flags
def test_joint_limit_below_its_range_names_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: exit 2 after five RuntimeWarning lines, blaming mpc.damping_target."""
    out = tmp_path / "run"
    _one_line_error(*_run(capsys, "simulate", "--controller", "mpc", "--joint-limit", "1e-9", "--duration", "0.1",
                          "--out", str(out)), "--joint-limit = 1e-09", "in [0.001, 1.5708) [rad]")
    assert not out.exists()


def test_joint_limit_too_narrow_for_the_damping_target_names_the_flag_and_what_works(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """In range but too narrow on this rig: the error gives the narrowest stops that reach the target."""
    out = tmp_path / "run"
    err = _one_line_error(*_run(capsys, "simulate", "--controller", "mpc", "--joint-limit", "0.003",
                                "--duration", "0.1", "--out", str(out)), "--joint-limit = 0.003", "on this rig",
                          "mpc.damping_target = 0.1")
    assert not out.exists()
    narrowest = float(re.search(r"in \[([0-9.e+-]+), ", err).group(1))
    model = FsmsModel(load_rig())
    ts = 0.01  # the rig's mpc.sample_time, a multiple of its 1 ms loop
    MpcDescription.from_rig(model, sample_time=ts, joint_limit=narrowest)  # it works
    with pytest.raises(ConfigError, match=r"mpc\.damping_target"):  # 3 % narrower do not (bisection: 2 %)
        MpcDescription.from_rig(model, sample_time=ts, joint_limit=narrowest / 1.03)


def test_sample_time_below_its_range_names_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: a Riccati error that never named --sample-time."""
    out = tmp_path / "run"
    _one_line_error(*_run(capsys, "simulate", "--sample-time", "1e-9", "--duration", "0.1", "--out", str(out)),
                    "--sample-time = 1e-09", f"in [{SAMPLE_TIME.low:g}, 1] [s]")
    assert not out.exists()
    path = _rig_file(tmp_path, "[control]\nsample_time = 1e-9\n")
    _one_line_error(*_run(capsys, "check-params", "--config", str(path)), "control.sample_time = 1e-09")


def test_sample_time_at_its_lower_bound_is_computable(capsys: pytest.CaptureFixture[str]) -> None:
    """The documented bound is one the realistic loop (servo design, Kalman filter) can run at."""
    status, out, err = _run(capsys, "simulate", "--sample-time", f"{SAMPLE_TIME.low:g}", "--modes", "3",
                            "--controller", "lqr", "--duration", "0.002", "--json")
    assert status == 0 and err == ""
    doc = json.loads(out)
    assert doc["status"] == "ok" and doc["sample_time_s"] == SAMPLE_TIME.low


def test_simulation_work_is_bounded_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    _one_line_error(*_run(capsys, "simulate", "--sample-time", "1e-5", "--duration", "100", "--out", str(out)),
                    "--duration = 100.0", "at most 4000000 samples", "<= 40 s")
    _one_line_error(*_run(capsys, "simulate", "--sample-time", "1", "--duration", "0.5", "--out", str(out)),
                    "--duration = 0.5", "at least one sample time")
    # a short stiff beam with 12 modes (top mode 3.1e5 rad/s): 623 substeps per 1 ms sample, 2.2e9 in an hour
    stiff = _rig_file(tmp_path, "[beam]\nlength = 0.3\nthickness = 0.01\n")
    model = FsmsModel(load_rig(stiff, modes=12))
    assert 3.6e6 * substep_count(model, 1e-3) > MAX_STEPS
    _one_line_error(*_run(capsys, "simulate", "--config", str(stiff), "--modes", "12", "--duration", "3600",
                          "--out", str(out)), "--duration = 3600.0", "substeps")
    assert not out.exists()


# --------------------------------------------------------------------------- fuzz
#: The keys the fuzz sets: those that feed the mechanical model, the motor and the sampling.
FUZZ_KEYS: tuple[tuple[str, str], ...] = tuple(
    (sec, key) for sec, keys in {
        "beam": ("length", "youngs_modulus", "width", "thickness", "mass_per_length", "area_moment"),
        "link": ("mass", "length", "inertia", "viscous_friction", "hub_mass"),
        "motor": ("resistance", "inductance", "torque_constant", "back_emf_constant", "rotor_inertia",
                  "gear_ratio", "voltage_limit"),
        "control": ("sample_time",),
    }.items() for key in keys)
#: Values outside every range: overflow, underflow, sign, zero.
OUT_OF_RANGE = (1e308, 1e-320, 5e-324, -1.0, 0.0, 1e30, 1e-30)


def _value(section: str, key: str) -> st.SearchStrategy[float]:
    """A value of ``section.key``: either end of its range, log-uniform inside it, or an extreme outside it."""
    check = SECTIONS[section].__dataclass_fields__[key].metadata["check"]
    lo = check.low if check.low > 0 else check.high * 1e-12
    inside = st.floats(math.log(lo), math.log(check.high)).map(math.exp).filter(check.ok)
    return st.one_of(st.sampled_from([check.low, check.high]), inside, inside, st.sampled_from(OUT_OF_RANGE))


@st.composite
def extreme_rigs(draw: st.DrawFn, max_modes: int) -> str:
    chosen = draw(st.lists(st.sampled_from(FUZZ_KEYS), unique=True, max_size=5))
    text: dict[str, list[str]] = {}
    for sec, key in chosen:
        text.setdefault(sec, []).append(f"{key} = {draw(_value(sec, key))!r}")
    modes = draw(st.integers(1, max_modes))
    sections = "".join(f"[{sec}]\n" + "\n".join(lines) + "\n" for sec, lines in text.items())
    return sections + f"[model]\nmodes = {modes}\n"


def _ends_cleanly(capsys: pytest.CaptureFixture[str], path: Path, *argv: str) -> None:
    status, out, err = _run(capsys, *argv, "--config", str(path), "--json")
    if status == 0:
        assert err == "" and isinstance(json.loads(out), dict)
    else:
        _one_line_error(status, out, err)


@settings(max_examples=250)
@given(text=extreme_rigs(12))
def test_fuzz_analysis_commands_end_in_a_result_or_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                            text: str) -> None:
    path = _rig_file(tmp_path, text)
    for argv in (["check-params"], ["modal"], ["modal", "--joint", "free"]):
        _ends_cleanly(capsys, path, *argv)


@settings(max_examples=100)
@given(text=extreme_rigs(6))
def test_fuzz_design_and_simulation_end_in_a_result_or_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                text: str) -> None:
    """Up to six modes: with more, python-control's margin polynomials overflow on any rig (unitau at 12 modes)."""
    path = _rig_file(tmp_path, text)
    for method in ("imsc", "place", "lqr"):
        _ends_cleanly(capsys, path, "tune", "--method", method, "--zeta", "0.1")
    for loop in ([], ["--ideal"]):
        _ends_cleanly(capsys, path, "simulate", "--controller", "lqr", "--duration", "0.05", "--backend", "python",
                      *loop)


# --------------------------------------------------------------------------- fuzz: flags and files
#: Flag values: valid ones, both ends of their ranges, and what argparse lets through but no check should.
ZETAS = ("0.05", "0.2", "1e-9", "0.999", "0", "1", "-0.1", "nan", "inf")
SAMPLE_TIMES = ("1e-3", "1e-4", "0.01", "0.2", "1", "1e-5", "1e-9", "0", "-1", "2", "nan")
DURATIONS = ("0.002", "0.01", "0.05", "0.2", "0", "-1", "1e9", "inf")
AMPLITUDES = ("0", "1e-9", "0.02", "1e3", "-0.01", "nan")


@st.composite
def command_lines(draw: st.DrawFn, command: str) -> list[str]:
    """``command`` with its flags, drawn from valid, boundary and invalid values (small durations)."""
    argv = [command]
    if command == "modal":
        argv += ["--joint", draw(st.sampled_from(["locked", "free"])), "--angle",
                 draw(st.sampled_from(["0", "0.5", "1.5707963", "1e300"]))]
    if command in ("tune", "loop"):
        argv += ["--method", draw(st.sampled_from(["imsc", "place", "lqr"])), "--zeta", draw(st.sampled_from(ZETAS))]
    if command == "tune":
        argv += ["--angle", draw(st.sampled_from(["0", "0.3", "1.5707963", "-3.2", "nan"]))]
    if command == "loop":
        argv += ["--sample-time", draw(st.sampled_from(SAMPLE_TIMES)),
                 "--estimator", draw(st.sampled_from(["kalman", "static"]))]
        argv += draw(st.sampled_from([[], ["--ideal"], ["--plant-modes", draw(st.sampled_from(["0", "3", "13"]))]]))
    if command == "simulate":
        ts = draw(st.sampled_from(SAMPLE_TIMES))
        duration = "0.002" if ts in ("1e-5", "1e-4") else draw(st.sampled_from(DURATIONS))
        argv += ["--controller", draw(st.sampled_from(["none", "lqr", "imsc", "eq28-joint"])),
                 "--sample-time", ts, "--duration", duration, "--backend", draw(st.sampled_from(["python", "casadi"])),
                 "--estimator", draw(st.sampled_from(["kalman", "static"])),
                 "--disturbance", draw(st.sampled_from(["pluck", "doublet", "tip-doublet", "none"])),
                 "--seed", draw(st.sampled_from(["0", "7", "-1"]))]
        argv += draw(st.sampled_from([[], ["--ideal"], ["--amplitude", draw(st.sampled_from(AMPLITUDES))]]))
    return argv


def _finite_json(text: str) -> dict:
    """The one JSON object on stdout, with every number finite (NaN and Infinity are not JSON)."""
    def refuse(name: str) -> float:
        raise AssertionError(f"non-finite {name} in the JSON output")

    doc = json.loads(text, parse_constant=refuse)
    assert isinstance(doc, dict)
    return doc


#: Examples per command: the simulation gets the most (all five take about 15 s, the budget is a minute).
FUZZ_EXAMPLES = {"check-params": 40, "modal": 40, "tune": 60, "loop": 60, "simulate": 150}


@pytest.mark.parametrize("command", list(FUZZ_EXAMPLES))
def test_fuzz_flags_and_files_end_in_a_result_or_one_line(tmp_path_factory: pytest.TempPathFactory,
                                                          capsys: pytest.CaptureFixture[str], command: str) -> None:
    """Any command, any flags, any rig: exit 0 with finite JSON, or exit 2 with one line and no file left.

    Up to four modes and 0.2 s of simulated time so the examples stay within about a minute
    (the VM and the Python loop: a compiled library per drawn rig would be most of it).
    """
    @settings(max_examples=FUZZ_EXAMPLES[command])
    @given(text=extreme_rigs(4), argv=command_lines(command), use_rig=st.booleans())
    def check(text: str, argv: list[str], use_rig: bool) -> None:
        _fuzz_one(tmp_path_factory, capsys, text, argv, use_rig)

    check()


def _fuzz_one(tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str], text: str,
              argv: list[str], use_rig: bool) -> None:
    folder = tmp_path_factory.mktemp("fuzz")
    config = ["--config", str(_rig_file(folder, text))] if use_rig else []
    out = folder / "run"
    extra = ["--out", str(out)] if argv[0] == "simulate" else []
    status, stdout, err = _run(capsys, *argv, *config, *extra, "--json")
    if status == 0:
        assert err == "", err
        _finite_json(stdout)
        if extra:
            assert sorted(p.name for p in out.iterdir()) == ["simulation.csv", "simulation.npz", "summary.json"]
    else:
        _one_line_error(status, stdout, err)
        assert not out.exists() or not any(out.iterdir())  # nothing half-written


def test_a_long_bad_value_is_cut_in_the_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A copied preset keeps its [assumptions] table (thousands of characters): the one-line error names the key
    and what was expected, and shows only the start of the value with its length."""
    from importlib.resources import files

    text = (files("fsms_design.presets") / "unitau.toml").read_text()
    cfg = tmp_path / "copy.toml"
    cfg.write_text(text)
    assert main(["modal", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and len(err) < 400, err
    assert err.count("assumptions = {") == 1 and "characters)" in err and "expected no [assumptions] table" in err
