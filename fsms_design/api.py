"""The top-level API: load a rig, model it, tune gains, predict and simulate the loop, run a study.

Function-first, in the style of python-control: every function takes and returns plain
objects, linear models are :class:`control.StateSpace` systems, and every result has a
one-line ``repr``.  Each name wraps the workbench's own machinery (nothing is computed
differently from the command line): :func:`load_rig` is :func:`fsms_design.config.load_rig`
with per-section overrides, :class:`Model` the symbolic model of Eqs. 3–20
(:class:`~fsms_design.model.FsmsModel`), :func:`tune` the gain synthesis of
:func:`fsms_design.design.tune`, :func:`simulate` the run of ``fsms-design simulate`` (the
same spec, law, metrics and verdict), :func:`predict` the exact linear prediction of the
sampled loop (:func:`fsms_design.prediction.predict_loop`) and :func:`run_study` the study
runner and report writer of ``fsms-design study``.

Examples
--------
>>> import fsms_design as fd
>>> rig = fd.load_rig("unitau", link={"mass": 0.5})
>>> model = fd.Model(rig, modes=2)
>>> design = fd.tune(model, "lqr", zeta=0.05)
>>> sim = fd.simulate(design, duration=10.0)
>>> fig = sim.plot()
>>> round(float(design.damping_ratios.min()), 3), sim.verdict.status.value
(0.05, 'target-missed')

The design meets its target on the 2-mode design model; on the realistic loop (truth
plant of more modes, sensors, estimator) the beam's first mode reaches less: the verdict
says so, and :func:`predict` gives the same number without simulating.

Progress bars (tqdm on stderr) appear only on an interactive terminal, never in CI or in
a pipe; ``progress=`` takes ``True``/``False`` or a callback.  The first simulation of a
loop compiles its C fast path once per machine (announced on stderr; ``compile=False`` or
``FSMS_DESIGN_COMPILE=0`` runs CasADi's virtual machine instead).
"""

from __future__ import annotations

import sys
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .checks import check_angle, check_modes, check_setting, check_zeta
from .config import Mpc, Rig
from .config import load_rig as _load_rig
from .design import DesignOptions, DesignResult
from .errors import InputError
from .model import FsmsModel
from .status import Status, Verdict

