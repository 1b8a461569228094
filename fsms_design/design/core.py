"""``tune``: one signature for every gain-synthesis method, one result type."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..checks import check_zeta
from ..errors import InputError
from ..io import dumps
from ..model import FsmsModel
from . import imsc, lmi, lqr, place
from .analysis import (
    Array,
    DesignModel,
    loop_margins,
    pluck_peaks,
    prepare,
    require_finite,
    split_modes,
    summary_info,
)
from .options import METHODS, DesignOptions
from .result import TARGET_SHARE, TARGET_WARNING, UNSTABLE_WARNING, DesignResult

Designer = Callable[[DesignModel, float, DesignOptions], tuple[Array, Array, Array, dict[str, Any]]]

DESIGNERS: dict[str, Designer] = {
    "imsc": imsc.design,
    "place": place.design,
    "lqr": lqr.design,
    "lmi": lmi.design,
}
assert tuple(DESIGNERS) == METHODS


def rig_fingerprint(model: FsmsModel) -> str:
    """Short hash of the rig values and mode count (to match a gains file with its rig).

    Parameters
    ----------
    model : FsmsModel
        The model whose rig and mode count are hashed.

    Returns
    -------
    str
        16 hexadecimal digits of the SHA-256 of the rig's values and ``n``.
    """
    text = dumps({"rig": model.rig.to_dict(), "n": model.n}, indent=None)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def tune(model: FsmsModel, method: str, zeta: float, q_r0: float = 0.0,
         options: DesignOptions | None = None) -> DesignResult:
    """Gains that damp the rig's beam to ``zeta``, and what they really achieve.

    Parameters
    ----------
    model : FsmsModel
        The rig's model; its ``n`` modes are designed for.
    method : {'imsc', 'place', 'lqr', 'lmi'}
        ``"imsc"`` (the paper's Eqs. 26–29 with joint regulation), ``"place"`` (single-input
        pole placement), ``"lqr"`` (modal-energy LQR, weight searched) or ``"lmi"`` (robust
        regional pole placement over payload and angle ranges).
    zeta : float
        Target damping ratio of the flexible modes, in (0, 1).
    q_r0 : float, optional
        Joint angle of the design point [rad]; ``|cos q_r0| >= options.min_cos_angle``.
    options : DesignOptions, optional
        Method options (:class:`~fsms_design.design.DesignOptions`); default ``DesignOptions()``.

    Returns
    -------
    DesignResult
        ``K`` (``u = ddq_r = -K x``), ``G_P``/``G_D`` (Eq. 26), the realised closed-loop poles of
        the design model (recomputed from ``K``), margins and pluck peaks.

    Raises
    ------
    InputError
        Unknown method, ``zeta`` outside (0, 1), ``q_r0`` near +-90 deg, bad options.
    DesignError
        Uncontrollable modes, unreachable or infeasible targets, ill-conditioned placements.

    Examples
    --------
    Pole placement for one mode puts the realised first-mode damping on the target:

    >>> from fsms_design.config import load_rig
    >>> from fsms_design.model import FsmsModel
    >>> res = tune(FsmsModel(load_rig("unitau"), 1), "place", 0.05)
    >>> res.K.shape                      # u = ddq_r = -K x, x = [q_r, q_f1, dq_r, dq_f1]
    (4,)
    >>> round(float(res.damping_ratios[0]), 4)
    0.05
    """
    if method not in METHODS:
        raise InputError(f"method = {method!r}: expected one of {list(METHODS)}")
    zeta = check_zeta(zeta)
    options = options if options is not None else DesignOptions()
    if not isinstance(options, DesignOptions):
        raise InputError(f"options = {options!r}: expected a DesignOptions")
    t0 = time.perf_counter()
    dm = prepare(model, q_r0, options)
    K, g_p, g_d, method_info = DESIGNERS[method](dm, zeta, options)
    K = np.asarray(K, float).ravel()
    require_finite(K, method)
    return analyse(dm, method, zeta, K, g_p, g_d, method_info, options, time.perf_counter() - t0)


def analyse(dm: DesignModel, method: str, zeta: float, K: Array, g_p: Array, g_d: Array,
            method_info: dict[str, Any], options: DesignOptions, elapsed: float = 0.0) -> DesignResult:
    """The closed-loop facts of a gain row ``K`` on the design model, as a :class:`DesignResult`.

    Parameters
    ----------
    dm : DesignModel
        The prepared design model (:func:`~fsms_design.design.analysis.prepare`).
    method : str
        The method's name, recorded in the result.
    zeta : float
        The damping target, in (0, 1).
    K : ndarray, shape (2n+2,)
        The gain row, ``u = ddq_r = -K x``.
    g_p, g_d : ndarray, shape (n, n)
        The paper's ``G_P``, ``G_D`` (Eq. 26) that go with ``K``.
    method_info : dict
        What the method reports about itself (its ``warnings`` are kept).
    options : DesignOptions
        The options the design used.
    elapsed : float, optional
        Design time [s], recorded in the result's ``info``.

    Returns
    -------
    DesignResult
        The realised closed-loop poles, damping ratios and frequencies of the design model
        (docs/model.rst item 5), the margins at the plant input, the pluck peaks and the
        warnings (target missed, unstable, overdamped).
    """
    split = split_modes(dm, K)
    gm, pm = loop_margins(dm, K)
    acc, ang, pluck_warn = pluck_peaks(dm, K)
    achieved = float(np.min(split.damping_ratios))
    info = summary_info(dm)
    info.update(method_info)
    warnings = list(method_info.get("warnings", [])) + pluck_warn
    if split.overdamped:
        warnings.append(f"flexible mode(s) {[k + 1 for k in split.overdamped]} overdamped (real pole pair)")
    if np.max(split.eigenvalues.real) >= 0.0:
        warnings.append(UNSTABLE_WARNING)
    if achieved < TARGET_SHARE * zeta:
        warnings.append(f"{TARGET_WARNING}: least flexible damping {achieved:.4g} < target {zeta:g}")
    info["warnings"] = warnings
    info["joint_eigenvalues"] = [[float(z.real), float(z.imag)] for z in split.joint]
    info["target_error_rel"] = achieved / zeta - 1.0
    info["config"] = dm.model.rig.name
    info["rig_fingerprint"] = rig_fingerprint(dm.model)
    info["options"] = options.to_json()
    info["design_time_s"] = elapsed
    return DesignResult(
        method=method, zeta_target=zeta, q_r0=dm.q_r0, n=dm.n, K=K, G_P=g_p, G_D=g_d,
        eigenvalues=split.eigenvalues, damping_ratios=split.damping_ratios,
        frequencies_rad_s=split.frequencies_rad_s, achieved_min_damping=achieved,
        gain_margin=gm, phase_margin_deg=pm, peak_accel_per_mm=acc, peak_angle_per_mm=ang, info=info,
    )
