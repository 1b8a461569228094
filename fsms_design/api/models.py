"""Rigs, models, designs and the loop prediction of the top-level API (:mod:`fsms_design.api`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_angle, check_modes
from ..config import Rig
from ..config import load_rig as _load_rig
from ..design import DesignOptions, DesignResult
from ..errors import InputError
from ..model import FsmsModel
from ..status import Verdict

if TYPE_CHECKING:  # types only: these modules load python-control, matplotlib, the simulator
    import control as ct

    from ..design.optimized import OptimizedDesign, RobustSpec
    from ..linearize import LinearModel
    from ..modal import ModalResult
    from ..prediction import LoopPrediction

Array = NDArray[np.float64]

#: Controllers :func:`simulate` runs on a :class:`Model` (those of ``fsms-design simulate``).
CONTROLLERS: tuple[str, ...] = ("none", "imsc", "place", "lqr", "lmi", "eq28", "eq28-joint", "mpc", "mpc-ltv",
                                "nmpc")
#: Controllers :func:`simulate` runs from a :class:`Design`: its gain row, or Eq. 28 with its ``G_P``, ``G_D``.
DESIGN_CONTROLLERS: tuple[str, ...] = ("linear", "eq28", "eq28-joint")
MPC_CONTROLLERS: tuple[str, ...] = ("mpc", "mpc-ltv", "nmpc")


# --------------------------------------------------------------------------- rigs and models
def load_rig(config: str | Path | Rig | None = None, *, modes: int | None = None,
             **sections: Mapping[str, Any]) -> Rig:
    """Load a rig from a preset or a TOML file, with optional overrides per section.

    Parameters
    ----------
    config
        A preset name (``"unitau"``, the default, or ``"paper-table1"``), a TOML file that
        overrides any subset of its ``base`` preset, or a :class:`~fsms_design.config.Rig`.
    modes
        If given, the rig's ``model.modes`` (1..12).
    **sections
        Overrides, one mapping per section: ``link={"mass": 0.5}``, ``beam={"damping_ratio": 0.01}``;
        checked like a file (unknown keys and out-of-range values are refused).

    Returns
    -------
    Rig
        The validated, frozen rig.

    Raises
    ------
    ConfigError
        An unknown preset or file, an unknown section or key, a value outside its range.

    Examples
    --------
    >>> import fsms_design as fd
    >>> rig = fd.load_rig("unitau", link={"mass": 0.5})
    >>> rig.link.mass, rig.tip_mass
    (0.5, 0.5)
    >>> fd.load_rig(link={"mass": -1.0})
    Traceback (most recent call last):
    ...
    fsms_design.errors.ConfigError: link.mass = -1.0: expected a finite number in [1e-06, 100000] [kg]
    """
    rig = config if isinstance(config, Rig) else _load_rig(config, modes=modes)
    if isinstance(config, Rig) and modes is not None:
        sections = {**sections, "model": {**sections.get("model", {}), "modes": modes}}
    return rig.with_values(**sections) if sections else rig


@dataclass(frozen=True, init=False, repr=False, eq=False)
class Model:
    """A rig's nonlinear model with ``modes`` assumed modes (Eq. 2), derived by Lagrange (Eqs. 3–20).

    Parameters
    ----------
    rig
        A :class:`~fsms_design.config.Rig`, or a preset name or TOML file (:func:`load_rig`);
        default ``unitau``.
    modes
        Number of assumed modes (1..12); default the rig's ``model.modes``.

    Attributes
    ----------
    fsms
        The underlying :class:`~fsms_design.model.FsmsModel` (CasADi functions, mass and
        stiffness matrices, the tip row).

    Examples
    --------
    >>> import fsms_design as fd
    >>> model = fd.Model("unitau", modes=2)
    >>> model
    Model('unitau', modes=2, locked beam modes 15.3, 201 rad/s)
    >>> sys = model.linearize("design")          # a control.StateSpace, input u = ddq_r
    >>> sys.nstates, sys.input_labels
    (6, ['ddq_r'])
    >>> [round(float(w), 1) for w in model.modal("locked").frequencies_rad_s]
    [15.3, 201.4]
    """

    fsms: FsmsModel

    def __init__(self, rig: Rig | str | Path | None = None, modes: int | None = None) -> None:
        if not isinstance(rig, Rig):
            rig = _load_rig(rig)
        n = 0 if modes is None else check_modes(modes, "modes", error=InputError)
        object.__setattr__(self, "fsms", FsmsModel(rig, n))

    @property
    def rig(self) -> Rig:
        """The rig."""
        return self.fsms.rig

    @property
    def modes(self) -> int:
        """Number of assumed modes ``n``."""
        return self.fsms.n

    def modal(self, joint: str = "locked", angle: float = 0.0) -> ModalResult:
        """Modal analysis of the beam modes with the joint locked or free.

        Parameters
        ----------
        joint
            ``"locked"`` (ideal servo, the beam carries ``m_r + m_m``) or ``"free"`` (zero torque).
        angle
            Joint angle ``q_r0`` [rad].

        Returns
        -------
        ModalResult
            Frequencies, damping ratios, the exact cantilever-with-tip-mass reference,
            shapes and joint-to-mode coupling (:func:`fsms_design.modal.modal_analysis`).

        Examples
        --------
        >>> import fsms_design as fd
        >>> res = fd.Model(modes=3).modal("free")
        >>> res.joint, res.n, bool(res.frequencies_rad_s[0] > 15.3)
        ('free', 3, True)
        """
        from ..modal import modal_analysis

        return modal_analysis(self.fsms, joint, angle)  # type: ignore[arg-type]

    def linear_model(self, kind: str = "design", angle: float = 0.0) -> LinearModel:
        """The labelled linearisation (matrices, signal names and units) at rest at ``angle``.

        Parameters
        ----------
        kind
            ``"design"`` (input the joint acceleration ``u = ddq_r``), ``"locked"`` (joint held,
            input the tip force) or ``"free"`` (inputs joint torque and tip force).
        angle
            Joint angle ``q_r0`` [rad].

        Returns
        -------
        LinearModel
            :func:`fsms_design.linearize.linearize`'s result; ``.ss`` is the StateSpace.

        Examples
        --------
        >>> import fsms_design as fd
        >>> lin = fd.Model(modes=1).linear_model("locked")
        >>> lin.states, lin.inputs
        (('q_f1', 'dq_f1'), ('F_tip',))
        """
        from ..linearize import linearize

        return linearize(self.fsms, angle, kind)  # type: ignore[arg-type]

    def linearize(self, kind: str = "design", angle: float = 0.0) -> ct.StateSpace:
        """The linearisation at rest as a python-control ``StateSpace`` with named signals.

        Parameters
        ----------
        kind
            ``"design"``, ``"locked"`` or ``"free"`` (:meth:`linear_model`).
        angle
            Joint angle ``q_r0`` [rad].

        Returns
        -------
        control.StateSpace
            States ``[q_r, q_f, dq_r, dq_f]`` (the locked model drops the joint), outputs
            ``q_r``, ``dq_r``, ``w_tip``, ``dw_tip``, ``y_ee``, ``strain_1..3``, ``a_tip``.

        Examples
        --------
        >>> import control as ct
        >>> import fsms_design as fd
        >>> sys = fd.Model(modes=2).linearize("locked")
        >>> sys.output_labels[:2], bool(max(ct.poles(sys).real) < 0)
        (['w_tip', 'dw_tip'], True)
        """
        return self.linear_model(kind, angle).ss

    def __repr__(self) -> str:
        omega = ", ".join(f"{w:.3g}" for w in self.fsms.locked_modes[0][:3])
        more = ", ..." if self.modes > 3 else ""
        return f"Model({self.rig.name!r}, modes={self.modes}, locked beam modes {omega}{more} rad/s)"


def _as_model(model: Model | FsmsModel | Rig | str | Path | None) -> Model:
    """A :class:`Model` from a model, an :class:`~fsms_design.model.FsmsModel`, a rig or a config."""
    if isinstance(model, Model):
        return model
    if isinstance(model, FsmsModel):
        return Model(model.rig, model.n)
    if model is None or isinstance(model, Rig | str | Path):
        return Model(model)
    raise InputError("model", type(model).__name__, "a Model, an FsmsModel, a Rig or a preset name / TOML file")


# --------------------------------------------------------------------------- designs
@dataclass(frozen=True, repr=False, eq=False)
class Design:
    """Gains for a damping target (:func:`tune`) and what they achieve on the design model.

    Attributes
    ----------
    result
        The :class:`~fsms_design.design.DesignResult` (margins, pluck peaks, ``info``).
    model
        The :class:`Model` it was designed on.
    optimized
        For ``method="optimize"``: the :class:`~fsms_design.design.optimized.OptimizedDesign`
        (loop prediction, realised damping, classical start, history); else ``None``.

    Examples
    --------
    >>> import fsms_design as fd
    >>> design = fd.tune(fd.Model(modes=2), "lqr", zeta=0.05)
    >>> design
    Design('lqr', 'unitau', 2 modes, target zeta 0.05, least 0.05, verdict ok)
    >>> design.K.shape, design.G_P.shape, design.poles.shape
    ((6,), (2, 2), (6,))
    """

    result: DesignResult
    model: Model
    optimized: OptimizedDesign | None = None

    @property
    def K(self) -> Array:  # noqa: N802 - the paper's symbol
        """State feedback ``u = ddq_r = -K x``, ``x = [q_r, q_f, dq_r, dq_f]`` [rad/s^2 per state unit]."""
        return self.result.K

    @property
    def states(self) -> list[str]:
        """The state names ``K`` multiplies, in order: ``q_r, q_f1..q_fn, dq_r, dq_f1..dq_fn``.

        Examples
        --------
        >>> import fsms_design as fd
        >>> design = fd.tune(fd.Model(modes=1), "lqr", zeta=0.05)
        >>> design.states, design.K.shape
        (['q_r', 'q_f1', 'dq_r', 'dq_f1'], (4,))
        """
        return self.result.states

    @property
    def G_P(self) -> Array:  # noqa: N802
        """Flexible position gains of Eq. 26 [N/m]."""
        return self.result.G_P

    @property
    def G_D(self) -> Array:  # noqa: N802
        """Flexible rate gains of Eq. 26 [N s/m]."""
        return self.result.G_D

    @property
    def poles(self) -> NDArray[np.complex128]:
        """Every closed-loop eigenvalue of ``A - B K`` on the design model, recomputed from ``K`` [1/s]."""
        return self.result.eigenvalues

    @property
    def damping_ratios(self) -> Array:
        """Damping ratio of each flexible mode of the closed loop, ascending frequency [1]."""
        return self.result.damping_ratios

    @property
    def frequencies_rad_s(self) -> Array:
        """Natural frequency of each flexible mode of the closed loop [rad/s]."""
        return self.result.frequencies_rad_s

    @property
    def method(self) -> str:
        """The design method."""
        return self.result.method

    @property
    def zeta(self) -> float:
        """The target damping ratio [1]."""
        return self.result.zeta_target

    @property
    def angle(self) -> float:
        """The joint angle of the design point ``q_r0`` [rad]."""
        return self.result.q_r0

    @property
    def verdict(self) -> Verdict:
        """``ok``, ``warning``, ``target-missed`` or ``unstable`` on the design model, with its reason."""
        return self.result.verdict

    def closed_loop(self) -> ct.StateSpace:
        """The closed design loop ``dx/dt = (A - B K) x + B v`` as a python-control ``StateSpace``.

        Returns
        -------
        control.StateSpace
            The design model's outputs and states; the input ``v`` adds to ``u = -K x``.

        Examples
        --------
        >>> import control as ct
        >>> import fsms_design as fd
        >>> design = fd.tune(fd.Model(modes=1), "place", zeta=0.1)
        >>> bool(max(ct.poles(design.closed_loop()).real) < 0)
        True
        """
        import control as ct

        lin = self.model.linear_model("design", self.angle)
        k = self.K[None, :]  # u = -K x + v: y = C x + D u = (C - D K) x + D v (the tip acceleration has D)
        return ct.ss(lin.A - lin.B @ k, lin.B, lin.C - lin.D @ k, lin.D, states=list(lin.states),
                     inputs=["v"], outputs=list(lin.outputs), name=f"{self.method}_closed")

    def to_json(self) -> dict[str, Any]:
        """The object ``fsms-design tune --out`` writes: design, loop prediction, rig and code version.

        Returns
        -------
        dict
            JSON-able (:func:`fsms_design.gains.gains_record`); ``fsms-design regress`` and
            ``simulate --gains`` read it back.

        Examples
        --------
        >>> import fsms_design as fd
        >>> obj = fd.tune(fd.Model(modes=1), "lqr", zeta=0.05).to_json()
        >>> obj["format"], obj["n"], obj["loop_prediction"]["available"]
        ('fsms-design-gains', 1, True)
        """
        from ..gains import gains_record

        if self.optimized is None:
            return gains_record(self.model.fsms, self.result)[1]
        opt = self.optimized  # the record's loop prediction is of the loop the gains were optimised on
        return gains_record(self.model.fsms, self.result, sample_time=opt.predicted.sample_time,
                            estimator=opt.predicted.info.get("estimator"), base=opt.to_json())[1]

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (a gains file for ``regress`` and ``simulate --gains``).

        Parameters
        ----------
        path
            The file.

        Returns
        -------
        Path
            The file written.

        Examples
        --------
        >>> import json, tempfile, pathlib
        >>> import fsms_design as fd
        >>> folder = tempfile.mkdtemp()
        >>> p = fd.tune(fd.Model(modes=1), "lqr", zeta=0.05).save(pathlib.Path(folder) / "gains.json")
        >>> json.loads(p.read_text())["method"]
        'lqr'
        """
        from ..io import write_json_atomic

        write_json_atomic(path, self.to_json())
        return Path(path)

    def __repr__(self) -> str:
        return (f"Design({self.method!r}, {self.model.rig.name!r}, {self.model.modes} modes, target zeta "
                f"{self.zeta:.3g}, least {self.result.achieved_min_damping:.3g}, verdict {self.verdict.status.value})")


