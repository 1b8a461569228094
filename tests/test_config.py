"""Rig configuration: presets, file overrides, validation, and the CLI's one-line errors."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from fsms_design.cli import main
from fsms_design.config import (
    DEFAULT_PRESET,
    MAX_MODES,
    PRESETS,
    SECTIONS,
    Rig,
    build_rig,
    check_modes,
    load_rig,
)
from fsms_design.errors import ConfigError, FsmsError
from fsms_design.modes import cantilever_tip_mass_frequencies
from tests.conftest import RIG_NAMES, make_rig

# --------------------------------------------------------------------------- bad configurations
#: (id, TOML text, key named in the error, value text named in the error).  Each one must
#: give exit status 2 from the CLI and a single stderr line naming the key and the value.
BAD_CONFIGS: list[tuple[str, str, str, str]] = [
    ("unknown-key", "[beam]\nlenght = 0.8\n", "beam.lenght", "0.8"),
    ("unknown-section", "[beem]\nlength = 0.8\n", "beem", "length"),
    ("unknown-top-level-key", "speed = 3.0\n", "speed", "3.0"),
    ("section-not-a-table", "beam = 3\n", "beam", "3"),
    ("string-for-number", '[beam]\nlength = "0.8"\n', "beam.length", "'0.8'"),
    ("bool-for-number", "[link]\nmass = true\n", "link.mass", "True"),
    ("nan", "[beam]\nyoungs_modulus = nan\n", "beam.youngs_modulus", "nan"),
    ("inf", "[link]\nlength = inf\n", "link.length", "inf"),
    ("negative-inf", "[beam]\nmass_per_length = -inf\n", "beam.mass_per_length", "-inf"),
    ("zero-length", "[beam]\nlength = 0.0\n", "beam.length", "0.0"),
    ("negative-mass", "[link]\nmass = -0.45\n", "link.mass", "-0.45"),
    ("negative-hub-mass", "[link]\nhub_mass = -0.1\n", "link.hub_mass", "-0.1"),
    ("zero-stiffness", "[beam]\nyoungs_modulus = 0\n", "beam.youngs_modulus", "0"),
    ("negative-area-moment", "[beam]\narea_moment = -2.9e-10\n", "beam.area_moment", "-2.9e-10"),
    ("negative-friction", "[link]\nviscous_friction = -0.01\n", "link.viscous_friction", "-0.01"),
    ("zero-gear", "[motor]\ngear_ratio = 0.0\n", "motor.gear_ratio", "0.0"),
    ("damping-one", "[beam]\ndamping_ratio = 1.0\n", "beam.damping_ratio", "1.0"),
    ("damping-negative", "[beam]\ndamping_ratio = -0.1\n", "beam.damping_ratio", "-0.1"),
    ("damping-list-bad-item", "[beam]\ndamping_ratio = [0.01, 1.5]\n", "beam.damping_ratio", "1.5"),
    ("damping-list-too-long", f"[beam]\ndamping_ratio = [{', '.join(['0.01'] * 13)}]\n",
     "beam.damping_ratio", "[0.01, 0.01"),
    ("damping-list-empty", "[beam]\ndamping_ratio = []\n", "beam.damping_ratio", "[]"),
    ("modes-zero", "[model]\nmodes = 0\n", "model.modes", "0"),
    ("modes-13", "[model]\nmodes = 13\n", "model.modes", "13"),
    ("modes-fraction", "[model]\nmodes = 2.5\n", "model.modes", "2.5"),
    ("sample-time-zero", "[control]\nsample_time = 0.0\n", "control.sample_time", "0.0"),
    ("invalid-toml", "[beam\nlength = 0.8\n", "config", "bad.toml"),
    ("bad-base", 'base = "paper-table2"\n', "base", "paper-table2"),
    ("base-not-a-string", "base = 1\n", "base", "1"),
    ("assumptions-in-user-file", '[assumptions]\n"beam.length" = "mine"\n', "assumptions", "beam.length"),
]


def _run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse usage errors exit through SystemExit
        status = int(exc.code or 0)
    out = capsys.readouterr()
    return status, out.out, out.err


def _assert_one_line_error(status: int, out: str, err: str, *needles: str) -> None:
    assert status == 2
    assert out == ""  # nothing on stdout: no partial output
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.mark.parametrize(("text", "key", "value"), [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS])
@pytest.mark.parametrize("command", ["modal", "check-params"])
def test_bad_config_gives_one_line_and_status_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, text: str, key: str, value: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    status, out, err = _run_cli([command, "--config", str(path), "--json"], capsys)
    _assert_one_line_error(status, out, err, key, value)
    assert f"fsms-design {command}: error:" in err


def test_damping_list_shorter_than_modes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two ratios for three modes: the rig refuses to build, so modal and check-params agree (exit 2)."""
    path = tmp_path / "short.toml"
    path.write_text("[beam]\ndamping_ratio = [0.01, 0.02]\n[model]\nmodes = 3\n", encoding="utf-8")
    for command in ("modal", "check-params"):
        status, out, err = _run_cli([command, "--config", str(path)], capsys)
        _assert_one_line_error(status, out, err, "beam.damping_ratio", "[0.01, 0.02]", "at least 3 values")
    path.write_text("[beam]\ndamping_ratio = [0.01, 0.02]\n", encoding="utf-8")  # 1 mode: valid, until --modes 3
    status, out, err = _run_cli(["check-params", "--config", str(path), "--modes", "3"], capsys)
    _assert_one_line_error(status, out, err, "beam.damping_ratio", "at least 3 values")
    # and --modes 2 makes the same file valid for the modal analysis
    status, out, err = _run_cli(["modal", "--config", str(path), "--modes", "2", "--json"], capsys)
    assert status == 0 and json.loads(out)["damping_ratios"] == pytest.approx([0.01, 0.02], abs=1e-12)


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["modal", "--config", "/nonexistent/rig.toml"], ("config", "/nonexistent/rig.toml")),
        (["modal", "--config", "no-such-preset"], ("config", "no-such-preset")),
        (["modal", "--modes", "0"], ("--modes", "0")),
        (["modal", "--modes", "13"], ("--modes", "13")),
        (["check-params", "--modes", "99"], ("--modes", "99")),
        (["modal", "--modes", "three"], ("--modes", "three")),
        (["modal", "--angle", "nan"], ("angle", "nan")),
        (["modal", "--joint", "welded"], ("--joint", "welded")),
    ],
)
def test_bad_command_line_gives_one_line_and_status_2(
    capsys: pytest.CaptureFixture[str], argv: list[str], needles: tuple[str, ...]
) -> None:
    status, out, err = _run_cli(argv, capsys)
    _assert_one_line_error(status, out, err, *needles)


