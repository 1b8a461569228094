"""The parameter audit (check-params): each check recomputed independently."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fsms_design.audit import MIN_SAMPLES_PER_PERIOD, MISMATCH, Finding, audit, findings_json
from fsms_design.cli import main
from fsms_design.config import Rig, load_rig
from fsms_design.model import FsmsModel
from fsms_design.modes import cantilever_tip_mass_frequencies
from tests.conftest import make_rig


def by_key(findings: list[Finding], key: str) -> list[Finding]:
    return [f for f in findings if f.key == key]


def warned(findings: list[Finding], key: str) -> bool:
    return any(f.level == "warning" for f in by_key(findings, key))


def first_mode(rig: Rig) -> float:
    return float(cantilever_tip_mass_frequencies(rig.beam, rig.link.mass + rig.link.hub_mass, 1)[0])


# --------------------------------------------------------------------------- area moment
def test_paper_table1_factor_ten_area_moment() -> None:
    """Table 1's I = 2.97e-9 m^4 is 9.98 times b h^3/12 of its own 25.4 x 5.2 mm section."""
    findings = audit(load_rig("paper-table1"))
    (f,) = by_key(findings, "beam.area_moment")
    assert f.level == "warning"
    section = 0.0254 * 0.0052**3 / 12
    assert f.values["ratio"] == pytest.approx(2.97e-9 / section, rel=1e-12)
    assert f.values["ratio"] == pytest.approx(9.98, abs=0.005)
    assert "9.98" in f.message and "factor of 10" in f.message


def test_unitau_area_moment_consistent(rig: Rig) -> None:
    """unitau and the non-preset rigs with a derived I: a note, ratio 1."""
    f = by_key(audit(rig), "beam.area_moment")[0]
    section = rig.beam.width * rig.beam.thickness**3 / 12
    assert f.values["ratio"] == pytest.approx(rig.beam.I / section, rel=1e-14)
    assert (f.level == "warning") == (abs(rig.beam.I / section - 1) > MISMATCH)
    if rig.beam.area_moment is None:
        assert f.level == "note" and f.values["ratio"] == 1.0


def test_area_moment_about_the_wrong_axis() -> None:
    rig = make_rig("unitau")
    b = rig.beam
    wrong = rig.with_values(beam={"area_moment": b.thickness * b.width**3 / 12})
    (f,) = by_key(audit(wrong), "beam.area_moment")
    assert f.level == "warning" and "wrong axis" in f.message
    # a 3 % discrepancy (data-sheet rounding) is not flagged
    close = rig.with_values(beam={"area_moment": 1.03 * b.I})
    assert not warned(audit(close), "beam.area_moment")


# --------------------------------------------------------------------------- mass per length
@pytest.mark.parametrize(("name", "level"), [("unitau", "warning"), ("stiff", "note")])
def test_mass_per_length_vs_density(name: str, level: str) -> None:
    """unitau: ρ = 0.32 kg/m is 10.3 % below 2700·b·h = 0.357 (reported); the steel rig matches."""
    rig = make_rig(name)
    (f,) = by_key(audit(rig), "beam.mass_per_length")
    solid = rig.beam.density * rig.beam.width * rig.beam.thickness
    assert f.values["density_x_area_kg_m"] == pytest.approx(solid, rel=1e-15)
    assert f.values["ratio"] == pytest.approx(rig.beam.mass_per_length / solid, rel=1e-15)
    assert f.level == level
    if name == "unitau":
        assert solid == pytest.approx(0.3566, abs=1e-4) and "-10.3 %" in f.message


# --------------------------------------------------------------------------- sampling and modes
def test_paper_sample_time_warning() -> None:
    """32 ms against the 48 rad/s first mode: 2π/(ω_1 Ts) = 4.07 samples per period."""
    rig = load_rig("paper-table1")
    (f,) = by_key(audit(rig), "control.sample_time")
    per = 2 * math.pi / (first_mode(rig) * 0.032)
    assert f.level == "warning" and f.values["samples_per_period"] == pytest.approx(per, rel=1e-12)
    assert per == pytest.approx(4.07, abs=0.01)
    assert not by_key(audit(load_rig("unitau")), "control.sample_time")


