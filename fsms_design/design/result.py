"""The result of a gain synthesis, its JSON form (``tune --json`` / ``--out``) and its reader."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_nesting
from ..errors import InputError
from ..frozen import freeze, readonly
from ..io import finite_jsonable
from ..model import state_names, state_units
from ..status import Status, Verdict, worst
from .options import METHODS

Array = NDArray[np.float64]

#: Marker of a gains file, so ``simulate --gains`` can refuse anything else.
FORMAT = "fsms-design-gains"
FORMAT_VERSION = 1

#: How :func:`~fsms_design.design.core.analyse` words the two warnings the verdict has its own
#: status for; every other warning makes the verdict ``warning``.
UNSTABLE_WARNING = "closed loop not asymptotically stable"
TARGET_WARNING = "target missed"
#: A design meets its target when its least flexible damping is at least this share of it.
TARGET_SHARE = 0.99


def _thaw(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _thaw(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [_thaw(v) for v in obj]
    return obj


@dataclass(frozen=True)
class DesignResult:
    """Gains for a damping target and what they really achieve on the design model.

    Attributes
    ----------
    method, zeta_target, q_r0, n
        How it was designed: method name, target damping ratio [1], joint angle [rad], modes.
    K
        ``(2n+2,)`` state feedback, ``u = ddq_r = -K x`` with
        ``x = [q_r, q_f, dq_r, dq_f]`` [rad/s^2 per state unit].
    G_P, G_D
        ``(n, n)`` flexible gains of Eq. 26/27 [N/m], [N s/m]: for ``imsc`` the matrices
        designed in modal space (Eq. 27/29); for the other methods those the beam-state part of
        ``K`` realises through the reaction ``M_fr u`` (rank one).
    eigenvalues
        All closed-loop eigenvalues of ``A - B K`` (design model), computed from ``K`` [1/s].
    damping_ratios, frequencies_rad_s
        Flexible modes of the closed loop, ascending frequency [1], [rad/s].
    achieved_min_damping
        Least flexible-mode damping ratio [1].
    gain_margin, phase_margin_deg
        Margins of the loop ``K (sI - A)^-1 B`` broken at the plant input [1], [deg]
        (``inf`` if there is no crossover).
    peak_accel_per_mm, peak_angle_per_mm
        Peak ``|ddq_r|`` [rad/s^2] and ``|q_r|`` [rad] of the linear closed loop released
        from a 1 mm static tip deflection.
    info
        Method-specific details (weights found, conditioning, spillover, joint regulation,
        uncertain-set check, warnings), JSON-able.

    The :attr:`verdict` (``ok``, ``warning``, ``target-missed``, ``unstable``) is derived from
    these numbers, so a result read back from a file has it too.
    """

    method: str
    zeta_target: float
    q_r0: float
    n: int
    K: Array
    G_P: Array
    G_D: Array
    eigenvalues: NDArray[np.complex128]
    damping_ratios: Array
    frequencies_rad_s: Array
    achieved_min_damping: float
    gain_margin: float
    phase_margin_deg: float
    peak_accel_per_mm: float
    peak_angle_per_mm: float
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = int(self.n)
        object.__setattr__(self, "n", n)
        for name in ("K", "G_P", "G_D", "damping_ratios", "frequencies_rad_s"):
            object.__setattr__(self, name, readonly(getattr(self, name)))
        object.__setattr__(self, "eigenvalues", readonly(self.eigenvalues, complex))
        shapes = {"K": (2 * n + 2,), "G_P": (n, n), "G_D": (n, n), "damping_ratios": (n,),
                  "frequencies_rad_s": (n,), "eigenvalues": (2 * n + 2,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise InputError(f"{name}: expected shape {shape} for n = {n}, got {getattr(self, name).shape}")
        for name in ("zeta_target", "q_r0", "achieved_min_damping", "gain_margin", "phase_margin_deg",
                     "peak_accel_per_mm", "peak_angle_per_mm"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "info", freeze(finite_jsonable(self.info)))

    def __repr__(self) -> str:  # one line (the dataclass's prints every array and the whole info)
        return (f"DesignResult(method={self.method!r}, n={self.n}, zeta_target={self.zeta_target:g}, "
                f"achieved_min_damping={self.achieved_min_damping:.4g}, verdict={self.verdict.status.value!r})")

    @property
    def states(self) -> list[str]:
        """State names of ``K`` (the order of docs/model.rst)."""
        return state_names(self.n)

    @property
    def target_met(self) -> bool:
        """Whether the least flexible damping is within 1 % below the target, or above it."""
        return self.achieved_min_damping >= TARGET_SHARE * self.zeta_target

    @property
    def verdict(self) -> Verdict:
        """How the design stands (:mod:`fsms_design.status`), the worst that applies.

        ``unstable`` (an eigenvalue of ``A - B K`` with ``Re >= 0``), ``target-missed`` (least
        flexible damping below 0.99 of the target), ``warning`` (any other warning of
        ``info["warnings"]``) or ``ok``; each with a one-line reason and its numbers.
        """
        max_re = float(np.max(self.eigenvalues.real))
        zmin, target = self.achieved_min_damping, self.zeta_target
        found = []
        if max_re >= 0.0:
            found.append(Verdict(Status.UNSTABLE, f"closed loop not asymptotically stable: max Re λ = {max_re:.4g} 1/s",
                                 {"max_real_eigenvalue": max_re}))
        if not self.target_met:
            found.append(Verdict(Status.TARGET_MISSED, f"least flexible damping {zmin:.4g} < {TARGET_SHARE:g} × "
                                 f"target {target:g}", {"achieved_min_damping": zmin, "zeta_target": target}))
        other = [w for w in self.info.get("warnings", ()) if not w.startswith((UNSTABLE_WARNING, TARGET_WARNING))]
        if other:
            found.append(Verdict(Status.WARNING, "; ".join(other), {"warnings": len(other)}))
        if not found:
            return Verdict(Status.OK, f"stable, least flexible damping {zmin:.4g} for target {target:g}",
                           {"achieved_min_damping": zmin, "zeta_target": target, "max_real_eigenvalue": max_re})
        return worst(found)

    def to_json(self) -> dict[str, Any]:
        """The ``tune --json`` object (also what ``--out`` writes and :func:`load_gains` reads)."""
        return finite_jsonable({
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "method": self.method,
            "zeta_target": self.zeta_target,
            "q_r0": self.q_r0,
            "n": self.n,
            "control_law": "u = ddq_r = -K x",
            "states": state_names(self.n),
            "state_units": state_units(self.n),
            "K": self.K,
            "G_P": self.G_P,
            "G_D": self.G_D,
            "closed_loop": {
                "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
                "damping_ratios": self.damping_ratios,
                "frequencies_rad_s": self.frequencies_rad_s,
            },
            "achieved_min_damping": self.achieved_min_damping,
            "target_met": self.target_met,
            "verdict": self.verdict.to_json(),
            "gain_margin": self.gain_margin,
            "phase_margin_deg": self.phase_margin_deg,
            "peak_accel_per_mm": self.peak_accel_per_mm,
            "peak_angle_per_mm": self.peak_angle_per_mm,
            "info": _thaw(self.info),
        })

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> DesignResult:
        """Rebuild a result from :meth:`to_json` output, validating it.

        Raises
        ------
        InputError
            Missing keys, wrong shapes or non-finite gains (one line).
        """
        if not isinstance(d, Mapping):
            raise InputError("gains: expected a JSON object")
        if d.get("format") != FORMAT:
            raise InputError(f"gains: format = {d.get('format')!r}: expected {FORMAT!r} (a `tune --out` file)")
        if d.get("version") != FORMAT_VERSION:
            raise InputError(f"gains: version = {d.get('version')!r}: expected {FORMAT_VERSION}")
        method = d.get("method")
        if method not in METHODS:
            raise InputError(f"gains: method = {method!r}: expected one of {list(METHODS)}")
        n = d.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 12:
            raise InputError(f"gains: n = {n!r}: expected an integer in [1, 12]")
        cl = d.get("closed_loop")
        if not isinstance(cl, Mapping):
            raise InputError("gains: closed_loop: expected an object")
        K = _array(d, "K", (2 * n + 2,))
        eig = _array(cl, "eigenvalues", (2 * n + 2, 2), prefix="closed_loop.")
        _check_verdict(d.get("verdict"))
        return cls(
            method=method, zeta_target=_number(d, "zeta_target"), q_r0=_number(d, "q_r0"), n=n, K=K,
            G_P=_array(d, "G_P", (n, n)), G_D=_array(d, "G_D", (n, n)),
            eigenvalues=eig[:, 0] + 1j * eig[:, 1],
            damping_ratios=_array(cl, "damping_ratios", (n,), prefix="closed_loop."),
            frequencies_rad_s=_array(cl, "frequencies_rad_s", (n,), prefix="closed_loop."),
            achieved_min_damping=_number(d, "achieved_min_damping"),
            gain_margin=_number(d, "gain_margin", none_is=math.inf),
            phase_margin_deg=_number(d, "phase_margin_deg", none_is=math.inf),
            peak_accel_per_mm=_number(d, "peak_accel_per_mm", none_is=math.inf),
            peak_angle_per_mm=_number(d, "peak_angle_per_mm", none_is=math.inf),
            info=d.get("info") or {},
        )


def _check_verdict(v: Any) -> None:
    """A stored verdict (optional: files before it have none) must name a known status.

    The result recomputes its verdict from its numbers, so a stored one is checked for form only.
    """
    if v is None:
        return
    status = v.get("status") if isinstance(v, Mapping) else None
    if status not in {s.value for s in Status}:
        raise InputError(f"gains: verdict.status = {status!r}: expected one of {[s.value for s in Status]}")


def _number(d: Mapping[str, Any], key: str, none_is: float | None = None) -> float:
    v = d.get(key)
    if v is None and none_is is not None and key in d:
        return none_is
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"gains: {key} = {v!r}: expected a finite number")
    return float(v)


def _array(d: Mapping[str, Any], key: str, shape: tuple[int, ...], prefix: str = "") -> Array:
    if key not in d:
        raise InputError(f"gains: {prefix}{key}: missing")
    try:
        arr = np.array(d[key], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"gains: {prefix}{key}: expected numbers of shape {shape}") from None
    if arr.shape != shape:
        raise InputError(f"gains: {prefix}{key}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"gains: {prefix}{key}: expected finite numbers")
    return arr


#: Largest gains file read [bytes]: a ``tune --out`` file of 12 modes is about 20 kB.
MAX_GAINS_BYTES = 10_000_000


def load_gains(path: str | Path) -> DesignResult:
    """Read a ``tune --out`` file.

    Raises
    ------
    InputError
        Unreadable file, invalid JSON (or nested deeper than
        :data:`~fsms_design.checks.MAX_JSON_DEPTH`), or not a valid gains object (one line).
    """
    p = Path(path)
    if p.exists() and not p.is_file():  # a device or a FIFO would be read for ever (/dev/zero)
        raise InputError("gains", str(path), "a regular file written by `tune --out`")
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_GAINS_BYTES + 1)
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"gains = {str(path)!r}: expected a readable gains file ({exc.__class__.__name__})") from None
    if len(raw) > MAX_GAINS_BYTES:
        raise InputError("gains", str(path), f"a gains file of at most {MAX_GAINS_BYTES // 1_000_000} MB "
                                             "(one written by `tune --out` is a few kB)")
    check_nesting(text, str(path), "gains", "JSON", InputError)  # before the recursive parser
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"gains = {str(path)!r}: invalid JSON (line {exc.lineno}: {exc.msg})") from None
    try:
        return DesignResult.from_json(data)
    except InputError as exc:
        raise InputError(f"gains = {str(path)!r}: {exc}") from None
