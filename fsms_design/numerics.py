"""Numerical building blocks shared by every stage: discretisation, integrators, substeps, pluck shape.

One place for each piece of numerics the workbench uses more than once:

- :func:`zoh` — exact zero-order-hold discretisation of ``dx/dt = A x + B u (+ c)`` by one
  matrix exponential (the Kalman filter, the MPC prediction models, the loop prediction);
  :func:`zoh_batch` the same for a stack of stage models at once (:func:`expm_batch`), and
  :class:`BlockZoh` exactly, without an exponential per stage, when only a block that constant
  states drive changes from stage to stage (the LTV MPC);
- :func:`phi_functions` and :class:`ExponentialRK4` — the exponential time-differencing RK4
  of Cox & Matthews (2002) for ``y' = λ ∘ y + N(y, t)`` with a constant diagonal ``λ``;
  with ``λ = 0`` it *is* classical RK4, so :func:`rk4` is the same stepper (the ideal loop
  and the nonlinear MPC integrate with it);
- :func:`substep_count` — the one rule for how many integration substeps a sample needs;
- :func:`pluck_shape` and :func:`pluck_state` — the static deflection under a tip force, the
  shape every "pluck" starts from (simulation, design peaks, MPC energy scale, robustness).

Nothing here knows about controllers or sensors; the model appears only as the source of
the beam matrices and frequencies.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # the model imports nothing from here; keep the import graph one-way
    from .model import FsmsModel

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- discretisation
def zoh(a: ArrayLike, b: ArrayLike, ts: float, c: ArrayLike | None = None) -> tuple[Array, Array, Array]:
    """Exact zero-order-hold discretisation of ``dx/dt = A x + B u + c``.

    Parameters
    ----------
    a, b
        Continuous matrices, shapes ``(..., nx, nx)`` and ``(..., nx, nu)`` (a batch is allowed).
    ts
        Sample time [s].
    c
        Optional constant drift ``(..., nx)`` (affine term of a linearisation off equilibrium).

    Returns
    -------
    Ad, Bd, cd
        ``x[k+1] = Ad x[k] + Bd u[k] + cd`` exactly for ``u`` held over the sample:
        the blocks of ``expm(Ts [[A, B, c], [0, 0, 0]])``.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    nx, nu = a.shape[-1], b.shape[-1]
    batch = a.shape[:-2]
    cc = np.zeros((*batch, nx)) if c is None else np.asarray(c, float)
    m = np.zeros((*batch, nx + nu + 1, nx + nu + 1))
    m[..., :nx, :nx] = a
    m[..., :nx, nx : nx + nu] = b
    m[..., :nx, -1] = cc
    e = sla.expm(m * ts)
    return e[..., :nx, :nx], e[..., :nx, nx : nx + nu], e[..., :nx, -1]


#: Padé coefficients of degrees 7, 9 and 13 and their norm bounds θ_m (Higham 2005; Al-Mohy & Higham 2009).
_PADE7 = (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0)
_PADE9 = (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0,
          1.0)
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0, 129060195264000.0,
           10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA7, _THETA9, _THETA13 = 0.9504178996162932, 2.097847961257068, 5.371920351148152


