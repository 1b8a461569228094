"""The result of a simulation (:class:`SimulationResult`, CSV/NPZ output) and how a run's rows become one.

A run never returns NaN silently: afterwards the outputs are scanned (:func:`scan`) for
non-finite values, divergence (``|w_tip| > max_tip_deflection_ratio · L_f`` or
``|dq_r| > max_joint_rate``) and a singular ``M_rf`` (Eq. 28); the result stops at the
first bad sample with that :class:`~fsms_design.status.Status` and keeps everything before
it (:func:`assemble`).
"""

from __future__ import annotations

import io as _io
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..frozen import FrozenMap
from ..io import OutputSet
from ..model import FsmsModel
from ..plant import DisturbanceSpec, motor_effort
from ..status import Status

if TYPE_CHECKING:  # the spec is only a type here
    from .spec import SimulationSpec

Array = NDArray[np.float64]
_UNIT_SUFFIX = {"s": "s", "rad": "rad", "rad/s": "rad_s", "rad/s^2": "rad_s2", "m": "m", "m/s": "m_s",
                "m/s^2": "m_s2", "A": "a", "V": "v", "N": "n", "m/m": "m_m", "1": "1"}
#: Channels the ideal sampled loop adds: the quasi-static effort of the held demand.
EFFORT_CHANNELS: tuple[str, ...] = ("quasi_static_voltage", "quasi_static_current")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """An immutable simulation result.

    Attributes
    ----------
    status, message
        How the run ended, in words.
    data
        ``(n_time, n_channel)`` read-only array; column 0 is the time ``t`` [s].
    channels, units
        Column names and units: ``t``, the state, ``tip_deflection``, then the loop's outputs
        (the ideal sampled loop ends with :data:`EFFORT_CHANNELS`).
    saturation
        Counts of samples (substeps for the current limit) at a limit.
    backend
        ``compiled``, ``casadi``, ``python`` or ``cvodes``.
    info
        Numbers of the run: substeps, servo gains, estimator, wall times [s].
    """

    status: Status
    message: str
    data: Array
    channels: tuple[str, ...]
    units: tuple[str, ...]
    saturation: Mapping[str, int]
    backend: str
    sample_time: float
    ideal: bool
    law: str
    estimator: str | None
    disturbance: DisturbanceSpec
    seed: int
    info: Mapping[str, Any]

    def __post_init__(self) -> None:
        arr = self.data
        if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.flags.owndata
                and not arr.flags.writeable):  # a read-only array of its own (assemble's) is kept, not copied
            arr = np.array(arr, dtype=float)
            arr.setflags(write=False)
        object.__setattr__(self, "data", arr)
        # FrozenMap, not MappingProxyType: results must pickle (study workers return them).
        object.__setattr__(self, "saturation", FrozenMap(self.saturation))
        object.__setattr__(self, "info", FrozenMap(
            {k: FrozenMap(v) if isinstance(v, Mapping) else v for k, v in self.info.items()}))

    def __repr__(self) -> str:  # one line (the dataclass's prints the data)
        end = float(self.data[-1, 0]) if self.data.shape[0] else 0.0
        return (f"SimulationResult(status={self.status.value!r}, law={self.law!r}, samples={self.data.shape[0]}, "
                f"t_end={end:g} s, backend={self.backend!r})")

    @property
    def t(self) -> Array:
        """Sample times [s]."""
        return self.data[:, 0]

    @property
    def n_time(self) -> int:
        """Number of samples kept."""
        return self.data.shape[0]

    @property
    def ok(self) -> bool:
        """Whether the run completed without a problem."""
        return self.status is Status.OK

    @property
    def x(self) -> Array:
        """The truth plant's mechanical states ``(n_time, 2P+2)``, ``[q_r, q_f1..q_fP, dq_r, dq_f1..dq_fP]``.

        The state columns follow ``t`` and precede ``tip_deflection`` in every loop's layout.
        """
        return self.data[:, 1 : self.channels.index("tip_deflection")]

    @property
    def u(self) -> Array:
        """The vibration law's joint-acceleration demand ``ddq_r_cmd`` at each sample [rad/s^2]."""
        return self.column("ddq_r_cmd")

    def column(self, name: str) -> Array:
        """The column ``name`` (read-only view)."""
        try:
            return self.data[:, self.channels.index(name)]
        except ValueError:
            raise KeyError(f"no channel {name!r}; channels: {list(self.channels)}") from None

    def has(self, name: str) -> bool:
        """Whether a channel exists."""
        return name in self.channels

    @property
    def column_names(self) -> tuple[str, ...]:
        """Channel names with a unit suffix, e.g. ``t_s``, ``tip_deflection_m``, ``voltage_v``."""
        return tuple(f"{c}_{_UNIT_SUFFIX.get(u, u.replace('/', '_'))}" for c, u in zip(self.channels, self.units,
                                                                                     strict=True))

    def to_csv(self) -> str:
        """CSV text: a header of :attr:`column_names`, one row per sample (17 significant digits)."""
        buf = _io.StringIO()
        np.savetxt(buf, self.data, delimiter=",", header=",".join(self.column_names), comments="", fmt="%.17g")
        return buf.getvalue()

    def add_to(self, files: OutputSet, stem: str = "simulation") -> dict[str, str]:
        """Add ``<stem>.csv`` and ``<stem>.npz`` to an output set (written when it commits); their paths."""
        def npz(fh: Any) -> None:
            np.savez(fh, data=self.data, columns=np.array(self.column_names), channels=np.array(self.channels),
                     units=np.array(self.units), status=np.array(self.status.value))

        files.add_text(f"{stem}.csv", self.to_csv())
        files.add(f"{stem}.npz", npz)
        paths = files.paths()
        return {"csv": paths[f"{stem}.csv"], "npz": paths[f"{stem}.npz"]}

    def write(self, out_dir: str | Path, stem: str = "simulation") -> dict[str, str]:
        """Write ``<stem>.csv`` and ``<stem>.npz`` together (both or neither, :class:`~fsms_design.io.OutputSet`)."""
        files = OutputSet(out_dir)
        paths = self.add_to(files, stem)
        files.commit()
        return paths