@pytest.mark.parametrize("per", [MIN_SAMPLES_PER_PERIOD * 0.99, MIN_SAMPLES_PER_PERIOD * 1.01])
def test_sample_time_threshold(rig: Rig, per: float) -> None:
    """Warned iff fewer than MIN_SAMPLES_PER_PERIOD samples per first-mode period."""
    ts = 2 * math.pi / (first_mode(rig) * per)
    findings = audit(rig.with_values(control={"sample_time": ts}))
    assert bool(by_key(findings, "control.sample_time")) == (per < MIN_SAMPLES_PER_PERIOD)


def _modes_below(rig: Rig, ts: float) -> int:
    w = cantilever_tip_mass_frequencies(rig.beam, rig.link.mass + rig.link.hub_mass, 60)
    assert w[-1] > math.pi / ts  # enough modes computed to count them all
    return int(np.sum(w < math.pi / ts))


def test_mode_count_adequacy(rig: Rig) -> None:
    """Too few modes below Nyquist: spillover warning; all covered: a note; above Nyquist: warning."""
    ts = rig.control.sample_time
    below = _modes_below(rig, ts)
    assert below >= 1
    if below > 1:
        (f,) = by_key(audit(rig, modes=below - 1), "model.modes")
        assert f.level == "warning" and f.values["modes_below_nyquist"] == below and "spillover" in f.message
    if below <= 12:
        (f,) = by_key(audit(rig, modes=below), "model.modes")
        assert f.level == "note" and f.values["modes_below_nyquist"] == below
    if below < 12:
        (f,) = by_key(audit(rig, modes=below + 1), "model.modes")
        assert f.level == "warning" and "above the Nyquist" in f.message


def test_unitau_default_modes_warning() -> None:
    """unitau at 1 ms: five beam modes lie below π/Ts = 3142 rad/s, one is modelled."""
    rig = load_rig("unitau")
    (f,) = by_key(audit(rig), "model.modes")
    assert f.level == "warning" and f.values["modes_below_nyquist"] == _modes_below(rig, 1e-3) == 5
    (f,) = by_key(audit(load_rig("paper-table1"), modes=2), "model.modes")
    assert f.level == "warning" and "mode 2" in f.message  # 623 rad/s > π/32 ms = 98 rad/s


# --------------------------------------------------------------------------- plain-words numbers
def test_first_mode_and_static_numbers(rig: Rig) -> None:
    """Frequencies, tip compliance L^3/(3EI) and gravity sag, cross-checked with the assumed modes."""
    findings = audit(rig)
    freq = next(f for f in findings if "first_mode_rad_s" in f.values)
    exact = cantilever_tip_mass_frequencies(rig.beam, rig.tip_mass, 2)
    assert freq.values["first_mode_rad_s"] == pytest.approx(exact[0], rel=1e-14)
    assert freq.values["second_mode_rad_s"] == pytest.approx(exact[1], rel=1e-14)
    static = next(f for f in findings if "tip_compliance_m_per_n" in f.values)
    b = rig.beam
    assert static.values["tip_compliance_m_per_n"] == pytest.approx(b.length**3 / (3 * b.EI), rel=1e-14)
    # Independent: the assumed-mode static tip compliance φ(L)^T K_ff^-1 φ(L) converges to
    # it from below (Rayleigh–Ritz in the compliance); 12 modes: within 0.1 %.
    model = FsmsModel(rig, 12)
    c12 = model.tip @ np.linalg.solve(model.K_ff, model.tip)
    assert c12 <= static.values["tip_compliance_m_per_n"] * (1 + 1e-9)
    assert c12 == pytest.approx(static.values["tip_compliance_m_per_n"], rel=1e-3)
    g = 9.80665
    sag = rig.tip_mass * g * b.length**3 / (3 * b.EI) + b.mass_per_length * g * b.length**4 / (8 * b.EI)
    assert static.values["gravity_sag_m"] == pytest.approx(sag, rel=1e-14)