def test_config_folder_and_binary_file_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _run_cli(["modal", "--config", str(tmp_path)], capsys)
    _assert_one_line_error(status, out, err, "config", str(tmp_path))
    binary = tmp_path / "rig.toml"
    binary.write_bytes(b"\xff\xfe[beam]\x00")
    status, out, err = _run_cli(["modal", "--config", str(binary)], capsys)
    _assert_one_line_error(status, out, err, "config", str(binary))


def test_config_error_names_key_value_and_range() -> None:
    """The message says what would have been valid, with the unit."""
    with pytest.raises(ConfigError) as info:
        make_rig("unitau").with_values(beam={"damping_ratio": 1.0})
    err = info.value
    assert err.key == "beam.damping_ratio" and err.value == 1.0
    assert str(err) == "beam.damping_ratio = 1.0: expected a finite number in [0, 1) [1]"
    with pytest.raises(ConfigError, match=r"link\.length = -0\.3: expected a finite number in \[0\.001, 100\] \[m\]"):
        make_rig("unitau").with_values(link={"length": -0.3})
    with pytest.raises(ConfigError, match=r"model\.modes = 13: expected an integer in \[1, 12\]"):
        load_rig(modes=13)
    assert isinstance(err, FsmsError) and isinstance(err, ValueError)


