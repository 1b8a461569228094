"""Simulations of the top-level API (:mod:`fsms_design.api`): :func:`simulate` and its :class:`Simulation`."""

from __future__ import annotations

import sys
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..checks import check_setting, check_zeta
from ..config import Mpc
from ..errors import InputError
from ..model import FsmsModel
from ..status import Status, Verdict
from .models import CONTROLLERS, DESIGN_CONTROLLERS, MPC_CONTROLLERS, Array, Design, Model, _as_model, tune

if TYPE_CHECKING:  # types only: these modules load python-control, matplotlib, the simulator
    import pandas as pd
    from matplotlib.figure import Figure

    from ..sim import SimulationResult, SimulationSpec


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
        from ..plots import Panel, Trace, time_response_figure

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
        from ..io import OutputSet, finite_jsonable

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
    from ..progress import progress_enabled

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
    from ..commands.simulate import build_law
    from ..controller import law_from_design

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
             estimator: str | None = None, sample_time: float | None = None, ideal: bool = False, seed: int = 0,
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
        ``"kalman"``, ``"static"`` or ``"least-squares"`` (realistic loop); default ``"kalman"``,
        or the estimator an ``"optimize"`` design was optimised with.
    sample_time
        Controller sample time [s]; default the rig's ``control.sample_time``, or the sample
        time an ``"optimize"`` design was optimised for (its gains are for that loop).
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
        compiling (also under ``FSMS_DESIGN_COMPILE=0``: the argument outranks the
        environment).  A compilation (once per machine and loop) is announced on stderr.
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
    from ..analysis import linear_first_mode
    from ..commands.simulate import summarize
    from ..plant import DisturbanceSpec
    from ..sim import SimulationSpec, check_work
    from ..sim import simulate as _simulate
    from ..sim.codegen import COMPILE_HOOKS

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
    opt = None if design is None else design.optimized
    if opt is not None:  # the loop the gains were optimised on, unless asked otherwise
        sample_time = opt.predicted.sample_time if sample_time is None else sample_time
        estimator = opt.predicted.info.get("estimator", "kalman") if estimator is None else estimator
    estimator = "kalman" if estimator is None else estimator
    for key, value in (("joint_limit", joint_limit), ("horizon", horizon)):
        if value is not None and controller not in MPC_CONTROLLERS:
            raise InputError(key, value, f"None: {key} applies to controller 'mpc', 'mpc-ltv' or 'nmpc'")
    joint_limit = None if joint_limit is None else check_setting(Mpc, "joint_limit", joint_limit, "joint_limit")
    horizon = None if horizon is None else check_setting(Mpc, "horizon", horizon, "horizon")
    if compile not in (None, True, False):
        raise InputError("compile", compile, "None, True or False")
    law, design = _law(model, design, controller, zeta, sample_time, joint_limit, horizon)
    from ..design.optimized import loop_servo

    spec = SimulationSpec(model.fsms, law, estimator=estimator, disturbance=DisturbanceSpec(disturbance, amplitude),
                          duration=duration, sample_time=sample_time, ideal=ideal, seed=seed,
                          q_r0=0.0 if design is None else design.angle, plant_modes=plant_modes,
                          backend={None: "auto", True: "compiled", False: "casadi"}[compile],
                          servo=None if design is None else loop_servo(design.result, model.fsms, sample_time, ideal))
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
