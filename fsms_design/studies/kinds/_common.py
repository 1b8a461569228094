"""Helpers shared by the closed-loop study kinds (not a kind: the leading underscore keeps it unregistered).

Case functions return plain data (numbers, strings, lists, dicts, numpy arrays): design and
simulation results are turned into dicts here, with the time series decimated for figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ...analysis import closed_loop_metrics
from ...checks import AnyCheck, Choice, Items, check_value
from ...plots import legend_below
from ...status import Status, Verdict, worst
from ..core import Finding, fmt_num

#: Most samples of a time series kept for a figure (a 45 s record at 1 ms is decimated 18x;
#: a 2.4 Hz oscillation keeps > 20 points per period).
MAX_POINTS = 2500
DEG = 180.0 / math.pi


def slug(text: str) -> str:
    """A file-name-safe version of ``text``."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def decimate(t: np.ndarray, max_points: int = MAX_POINTS) -> slice:
    """A stride slice that keeps at most about ``max_points`` samples of ``t``."""
    return slice(None, None, max(1, math.ceil(len(t) / max_points)))


def finite(v: Any) -> float | None:
    """``float(v)`` if finite, else ``None`` (table cells, JSON)."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def design_plain(d: Any) -> dict[str, Any]:
    """The numbers of a :class:`~fsms_design.design.DesignResult` as plain data."""
    return {
        "method": d.method, "zeta_target": d.zeta_target, "n": d.n, "K": np.array(d.K),
        "G_P": np.array(d.G_P), "G_D": np.array(d.G_D), "eigenvalues": np.array(d.eigenvalues),
        "damping_ratios": np.array(d.damping_ratios), "frequencies_rad_s": np.array(d.frequencies_rad_s),
        "achieved_min_damping": d.achieved_min_damping, "gain_margin": d.gain_margin,
        "phase_margin_deg": d.phase_margin_deg, "peak_accel_per_mm": d.peak_accel_per_mm,
        "peak_angle_per_mm": d.peak_angle_per_mm, "warnings": list(d.info.get("warnings", [])),
        "design_time_s": float(d.info.get("design_time_s", float("nan"))),
        "joint_eigenvalues": list(d.info.get("joint_eigenvalues", [])),
    }


def sim_plain(r: Any, *, design_damping: float | None = None, channels: Iterable[str] = (),
              floor: float = 0.05, max_points: int = MAX_POINTS) -> dict[str, Any]:
    """A :class:`~fsms_design.sim.SimulationResult` as plain data: status, metrics, decimated traces.

    ``channels`` are kept (decimated, as ``traces[name]``) where the result has them;
    ``metrics`` are :func:`~fsms_design.analysis.closed_loop_metrics` of the whole record.
    """
    metrics = closed_loop_metrics(r, design_damping=design_damping, floor=floor) if r.n_time > 1 else {}
    sl = decimate(r.t, max_points)
    traces = {"t": np.array(r.t[sl])}
    for ch in channels:
        if r.has(ch):
            traces[ch] = np.array(r.column(ch)[sl])
    return {"status": r.status.value, "message": r.message, "end_time_s": float(r.t[-1]) if r.n_time else 0.0,
            "metrics": metrics, "traces": traces, "saturation": dict(r.saturation), "backend": r.backend,
            "sample_time_s": r.sample_time, "plant_modes": int(r.info.get("plant_modes", 0))}


def zero_phase_lowpass(y: np.ndarray, sample_time: float, corner_rad_s: float, order: int = 2,
                       max_ratio: float = 0.8) -> tuple[np.ndarray, float]:
    """A record low-passed by a Butterworth filter run forward and backward (zero phase), and the corner used.

    Forward and backward squares the magnitude, ``|H(jω)|² = 1/(1 + (ω/ω_c)^{2·order})``, and cancels the
    phase, so a display of the filtered signal lags nothing.  The corner is capped at ``max_ratio`` of the
    Nyquist frequency ``π/T_s`` of the record (a digital design needs ``ω_c`` below it).

    Parameters
    ----------
    y
        Samples at ``sample_time`` [s] (a record of the realistic loop: one row per controller sample).
    corner_rad_s
        Requested corner ``ω_c`` [rad/s].

    Returns
    -------
    tuple
        The filtered samples (a copy of ``y`` when the record is too short to filter) and ``ω_c`` in use.
    """
    from scipy.signal import butter, sosfiltfilt

    nyquist = np.pi / float(sample_time)
    corner = min(float(corner_rad_s), max_ratio * nyquist)
    sos = butter(order, corner / nyquist, output="sos")
    y = np.asarray(y, float)
    if y.size <= 3 * (2 * order + 1):  # sosfiltfilt's default padding needs a longer record
        return y.copy(), corner
    return sosfiltfilt(sos, y), corner


def plant_modes_of(sims: Iterable[Mapping[str, Any] | None]) -> str:
    """The truth-plant order of some :func:`sim_plain` runs, as a table cell or a summary word: ``"5"``,
    ``"5–6"`` (several), or ``"–"`` (none ran)."""
    ps = sorted({int(s["plant_modes"]) for s in sims if s and s.get("plant_modes")})
    if not ps:
        return "–"
    return str(ps[0]) if len(ps) == 1 else f"{ps[0]}–{ps[-1]}"


def metric(sim: Mapping[str, Any] | None, key: str) -> float | None:
    """``sim["metrics"][key]`` or ``None`` (a failed case, a metric that does not apply)."""
    if not sim:
        return None
    return finite(sim.get("metrics", {}).get(key))


def xy_series(xs: Iterable[Any], value: Callable[[Any], Any], fn: Callable[[Any], Any]) -> tuple[np.ndarray, ...]:
    """``(x, y)`` arrays of a figure line: ``y = fn(value(x))`` for each ``x`` where both exist (not ``None``)."""
    px, py = [], []
    for x in xs:
        v = value(x)
        y = None if v is None else fn(v)
        if y is not None:
            px.append(x)
            py.append(y)
    return np.array(px), np.array(py)


# --------------------------------------------------------------------------- parameter checks
def check_params(params: Mapping[str, Any], checks: Mapping[str, AnyCheck]) -> dict[str, Any]:
    """A kind's parameters with every key of ``checks`` checked and converted by the one mechanism.

    Lists come back as tuples; an error names ``study.<key>`` (:func:`fsms_design.checks.check_value`).
    """
    p = dict(params)
    for key, check in checks.items():
        p[key] = check_value(f"study.{key}", p[key], check)
    return p


def distinct(choices: Sequence[str]) -> Items:
    """A non-empty list of distinct members of ``choices``."""
    return Items(Choice(tuple(choices)), distinct=True)


# --------------------------------------------------------------------------- figures
def panel_lines_figure(panels: Sequence[tuple[Any, ...]], *, xlabel: str, ylabel: str = "", title: str = "",
                       logx: bool = False, logy: bool | Sequence[bool] = False, identity: bool = False,
                       sharey: bool = True) -> Any:
    """Side-by-side panels of curves ``label -> (x, y)`` (one panel per loop or per quantity).

    ``panels`` holds ``(title, curves)`` or ``(title, curves, ylabel)``.  As in
    :func:`fsms_design.plots.convergence_figure`, labels sharing the text before ``", "`` share a
    colour and marker in every panel and the rest of the label picks the line style (so
    ``"place, realistic"`` and ``"place, linear prediction"`` are solid and dashed in one colour).
    ``identity`` draws the dashed ``y = x`` reference; ``logy`` may be one flag per panel; log axes label
    the swept x values and
    ``1, 2, 5`` decades in plain numbers.  Axis labels carry units (``name [unit]``).
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    axes = fig.subplots(1, len(panels), sharey=sharey, squeeze=False)[0]
    plain = FuncFormatter(lambda v, _pos: f"{v:g}")
    groups: dict[str, int] = {}
    subs: dict[str, int] = {}
    logys = [bool(logy)] * len(panels) if isinstance(logy, bool) else [bool(v) for v in logy]
    for ax, panel, log_y in zip(axes, panels, logys, strict=True):
        name, curves = panel[0], panel[1]
        lo, hi = math.inf, -math.inf
        for lab, (x, y) in curves.items():
            g, _, rest = lab.partition(", ")
            i = groups.setdefault(g, len(groups))
            j = subs.setdefault(rest, len(subs))
            x, y = np.asarray(x, float), np.asarray(y, float)
            ax.plot(x, y, color=f"C{i % 10}", marker="osd^v<>"[i % 7], ms=4, lw=1.1, fillstyle="none",
                    ls=("-", "--", ":", "-.")[j % 4], label=lab)
            if x.size:
                lo, hi = min(lo, float(np.nanmin(x))), max(hi, float(np.nanmax(x)))
        if identity and math.isfinite(lo):
            ax.plot([lo, hi], [lo, hi], color="0.4", ls="--", lw=0.8, label="y = x")
        xs = np.unique(np.concatenate([np.asarray(x, float) for x, _ in curves.values()] or [np.zeros(0)]))
        if logx:
            ax.set_xscale("log")
            if 0 < xs.size <= 8:  # label the swept values themselves, no minor labels
                ax.set_xticks(xs, [f"{v:g}" for v in xs])
                ax.xaxis.set_minor_formatter(NullFormatter())
        if log_y:
            ax.set_yscale("log")
            ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_formatter(NullFormatter())
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        if len(panel) > 2:
            ax.set_ylabel(panel[2])
    legend_below(fig, axes, fontsize=6.5)  # below the panels: never over a curve
    if ylabel:
        axes[0].set_ylabel(ylabel)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