def first_bad_state(model: FsmsModel, xs: Array, *, finite: bool = False) -> int | None:
    """First row of mechanical states that is non-finite or beyond the divergence limits.

    ``finite``: the caller knows every entry is finite (the test is then skipped).
    """
    sim = model.rig.simulation
    n = model.n
    with np.errstate(invalid="ignore"):
        bad = np.abs(xs[:, 1 : n + 1] @ model.tip) > sim.max_tip_deflection_ratio * model.rig.beam.length
        if not finite:
            bad |= ~np.all(np.isfinite(xs), axis=1)
        bad |= np.abs(xs[:, n + 1]) > sim.max_joint_rate
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else None


def scan(model: FsmsModel, data: Array, names: tuple[str, ...], ts: float) -> tuple[int | None, Status, str]:
    """First bad sample, its status and a message (``None`` if the run is clean)."""
    n = model.n
    sim = model.rig.simulation
    # One sum instead of a boolean copy of the whole run: a finite total means every entry is finite
    # (an overflowing sum of finite entries only sends the run to the exact check).
    all_finite = bool(np.isfinite(np.sum(data)))
    candidates: list[tuple[int, Status, str]] = []
    if not all_finite:
        finite = np.all(np.isfinite(data), axis=1)
        if not finite.all():
            k = int(np.flatnonzero(~finite)[0])
            cols = [names[j] for j in np.flatnonzero(~np.isfinite(data[k]))][:3]
            candidates.append((k, Status.DIVERGED, f"non-finite {', '.join(cols)} at t = {k * ts:.6g} s"))
    xs = data[:, : 2 * n + 2]
    k_state = first_bad_state(model, xs if all_finite else np.where(np.isfinite(xs), xs, 0.0), finite=True)
    if k_state is not None:
        w = float(xs[k_state, 1 : n + 1] @ model.tip)
        candidates.append((k_state, Status.DIVERGED,
                           f"diverged at t = {k_state * ts:.6g} s: tip deflection {w:.4g} m, joint rate "
                           f"{xs[k_state, n + 1]:.4g} rad/s (limits {sim.max_tip_deflection_ratio:g} L_f, "
                           f"{sim.max_joint_rate:g} rad/s)"))
    if "flag_singular" in names:
        sing = np.flatnonzero(data[:, names.index("flag_singular")] > 0.5)
        if sing.size:
            k = int(sing[0])
            candidates.append((k, Status.SINGULAR,
                               f"M_rf singular (|cos q_r_hat| < {sim.singular_cos:g}) at t = {k * ts:.6g} s, "
                               f"q_r = {data[k, 0]:.4g} rad"))
    if not candidates:
        return None, Status.OK, ""
    return min(candidates, key=lambda c: c[0])