if TYPE_CHECKING:  # types only: these modules load python-control, matplotlib, the simulator
    import control as ct
    import pandas as pd
    from matplotlib.figure import Figure

    from .linearize import LinearModel
    from .modal import ModalResult
    from .prediction import LoopPrediction
    from .sim import SimulationResult, SimulationSpec
    from .studies import StudyRun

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
        from .modal import modal_analysis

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
        from .linearize import linearize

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

    @property
    def K(self) -> Array:  # noqa: N802 - the paper's symbol
        """State feedback ``u = ddq_r = -K x``, ``x = [q_r, q_f, dq_r, dq_f]`` [rad/s^2 per state unit]."""
        return self.result.K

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
        from .gains import gains_record

        return gains_record(self.model.fsms, self.result)[1]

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
        from .io import write_json_atomic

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
         options: DesignOptions | Mapping[str, Any] | None = None) -> Design:
    """Gains that damp the beam modes to ``zeta``, with the closed loop they really achieve.

    Parameters
    ----------
    model
        The :class:`Model` (its ``modes`` are designed for).
    method
        ``"imsc"`` (independent modal-space control, Eqs. 26–29, with joint regulation),
        ``"place"`` (pole placement), ``"lqr"`` (modal-energy LQR, weight searched) or
        ``"lmi"`` (robust regional pole placement over payload and angle ranges).
    zeta
        Target damping ratio of the flexible modes, in (0, 1).
    angle
        Joint angle of the design point ``q_r0`` [rad].
    options
        :class:`~fsms_design.design.DesignOptions` or a mapping of its fields.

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
    from .design import tune as _tune

    m = _as_model(model)
    return Design(_tune(m.fsms, method, zeta, angle, _options(options)), m)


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
    from .prediction import predict_loop

    if isinstance(design, Design):
        if gain is not None:
            raise InputError("gain", "given", "no gain with a Design (it has its K)")
        model, k, q0 = design.model, design.K, design.angle
    else:
        model = _as_model(design)
        if gain is None:
            raise InputError("gain", None, f"the law's K ({2 * model.modes + 2} numbers) to predict a model's loop")
        k, q0 = np.asarray(gain, float), 0.0
    q0 = q0 if angle is None else check_angle(angle)
    return predict_loop(model.fsms, k, plant_modes=plant_modes, estimator=estimator, sample_time=sample_time,
                        q_r0=q0, ideal=ideal)


# --------------------------------------------------------------------------- simulations
@dataclass(frozen=True, repr=False, eq=False)
class Simulation:
    """A closed-loop simulation (:func:`simulate`): the samples, the metrics, the prediction and one verdict.

    Attributes
    ----------
    result
        The :class:`~fsms_design.sim.SimulationResult` (every channel with its unit).
    summary
        The ``fsms-design simulate --json`` object of the run (metrics, decay fit,
        prediction, verdict).
    spec
        The :class:`~fsms_design.sim.SimulationSpec` that ran.
    design
        The :class:`Design` whose law ran, or ``None`` (no law, an MPC).

    Examples
    --------
    >>> import fsms_design as fd
    >>> sim = fd.simulate(fd.Model(modes=2), controller="none", duration=2.0)
    >>> float(sim.t[-1]), sim.tip_deflection.shape
    (2.0, (2001,))
    >>> sim
    Simulation('none', 'unitau', realistic, 2 s, status ok, realised zeta ..., verdict ...)
    """

    result: SimulationResult
    summary: Mapping[str, Any]
    spec: SimulationSpec
    design: Design | None = None
    controller: str = field(default="none")

    @property
    def t(self) -> Array:
        """Sample times [s]."""
        return self.result.t

    @property
    def tip_deflection(self) -> Array:
        """True tip deflection ``w(L_f) = φ(L_f)^T q_f`` of the truth plant [m]."""
        return self.result.column("tip_deflection")

    @property
    def joint_angle(self) -> Array:
        """Joint angle ``q_r`` [rad]."""
        return self.result.column("q_r")

    @property
    def voltage(self) -> Array | None:
        """Motor voltage [V]: the amplifier's (realistic loop), the quasi-static one of the demand (ideal
        sampled loop), or ``None`` (the continuous ideal loop has no motor)."""
        for name in ("voltage", "quasi_static_voltage"):
            if self.result.has(name):
                return self.result.column(name)
        return None

    @property
    def damping(self) -> float | None:
        """Damping ratio measured from the tip's decay, or ``None`` where not measured well (see :attr:`verdict`)."""
        return self.summary["realised"]["zeta"]

    @property
    def predicted_damping(self) -> float | None:
        """Least damping ratio of the loop prediction over the truth plant's beam modes (``None``: no prediction)."""
        pred = self.summary.get("predicted")
        return None if pred is None else float(pred["least_damped_zeta"])

    @property
    def verdict(self) -> Verdict:
        """The run's one verdict: how it ended, the prediction, saturation, the target, the measurement."""
        v = self.summary["verdict"]
        return Verdict(Status(v["status"]), v["reason"], v.get("numbers", {}))

    @property
    def status(self) -> Status:
        """How the run itself ended (``ok``, ``diverged``, ``singular_M_rf``, ``failed``)."""
        return self.result.status

    @property
    def channels(self) -> tuple[str, ...]:
        """Names of every recorded channel (:meth:`column`)."""
        return self.result.channels

    def column(self, name: str) -> Array:
        """The samples of channel ``name`` (see :attr:`channels`).

        Parameters
        ----------
        name
            A channel, e.g. ``"dq_r"``, ``"current"``, ``"q_f1_hat"``.

        Returns
        -------
        numpy.ndarray
            Read-only samples.

        Examples
        --------
        >>> import fsms_design as fd
        >>> sim = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5)
        >>> sim.column("dq_r").shape
        (501,)
        """
        return self.result.column(name)

    def to_json(self) -> dict[str, Any]:
        """The ``fsms-design simulate --json`` object of this run (a copy).

        Returns
        -------
        dict
            Metrics, ``predicted``, ``realised``, ``verdict``.

        Examples
        --------
        >>> import fsms_design as fd
        >>> obj = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5).to_json()
        >>> obj["controller"], obj["status"]
        ('none', 'ok')
        """
        import copy

        return copy.deepcopy(dict(self.summary))

    def to_dataframe(self) -> pd.DataFrame:
        """Every channel as a pandas DataFrame indexed by time, columns named with their unit (``tip_deflection_m``).

        Returns
        -------
        pandas.DataFrame
            One row per sample.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install 'fsms-design[dataframe]'``).

        Examples
        --------
        >>> import fsms_design as fd
        >>> df = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5).to_dataframe()
        >>> df.index.name, "tip_deflection_m" in df.columns, len(df)
        ('t_s', True, 501)
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Simulation.to_dataframe needs pandas: pip install 'fsms-design[dataframe]' "
                              "(or pip install pandas)") from None
        names = self.result.column_names
        df = pd.DataFrame(np.array(self.result.data), columns=list(names))
        return df.set_index(names[0])

    def plot(self) -> Figure:
        """Tip deflection, joint angle and motor voltage against time, with the verdict in the title.

        Returns
        -------
        matplotlib.figure.Figure
            Built without pyplot (no ``show()``, no global state); display or save it.

        Examples
        --------
        >>> import fsms_design as fd
        >>> fig = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5).plot()
        >>> [ax.get_ylabel() for ax in fig.axes]
        ['tip deflection [mm]', 'joint angle q_r [rad]', 'motor voltage [V]']
        """
        from .plots import Panel, Trace, time_response_figure

        t = self.t
        panels = [Panel("tip deflection", "mm", [Trace("w(L)", t, 1e3 * self.tip_deflection)]),
                  Panel("joint angle q_r", "rad", [Trace("q_r", t, self.joint_angle)])]
        if self.voltage is not None:
            panels.append(Panel("motor voltage", "V", [Trace("V", t, self.voltage)]))
        zeta = self.damping
        measured = "n/a" if zeta is None else f"{zeta:.4g}"
        title = (f"{self.controller} on {self.spec.model.rig.name}: realised zeta {measured}, "
                 f"verdict {self.verdict.status.value}")
        return time_response_figure(panels, title=title)

    def save(self, out: str | Path) -> dict[str, str]:
        """Write ``simulation.csv``, ``simulation.npz`` and ``summary.json`` into ``out`` (together or not at all).

        Parameters
        ----------
        out
            A folder (created if missing).

        Returns
        -------
        dict
            The paths written (``csv``, ``npz``, ``summary``).

        Examples
        --------
        >>> import tempfile
        >>> import fsms_design as fd
        >>> paths = fd.simulate(fd.Model(modes=1), controller="none", duration=0.5).save(tempfile.mkdtemp())
        >>> sorted(paths)
        ['csv', 'npz', 'summary']
        """
        from .io import OutputSet, finite_jsonable

        files = OutputSet(out)
        paths = {**self.result.add_to(files), "summary": str(Path(out) / "summary.json")}
        files.add_json("summary.json", finite_jsonable({**self.to_json(), "series": paths}))
        files.commit()
        return paths

    def __repr__(self) -> str:
        zeta = self.damping
        loop = "ideal" if self.result.ideal else "realistic"
        return (f"Simulation({self.controller!r}, {self.spec.model.rig.name!r}, {loop}, {self.spec.duration:g} s, "
                f"status {self.status.value}, realised zeta {'n/a' if zeta is None else f'{zeta:.3g}'}, "
                f"verdict {self.verdict.status.value})")


#: Whether this process has announced a compilation on stderr (once per process).
_ANNOUNCED: list[bool] = [False]


def _announce(so: Path) -> None:
    """Say once per process, on stderr, that the C fast path is being compiled (and how to skip it)."""
    if _ANNOUNCED[0]:
        return
    _ANNOUNCED[0] = True
    print(f"fsms-design: compiling the C fast path of this loop (once per machine, cached as {so}); "
          "compile=False or FSMS_DESIGN_COMPILE=0 skips it", file=sys.stderr, flush=True)


def _progress(progress: bool | Callable[[int, int], object] | None, total: int) -> bool | Callable[[int], object]:
    """The simulator's progress argument: a bar on a terminal (``None``), on or off, or a ``(done, total)`` callback."""
    from .progress import progress_enabled

    if progress is None:
        return progress_enabled()
    if not callable(progress):
        return bool(progress)
    done = [0]

    def update(samples: int) -> None:
        done[0] += int(samples)
        progress(done[0], total)
    return update