def test_missing_required_key_is_a_config_error() -> None:
    """build_rig from an incomplete mapping names the first missing key (no TypeError)."""
    with pytest.raises(ConfigError, match=r"beam\.youngs_modulus = None: expected a value"):
        build_rig({"beam": {"length": 1.0}})


def test_with_values_validates_like_a_file() -> None:
    rig = make_rig("unitau")
    for bad in ({"beam": {"length": math.nan}}, {"link": {"colour": 1}}, {"wheels": {"count": 4}}):
        with pytest.raises(ConfigError):
            rig.with_values(**bad)


# --------------------------------------------------------------------------- good configurations
def _same_except(a: Rig, b: Rig, changed: set[str]) -> None:
    """Every key of a and b agrees except those in ``changed`` (``section.key``)."""
    da, db = a.to_dict(), b.to_dict()
    for sec in SECTIONS:
        for k in set(da[sec]) | set(db[sec]):
            if f"{sec}.{k}" not in changed:
                assert da[sec].get(k) == db[sec].get(k), f"{sec}.{k}"


def test_presets_load() -> None:
    assert set(PRESETS) == {"unitau", "paper-table1"} and DEFAULT_PRESET == "unitau"
    default = load_rig()
    assert default.name == "unitau"
    _same_except(default, load_rig("unitau"), set())
    unitau, paper = load_rig("unitau"), load_rig("paper-table1")
    # unitau: I derived from the section; paper-table1: Table 1's I literally
    assert unitau.beam.area_moment is None
    assert unitau.beam.I == pytest.approx(0.0254 * 0.0052**3 / 12, rel=1e-15)
    assert unitau.beam.I == pytest.approx(2.976e-10, rel=1e-3)
    assert paper.beam.I == 2.97e-9
    # Table 1 values as printed
    for rig in (unitau, paper):
        assert (rig.beam.length, rig.beam.youngs_modulus, rig.beam.mass_per_length) == (0.81, 7.1e10, 0.32)
        assert (rig.link.mass, rig.link.length, rig.motor.gear_ratio) == (0.45, 0.30, 20.0)
    # first modes of docs/model.rst item 2: ~15.3 rad/s (unitau) and ~48 rad/s (paper-table1)
    assert cantilever_tip_mass_frequencies(unitau.beam, unitau.tip_mass, 1)[0] == pytest.approx(15.3, abs=0.1)
    assert cantilever_tip_mass_frequencies(paper.beam, paper.tip_mass, 1)[0] == pytest.approx(48.0, abs=0.5)
    assert paper.control.sample_time == 0.032
    # every assumption names a real key of the rig, with a reason
    for rig in (unitau, paper):
        assert rig.assumptions
        for key, why in rig.assumptions.items():
            sec, name = key.split(".")
            assert name in {f.name for f in dataclasses.fields(SECTIONS[sec])}, key
            assert len(why) > 10


def test_file_overrides_a_subset(tmp_path: Path) -> None:
    """A file changes only what it names; the overridden keys stop being assumptions."""
    path = tmp_path / "rig.toml"
    path.write_text("[link]\ninertia = 0.004\nhub_mass = 0.12\n[model]\nmodes = 4\n", encoding="utf-8")
    rig = load_rig(path)
    base = load_rig("unitau")
    assert rig.name == str(path)
    assert (rig.link.inertia, rig.link.hub_mass, rig.model.modes) == (0.004, 0.12, 4)
    _same_except(rig, base, {"link.inertia", "link.hub_mass", "model.modes"})
    for key in ("link.inertia", "link.hub_mass", "model.modes"):
        assert key in base.assumptions and key not in rig.assumptions
    assert set(base.assumptions) - set(rig.assumptions) == {"link.inertia", "link.hub_mass", "model.modes"}
    assert rig.tip_mass == pytest.approx(0.45 + 0.12, rel=1e-15)
    assert rig.joint_inertia == pytest.approx(0.004 + 20.0**2 * rig.motor.rotor_inertia, rel=1e-15)