def test_damping_decay_time() -> None:
    """unitau's ζ = 0.0064 was calibrated to the paper's ~40 s decay: ln 50/(ζ ω_1) = 40 s."""
    rig = load_rig("unitau")
    (f,) = [f for f in by_key(audit(rig), "beam.damping_ratio") if "decay_to_2pct_s" in f.values]
    assert f.values["decay_to_2pct_s"] == pytest.approx(math.log(50) / (0.0064 * first_mode(rig)), rel=1e-12)
    assert f.values["decay_to_2pct_s"] == pytest.approx(40.0, abs=0.5)
    undamped = audit(rig.with_values(beam={"damping_ratio": 0.0}))
    assert any("undamped" in f.message for f in by_key(undamped, "beam.damping_ratio"))


def test_short_damping_list_warned() -> None:
    rig = make_rig("unitau").with_values(beam={"damping_ratio": [0.01, 0.02]})
    assert warned(audit(rig, modes=3), "beam.damping_ratio")
    assert not warned(audit(rig, modes=2), "beam.damping_ratio")


def test_motor_numbers_and_constants() -> None:
    rig = make_rig("stiff")
    m = rig.motor
    (f,) = by_key(audit(rig), "motor")
    stall = m.gear_ratio * m.torque_constant * m.voltage_limit / m.resistance
    m_rr = rig.link.mass * rig.link.length**2 / 4 + rig.link.inertia + m.gear_ratio**2 * m.rotor_inertia
    assert f.values["peak_joint_torque_n_m"] == pytest.approx(stall, rel=1e-14)
    assert f.values["peak_joint_accel_rad_s2"] == pytest.approx(stall / m_rr, rel=1e-14)
    limited = rig.with_values(motor={"current_limit": 1.0})
    (f,) = by_key(audit(limited), "motor")
    assert f.values["peak_joint_torque_n_m"] == pytest.approx(m.gear_ratio * m.torque_constant * 1.0, rel=1e-14)
    assert not by_key(audit(rig), "motor.back_emf_constant")
    assert warned(audit(rig.with_values(motor={"back_emf_constant": 0.08})), "motor.back_emf_constant")


def test_warnings_first_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    rig = load_rig("paper-table1")
    findings = audit(rig)
    levels = [f.level for f in findings]
    assert levels == sorted(levels, key=lambda lv: lv != "warning")
    js = findings_json(rig, findings)
    assert set(js) == {"config", "warnings", "notes", "assumptions"}
    assert main(["check-params", "--config", "paper-table1", "--json"]) == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)  # the whole of stdout is exactly one JSON object
    assert isinstance(doc, dict) and out.err == ""
    assert doc["config"] == "paper-table1"
    (w,) = [w for w in doc["warnings"] if w["key"] == "beam.area_moment"]
    assert w["values"]["ratio"] == pytest.approx(9.979, abs=1e-3)
    assert doc["assumptions"] == dict(rig.assumptions)
    assert {n["key"] for n in doc["notes"]} >= {"beam", "motor"}


def test_check_params_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-params", "--config", "paper-table1"]) == 0
    out = capsys.readouterr().out
    assert "WARNING  beam.area_moment" in out and "factor of 10" in out
    assert "assumptions" in out
    assert main(["check-params", "--config", "unitau", "--modes", "5"]) == 0
    out = capsys.readouterr().out
    assert "5 mode(s)" in out and "WARNING  beam.area_moment" not in out
    assert "    model.modes: the paper" not in out  # --modes chose the count: no longer an assumption