# --------------------------------------------------------------------------- verdicts of findings
#: Share of the design's (or the target's) damping a simulated loop must realise for its claim to stand:
#: the decay identification of a noisy sampled loop scatters by a few per cent, a loop that realises
#: less than 80 % of what the design promises has lost the claim.
REALISED_SHARE = 0.8


def num(v: Any, unit: str = "") -> str:
    """A number as the report shows it (three significant figures, "–" for a missing one), with its unit."""
    return fmt_num(v, unit)


def design_verdict(d: Mapping[str, Any], what: str = "design") -> Verdict:
    """The verdict of a design from its plain numbers (:func:`design_plain`), by the rule of
    :attr:`fsms_design.design.DesignResult.verdict`: unstable, target-missed, warning, ok."""
    from ...design.result import TARGET_SHARE, TARGET_WARNING, UNSTABLE_WARNING

    zmin, target = float(d["achieved_min_damping"]), float(d["zeta_target"])
    stable = stability_verdict(d, what)
    if not stable.ok:
        return stable
    if not zmin >= TARGET_SHARE * target:
        return Verdict(Status.TARGET_MISSED, f"{what}: least flexible ζ {num(zmin)} below the target {num(target)}")
    other = [w for w in d.get("warnings", ()) if not w.startswith((UNSTABLE_WARNING, TARGET_WARNING))]
    if other:
        return Verdict(Status.WARNING, f"{what}: {other[0]}")
    return Verdict(Status.OK)


