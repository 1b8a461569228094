"""What every design method shares: the scaled design model, checks, and closed-loop analysis.

The design model (docs/model.rst, conventions) is the linearisation with the joint acceleration as input,

    x = [q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn],   u = ddq_r = -K x,
    M_ff ddq_f + B_f dq_f + K_ff q_f = -M_fr(q_r0) u.

**Scaling.**  In these raw coordinates the problem is badly scaled: ``q_f`` is of the order of
1e-3 m, ``q_r`` of radians, and the frequencies span 1..1e4 rad/s.  Every method therefore
works in *energy coordinates* ``xi = T^-1 x``:

    xi = [sqrt(M_rr) omega_j q_r,  omega_k eta_k,  sqrt(M_rr) dq_r,  deta_k],   q_f = Phi eta,

with ``Phi`` the mass-normalised locked-joint modes (``Phi^T M_ff Phi = I``), ``omega_k`` their
frequencies and ``omega_j`` the joint bandwidth.  Then ``|xi|^2 / 2`` is the beam's modal
energy (kinetic plus potential, Eq. 6/7) plus a joint energy of the same size, every state is
in sqrt(J), each beam mode is a 2x2 block, and the input reaches mode ``k`` with the
dimensionless gain ``sqrt(kappa_k)`` (the joint-to-mode coupling of :mod:`fsms_design.modal`).
Placement and the LMIs also divide time by ``omega_1`` so their eigenvalues are O(1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
import scipy.optimize as so
from numpy.typing import NDArray

from ..checks import check_angle
from ..errors import DesignError, InputError
from ..frozen import readonly
from ..linearize import LinearModel, linearize
from ..modal import beam_modes, sort_eigs
from ..model import FsmsModel
from ..numerics import pluck_state
from .options import DesignOptions

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Relative PBH margin below which a mode counts as uncontrollable (see :func:`pbh_margins`).
PBH_TOL = 1e-8

#: Initial tip deflection of the "pluck" response the peaks are normalised to [m].
PLUCK_M = 1.0e-3


@dataclass(frozen=True)
class DesignModel:
    """The linear design model at ``q_r0`` with its scaling and modal data.

    Attributes
    ----------
    linear
        The design model it was built from, :func:`fsms_design.linearize.linearize`
        (``"design"``) at ``q_r0``: labelled states, input and outputs; :attr:`A`, :attr:`B`
        are its matrices.
    omega, zeta0, phi
        Locked-joint frequencies [rad/s], open-loop damping ratios [1] and mass-normalised
        modes (columns) [1/sqrt(kg)].
    T
        ``x = T xi`` (see module docstring); ``At = T^-1 A T``, ``Bt = T^-1 B``.
    joint_bandwidth, joint_damping
        The joint regulation pair [rad/s], [1].
    omega_ref
        Time scale of placement and LMIs, ``omega_1`` [rad/s].
    M_fr
        Coupling column ``M_fr(q_r0)`` [kg m] (Eq. 16).
    """

    model: FsmsModel
    q_r0: float
    n: int
    linear: LinearModel
    omega: Array
    zeta0: Array
    phi: Array
    T: Array
    Tinv: Array
    At: Array
    Bt: Array
    joint_bandwidth: float
    joint_damping: float
    omega_ref: float
    M_fr: Array

    @property
    def A(self) -> Array:  # noqa: N802 - the state-space symbol
        """State matrix of the design model [1/s, 1/s^2]."""
        return self.linear.A

    @property
    def B(self) -> Array:  # noqa: N802
        """Input column of the joint acceleration ``(2n + 2, 1)``."""
        return self.linear.B

    @property
    def size(self) -> int:
        """Number of states ``2n + 2``."""
        return 2 * self.n + 2

    @property
    def i_dqr(self) -> int:
        """Index of ``dq_r`` in the state."""
        return self.n + 1

    def joint_poles(self) -> CArray:
        """The slow joint pair ``omega_j (-zeta_j +- i sqrt(1 - zeta_j^2))`` [1/s]."""
        wj, zj = self.joint_bandwidth, self.joint_damping
        p = wj * complex(-zj, np.sqrt(1.0 - zj * zj))
        return np.array([p, p.conjugate()])

    def target_frequencies(self, options: DesignOptions) -> Array:
        """Closed-loop natural frequency per flexible mode [rad/s] (kept, scaled or given)."""
        if options.target_frequencies is None:
            return self.omega * options.frequency_scale
        tf = np.asarray(options.target_frequencies, float)
        if tf.shape != (self.n,):
            raise InputError(
                f"options.target_frequencies = {list(tf)}: expected {self.n} frequencies (one per mode)"
            )
        return tf

    def gains_from_k(self, K: Array) -> tuple[Array, Array]:
        """The paper's ``G_P``, ``G_D`` (Eq. 26) realised by a state feedback ``u = -K x``.

        The reaction on the beam is ``M_fr u`` (Eq. 25), so the beam-state part of ``K`` acts
        as ``G_P = -M_fr K_qf``, ``G_D = -M_fr K_dqf`` (rank one: one actuator) [N/m, N s/m].
        """
        n = self.n
        return -np.outer(self.M_fr, K[1 : n + 1]), -np.outer(self.M_fr, K[n + 2 :])


def scaling(model: FsmsModel, omega: Array, phi: Array, joint_bandwidth: float) -> Array:
    """The matrix ``T`` of ``x = T xi`` (energy coordinates, module docstring)."""
    n = model.n
    s = np.sqrt(model.M_rr)
    T = np.zeros((2 * n + 2, 2 * n + 2))
    T[0, 0] = 1.0 / (s * joint_bandwidth)
    T[1 : n + 1, 1 : n + 1] = phi / omega[None, :]
    T[n + 1, n + 1] = 1.0 / s
    T[n + 2 :, n + 2 :] = phi
    return T


def prepare(model: FsmsModel, q_r0: float, options: DesignOptions) -> DesignModel:
    """Linearise, scale and check the design model (angle threshold, controllability).

    Raises
    ------
    InputError
        ``q_r0`` where ``|cos q_r0| < options.min_cos_angle``.
    DesignError
        A mode the joint cannot reach (PBH test in the scaled basis).
    """
    q_r0 = check_angle(q_r0, options.min_cos_angle)  # finite, and M_rf ~ cos q_r0 far from zero
    lin = linearize(model, q_r0, "design")
    A, B = lin.A, lin.B
    omega, phi = model.locked_modes
    zeta0 = np.asarray(model.rig.beam.damping_ratios(model.n), float)
    wj = options.joint_bandwidth if options.joint_bandwidth is not None else options.joint_bandwidth_ratio * omega[0]
    if wj >= omega[0]:
        raise InputError(
            f"options.joint_bandwidth = {wj:g} rad/s: expected a joint bandwidth below the first beam "
            f"mode ({omega[0]:.4g} rad/s)"
        )
    T = scaling(model, omega, phi, wj)
    Tinv = np.linalg.inv(T)
    dm = DesignModel(
        model=model, q_r0=q_r0, n=model.n, linear=lin, omega=readonly(omega, None),
        zeta0=readonly(zeta0, None), phi=readonly(phi, None), T=readonly(T, None), Tinv=readonly(Tinv, None),
        At=readonly(Tinv @ A @ T, None), Bt=readonly(Tinv @ B, None), joint_bandwidth=float(wj),
        joint_damping=float(options.joint_damping), omega_ref=float(omega[0]),
        M_fr=readonly(model.M_rf(q_r0), None),
    )
    margins = pbh_margins(dm)
    bad = [k for k, m in enumerate(margins) if m < PBH_TOL]
    if bad:
        k = bad[0]
        raise DesignError(
            f"mode {k + 1} ({omega[k]:.4g} rad/s) is uncontrollable from the joint at q_r0 = {q_r0:g} rad "
            f"(PBH margin {margins[k]:.2g} < {PBH_TOL:g})"
        )
    return dm


def pbh_margins(dm: DesignModel) -> Array:
    """PBH controllability margin of each flexible mode, in the scaled, time-normalised basis.

    ``sigma_min([lambda I - At, Bt]) / ||[At, Bt]||`` at each open-loop flexible eigenvalue
    ``lambda``: zero exactly when the mode is uncontrollable (Hautus), and dimensionless
    thanks to the scaling.  Returned per mode, in ascending frequency.
    """
    At = dm.At / dm.omega_ref
    Bt = dm.Bt / dm.omega_ref
    N = dm.size
    norm = np.linalg.norm(np.hstack([At, Bt]), 2)
    out = np.empty(dm.n)
    for k in range(dm.n):
        w, z = dm.omega[k] / dm.omega_ref, dm.zeta0[k]
        lam = w * complex(-z, np.sqrt(max(0.0, 1.0 - z * z)))
        mat = np.hstack([lam * np.eye(N) - At, Bt.astype(complex)])
        out[k] = np.linalg.svd(mat, compute_uv=False)[-1] / norm
    return out


# ----------------------------------------------------------------------------- closed loop
@dataclass(frozen=True)
class ModeSplit:
    """Closed-loop eigenvalues split into the joint pair and the flexible modes."""

    eigenvalues: CArray  # all, sorted by modulus then imaginary part
    joint: CArray  # the two joint eigenvalues
    flexible: CArray  # one per flexible mode (upper half plane, or -omega*zeta for a real pair)
    damping_ratios: Array  # per flexible mode, ascending frequency
    frequencies_rad_s: Array
    overdamped: tuple[int, ...]  # indices of flexible modes that became a real pair


def split_modes(dm: DesignModel, K: Array) -> ModeSplit:
    """Eigen-analysis of ``A - B K``: which pair is the joint, and each flexible mode's ζ, ω.

    The flexible modes are picked by :func:`fsms_design.modal.beam_modes` (the largest
    participation of the locked modal coordinates); the other two eigenvalues are the joint
    pair.  A flexible mode that became overdamped (two real
    eigenvalues ``l1, l2``) is reported with ``omega = sqrt(l1 l2)`` and
    ``zeta = -(l1 + l2) / (2 omega) >= 1``.
    """
    eigs, vecs = np.linalg.eig(dm.A - dm.B @ K[None, :])
    modes = beam_modes(dm.model, eigs, vecs)
    return ModeSplit(
        eigenvalues=readonly(sort_eigs(eigs), None), joint=modes.other, flexible=modes.eigenvalues,
        damping_ratios=modes.damping_ratios, frequencies_rad_s=modes.frequencies_rad_s,
        overdamped=modes.overdamped,
    )


def loop_margins(dm: DesignModel, K: Array) -> tuple[float, float]:
    """Gain margin [1] and phase margin [deg] of the loop ``K (sI - A)^-1 B`` at the plant input.

    The first two values of :func:`loop_margin_data`.
    """
    gm, pm, _, _ = loop_margin_data(dm, K)
    return gm, pm


def plant_input_loop(dm: DesignModel, K: Array) -> ct.StateSpace:
    """The loop ``L(s) = K (sI - A)^-1 B`` broken at the plant input ``u = ddq_r`` (``u = -L e``).

    Realised in the energy coordinates (module docstring): a similarity transform of
    ``ss(A, B, K, 0)``, so the same transfer function, better conditioned.
    """
    return ct.ss(dm.At, dm.Bt, K[None, :] @ dm.T, np.zeros((1, 1)))


def loop_margin_data(dm: DesignModel, K: Array) -> tuple[float, float, float, float]:
    """Gain margin [1], phase margin [deg] and their crossover frequencies [rad/s] at the plant input.

    python-control :func:`control.stability_margins` on :func:`plant_input_loop` (the loop
    broken at ``u``): ``(gm, pm, w_pc, w_gc)`` with ``w_pc`` the phase crossover (where the
    gain margin is read, ``∠L = −180°``) and ``w_gc`` the gain crossover (``|L| = 1``, where
    the phase margin is read).  ``inf`` margins (and ``nan`` frequencies) when the phase (gain)
    never crosses over.  Where its polynomial method overflows (a loop of high order, e.g.
    12 modes: the polynomial coefficients leave the float range), the margins are read from
    the frequency response on a dense grid instead (20 000 points, log-spaced from 1e-3 rad/s
    to 100 times the fastest open-loop eigenvalue; crossings interpolated by python-control).
    """
    loop = plant_input_loop(dm, K)
    try:
        with np.errstate(all="ignore"):
            gm, pm, _, wpc, wgc, _ = ct.stability_margins(loop)
    except (np.linalg.LinAlgError, ValueError):
        w_max = float(np.max(np.abs(np.linalg.eigvals(dm.A))))
        grid = np.logspace(-3.0, math.log10(100.0 * max(w_max, 1e-2)), 20_000)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(ct.frd(loop, grid))
    return float(gm), float(pm), float(wpc), float(wgc)


def pluck_peaks(dm: DesignModel, K: Array, max_samples: int = 2_000_000) -> tuple[float, float, list[str]]:
    """Peak ``|ddq_r|`` [rad/s^2] and ``|q_r|`` [rad] of the linear closed loop after a 1 mm pluck.

    The response is a sum of modes ``sum_i c_i exp(lambda_i t)`` (eigen-decomposition of
    ``A - B K``), sampled at 40 points per period of the fastest mode still significant (so a
    sampled maximum is within ``1 - cos(pi/40) = 0.3 %`` of the true one) and stopped once the
    bound ``sum_i |c_i| exp(Re lambda_i t)`` falls below the peak found (no later value can
    exceed it).  Every sampled local maximum within 0.5 % of the largest is then refined by
    Brent's method between its neighbouring samples.
    """
    warnings: list[str] = []
    acl = dm.A - dm.B @ K[None, :]
    eigs, vecs = np.linalg.eig(acl)
    if np.max(eigs.real) >= 0.0:
        return np.inf, np.inf, ["closed loop not asymptotically stable: pluck peaks are unbounded"]
    cond = np.linalg.cond(dm.Tinv @ vecs)
    if cond > 1e10:
        warnings.append(f"closed-loop eigenvectors nearly dependent (cond {cond:.2g}): pluck peaks approximate")
    coef = np.linalg.solve(vecs, pluck_state(dm.model, PLUCK_M).astype(complex))
    c_u = (-(K @ vecs)) * coef
    c_q = vecs[0] * coef
    return (_peak_of_modes(c_u, eigs, max_samples, warnings),
            _peak_of_modes(c_q, eigs, max_samples, warnings), warnings)


def _peak_of_modes(c: CArray, eigs: CArray, max_samples: int, warnings: list[str]) -> float:
    """``max_t |sum_i c_i exp(lambda_i t)|`` for a stable, real-valued modal sum."""

    def value(t: float) -> float:
        return abs(float((np.exp(eigs * t) @ c).real))

    t0 = 0.0
    peak = value(0.0)
    candidates: list[tuple[float, float, float]] = [(peak, 0.0, 0.0)]  # (sampled value, t, dt)
    mag = np.abs(c)
    used = 0
    while True:
        env = mag * np.exp(eigs.real * t0)
        bound = float(env.sum())
        if bound <= peak * (1.0 + 1e-9) or bound < 1e-300:
            break
        active = env > 1e-9 * max(bound, peak)
        dt = 2.0 * np.pi / (40.0 * float(np.max(np.abs(eigs[active]))))
        t = t0 + dt * np.arange(0, 4097)
        vals = np.abs((np.exp(np.outer(t, eigs[active])) @ c[active]).real)
        inner = np.nonzero((vals[1:-1] >= vals[:-2]) & (vals[1:-1] >= vals[2:]) & (vals[1:-1] > 0.99 * peak))[0] + 1
        candidates += [(float(vals[i]), float(t[i]), dt) for i in inner]
        peak = max(peak, float(vals.max()))
        t0 = float(t[-1])
        used += len(t)
        if used >= max_samples:
            warnings.append(f"pluck response not settled after {t0:.3g} s: peak over that window")
            break
    for v, tc, dt in candidates:
        if v >= 0.995 * peak and dt > 0.0:
            opt = so.minimize_scalar(lambda s: -value(s), bounds=(max(0.0, tc - dt), tc + dt),
                                     method="bounded", options={"xatol": dt * 1e-6})
            peak = max(peak, -float(opt.fun))
    return peak


def summary_info(dm: DesignModel) -> dict[str, Any]:
    """Information every result carries: the joint pair, scaling and controllability."""
    return {
        "joint_regulation": {
            "bandwidth_rad_s": dm.joint_bandwidth,
            "damping": dm.joint_damping,
        },
        "open_loop": {
            "frequencies_rad_s": dm.omega.tolist(),
            "damping_ratios": dm.zeta0.tolist(),
        },
        "pbh_margins": pbh_margins(dm).tolist(),
        "coupling_factor": ((dm.phi.T @ dm.M_fr) ** 2 / dm.model.M_rr).tolist(),
        "scaling": "energy coordinates xi = [sqrt(M_rr) w_j q_r, w_k eta_k, sqrt(M_rr) dq_r, deta_k], q_f = Phi eta",
    }


def require_finite(K: Array, method: str) -> None:
    """A gain row with a NaN/inf is a failed design, never a result."""
    if not np.all(np.isfinite(K)):
        raise DesignError(f"{method}: the design produced non-finite gains")