def _law(model: Model, target: Design | None, controller: str, zeta: float, sample_time: float | None,
         joint_limit: float | None, horizon: int | None) -> tuple[Any, Design | None]:
    """The vibration law of ``simulate`` and the design it came from (the command line's own ``build_law``)."""
    from .commands.simulate import build_law
    from .controller import law_from_design

    if target is not None:
        if controller == "linear":
            return law_from_design(target.result, "linear", q_r0=target.angle, model=model.fsms), target
        return law_from_design(target.result, "eq28", q_r0=target.angle, model=model.fsms,
                               joint_regulation=controller == "eq28-joint"), target
    if controller in MPC_CONTROLLERS:
        args = types.SimpleNamespace(controller=controller, gains=None, zeta=zeta, sample_time=sample_time,
                                     joint_limit=joint_limit, horizon=horizon)
        return build_law(model.fsms, args)[0], None
    if controller == "none":
        return None, None
    if controller.startswith("eq28"):  # Eq. 28 with the IMSC gains, as on the command line
        return _law(model, tune(model, "imsc", zeta), controller, zeta, sample_time, joint_limit, horizon)
    return _law(model, tune(model, controller, zeta), "linear", zeta, sample_time, joint_limit, horizon)


def simulate(target: Design | Model | FsmsModel, *, controller: str | None = None, zeta: float = 0.05,
             duration: float = 10.0, disturbance: str = "pluck", amplitude: float | None = None,
             estimator: str = "kalman", sample_time: float | None = None, ideal: bool = False, seed: int = 0,
             joint_limit: float | None = None, horizon: int | None = None, plant_modes: int | None = None,
             compile: bool | None = None,
             progress: bool | Callable[[int, int], object] | None = None) -> Simulation:
    """Simulate the sampled-data nonlinear closed loop after a disturbance and judge what it achieved.

    The realistic loop of ``fsms-design simulate``: truth plant (more modes than the design
    knows), DC motor and PID servo, potentiometer, tachometer, strain gauges, accelerometer,
    12-bit converters, the estimator and the law, every sample; with ``ideal=True`` ideal
    sensors and a perfect acceleration servo.

    Parameters
    ----------
    target
        A :class:`Design` (its gains run), or a :class:`Model` with a ``controller``.
    controller
        With a design: ``"linear"`` (default, ``u = -K x_hat``), ``"eq28"`` (the literal
        Eq. 28 with its ``G_P``, ``G_D``) or ``"eq28-joint"`` (Eq. 28 plus the design's joint
        regulation).  With a model: ``"none"`` (default), a design method (``"imsc"``,
        ``"place"``, ``"lqr"``, ``"lmi"``, tuned for ``zeta``), ``"eq28"``, ``"eq28-joint"``
        or an MPC (``"mpc"``, ``"mpc-ltv"``, ``"nmpc"``, from the rig's ``[mpc]`` section).
    zeta
        Damping target of a design made here (a model with a design method), in (0, 1).
    duration
        Simulated time [s].
    disturbance
        ``"pluck"`` (released tip deflection), ``"doublet"`` (joint doublet) or ``"tip-doublet"``.
    amplitude
        Disturbance size: m of tip deflection, rad or N (default the rig's ``[disturbance]``).
    estimator
        ``"kalman"``, ``"static"`` or ``"least-squares"`` (realistic loop).
    sample_time
        Controller sample time [s] (default the rig's ``control.sample_time``).
    ideal
        Ideal sensors and a perfect servo (continuous in time for a linear law).
    seed
        Seed of the sensor noise.
    joint_limit
        MPC only: joint stops ``|q_r| <= joint_limit`` [rad].
    horizon
        MPC only: prediction horizon [samples].
    plant_modes
        Modes of the truth plant (default: every beam mode below the Nyquist frequency, at least ``n + 3``).
    compile
        ``None`` (default): the compiled C fast path where a compiler is found, unless
        ``FSMS_DESIGN_COMPILE=0``; ``False``: CasADi's virtual machine; ``True``: insist on
        compiling.  A compilation (once per machine and loop) is announced on stderr.
    progress
        ``None``: a progress bar on an interactive terminal only; ``True``/``False``; or a
        callback ``progress(done, total)`` in samples.

    Returns
    -------
    Simulation
        ``t``, ``tip_deflection``, ``joint_angle``, ``voltage``, ``damping`` (measured),
        ``verdict``, ``to_dataframe()``, ``plot()``.

    Raises
    ------
    InputError, ConfigError
        A bad choice or value (one line naming it), a run beyond the work caps.

    Examples
    --------
    >>> import fsms_design as fd
    >>> model = fd.Model(modes=2)
    >>> sim = fd.simulate(model, controller="mpc", joint_limit=0.1, duration=1.0)
    >>> sim.controller, bool(abs(sim.joint_angle).max() <= 0.1 + 1e-3)
    ('mpc', True)
    >>> calls = []
    >>> _ = fd.simulate(model, controller="none", duration=0.5, progress=lambda done, total: calls.append(done))
    >>> calls[-1]
    501
    """
    from .analysis import linear_first_mode
    from .commands.simulate import summarize
    from .plant import DisturbanceSpec
    from .sim import SimulationSpec, check_work
    from .sim import simulate as _simulate
    from .sim.codegen import COMPILE_HOOKS

    if isinstance(target, Design):
        model, design = target.model, target
        controller = "linear" if controller is None else controller
        if controller not in DESIGN_CONTROLLERS:
            raise InputError("controller", controller, f"one of {list(DESIGN_CONTROLLERS)} with a Design (pass a "
                                                       "Model for another controller)")
    else:
        model, design = _as_model(target), None
        controller = "none" if controller is None else controller
        if controller not in CONTROLLERS:
            raise InputError("controller", controller, f"one of {list(CONTROLLERS)}")
    zeta = check_zeta(zeta)
    for key, value in (("joint_limit", joint_limit), ("horizon", horizon)):
        if value is not None and controller not in MPC_CONTROLLERS:
            raise InputError(key, value, f"None: {key} applies to controller 'mpc', 'mpc-ltv' or 'nmpc'")
    joint_limit = None if joint_limit is None else check_setting(Mpc, "joint_limit", joint_limit, "joint_limit")
    horizon = None if horizon is None else check_setting(Mpc, "horizon", horizon, "horizon")
    if compile not in (None, True, False):
        raise InputError("compile", compile, "None, True or False")
    law, design = _law(model, design, controller, zeta, sample_time, joint_limit, horizon)
    spec = SimulationSpec(model.fsms, law, estimator=estimator, disturbance=DisturbanceSpec(disturbance, amplitude),
                          duration=duration, sample_time=sample_time, ideal=ideal, seed=seed,
                          q_r0=0.0 if design is None else design.angle, plant_modes=plant_modes,
                          backend={None: "auto", True: "compiled", False: "casadi"}[compile])
    check_work(spec)
    COMPILE_HOOKS.append(_announce)
    try:
        result = _simulate(spec, progress=_progress(progress, spec.n_samples))
    finally:
        COMPILE_HOOKS.remove(_announce)
    gain = spec.law.linear_gain() if hasattr(spec.law, "linear_gain") else [0.0]
    zeta_lin, _ = linear_first_mode(model.fsms, gain)
    label = controller if design is None or controller != "linear" else design.method
    args = types.SimpleNamespace(controller=label)  # what summarize reads of the command line's flags
    summary = summarize(result, args, model.rig.name, model.modes, zeta_lin, None if design is None else design.result,
                        law=spec.law, spec=spec)
    summary["controller"] = label
    return Simulation(result, summary, spec, design, label)