def stability_verdict(d: Mapping[str, Any], what: str = "design") -> Verdict:
    """``unstable`` when a closed-loop eigenvalue of a design (:func:`design_plain`) has ``Re >= 0``, else ``ok``."""
    ev = np.asarray(d["eigenvalues"], complex)
    max_re = float(np.max(ev.real)) if ev.size else math.nan
    if not max_re < 0.0:
        return Verdict(Status.UNSTABLE, f"{what}: closed-loop eigenvalue with Re = {num(max_re)} ≥ 0")
    return Verdict(Status.OK)


def run_verdict(v: Mapping[str, Any] | None, what: str) -> Verdict:
    """The verdict of a simulation from its plain status (:func:`sim_plain`); a missing run is ``failed``."""
    if v is None:
        return Verdict(Status.FAILED, f"{what}: the run failed")
    status = Status(v["status"])
    if status is Status.OK:
        return Verdict(Status.OK)
    return Verdict(status, f"{what}: {status.value}" + (f" ({v['message']})" if v.get("message") else ""))


def realised_verdict(realised: float | None, promised: float | None, what: str,
                     share: float = REALISED_SHARE, decay: Mapping[str, Any] | None = None) -> Verdict:
    """``no-decay`` (or the decay's own status and reason, from ``decay``: the ``metrics["decay"]`` of
    :func:`sim_plain`) when no damping was identified, ``target-missed`` below ``share`` of the promise."""
    if realised is None:
        if decay and decay.get("status") not in (None, "ok"):
            return Verdict(decay["status"], f"{what}: no damping measured: {decay.get('reason') or decay['status']}")
        return Verdict(Status.NO_DECAY, f"{what}: no decay identified above the noise floor")
    if promised is not None and realised < share * promised:
        return Verdict(Status.TARGET_MISSED, f"{what}: realised ζ {num(realised)} is below {share:.0%} of the "
                                             f"{num(promised)} promised")
    return Verdict(Status.OK)