def assemble(spec: SimulationSpec, rows: Array, names: tuple[str, ...], units: tuple[str, ...],
             status: Status | None, message: str, backend: str, info: dict[str, Any], *,
             effort: bool = False) -> SimulationResult:
    """The result of a run's output ``rows`` (named ``names``): scanned, flags counted, columns labelled.

    Parameters
    ----------
    status, message
        How the loop itself ended (``None``: it ran to the end); a bad sample found by
        :func:`scan` takes precedence.
    effort
        Append :data:`EFFORT_CHANNELS`: the quasi-static voltage and current of the joint
        acceleration actually imposed, ``ddq_r_ref`` (:func:`~fsms_design.plant.motor_effort`).
    """
    ts = spec.sample_time
    k_bad, scan_status, scan_msg = scan(spec.plant_model, rows, names, ts)
    if k_bad is not None:
        rows = rows[:k_bad]
        status, message = scan_status, scan_msg
    elif status is None:
        status = Status.OK
        message = f"completed {rows.shape[0]} samples ({(rows.shape[0] - 1) * ts:.6g} s)"
    flag_cols = [j for j, nm in enumerate(names) if nm.startswith("flag_")]
    saturation = {names[j][5:]: int(np.sum(rows[:, j])) for j in flag_cols if names[j] != "flag_singular"}
    data, ch, un = _labelled(spec, rows, names, units, flag_cols)
    if effort:
        data, ch, un = _with_effort(spec.plant_model, data, ch, un)
    data.setflags(write=False)  # a new array no one else holds: the result keeps it without a copy
    law = spec.law
    return SimulationResult(
        status=status, message=message, data=data, channels=ch, units=un, saturation=saturation,
        backend=backend, sample_time=ts, ideal=spec.ideal, law=str(getattr(law, "name", type(law).__name__)),
        estimator=None if spec.ideal else spec.estimator, disturbance=spec.disturbance, seed=int(spec.seed),
        info={"requested_samples": spec.n_samples, "n_modes": spec.model.n, "plant_modes": spec.plant_model.n,
              "plant_order": spec.plant_order.to_json(), **info},
    )


def _labelled(spec: SimulationSpec, rows: Array, names: tuple[str, ...], units: tuple[str, ...],
              flag_cols: list[int]) -> tuple[Array, tuple[str, ...], tuple[str, ...]]:
    """``t``, the state, ``tip_deflection`` and the other outputs without the flags, with names and units."""
    model = spec.plant_model
    n = model.n
    keep = [j for j in range(len(names)) if j not in flag_cols]
    data = np.empty((rows.shape[0], len(keep) + 2))  # filled in place: one copy of the run, not three
    data[:, 0] = np.arange(rows.shape[0]) * spec.sample_time
    data[:, 1 : 2 * n + 3] = _columns(rows, keep[: 2 * n + 2])
    data[:, 2 * n + 3] = rows[:, 1 : n + 1] @ model.tip
    data[:, 2 * n + 4 :] = _columns(rows, keep[2 * n + 2 :])
    ch = ("t", *(names[j] for j in keep[: 2 * n + 2]), "tip_deflection", *(names[j] for j in keep[2 * n + 2 :]))
    un = ("s", *(units[j] for j in keep[: 2 * n + 2]), "m", *(units[j] for j in keep[2 * n + 2 :]))
    return data, ch, un


def _columns(rows: Array, idx: list[int]) -> Array:
    """``rows[:, idx]``: a view when ``idx`` is a run of consecutive columns (the flags are last), else a take
    (fancy indexing copies at a third of the speed on the long runs)."""
    if idx and idx == list(range(idx[0], idx[-1] + 1)):
        return rows[:, idx[0] : idx[-1] + 1]
    return np.take(rows, idx, axis=1)


def _with_effort(model: FsmsModel, data: Array, channels: tuple[str, ...],
                 units: tuple[str, ...]) -> tuple[Array, tuple[str, ...], tuple[str, ...]]:
    """``data`` with the quasi-static armature voltage [V] and current [A] of each sample appended."""
    volts = amps = np.zeros(0)
    if data.shape[0]:
        n = model.n
        volts, amps = motor_effort(model, data[:, 1 : 2 * n + 3], data[:, channels.index("ddq_r_ref")],
                                   data[:, channels.index("f_tip")])
    return np.column_stack([data, volts, amps]), (*channels, *EFFORT_CHANNELS), (*units, "V", "A")