# --------------------------------------------------------------------------- studies
@dataclass(frozen=True, repr=False, eq=False)
class StudyOutcome:
    """A study that has run (:func:`run_study`): its result, findings and report.

    Attributes
    ----------
    run
        The :class:`~fsms_design.studies.StudyRun` (result, every case's outcome, errors).
    report
        The report page written (``OUT/<study>/index.html``), or ``None`` without ``out``.

    Examples
    --------
    See :func:`run_study`.
    """

    run: StudyRun
    report: Path | None = None

    @property
    def name(self) -> str:
        """The study's name."""
        return self.run.study.name

    @property
    def ok(self) -> bool:
        """Whether every case ran and the study assembled."""
        return self.run.ok

    @property
    def summary(self) -> str:
        """The one-line result (as in the reports' index), or the error."""
        return self.run.result.summary if self.run.result is not None else self.run.error

    @property
    def findings(self) -> list[str]:
        """The key results in words, with their status."""
        if self.run.result is None:
            return []
        return [f"[{f.status.value}] {f.text}" if getattr(f, "status", None) is not None else f.text
                for f in self.run.result.findings]

    def __repr__(self) -> str:
        where = f", report {self.report}" if self.report is not None else ""
        return f"StudyOutcome({self.name!r}, {self.run.status}, {len(self.run.outcomes)} cases{where})"


