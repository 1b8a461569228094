"""Frequency-domain views of a design: the loop at the plant input, the beam's response, the root locus.

- :func:`loop_bode`: the loop ``L(s) = K (sI − A)^-1 B`` of a static state feedback
  ``u = ddq_r = −K x`` broken at the plant input (the joint-acceleration demand the servo
  receives), on the design model (docs/model.rst, conventions), with its gain and phase
  margins and their crossover frequencies (:func:`fsms_design.design.analysis.loop_margin_data`);
- :func:`tip_response`: the frequency response from the joint acceleration ``ddq_r`` to the tip
  deflection ``w(L_f)`` of the design model (``n`` assumed modes) and of the truth plant
  (``P`` modes, :func:`fsms_design.plant.truth_plant_modes`), both with the joint
  acceleration as input (the ``design`` linearisation of :func:`fsms_design.linearize.linearize`:
  ``M_ff ddq_f + B_f dq_f + K_ff q_f = −M_fr(q_r0) ddq_r``, Eqs. 14–17), so the unmodelled
  modes show as the truth plant's extra resonances;
- :func:`damping_locus`: the closed-loop poles of each design method as its damping target
  sweeps (a root locus over the design parameter ``ζ``), recomputed from the gains.

Every function returns frozen arrays for :mod:`fsms_design.plots` to draw.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .design.analysis import DesignModel, loop_margin_data, plant_input_loop, split_modes
from .frozen import readonly
from .linearize import linearize
from .model import FsmsModel

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Points of the log-spaced part of a frequency grid (about 200 per decade over the 3–4 decades drawn).
GRID_POINTS = 800

#: Half-width, in units of ``ζ_k ω_k``, of the dense patch around each lightly damped mode, and its points:
#: the half-power band is ``±ζω``, so ``±4 ζω`` in 41 steps puts the sampled peak within ``0.2 ζ`` (relative)
#: of the true one.
PATCH_WIDTH, PATCH_POINTS = 4.0, 41


def frequency_grid(lo: float, hi: float, modes: Sequence[tuple[float, float]] = (),
                   exact: Sequence[float] = ()) -> Array:
    """A log grid ``lo..hi`` [rad/s] densified around each resonance, with ``exact`` points added.

    Parameters
    ----------
    lo, hi : float
        Ends of the grid [rad/s], ``0 < lo < hi``.
    modes : sequence of (float, float), optional
        ``(ω_k [rad/s], ζ_k [1])`` of lightly damped modes: :data:`PATCH_POINTS` points over
        ``ω_k ± PATCH_WIDTH ζ_k ω_k`` each (the mode's own frequency among them).
    exact : sequence of float, optional
        Frequencies put on the grid as they are (e.g. crossovers); non-finite ones are skipped.

    Returns
    -------
    ndarray
        Ascending, unique frequencies within ``[lo, hi]`` [rad/s].
    """
    parts = [np.logspace(math.log10(lo), math.log10(hi), GRID_POINTS)]
    for w, z in modes:
        half = PATCH_WIDTH * max(float(z), 1e-4) * float(w)
        parts.append(np.linspace(w - half, w + half, PATCH_POINTS))
    parts.append(np.array([float(w) for w in exact if math.isfinite(w)]))
    g = np.unique(np.concatenate(parts))
    return g[(g >= lo) & (g <= hi)]


def _response(sys: ct.StateSpace, omega: Array) -> CArray:
    """``G(jω)`` of a SISO system on ``omega`` (python-control :func:`control.frequency_response`)."""
    return np.asarray(ct.frequency_response(sys, omega).complex, complex).reshape(-1)


def unwrapped_phase_deg(g: CArray) -> Array:
    """Unwrapped phase of a frequency response, shifted by whole turns to start in ``(−360°, 0°]``.

    Parameters
    ----------
    g : ndarray of complex
        Response on an ascending grid, fine enough that the phase moves less than 180° per step.

    Returns
    -------
    ndarray
        Phase [deg], continuous along the grid.
    """
    ph = np.degrees(np.unwrap(np.angle(g)))
    return ph - 360.0 * math.ceil(ph[0] / 360.0) if ph.size else ph


# --------------------------------------------------------------------------- the loop at the plant input
@dataclass(frozen=True)
class LoopBode:
    """Bode data of the loop at the plant input with its margins.

    Attributes
    ----------
    omega
        Frequencies [rad/s] (the crossover frequencies included exactly).
    response
        ``L(jω)`` [1].
    magnitude_db, phase_deg
        ``20 log10 |L|`` [dB] and the unwrapped phase [deg].
    gain_margin, phase_margin_deg
        Margins [1], [deg] (``inf`` where the phase, the gain, never crosses over).
    omega_pc, omega_gc
        Phase crossover (``∠L = −180°``) and gain crossover (``|L| = 1``) [rad/s]; ``nan`` for none.
    """

    omega: Array
    response: CArray
    magnitude_db: Array
    phase_deg: Array
    gain_margin: float
    phase_margin_deg: float
    omega_pc: float
    omega_gc: float


def loop_bode(dm: DesignModel, K: ArrayLike) -> LoopBode:
    """Bode data of ``L(s) = K (sI − A)^-1 B`` at the plant input and its margins.

    The loop of ``u = ddq_r = −K x`` on the design model (Eqs. 14–17 with the joint
    acceleration as input) broken at ``u``.  The grid spans a decade below the slower of the
    joint bandwidth and the crossovers to three times the fastest beam mode, densified at the
    beam resonances, with the crossover frequencies on it exactly (:func:`frequency_grid`).

    Parameters
    ----------
    dm : DesignModel
        The design model (:func:`fsms_design.design.analysis.prepare`).
    K : array_like, shape (2n + 2,)
        State-feedback gains [rad/s² per state unit].

    Returns
    -------
    LoopBode
        ``L(jω)``, its magnitude [dB] and phase [deg], the margins and crossover frequencies.

    Examples
    --------
    >>> from fsms_design.config import load_rig
    >>> from fsms_design.design import DesignOptions, tune
    >>> from fsms_design.design.analysis import prepare
    >>> model = FsmsModel(load_rig("unitau"), 1)
    >>> b = loop_bode(prepare(model, 0.0, DesignOptions()), tune(model, "place", 0.05).K)
    >>> i = list(b.omega).index(b.omega_gc)  # the gain crossover is on the grid: |L| = 1 there
    >>> round(float(abs(b.response[i])), 9), bool(abs(b.phase_deg[i] + 180 - b.phase_margin_deg) < 1e-6)
    (1.0, True)
    """
    K = np.asarray(K, float)
    gm, pm, wpc, wgc = loop_margin_data(dm, K)
    finite = [w for w in (wpc, wgc) if math.isfinite(w) and w > 0.0]
    lo = 0.1 * min([dm.joint_bandwidth, *finite])
    hi = 3.0 * max([float(dm.omega[-1]), *finite])
    omega = frequency_grid(lo, hi, list(zip(dm.omega, dm.zeta0, strict=True)), finite)
    g = _response(plant_input_loop(dm, K), omega)
    return LoopBode(omega=readonly(omega, None), response=readonly(g, None),
                    magnitude_db=readonly(20.0 * np.log10(np.abs(g)), None),
                    phase_deg=readonly(unwrapped_phase_deg(g), None), gain_margin=gm, phase_margin_deg=pm,
                    omega_pc=wpc, omega_gc=wgc)


# --------------------------------------------------------------------------- joint acceleration to tip deflection
@dataclass(frozen=True)
class TipResponse:
    """``w(L_f) / ddq_r`` of the design model and the truth plant on one grid.

    Attributes
    ----------
    omega
        Frequencies [rad/s].
    design, truth
        Responses [m s²/rad] (per unit joint acceleration) of the ``n``-mode design model and the
        ``P``-mode truth plant.
    design_modes, truth_modes
        ``n`` and ``P``.
    design_frequencies, truth_frequencies
        Locked-joint frequencies of each model [rad/s] (where the resonances are).
    nyquist_rad_s
        ``π / Ts`` of the controller's sample time [rad/s].
    """

    omega: Array
    design: CArray
    truth: CArray
    design_modes: int
    truth_modes: int
    design_frequencies: Array
    truth_frequencies: Array
    nyquist_rad_s: float


def tip_channel(model: FsmsModel, q_r0: float = 0.0) -> ct.StateSpace:
    """The channel from the joint acceleration to the tip deflection of the design linearisation.

    Parameters
    ----------
    model : FsmsModel
        The model (its ``n`` assumed modes).
    q_r0 : float, optional
        Joint angle of the operating point [rad].

    Returns
    -------
    control.StateSpace
        SISO ``ddq_r`` [rad/s²] -> ``w_tip`` [m] (:func:`fsms_design.linearize.linearize`, ``"design"``).
    """
    lin = linearize(model, q_r0, "design")
    c, d = lin.output_row("w_tip")
    return ct.ss(lin.A, lin.B, c[None, :], d[None, :])


def tip_response(model: FsmsModel, truth: FsmsModel, sample_time: float, q_r0: float = 0.0) -> TipResponse:
    """The joint-acceleration-to-tip responses of the design model and of the truth plant on one grid.

    The grid spans a decade below the first beam mode to 1.5 times the larger of the truth plant's
    fastest mode and the Nyquist frequency ``π / Ts``, densified at both models' resonances.

    Parameters
    ----------
    model : FsmsModel
        The design model's ``n`` assumed modes.
    truth : FsmsModel
        The truth plant's ``P`` modes (:func:`fsms_design.plant.truth_plant_modes`).
    sample_time : float
        Controller sample time ``Ts`` [s] (for the Nyquist frequency).
    q_r0 : float, optional
        Joint angle of the operating point [rad].

    Returns
    -------
    TipResponse
        Both responses [m s²/rad], the locked-joint frequencies and ``π / Ts``.
    """
    wd, wt = model.locked_modes[0], truth.locked_modes[0]
    zd = np.asarray(model.rig.beam.damping_ratios(model.n), float)
    zt = np.asarray(truth.rig.beam.damping_ratios(truth.n), float)
    nyquist = math.pi / float(sample_time)
    omega = frequency_grid(0.1 * float(min(wd[0], wt[0])), 1.5 * max(float(wt[-1]), nyquist),
                           [*zip(wd, zd, strict=True), *zip(wt, zt, strict=True)])
    return TipResponse(omega=readonly(omega, None), design=readonly(_response(tip_channel(model, q_r0), omega), None),
                       truth=readonly(_response(tip_channel(truth, q_r0), omega), None), design_modes=model.n,
                       truth_modes=truth.n, design_frequencies=readonly(wd, None),
                       truth_frequencies=readonly(wt, None), nyquist_rad_s=nyquist)


def static_tip_gain(model: FsmsModel, q_r0: float = 0.0) -> float:
    """Tip deflection per unit joint acceleration at zero frequency: ``−φ(L_f)ᵀ K_ff⁻¹ M_fr(q_r0)``.

    The quasi-static beam of ``K_ff q_f = −M_fr ddq_r`` (Eq. 14 without the beam's inertia and
    damping; ``K_ff`` of Eq. 20, ``M_fr`` of Eq. 16).

    Parameters
    ----------
    model : FsmsModel
        The model.
    q_r0 : float, optional
        Joint angle [rad].

    Returns
    -------
    float
        ``w_tip / ddq_r`` at ``ω → 0`` [m s²/rad] (negative: the tip lags the accelerating link).
    """
    return -float(model.tip @ np.linalg.solve(model.K_ff, model.M_rf(q_r0)))


def resonance_peaks(omega: ArrayLike, response: ArrayLike) -> Array:
    """Frequencies of the local maxima of a response's magnitude on its grid.

    Parameters
    ----------
    omega : array_like
        Ascending frequencies [rad/s].
    response : array_like
        The response on ``omega``.

    Returns
    -------
    ndarray
        Frequencies [rad/s] of the interior local maxima of ``|response|``.
    """
    w = np.asarray(omega, float)
    a = np.abs(np.asarray(response))
    i = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    return w[i]


# --------------------------------------------------------------------------- root locus over the damping target
@dataclass(frozen=True)
class DampingLocus:
    """Closed-loop poles of one method over its damping targets.

    Attributes
    ----------
    targets
        Damping targets ``ζ`` (ascending) [1].
    flexible
        ``(targets, n)``: each flexible mode's pole (upper half plane; ``−ωζ`` for a real pair) [rad/s].
    joint
        ``(targets, 2)``: the joint pair [rad/s].
    """

    targets: Array
    flexible: CArray
    joint: CArray


def damping_locus(dm: DesignModel, gains: Mapping[float, ArrayLike]) -> DampingLocus:
    """The locus of ``eig(A − BK)`` on the design model over the damping targets of the gains.

    The poles are split into the joint pair and the flexible modes (one per mode, in ascending
    open-loop frequency) by :func:`fsms_design.design.analysis.split_modes`.

    Parameters
    ----------
    dm : DesignModel
        The design model the gains were designed on.
    gains : mapping of float to array_like
        Target ``ζ`` -> that design's ``K``.

    Returns
    -------
    DampingLocus
        Targets (ascending), each one's flexible poles and joint pair [rad/s].
    """
    targets = sorted(float(z) for z in gains)
    splits = [split_modes(dm, np.asarray(gains[z], float)) for z in targets]
    flex = np.array([np.asarray(s.flexible, complex) for s in splits]).reshape(len(targets), dm.n)
    joint = np.array([np.asarray(s.joint, complex) for s in splits]).reshape(len(targets), -1)
    return DampingLocus(targets=readonly(np.array(targets), None), flexible=readonly(flex, None),
                        joint=readonly(joint, None))