def expm_batch(m: Array) -> Array:
    """``expm`` of a stack of small matrices ``(K, n, n)`` at once: Padé 7, 9 or 13 with scaling and squaring.

    The algorithm of :func:`scipy.linalg.expm` (Al-Mohy & Higham 2009: the degree and the scaling
    from ``‖A^k‖^{1/k}``, not ``‖A‖``, so a stiff, badly scaled model is not over-scaled; degrees
    3 and 5 are left out, the sampled beam models never come that close to zero), with one degree and
    scaling for the whole stack (the largest), vectorised over it: scipy's per-matrix calls cost
    ~30 µs each, which for N = 50 stages is most of an LTV step.
    """
    a2 = m @ m
    a4 = a2 @ a2
    a6 = a4 @ a2
    a8 = a4 @ a4

    def d(p: Array, k: int) -> float:  # ‖p‖₁^{1/k}, the largest over the stack
        return float(np.max(np.abs(p).sum(axis=-2))) ** (1.0 / k)

    eye = np.eye(m.shape[-1])
    d8 = d(a8, 8)
    eta3 = max(d(a6, 6), d8)
    if eta3 <= _THETA9:  # degree 7 or 9, no scaling: five products instead of eight
        b = _PADE7 if eta3 <= _THETA7 else _PADE9
        if b is _PADE7:
            u = m @ (b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
            v = b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
        else:
            u = m @ (b[9] * a8 + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
            v = b[8] * a8 + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
        return np.linalg.solve(v - u, v + u)
    eta = min(eta3, max(d8, d(a4 @ a6, 10)))
    sq = max(0, math.ceil(math.log2(eta / _THETA13))) if eta > _THETA13 else 0
    a, a2, a4, a6 = m / 2.0**sq, a2 / 4.0**sq, a4 / 16.0**sq, a6 / 64.0**sq
    b = _PADE13
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
    r = np.linalg.solve(v - u, v + u)
    for _ in range(sq):
        r = r @ r
    return r


def zoh_batch(a: Array, b: Array, ts: float, c: Array) -> tuple[Array, Array, Array]:
    """:func:`~fsms_design.numerics.zoh` of stacks (K, nx, nx), (K, nx, nu), (K, nx), by :func:`expm_batch`."""
    k, nx, nu = b.shape
    m = np.zeros((k, nx + nu + 1, nx + nu + 1))
    m[:, :nx, :nx] = a
    m[:, :nx, nx : nx + nu] = b
    m[:, :nx, -1] = c
    e = expm_batch(m * ts)
    return e[:, :nx, :nx], e[:, :nx, nx : nx + nu], e[:, :nx, -1]



def driven_states(varying: ArrayLike, nonzero: ArrayLike) -> Array | None:
    """The states ``Y`` of a block-triangular split of a stage-varying augmented model (:class:`BlockZoh`).

    Parameters
    ----------
    varying, nonzero
        ``(nx, m)`` masks of the augmented rows ``[A_k | B_k | c_k]`` (``m = nx + nu + 1``): entries that
        change from stage to stage, and entries that may be non-zero at some stage.

    Returns
    -------
    ndarray or None
        ``Y`` (sorted state indices): the rows of the varying entries, closed under "a row reading a state
        of ``Y`` is in ``Y``", so that ``M[Z, Y] = 0``.  ``None`` when no split helps: nothing varies, a
        varying entry reads a state of ``Y`` (``M[Y, Y]`` would change), or ``Y`` is every state.
    """
    var = np.asarray(varying, bool)
    nz = np.asarray(nonzero, bool) | var
    nx = var.shape[0]
    y = var.any(axis=1)
    while True:
        grown = y | nz[:, :nx][:, y].any(axis=1)
        if np.array_equal(grown, y):
            break
        y = grown
    if not y.any() or y.all() or var[:, :nx][:, y].any():
        return None
    return np.nonzero(y)[0]


@dataclass(frozen=True)
class BlockZoh:
    """Exact ZOH of stage models that differ only in how constant "driving" states feed the others.

    With ``Y`` the driven states (:func:`driven_states`) and ``Z`` the rest of the augmented
    variables (the other states, the inputs and the constant 1 of :func:`zoh`), the augmented
    matrix of stage ``k`` is, rows and columns ordered ``(Y, Z)``,

        M_k = [[F, H_k], [0, N]],     exp(Ts M_k) = [[e^{Ts F}, L(H_k)], [0, e^{Ts N}]],

    with ``F`` and ``N`` the same at every stage and the Sylvester-type integral
    ``L(H) = ∫_0^Ts e^{(Ts−τ)F} H e^{τN} dτ`` linear in ``H`` (Van Loan 1978).  So one matrix
    ``K`` (``vec L(H) = K vec H``), built once from the exponentials of the unit couplings, gives
    every stage's exact ZOH by one product: no matrix exponential per stage.  For the LTV MPC
    (acceleration-driven model, Eq. 22) ``Y`` is the beam and ``Z`` the joint, its input and the
    offset: the beam block and the joint's double integrator do not depend on the trajectory.

    Attributes
    ----------
    template
        ``exp(Ts M)`` with ``H = 0`` (m, m): the constant blocks.
    rows, cols
        ``Y`` and ``Z`` (augmented indices).
    gain
        ``K`` of shape ``(len(Y)·len(Z), len(Y)·len(Z))``, row-major ``vec``.
    nx, nu
        Sizes of the state and the input.
    """

    template: Array
    rows: Array
    cols: Array
    gain: Array
    nx: int
    nu: int

    @classmethod
    def build(cls, top: ArrayLike, rows: ArrayLike, ts: float) -> BlockZoh:
        """From one stage's continuous rows ``[A | B | c]`` (nx, m), the driven states ``Y`` and ``Ts`` [s].

        The constant blocks are read from ``top``; its ``M[Y, Z]`` block is ignored.
        """
        top = np.asarray(top, float)
        nx, size = top.shape
        full = np.zeros((size, size))
        full[:nx] = top
        y = np.asarray(rows, int)
        z = np.setdiff1d(np.arange(size), y)
        full[np.ix_(y, z)] = 0.0
        if np.any(full[np.ix_(z, y)] != 0.0):
            raise ValueError("BlockZoh.build: the model is not block-triangular in the given rows (M[Z, Y] != 0)")
        unit = np.repeat(full[None], y.size * z.size, axis=0)
        pos = np.arange(y.size * z.size)
        unit[pos, np.repeat(y, z.size), np.tile(z, y.size)] = 1.0  # E_pq, row-major over (Y, Z)
        gain = sla.expm(unit * ts)[:, y[:, None], z[None, :]].reshape(pos.size, -1).T
        return cls(template=sla.expm(full * ts), rows=y, cols=z, gain=gain, nx=nx, nu=size - nx - 1)

    def __call__(self, h: Array) -> tuple[Array, Array, Array]:
        """``Ad``, ``Bd``, ``cd`` of :func:`zoh` for the stages' couplings ``H_k = M_k[Y, Z]`` (K, |Y|, |Z|)."""
        k = h.shape[0]
        e = np.repeat(self.template[None, : self.nx], k, axis=0)
        e[:, self.rows[:, None], self.cols[None, :]] = (h.reshape(k, -1) @ self.gain.T).reshape(h.shape)
        nx = self.nx
        return e[:, :, :nx], e[:, :, nx : nx + self.nu], e[:, :, -1]


# --------------------------------------------------------------------------- exponential RK4
def phi_functions(z: ArrayLike, kmax: int = 3) -> Array:
    """``φ_0..φ_kmax`` of ETD schemes, ``φ_0 = e^z``, ``φ_{k+1}(z) = (φ_k(z) − 1/k!)/z``.

    For ``|z| < 1`` a 30-term Taylor series ``φ_k = Σ z^j/(j+k)!`` avoids the cancellation of
    the recurrence (the series' truncation error is below 1e-30 there).

    Returns
    -------
    ndarray
        Shape ``(kmax + 1,) + z.shape``.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty((kmax + 1, *z.shape))
    small = np.abs(z) < 1.0
    zs = np.where(small, z, 0.0)
    zl = np.where(small, 1.0, z)
    for k in range(kmax + 1):
        series = sum(zs**j / math.factorial(j + k) for j in range(30))
        if k == 0:
            rec = np.exp(zl)
        else:
            rec = (out[k - 1] - 1.0 / math.factorial(k - 1)) / zl
        out[k] = np.where(small, series, rec)
    return out


@dataclass(frozen=True)
class ExponentialRK4:
    """ETDRK4 (Cox & Matthews 2002) for ``y' = λ ∘ y + N(y, t)`` with a constant diagonal ``λ``.

    The diagonal linear part is integrated exactly, the rest with RK4 weights; for ``λ = 0``
    the scheme is classical RK4, for ``λ h → −∞`` it gives the quasi-static value of the stiff
    components, so it is stable for any stiffness.

    Parameters
    ----------
    lam
        The diagonal linear part [1/s] (0 for the non-stiff components, which then follow
        classical RK4 exactly).
    h
        Step [s].
    """

    lam: tuple[float, ...]
    h: float

    @cached_property
    def coefficients(self) -> dict[str, Array]:
        """``E = e^{λh}``, ``E2 = e^{λh/2}``, ``Q = (h/2) φ1(λh/2)`` and the weights ``f1..f3``."""
        z = np.asarray(self.lam, float) * self.h
        p = phi_functions(z)
        p_half = phi_functions(0.5 * z)
        h = self.h
        return {
            "E": p[0], "E2": p_half[0], "Q": 0.5 * h * p_half[1],
            "f1": h * (p[1] - 3.0 * p[2] + 4.0 * p[3]),
            "f2": h * (2.0 * p[2] - 4.0 * p[3]),
            "f3": h * (4.0 * p[3] - p[2]),
        }

    def step(self, nonlinear: Callable[[Any, Any], Any], y: Any, t: Any) -> Any:
        """One step from ``(y, t)``; ``nonlinear(y, t)`` is ``N``.  Works on SX or DM."""
        c = {k: ca.DM(v) for k, v in self.coefficients.items()}
        h = self.h
        n_u = nonlinear(y, t)
        e2y = c["E2"] * y  # once: SX does not merge the two equal products (same values, fewer operations)
        a = e2y + c["Q"] * n_u
        n_a = nonlinear(a, t + 0.5 * h)
        b = e2y + c["Q"] * n_a
        n_b = nonlinear(b, t + 0.5 * h)
        cc = c["E2"] * a + c["Q"] * (2.0 * n_b - n_u)
        n_c = nonlinear(cc, t + h)
        return c["E"] * y + c["f1"] * n_u + c["f2"] * (n_a + n_b) + c["f3"] * n_c


def rk4(rhs: Callable[[Any, Any], Any], y: Any, t: Any, h: float, steps: int = 1) -> Any:
    """``steps`` classical RK4 steps of ``dy/dt = rhs(y, t)`` from ``(y, t)`` (CasADi SX/DM).

    The same stepper as :class:`ExponentialRK4` with ``λ = 0`` (whose weights reduce to
    RK4's ``1/6, 1/3, 1/3, 1/6``), so the workbench has one RK4.
    """
    size = int(y.numel()) if hasattr(y, "numel") else len(y)
    scheme = ExponentialRK4(tuple(np.zeros(size)), float(h))
    for j in range(steps):
        y = scheme.step(rhs, y, t + j * h)
    return y


# --------------------------------------------------------------------------- substeps
def substep_count(model: FsmsModel, sample_time: float, extra_rates: Sequence[float] = (),
                  ratio: float | None = None, max_step: float | None = None) -> int:
    """Integration substeps per sample: ``h <= max_step`` and ``h ω_max <= ratio``.

    ``ω_max`` is the highest locked-joint modal frequency (the non-stiff part RK4 must
    resolve); ``extra_rates`` are further non-stiff rates [1/s] to resolve; ``ratio``
    defaults to ``simulation.step_frequency_ratio`` and ``max_step`` to
    ``simulation.max_step``.  Stiff linear poles are handled exactly by
    :class:`ExponentialRK4` and need no substeps.
    """
    sim = model.rig.simulation
    w_max = max([float(np.max(model.locked_modes[0])), *extra_rates])
    h_max = min(sim.max_step if max_step is None else max_step,
                (sim.step_frequency_ratio if ratio is None else ratio) / w_max)
    return max(1, math.ceil(sample_time / h_max - 1e-9))


# --------------------------------------------------------------------------- pluck
def pluck_shape(model: FsmsModel) -> Array:
    """Modal coordinates of the static deflection under a tip force, unit tip deflection [m/m].

    ``K_ff q_f = φ(L) F`` scaled so that ``φ(L)^T q_f = 1``.
    """
    y = np.linalg.solve(model.K_ff, model.tip)
    return y / float(model.tip @ y)


def pluck_state(model: FsmsModel, deflection: float, q_r: float = 0.0) -> Array:
    """State at rest at joint angle ``q_r`` with the beam deflected statically by ``deflection`` at the tip.

    The shape is :func:`pluck_shape` (the static response to a tip force), as a pluck.
    """
    y = np.linalg.solve(model.K_ff, model.tip)
    x = np.zeros(2 * model.n + 2)
    x[0] = q_r
    x[1 : model.n + 1] = float(deflection) * y / float(model.tip @ y)
    return x


def tip_compliance(model: FsmsModel) -> float:
    """Static tip deflection per unit tip force, ``φ(L)^T K_ff⁻¹ φ(L)`` [m/N]."""
    return float(model.tip @ np.linalg.solve(model.K_ff, model.tip))


# --------------------------------------------------------------------------- acceleration-driven model
def rk4_accel(model: FsmsModel, x: ca.SX, ddq_r: ca.SX, dt: float, substeps: int) -> ca.SX:
    """The state after ``dt`` [s] of the nonlinear model with ``ddq_r`` held (no tip force).

    ``substeps`` classical RK4 steps of ``f_accel_dynamics(x, [ddq_r, 0])`` (Eq. 14 with the
    joint acceleration prescribed), symbolically.
    """
    f = model.f_accel_dynamics
    w = ca.vertcat(ddq_r, 0.0)
    return rk4(lambda y, _t: f(y, w), x, 0.0, dt / substeps, substeps)


def _step_function(model: FsmsModel, dt: float, substeps: int) -> ca.Function:
    x = ca.SX.sym("x", 2 * model.n + 2)
    u = ca.SX.sym("u")
    return ca.Function("accel_step", [x, u], [rk4_accel(model, x, u, dt, substeps)])


def accel_step(model: FsmsModel, dt: float, substeps: int | None = None) -> ca.Function:
    """CasADi ``x⁺ = F(x, ddq_r)``: one held sample of the nonlinear accel-driven model (:func:`rk4_accel`).

    ``substeps`` defaults to :func:`substep_count` (``h <= simulation.max_step``,
    ``h ω_max <= simulation.step_frequency_ratio``), the rule of the simulator's sampled
    ideal loop, so a loop built on this step follows that loop's trajectory.
    """
    return _step_function(model, float(dt), substeps or substep_count(model, dt))


# --------------------------------------------------------------------------- Riccati
def solve_dare(a: ArrayLike, b: ArrayLike, q: ArrayLike, r: ArrayLike | None = None, *,
               max_doublings: int = 80) -> Array:
    """Stabilising solution of ``X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q`` (symmetrised).

    The input is whitened first (``B R^{-1/2}``, unit weight: the same ``X``, which depends on
    ``B R⁻¹ Bᵀ`` only), then SciPy's Schur method solves it.  Where the Schur reordering fails
    (a closed loop with eigenvalues within ~1e-7 of the unit circle: a nearly unobservable
    slow state of a filter whose measurements are nearly noise-free) the structured doubling
    algorithm (Chu, Fan, Lin & Wang 2004) is used instead: it doubles the horizon of the
    Riccati recursion each iteration, so a closed-loop eigenvalue ``|λ| = 1 − ε`` needs only
    ``log2(1/ε)`` iterations, and it needs no eigenvalue reordering.

    Raises
    ------
    numpy.linalg.LinAlgError
        Neither method converges to a finite, symmetric solution.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    q = 0.5 * (np.asarray(q, float) + np.asarray(q, float).T)
    rr = np.eye(b.shape[1]) if r is None else np.atleast_2d(np.asarray(r, float))
    bw = b @ np.linalg.inv(sla.sqrtm(rr).real)
    try:
        x = sla.solve_discrete_are(a, bw, q, np.eye(b.shape[1]))
        if np.all(np.isfinite(x)):
            return 0.5 * (x + x.T)
    except (ValueError, np.linalg.LinAlgError):
        pass
    return _dare_doubling(a, bw, q, max_doublings)


def _dare_doubling(a: Array, b: Array, q: Array, max_doublings: int) -> Array:
    """Structured doubling for the DARE with unit input weight (see :func:`solve_dare`)."""
    eye = np.eye(a.shape[0])
    ak, gk, hk = a.copy(), b @ b.T, q.copy()
    for _ in range(max_doublings):
        w = np.linalg.solve(eye + gk @ hk, eye)  # (I + G H)^-1
        a_next = ak @ w @ ak
        g_next = gk + ak @ w @ gk @ ak.T
        h_next = hk + ak.T @ hk @ w @ ak
        g_next, h_next = 0.5 * (g_next + g_next.T), 0.5 * (h_next + h_next.T)
        done = np.linalg.norm(h_next - hk) <= 1e-14 * max(1.0, np.linalg.norm(h_next))
        ak, gk, hk = a_next, g_next, h_next
        if done:
            break
    else:
        raise np.linalg.LinAlgError(f"structured doubling did not converge in {max_doublings} doublings")
    if not np.all(np.isfinite(hk)):
        raise np.linalg.LinAlgError("structured doubling diverged")
    return hk