def list_studies() -> dict[str, str]:
    """Every study the runner finds: ``./studies``, else the definitions shipped with the package.

    Returns
    -------
    dict
        Study name -> title.

    Examples
    --------
    >>> import fsms_design as fd
    >>> "paper-reproduction" in fd.list_studies()
    True
    """
    from .studies import list_studies as _list

    return _list()


def run_study(name: str | Path, *, quick: bool = False, out: str | Path | None = None, config: str | Path | None = None,
              jobs: int = 1, cache: str | Path | None = None, force: bool = False, pdf: bool = True,
              progress: bool | None = None) -> StudyOutcome:
    """Run one study (a name of :func:`list_studies` or a study TOML file) and optionally write its report.

    Parameters
    ----------
    name
        Study name or file.
    quick
        Apply the study's ``[quick]`` overrides (reduced size, as ``--quick``).
    out
        Reports folder: writes ``out/<study>/index.html`` (and ``report.pdf``) and ``out/index.html``.
    config
        A rig (preset or TOML file) replacing the study's own rigs.
    jobs
        Local worker processes (1: in this process).
    cache
        Case-cache folder (``None``: no cache).
    force
        Recompute every case (the cache is refreshed).
    pdf
        Render the PDF report too (needs WeasyPrint's Pango).
    progress
        ``None``: a bar of the cases on an interactive terminal only; ``True``/``False``.

    Returns
    -------
    StudyOutcome
        The run, its summary and findings, the report's path.

    Raises
    ------
    ConfigError
        An unknown study or a bad study file (before anything runs).

    Examples
    --------
    A study file of one's own (here two assumed modes against the exact cantilever; the
    shipped studies are larger: ``fd.run_study("modal-convergence", quick=True, out="reports")``):

    >>> import pathlib, tempfile
    >>> import fsms_design as fd
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "tiny.toml"
    >>> _ = path.write_text('''
    ... [study]
    ... name = "tiny"
    ... kind = "modal-convergence"
    ... rigs = ["unitau"]
    ... max_modes = 2
    ... joints = ["locked"]
    ... track_modes = 1
    ... ''')
    >>> res = fd.run_study(path)
    >>> res
    StudyOutcome('tiny', ok, 3 cases)
    >>> res.summary
    'n = 2: frequency errors ≤ 0.4 % (modes 1..1); min MAC 0.999974'
    """
    from .checks import Check, check_value
    from .studies import CaseCache, Executors, assemble_study, compute_study, find_study, load_study

    jobs = int(check_value("jobs", jobs, Check(low=1, integer=True), error=InputError))
    rig = _load_rig(config) if config is not None else None
    study = load_study(find_study(str(name)), quick=quick, rig=rig)
    with Executors(jobs) as executors:
        computed = compute_study(study, executors, CaseCache(None if cache is None else str(cache)), force=force,
                                 show_progress=progress)
    run = assemble_study(computed)
    report = None
    if out is not None:
        from .io import writable_folder
        from .report import write_index, write_report

        folder = writable_folder(str(out))
        report = write_report(run, folder, command=f"fsms_design.run_study({study.name!r}, quick={quick})", pdf=pdf)
        write_index(folder)
    return StudyOutcome(run, report)


__all__ = ["CONTROLLERS", "DESIGN_CONTROLLERS", "Design", "Model", "Simulation", "StudyOutcome", "list_studies",
           "load_rig", "predict", "run_study", "simulate", "tune"]