def _options(options: DesignOptions | Mapping[str, Any] | None) -> DesignOptions | None:
    if options is None or isinstance(options, DesignOptions):
        return options
    if not isinstance(options, Mapping):
        raise InputError("options", type(options).__name__, "a DesignOptions or a mapping of its fields")
    known = set(DesignOptions.__dataclass_fields__)
    for k in options:
        if k not in known:
            raise InputError(f"options.{k}", options[k], f"one of the options {sorted(known)}")
    return DesignOptions(**options)


def tune(model: Model | FsmsModel, method: str, zeta: float, *, angle: float = 0.0,
         options: DesignOptions | Mapping[str, Any] | None = None, sample_time: float | None = None,
         estimator: str = "kalman", plant_modes: int | None = None, robust: bool | RobustSpec = False,
         realistic: bool = False, seed: int = 0, servo: bool = False) -> Design:
    """Gains that damp the beam modes to ``zeta``, with the closed loop they really achieve.

    Parameters
    ----------
    model
        The :class:`Model` (its ``modes`` are designed for).
    method
        ``"imsc"`` (independent modal-space control, Eqs. 26–29, with joint regulation),
        ``"place"`` (pole placement), ``"lqr"`` (modal-energy LQR, weight searched),
        ``"lmi"`` (robust regional pole placement over payload and angle ranges) or
        ``"optimize"`` (``K`` optimised over the exact prediction of the rig's sampled loop:
        :func:`fsms_design.design.optimize.optimize`, ``tune --method optimize``).
    zeta
        Target damping ratio of the flexible modes, in (0, 1).
    angle
        Joint angle of the design point ``q_r0`` [rad].
    options
        :class:`~fsms_design.design.DesignOptions` or a mapping of its fields.
    sample_time, estimator, plant_modes, robust, realistic, seed, servo
        ``"optimize"`` only: the loop's sample time [s] (default the rig's), estimator, truth
        plant modes (default :func:`~fsms_design.plant.truth_plant_modes`), a robust design
        (``True`` or a :class:`~fsms_design.design.optimized.RobustSpec`), the realistic
        nonlinear check of the design and its start, that simulation's noise seed, and the
        joint servo's PID gains optimised with ``K`` (:func:`simulate` and :func:`predict` of
        the design then use them).

    Returns
    -------
    Design
        ``K``, ``G_P``, ``G_D``, the realised ``poles`` and ``damping_ratios``, ``verdict``.

    Raises
    ------
    InputError
        Unknown method, ``zeta`` outside (0, 1), ``angle`` near +-90 deg, unknown options.
    DesignError
        Uncontrollable modes, an unreachable or infeasible target.

    Examples
    --------
    >>> import fsms_design as fd
    >>> design = fd.tune(fd.Model(modes=2), "lqr", zeta=0.05)
    >>> [round(float(z), 4) for z in design.damping_ratios]
    [0.05, 0.05]
    >>> design.verdict.status.value
    'ok'
    """
    from ..design import OPTIMIZE
    from ..design import tune as _tune

    m = _as_model(model)
    loop_args = {"sample_time": (sample_time, None), "estimator": (estimator, "kalman"),
                 "plant_modes": (plant_modes, None), "robust": (robust, False), "realistic": (realistic, False),
                 "seed": (seed, 0), "servo": (servo, False)}
    if method != OPTIMIZE:
        for key, (value, default) in loop_args.items():
            if value != default:
                raise InputError(key, value, f"only with method {OPTIMIZE!r} (the loop-based design)")
        return Design(_tune(m.fsms, method, zeta, angle, _options(options)), m)
    opt = _optimized(m, zeta, angle, _options(options), sample_time, estimator, plant_modes, robust, realistic, seed,
                     servo)
    return Design(opt.design, m, opt)