#: Share of MPC steps that may overrun the re-plan period before the real-time claim is lost (a rare
#: overrun on a shared machine is a ``warning``; more than 1 % of the steps late is a controller that
#: does not keep its period).
LATE_SHARE = 0.01


def realtime_verdict(stats: Iterable[Mapping[str, Any]], what: str, late_share: float = LATE_SHARE) -> Verdict:
    """The real-time claim of MPC runs: every step's solve within the re-plan period.

    ``stats`` are :meth:`fsms_design.mpc.MpcController.stats` of one or more runs (``period_ms``,
    ``steps_over_period``, ``solve_ms_max``, ``solve_ms_p99``, ``steps``).  ``ok`` when no step was
    slower than the period, ``warning`` when some were (at most ``late_share`` of them),
    ``target-missed`` beyond; without measured steps ``warning`` (nothing to claim).
    """
    st = [s for s in stats if s and s.get("steps")]
    if not st:
        return Verdict(Status.WARNING, f"{what}: no MPC step timed, the real-time claim is not checked")
    steps = sum(int(s["steps"]) for s in st)
    late = sum(int(s.get("steps_over_period") or 0) for s in st)
    worst_ms = max(float(s["solve_ms_max"]) for s in st if s.get("solve_ms_max") is not None)
    p99 = max(float(s["solve_ms_p99"]) for s in st if s.get("solve_ms_p99") is not None)
    period = min(float(s["period_ms"]) for s in st)
    numbers = {"steps": steps, "steps_over_period": late, "solve_ms_max": worst_ms, "solve_ms_p99": p99,
               "period_ms": period}
    if late == 0:
        return Verdict(Status.OK, "", numbers)
    text = (f"{what}: {late} of {steps} steps slower than the {num(period, 'ms')} re-plan period "
            f"(worst solve {num(worst_ms, 'ms')}, p99 {num(p99, 'ms')})")
    status = Status.WARNING if late <= late_share * steps else Status.TARGET_MISSED
    return Verdict(status, text, numbers)


def zeta_text(v: Mapping[str, Any] | None) -> str:
    """A run's identified damping ratio as the report shows it, or "–" with the decay's status (``no-decay``,
    ``fit-poor``) or "run failed" when there is none."""
    if v is None:
        return "– (run failed)"
    x = metric(v, "estimated_damping_ratio")
    if x is not None:
        return num(x)
    dec = (v.get("metrics") or {}).get("decay") or {}
    if dec.get("zeta_at_least") is not None:  # a decay too fast to fit: its bound, not a measurement
        return f"– (too fast to fit: ζ ≳ {dec['zeta_at_least']:.2g})"
    return f"– ({dec.get('status', 'no-decay')})"


def loop_claim(v: Mapping[str, Any] | None, promised: float | None, what: str) -> Verdict:
    """A closed loop's claim "realises its damping": the run's status and the realised ζ against ``promised``
    (:func:`realised_verdict`)."""
    if v is None:
        return run_verdict(None, what)
    decay = (v.get("metrics") or {}).get("decay")
    return worst([run_verdict(v, what), realised_verdict(metric(v, "estimated_damping_ratio"), promised, what,
                                                         decay=decay)])


def finding(text: str, verdicts: Iterable[Verdict]) -> Finding:
    """A finding whose status is the worst of ``verdicts`` (``ok`` for none), with that verdict's reason."""
    w = worst(verdicts)
    return Finding(text, w.status, "" if w.ok else w.reason)
