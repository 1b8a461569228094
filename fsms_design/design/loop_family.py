"""The sampled loop as an affine function of the gains, its eigenvalues and their exact derivatives.

What :mod:`fsms_design.design.optimize` works on (its docstring derives ``M(p) = M_0 + Σ p_i E_i``),
and the effort of a gain in the loop (the peak acceleration after a pluck).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ..model import FsmsModel
from ..prediction import LoopParts, one_period_map, plant_chain_model

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Sharpness of the soft-max of the decay rates, times ``1/σ_min``.
SHARPNESS = 20.0
#: Relative distance within which an eigenvalue counts as one the law cannot move (:func:`fixed_poles`).
FIXED_TOL = 1.0e-4


# --------------------------------------------------------------------------- the loop as a function of p
@dataclass(frozen=True)
class LoopEval:
    """One evaluation of the loop at gains ``p``.

    Attributes
    ----------
    zeta
        ``(P,)`` damping ratio of each plant mode (by locked-mode index) [1].
    zeta_grad
        ``(P, nk)`` its gradient with respect to ``p`` (``None`` when not asked for).
    rate, rate_grad
        Soft-max of the decay rates ``Re s`` of the movable non-beam poles [1/s] and its gradient.
    max_rate
        The largest of those rates [1/s] (the soft-max is above it).
    radius
        Spectral radius of ``M`` (below 1: stable).
    """

    zeta: Array
    zeta_grad: Array | None
    rate: float
    rate_grad: Array | None
    max_rate: float
    radius: float


@dataclass(frozen=True)
class LoopFamily:
    """``M(p) = M_0 + Σ p_i E_i``: the one-period map of one plant as an affine function of the gains.

    Attributes
    ----------
    plant
        The truth plant (``P`` modes) the loop integrates.
    design_modes
        ``n``.
    sample_time
        ``Ts`` [s].
    m0, e
        ``M_0`` and ``E`` ``(nk, N, N)``.
    parts
        The :class:`~fsms_design.prediction.LoopParts` at zero gain (estimator, servo, chain).
    tinv
        ``T⁻¹``: ``K = p T⁻¹``.
    fixed
        Eigenvalues of ``M`` no gain moves (excluded from the decay constraint).
    sharpness
        ``β`` of the soft-max [s].
    """

    plant: FsmsModel
    design_modes: int
    sample_time: float
    m0: Array
    e: Array
    parts: LoopParts
    tinv: Array
    fixed: CArray = field(default_factory=lambda: np.zeros(0, complex))
    sharpness: float = 1.0

    def gain(self, p: Array) -> Array:
        """``K = p T⁻¹``."""
        return np.asarray(p, float) @ self.tinv

    def matrix(self, p: Array) -> Array:
        """``M(p)``."""
        return self.m0 + np.tensordot(np.asarray(p, float), self.e, axes=1)

    def sensitivity(self, w: CArray, v: CArray) -> CArray:
        """``∂z/∂p`` of the eigenvalue with left/right eigenvectors ``w``, ``v`` ``(nk,)``."""
        return np.einsum("a,jab,b->j", w.conj(), self.e, v) / (w.conj() @ v)

    def evaluate(self, p: Array, grad: bool = True) -> LoopEval:
        """Damping per plant mode, the soft-max decay rate of the other movable poles, their gradients."""
        from ..modal import beam_modes

        p = np.asarray(p, float)
        m = self.matrix(p)
        ts = self.sample_time
        z, wl, vr = sla.eig(m, left=True, right=True)
        bm = beam_modes(self.plant, z, vr, sample_time=ts)
        order = np.argsort(np.asarray(bm.locked_mode))
        zeta = np.asarray(bm.damping_ratios, float)[order]
        nk = p.size
        zg = np.zeros((zeta.size, nk)) if grad else None
        need_fd = []
        if grad:
            for row, k in enumerate(order):
                unit = bm.indices[k]
                if len(unit) != 1:
                    need_fd.append(row)
                    continue
                i = unit[0]
                lam = complex(bm.eigenvalues[k])
                dz = self.sensitivity(wl[:, i], vr[:, i])
                dlam = dz / (z[i] * ts)
                if abs(np.exp(lam * ts) - z[i]) > abs(np.exp(lam * ts) - np.conj(z[i])):
                    dlam = dlam.conj()
                r = abs(lam)
                zg[row] = -dlam.real / r + lam.real * (lam.conjugate() * dlam).real / r**3
        beam = {i for u in bm.indices for i in u}
        other = [i for i in range(z.size) if i not in beam and abs(z[i]) > 1e-300]
        other = _without_fixed(z, other, self.fixed)
        rates = np.log(np.abs(z[other])) / ts
        top = float(np.max(rates)) if rates.size else -math.inf
        if rates.size:
            wts = np.exp(self.sharpness * (rates - top))
            smax = top + math.log(float(np.sum(wts))) / self.sharpness
            wts /= np.sum(wts)
        else:
            smax, wts = -math.inf, np.zeros(0)
        rg = None
        if grad:
            rg = np.zeros(nk)
            for wt, i in zip(wts, other, strict=True):
                if wt > 1e-12:
                    rg += wt * (self.sensitivity(wl[:, i], vr[:, i]) / z[i]).real / ts
        if need_fd:
            h = 1e-6 * max(1.0, float(np.max(np.abs(p))))
            for j in range(nk):
                dp = np.zeros(nk)
                dp[j] = h
                up, dn = self.evaluate(p + dp, False).zeta, self.evaluate(p - dp, False).zeta
                for row in need_fd:
                    zg[row, j] = (up[row] - dn[row]) / (2.0 * h)
        return LoopEval(zeta, zg, float(smax), rg, top, float(np.max(np.abs(z))))


def _without_fixed(z: CArray, idx: list[int], fixed: CArray) -> list[int]:
    """``idx`` less the eigenvalue nearest each of ``fixed`` (when it is within :data:`FIXED_TOL`)."""
    out = list(idx)
    for f in fixed:
        if not out:
            break
        d = np.abs(z[out] - f)
        j = int(np.argmin(d))
        if d[j] <= FIXED_TOL * max(1.0, abs(f)):
            out.pop(j)
    return out


def loop_parts(model: FsmsModel, plant: FsmsModel, gain: Array | None = None, *, sample_time: float,
               estimator: str = "kalman", q_r0: float = 0.0) -> LoopParts:
    """The :class:`~fsms_design.prediction.LoopParts` of ``plant``'s loop with the law ``gain`` (default zero).

    The estimator and the servo are designed on ``model`` (the nominal design model), the
    plant chain is ``plant``'s (the nominal truth plant, or a scenario's); the same parts as
    :func:`~fsms_design.prediction.predict_loop` builds.
    """
    from ..controller import design_servo
    from ..estimator import loop_estimator
    from ..sensors import SensorSuite
    from ..sim import servo_rate

    ts = float(sample_time)
    ts_servo, _ = servo_rate(model, ts)
    est = loop_estimator(estimator, model, ts, ts_servo, float(q_r0))
    k = np.zeros(2 * model.n + 2) if gain is None else np.asarray(gain, float).ravel()
    return LoopParts(plant_chain_model(plant, SensorSuite(plant, ts, ts_servo), q_r0), est,
                     design_servo(model, ts_servo), k, ts, ts_servo)


def loop_family(model: FsmsModel, plant: FsmsModel, tinv: Array, *, sample_time: float, estimator: str = "kalman",
                q_r0: float = 0.0) -> LoopFamily:
    """The loop of a plant as an affine function of ``p`` (module docstring).

    The estimator and the servo are designed on ``model`` (the nominal design model), the
    plant chain is ``plant``'s (the nominal truth plant, or a scenario's): :func:`loop_parts`.
    """
    ts = float(sample_time)
    parts = loop_parts(model, plant, sample_time=ts, estimator=estimator, q_r0=q_r0)
    m0 = one_period_map(parts)
    e = np.stack([one_period_map(replace(parts, gain=np.asarray(row, float))) - m0 for row in tinv])
    return LoopFamily(plant, model.n, ts, m0, e, parts, np.asarray(tinv, float))


def fixed_poles(fam: LoopFamily, p: Array) -> CArray:
    """Eigenvalues of ``M(p)`` no gain moves: those that ``M(0)``, ``M(p)`` and ``M(−p/2 + q)`` share.

    (``q`` a fixed pseudo-random row of the size of ``p``.)  A pole uncontrollable or unobservable
    through the law stays exactly where it is for every gain; a defective cluster of them (the
    estimator's repeated filter poles) is perturbed by rounding only, ``eps^(1/m)``, hence the
    matching tolerance :data:`FIXED_TOL` relative.
    """
    q = np.cos(np.arange(1, p.size + 1) * 2.3) * float(np.max(np.abs(p)))
    sets = [np.linalg.eigvals(fam.matrix(g)) for g in (np.zeros_like(p), p, -0.5 * p + q)]
    out = []
    for f in sets[1]:
        if all(np.min(np.abs(other - f)) <= FIXED_TOL * max(1.0, abs(f)) for other in (sets[0], sets[2])):
            out.append(f)
    return np.asarray(out, complex)


def ready_family(fam: LoopFamily, p_ref: Array, sigma_min: float) -> LoopFamily:
    """The family ready for the optimiser: the poles fixed at ``p_ref`` and the soft-max sharpness for ``σ_min``."""
    return replace(fam, fixed=fixed_poles(fam, p_ref), sharpness=SHARPNESS / sigma_min)



# --------------------------------------------------------------------------- effort in the loop
def loop_peak_accel(fam: LoopFamily, p: Array, pluck_m: float = 1.0e-3, max_steps: int = 100_000) -> float:
    """Peak ``|a|`` [rad/s²] of the sampled loop released from a static tip deflection of ``pluck_m``.

    ``X[k+1] = M X[k]`` from the pluck (plant at rest in the deflected shape, estimator at rest
    at zero), ``a[k]`` the last state (the demand of the previous sample); stopped when the
    response has fallen below 1e-4 of its start or after ``max_steps`` samples.
    """
    return map_peak_accel(fam.matrix(p), fam.plant, pluck_m, max_steps)


def map_peak_accel(m: Array, plant: FsmsModel, pluck_m: float = 1.0e-3, max_steps: int = 100_000) -> float:
    """:func:`loop_peak_accel` of a one-period map ``M`` (e.g. ``predict_loop(...).matrix.A``) of ``plant``'s loop."""
    from ..numerics import pluck_shape

    m = np.asarray(m, float)
    x = np.zeros(m.shape[0])
    x[1 : plant.n + 1] = pluck_m * pluck_shape(plant)
    if np.max(np.abs(np.linalg.eigvals(m))) >= 1.0:
        return math.inf
    peak, x0 = 0.0, float(np.linalg.norm(x))
    for k in range(max_steps):
        x = m @ x
        peak = max(peak, abs(float(x[-1])))
        if k % 500 == 499 and np.linalg.norm(x) < 1e-4 * x0:
            break
    return peak