def _optimized(m: Model, zeta: float, angle: float, options: DesignOptions | None, sample_time: float | None,
               estimator: str, plant_modes: int | None, robust: bool | RobustSpec, realistic: bool,
               seed: int, servo: bool = False) -> OptimizedDesign:
    """:func:`fsms_design.design.optimize.optimize` with :func:`tune`'s arguments checked."""
    from ..design.optimize import optimize
    from ..design.optimized import RobustSpec

    if robust is True:
        robust = RobustSpec(seed=seed)
    elif robust is False:
        robust = None
    elif not isinstance(robust, RobustSpec):
        raise InputError("robust", robust, "True, False or a RobustSpec")
    for key, flag in (("realistic", realistic), ("servo", servo)):
        if not isinstance(flag, bool):
            raise InputError(key, flag, "True or False")
    return optimize(m.fsms, zeta, q_r0=angle, sample_time=sample_time, estimator=estimator, plant_modes=plant_modes,
                    robust=robust, realistic=realistic, options=options, seed=seed, servo=servo)


# --------------------------------------------------------------------------- the loop prediction
def predict(design: Design | Model | FsmsModel, gain: Any = None, *, angle: float | None = None,
            plant_modes: int | None = None, estimator: str = "kalman", sample_time: float | None = None,
            ideal: bool = False) -> LoopPrediction:
    """The exact linear prediction of the sampled loop: truth plant, motor, servo, sensors, estimator, law.

    Parameters
    ----------
    design
        A :class:`Design`, or a :class:`Model` with a ``gain``.
    gain
        The law's ``K`` (``a = -K x_hat``, ``2n + 2`` numbers) when ``design`` is a model.
    angle
        Joint angle of the operating point [rad] (default: the design's, else 0).
    plant_modes
        Modes of the truth plant (default :func:`~fsms_design.plant.truth_plant_modes`: every
        beam mode below the Nyquist frequency, at least ``n + 3``).
    estimator
        ``"kalman"``, ``"static"`` or ``"least-squares"``.
    sample_time
        Controller sample time [s] (default the rig's ``control.sample_time``).
    ideal
        The ideal loop (perfect servo and sensors) instead of the realistic one.

    Returns
    -------
    LoopPrediction
        Per beam mode of the truth plant its damping ratio and frequency (``modes``),
        ``least_damped_zeta``, ``stable``, ``verdict(target)``.

    Examples
    --------
    >>> import fsms_design as fd
    >>> design = fd.tune(fd.Model(modes=2), "lqr", zeta=0.05)
    >>> pred = fd.predict(design)
    >>> pred.stable, pred.plant_modes, round(float(pred.modes[0].damping_ratio), 3)
    (True, 5, 0.04)
    """
    from ..design.optimized import loop_servo
    from ..prediction import predict_loop

    servo = None
    if isinstance(design, Design):
        if gain is not None:
            raise InputError("gain", "given", "no gain with a Design (it has its K)")
        model, k, q0 = design.model, design.K, design.angle
        servo = loop_servo(design.result, model.fsms, sample_time, ideal)
    else:
        model = _as_model(design)
        if gain is None:
            raise InputError("gain", None, f"the law's K ({2 * model.modes + 2} numbers) to predict a model's loop")
        k, q0 = np.asarray(gain, float), 0.0
    q0 = q0 if angle is None else check_angle(angle)
    return predict_loop(model.fsms, k, plant_modes=plant_modes, estimator=estimator, sample_time=sample_time,
                        q_r0=q0, ideal=ideal, servo=servo)