def test_file_with_base_preset(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text('base = "paper-table1"\n[control]\nsample_time = 0.01\n', encoding="utf-8")
    rig = load_rig(path)
    paper = load_rig("paper-table1")
    assert rig.beam.I == 2.97e-9 and rig.control.sample_time == 0.01
    _same_except(rig, paper, {"control.sample_time"})
    assert dict(rig.assumptions) == {k: v for k, v in paper.assumptions.items() if k != "control.sample_time"}


def test_section_change_rederives_area_moment(tmp_path: Path) -> None:
    """Width/thickness overrides re-derive I (unitau) unless I is given explicitly (paper-table1)."""
    path = tmp_path / "rig.toml"
    path.write_text("[beam]\nwidth = 0.03\nthickness = 0.004\n", encoding="utf-8")
    rig = load_rig(path)
    assert rig.beam.I == pytest.approx(0.03 * 0.004**3 / 12, rel=1e-15)
    assert rig.beam.EI == pytest.approx(7.1e10 * 0.03 * 0.004**3 / 12, rel=1e-15)
    base = load_rig("unitau")
    ratio = cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, 2) / cantilever_tip_mass_frequencies(
        base.beam, base.tip_mass, 2)
    assert ratio == pytest.approx([math.sqrt(rig.beam.I / base.beam.I)] * 2, rel=1e-12)  # ω ∝ sqrt(EI) at fixed ρ
    path.write_text('base = "paper-table1"\n[beam]\nthickness = 0.004\n', encoding="utf-8")
    assert load_rig(path).beam.I == 2.97e-9
    path.write_text("[beam]\nthickness = 0.004\narea_moment = 1.1e-10\n", encoding="utf-8")
    assert load_rig(path).beam.I == 1.1e-10


def test_modes_override_and_check_modes() -> None:
    rig = load_rig("unitau", modes=6)
    assert rig.model.modes == 6
    assert "model.modes" not in rig.assumptions  # the user chose it
    assert load_rig("unitau", modes=2.0).model.modes == 2  # a whole float is a count
    for n in range(1, MAX_MODES + 1):
        assert check_modes(n) == n
    for bad in (0, 13, -1, 2.5, True, "3", math.nan, None):
        with pytest.raises(ConfigError, match="modes"):
            check_modes(bad)


@pytest.mark.parametrize("name", ["paper-table1", *RIG_NAMES])
def test_to_dict_round_trips(name: str) -> None:
    rig = make_rig(name)
    again = build_rig(rig.to_dict(), name=rig.name, assumptions=rig.assumptions)
    assert again == rig
    for sec in SECTIONS:
        assert getattr(again, sec) == getattr(rig, sec)
    assert dict(again.assumptions) == dict(rig.assumptions)


def test_damping_ratios_per_mode() -> None:
    scalar = make_rig("stiff").beam
    assert scalar.damping_ratios(3) == (0.02, 0.02, 0.02)
    listed = make_rig("heavy").beam
    assert listed.damping_ratios(2) == (0.004, 0.011)
    assert len(listed.damping_ratios(12)) == 12
    short = make_rig("unitau").with_values(beam={"damping_ratio": [0.01, 0.02]}).beam
    with pytest.raises(ConfigError, match=r"beam\.damping_ratio"):
        short.damping_ratios(3)


def test_rig_is_frozen_and_described() -> None:
    rig = make_rig("unitau")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.beam.length = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.link = rig.link  # type: ignore[misc]
    rows = {r["key"]: r for r in rig.describe()}
    assert rows["beam.area_moment"]["value"] == pytest.approx(rig.beam.I)  # derived value shown
    assert rows["beam.length"]["unit"] == "m" and rows["beam.length"]["assumption"] is None
    assert rows["link.inertia"]["assumption"] == rig.assumptions["link.inertia"]
    n_fields = sum(len(dataclasses.fields(cls)) for cls in SECTIONS.values())
    assert len(rows) == n_fields
    assert hash(rig) == hash(make_rig("unitau"))
